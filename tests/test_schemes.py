"""The coupling-scheme registry, the one scenario -> scheme mapping that ``robomould run`` uses,
the accelerators by name, adaptive intervals with every scheme, and a new scheme added as one
small class and one registry line (docs/master.md), checked against the theory of its order."""
from dataclasses import dataclass

import numpy as np
import pytest

from robomould.fmus import oscillator
from robomould.fmus.oscillator import DEFAULT, STIFF, Mass1, Mass2, exact_solution
from robomould.master.cosim import (ACCELERATORS, SCENARIO_ALGORITHMS, SCHEMES, Adaptive, Fixed, GaussSeidel,
                                    Iterative, Jacobi, MemoryObserver, System, register_scheme,
                                    scheme_from_scenario)
from robomould.scenario.errors import UserError
from robomould.scenario.schema import SCHEMA, Scenario

INTERVALS = [1 / 100, 1 / 200, 1 / 400, 1 / 800]


def oscillator_system(case=DEFAULT, bond=False, approx_fc=None):
    """The two-mass oscillator, in-process (the same numbers as the FMUs, test_master_core)."""
    p1, p2 = oscillator.parameters(case)
    s = System()
    s.add_python("m1", Mass1, p1)
    s.add_python("m2", Mass2, p2)
    s.connect("m1.x1", "m2.x1")
    s.connect("m1.v1", "m2.v1")
    s.connect("m2.Fc", "m1.Fc", approx=approx_fc)
    if bond:
        s.power_bond("m1.v1", "m1.Fc", "m2.Fc", "m2.v1", work=("m1.W1", "m2.W2"))
    return s


def errors(system, algorithm, interval, end=1.0, case=DEFAULT, **run):
    """(n, 2) errors of x1, x2 at the communication points against the exact solution (m)."""
    obs = MemoryObserver(["m1.x1", "m2.x2"])
    res = system.run(algorithm, interval=interval, end=end, observers=[obs], **run)
    ex = exact_solution(obs.t, case)
    return np.column_stack([obs["m1.x1"] - ex[:, 0], obs["m2.x2"] - ex[:, 2]]), res


def fitted_order(values):
    return np.polyfit(np.log(INTERVALS), np.log(values), 1)[0]


# ------------------------------------------------------------------ the scenario -> scheme mapping
def test_robomould_run_couples_with_the_scenarios_iterative_settings(monkeypatch, tmp_path):
    """The bug: ``robomould run`` with cosim.algorithm = "iterative" ran Iterative() with the
    class defaults (30, 1e-8, 1e-10), not the scenario's values.  run_scenario is followed up
    to System.run, which records what it is given."""
    from robomould.master.job import run as run_mod

    fake = tmp_path / "fake.fmu"
    fake.write_bytes(b"")
    monkeypatch.setattr(run_mod, "ensure_fmus", lambda d: {"RobotArm": fake, "PowderDEM": fake})
    seen = {}

    class Stop(Exception):
        pass

    def run(self, algorithm, interval, end, **kw):
        seen.update(algorithm=algorithm, interval=interval, params=self._params)
        raise Stop
    monkeypatch.setattr(System, "run", run)
    sc = Scenario({"cosim": {"algorithm": "iterative", "max_iterations": 7, "iteration_rtol": 3e-5,
                             "iteration_atol": 2e-7, "extrapolation": "linear", "coupling_interval_s": 4e-3}})
    with pytest.raises(Stop):
        run_mod.run_scenario(sc, tmp_path / "out", progress=False)
    alg = seen["algorithm"]
    assert type(alg) is Iterative
    assert (alg.max_iterations, alg.rtol, alg.atol, alg.extrapolation) == (7, 3e-5, 2e-7, "linear")
    assert seen["interval"] == Fixed(4e-3)
    assert seen["params"]["powder"]["interpolation"] == "hermite"   # the end-of-step pose is known


def test_scenario_defaults_are_the_schemas():
    cosim = SCHEMA["cosim"]
    alg, ival = scheme_from_scenario(Scenario({"cosim": {"algorithm": "iterative"}}).cosim)
    assert (alg.max_iterations, alg.rtol, alg.atol) == (cosim["max_iterations"].default,
                                                       cosim["iteration_rtol"].default,
                                                       cosim["iteration_atol"].default) == (20, 1e-6, 1e-9)
    assert alg.extrapolation == cosim["extrapolation"].default
    assert ival == Fixed(cosim["coupling_interval_s"].default)
    # a plain dict takes every missing value from the schema too
    alg2, ival2 = scheme_from_scenario({"algorithm": "iterative"})
    assert alg2 == alg and ival2 == ival
    # and so do the scheme classes of the Python API
    assert Iterative() == alg and Jacobi().extrapolation == cosim["extrapolation"].default
    alg, ival = scheme_from_scenario({"adaptive": True})
    assert type(alg) is Jacobi
    assert ival == Adaptive(initial=cosim["coupling_interval_s"].default,
                            tolerance=cosim["adaptive_tolerance_j"].default,
                            h_min=cosim["min_interval_s"].default, h_max=cosim["max_interval_s"].default)


def test_unknown_algorithm_is_refused_naming_the_key_value_and_names():
    # a dict does not pass the schema's choices first: the mapping checks the name itself
    with pytest.raises(UserError) as e:
        scheme_from_scenario({"algorithm": "gauss_seidel"})
    msg = str(e.value)
    assert "cosim.algorithm" in msg and "'gauss_seidel'" in msg
    assert all(n in msg for n in ("jacobi", "gauss_seidel_robot_first", "gauss_seidel_powder_first", "iterative"))
    with pytest.raises(UserError, match="cosim.max_iteration"):
        scheme_from_scenario({"max_iteration": 3})


def test_every_scenario_algorithm_has_a_registered_scheme():
    assert set(SCENARIO_ALGORITHMS) == set(SCHEMA["cosim"]["algorithm"].choices)
    assert all(registered in SCHEMES for registered, _ in SCENARIO_ALGORITHMS.values())


@pytest.mark.parametrize("name,order,interpolation", [
    ("jacobi", None, "constant_acceleration"),
    ("gauss_seidel_robot_first", ["robot", "powder"], "hermite"),
    ("gauss_seidel_powder_first", ["powder", "robot"], "constant_acceleration"),
    ("iterative", None, "hermite")])
def test_powder_interpolation_follows_the_scheme(name, order, interpolation):
    from robomould.master.job.run import powder_interpolation
    alg, _ = scheme_from_scenario({"algorithm": name})
    if order is not None:
        assert list(alg.order) == order
    assert powder_interpolation(alg) == interpolation


# ------------------------------------------------------------------ names in the Python API
def test_names_and_objects_give_the_same_run():
    s = oscillator_system()
    for name, obj in (("jacobi", Jacobi()), ("gauss_seidel", GaussSeidel(["m1", "m2"])),
                      ("iterative", Iterative())):
        a, _ = errors(s, name, 0.01, end=0.2)
        b, _ = errors(s, obj, 0.01, end=0.2)
        assert np.array_equal(a, b), name
    with pytest.raises(UserError, match="algorithm = 'gauss'.*'jacobi'.*'gauss_seidel'.*'iterative'"):
        s.run("gauss", interval=0.01, end=0.1)
    with pytest.raises(UserError, match="accelerator = 'newton'.*aitken, iqn, relaxation"):
        s.run(Iterative(accelerator="newton"), interval=0.01, end=0.1)


def test_a_scheme_object_can_be_run_again():
    """A run binds a copy: the options object holds no run state."""
    s = oscillator_system()
    alg = Jacobi(extrapolation="linear")
    a, _ = errors(s, alg, 0.01, end=0.3)
    b, _ = errors(s, alg, 0.01, end=0.3)
    assert np.array_equal(a, b) and not hasattr(alg, "y0")


@pytest.mark.parametrize("accelerator", sorted(ACCELERATORS))
def test_every_accelerator_converges_to_the_same_step(accelerator):
    """Stiff coupling (dc h / m = 1 at 10 ms, where explicit coupling is at its limit): the fixed
    point of each step does not depend on how it is reached, so every accelerator gives the
    IQN-ILS result within the iteration tolerance (relaxation needs ω < 1 here)."""
    s = oscillator_system(case=STIFF)
    tol = dict(rtol=1e-10, atol=1e-12, max_iterations=200, strict=True)
    ref, r_ref = errors(s, Iterative(extrapolation="linear", **tol), 0.01, end=0.5, case=STIFF)
    got, r = errors(s, Iterative(extrapolation="linear", accelerator=accelerator,
                                 omega=0.5 if accelerator == "relaxation" else 1.0, **tol), 0.01, end=0.5, case=STIFF)
    assert r.stats.not_converged == 0
    assert np.max(np.abs(got - ref)) < 1e-8
    if accelerator != "iqn":   # the quasi-Newton update needs the fewest iterations
        assert np.mean(r.stats.iterations) > np.mean(r_ref.stats.iterations)


@pytest.mark.parametrize("name", ["jacobi", "gauss_seidel", "iterative"])
def test_adaptive_interval_with_every_scheme(name):
    """The PI controller drives any scheme: the interval adapts, and the run lands on the end
    time and on every sampling point."""
    s = oscillator_system(bond=True)
    obs = MemoryObserver(["m1.x1"], interval=0.05)
    res = s.run(name, interval=Adaptive(initial=1e-3, tolerance=1e-3, h_min=1e-5, h_max=2e-2), end=0.5,
                observers=[obs])
    assert res.end_tick == 500_000_000
    assert list(obs.ticks) == [k * 50_000_000 for k in range(11)]
    iv = res.stats.intervals
    assert max(iv) > 2 * min(iv)


# ------------------------------------------------------------------ a new scheme: one class, one line
@dataclass
class LinearFirstGaussSeidel(GaussSeidel):
    """Gauss-Seidel whose first slave always gets linearly extrapolated inputs (they come from
    the previous steps only); the later slaves get the scheme's approximation of the values
    just computed."""

    def inputs(self, k, h, y1, ext):
        if k == 0:
            return self.held(h, linear=True)
        return super().inputs(k, h, y1, ext)


@pytest.fixture
def linear_first():
    register_scheme("gauss_seidel_linear_first", LinearFirstGaussSeidel)
    yield "gauss_seidel_linear_first"
    del SCHEMES["gauss_seidel_linear_first"]


def test_new_scheme_has_the_order_its_connections_give(linear_first):
    """Theory.  Over a step a held input differs from the exact signal by its mean offset,
    -h/2 u' held at the step start, +h/2 u' held at the step end, O(h²) when linear; to first
    order in h the global error is the sum of the linear system's responses to these offsets,
    one per connection.  With m1 first (Mass1 has no feedthrough, so the values it passes on
    are its own): m1's input Fc is extrapolated linearly (second order), m2's inputs x1, v1
    are held at the end values just computed (first order).  So the new scheme is first order,
    and its error is that of x1, v1 held at the end: e_new = (e_GS - e_J)/2 + O(h²), with
    e_GS = (-R_Fc + R_x)h/2 (Gauss-Seidel zoh, m1 first) and e_J = -(R_Fc + R_x)h/2 (Jacobi zoh).
    With extrapolation = "linear" every input is second order: order 2."""
    s = oscillator_system()
    order = ["m1", "m2"]
    new, gs, jac = [], [], []
    for h in INTERVALS:
        new.append(errors(s, SCHEMES[linear_first](order), h)[0])
        gs.append(errors(s, GaussSeidel(order), h)[0])
        jac.append(errors(s, Jacobi(), h)[0])
    e_new = [np.abs(e).max() for e in new]
    rest = [np.abs(n - (g - j) / 2).max() for n, g, j in zip(new, gs, jac)]
    print(f"linear first, zoh after: errors {np.round(e_new, 6)} -> order {fitted_order(e_new):.3f}; "
          f"e_new - (e_GS - e_J)/2: {np.round(rest, 6)} -> order {fitted_order(rest):.3f}")
    assert fitted_order(e_new) == pytest.approx(1.0, abs=0.15)
    assert fitted_order(rest) == pytest.approx(2.0, abs=0.15)   # the first-order part is the downstream's
    assert rest[-1] < 0.1 * e_new[-1]
    # by name (order of add_*), as System.run(algorithm=...) takes it
    lin = [np.abs(errors(s, linear_first, h, extrapolation="linear")[0]).max() for h in INTERVALS]
    print(f"linear first, linear after: {np.round(lin, 7)} -> order {fitted_order(lin):.3f}")
    assert fitted_order(lin) == pytest.approx(2.0, abs=0.15)
    # with extrapolation = "linear" it is Gauss-Seidel linear; with zoh, Gauss-Seidel with a
    # linear approximation on the first slave's inputs only (why it is not in the product registry)
    a, _ = errors(s, linear_first, 0.01, extrapolation="linear")
    b, _ = errors(s, GaussSeidel(order, extrapolation="linear"), 0.01)
    assert np.array_equal(a, b)
    c, _ = errors(s, LinearFirstGaussSeidel(order), 0.01)
    d, _ = errors(oscillator_system(approx_fc="linear"), GaussSeidel(order), 0.01)
    assert np.array_equal(c, d)


def test_saved_master_state_names_no_module_of_ours():
    """The master state in a checkpoint is plain Python and numpy: moving a class between
    modules cannot make a saved checkpoint unreadable."""
    import pickle
    saved = []
    oscillator_system(bond=True).run(Iterative(extrapolation="linear"), interval=0.01, end=0.1,
                                     checkpoint=lambda st: saved.append(st), checkpoint_interval=0.05)
    assert saved and b"robomould" not in pickle.dumps(saved[-1]["coupling"])
    assert saved[-1]["coupling"]["stats"]["steps"] == 5
