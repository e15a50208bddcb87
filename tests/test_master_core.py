"""Master plumbing: integer ticks, observers (HDF5 readable while running), API errors,
and the in-process Python slave giving the same numbers as the FMU."""
import h5py
import numpy as np
import pytest

from robomould.fmus import oscillator
from robomould.fmus.oscillator import Mass1, Mass2
from robomould.master.cosim.system import Adaptive, GaussSeidel, Jacobi, System
from robomould.scenario.errors import UserError
from robomould.master.cosim.observers import HDF5Writer, MemoryObserver
from robomould.scenario.ticks import exact_ticks, ticks_grid, to_seconds, to_ticks


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    return oscillator.build(tmp_path_factory.getbasetemp() / "oscillator_fmus")


def python_system(bond=False):
    s = System()
    s.add_python("m1", Mass1)
    s.add_python("m2", Mass2)
    s.connect("m1.x1", "m2.x1")
    s.connect("m1.v1", "m2.v1")
    s.connect("m2.Fc", "m1.Fc")
    if bond:
        s.power_bond("m1.v1", "m1.Fc", "m2.Fc", "m2.v1", work=("m1.W1", "m2.W2"))
    return s


def test_ticks_do_not_accumulate_round_off():
    h = exact_ticks(0.1, "interval")
    assert h == 100_000_000
    t = 0.0
    for _ in range(10):
        t += 0.1          # float accumulation drifts ...
    assert t != 1.0
    assert to_seconds(10 * h) == 1.0   # ... ticks do not
    assert ticks_grid(0, 3, 10) == [0, 3, 6, 9, 10]
    with pytest.raises(UserError, match="whole number of 1 ns ticks"):
        exact_ticks(1.5e-10, "interval")
    with pytest.raises(UserError, match="finite"):
        to_ticks(float("nan"))


def test_fixed_and_adaptive_runs_end_exactly_on_the_end_time():
    s = python_system(bond=True)
    obs = MemoryObserver(["m1.x1"])
    r = s.run(Jacobi(), interval=0.003, end=0.1, observers=[obs])   # 0.1 is no multiple of 0.003
    assert r.end_tick == 100_000_000 and obs.ticks[-1] == 100_000_000
    assert r.stats.intervals[-1] == pytest.approx(0.001)
    obs = MemoryObserver(["m1.x1"], interval=0.01)
    r = s.run(Jacobi(), interval=Adaptive(initial=7e-4, tolerance=1e-3, h_min=1e-5, h_max=3e-3), end=0.1,
              observers=[obs])
    assert r.end_tick == 100_000_000
    assert list(obs.ticks) == [k * 10_000_000 for k in range(11)]  # sampled on the output grid


def test_python_slave_and_fmu_give_identical_numbers(fmus):
    a = MemoryObserver(["m1.x1", "m2.Fc"])
    python_system().run(Jacobi(extrapolation="linear"), interval=0.01, end=0.5, observers=[a])
    s = System()
    s.add_fmu("m1", fmus[0])
    s.add_fmu("m2", fmus[1])
    s.connect("m1.x1", "m2.x1")
    s.connect("m1.v1", "m2.v1")
    s.connect("m2.Fc", "m1.Fc")
    b = MemoryObserver(["m1.x1", "m2.Fc"])
    s.run(Jacobi(extrapolation="linear"), interval=0.01, end=0.5, observers=[b])
    assert np.array_equal(a["m1.x1"], b["m1.x1"]) and np.array_equal(a["m2.Fc"], b["m2.Fc"])


def test_hdf5_writer_is_readable_while_running_and_documents_arrays(tmp_path):
    path = tmp_path / "run.h5"
    seen = []

    def peek(t, end):
        if not seen and t >= 0.5:  # mid-run: another reader opens the file
            with h5py.File(path, "r", swmr=True) as f:
                seen.append(len(f["time"]))
    w = HDF5Writer(path, {"x": ["m1.x1", "m2.x2"], "m1/force": ["m1.Fc"],
                          "residual": ["master.energy_residual"]},
                   frames={"x": "world"}, flush_every=10, scenario_toml="[cosim]\n")
    python_system(bond=True).run(Jacobi(), interval=0.01, end=1.0, observers=[w], progress=peek)
    assert seen and 40 <= seen[0] <= 51  # flushed as it goes (every 10 records)
    with h5py.File(path, "r") as f:
        assert f["time"].shape == (101,) and f["time"][-1] == 1.0
        assert f["x"].shape == (101, 2)
        assert dict(f["x"].attrs)["unit"] == "m" and f["x"].attrs["shape"] == "(n, 2)"
        assert f["x"].attrs["frame"] == "world"
        assert f["m1/force"].attrs["unit"] == "N" and f["residual"].attrs["unit"] == "J"
        assert "git_revision" in f.attrs and "version.robomould" in f.attrs and f.attrs["scenario"] == "[cosim]\n"
        assert f["x"][0, 0] == 1.0


def test_bad_system_descriptions_are_clear_errors():
    s = python_system()
    with pytest.raises(UserError, match="has no variable 'x9'"):
        s.connect("m1.x9", "m2.v1_rate")
        s.run("jacobi", interval=0.01, end=0.1)
    s = python_system()
    with pytest.raises(UserError, match="already connected"):
        s.connect("m1.v1", "m2.x1")
    with pytest.raises(UserError, match="order"):
        s.run(GaussSeidel(order=["m1"]), interval=0.01, end=0.1)
    with pytest.raises(UserError, match="needs at least one power_bond"):
        s.run("jacobi", interval=Adaptive(1e-3, 1e-3, 1e-5, 1e-2), end=0.1)
    with pytest.raises(UserError, match="extrapolation"):
        s.run(Jacobi(extrapolation="cubic"), interval=0.01, end=0.1)
    with pytest.raises(UserError, match="not an input"):
        s2 = python_system()
        s2.connect("m2.x2", "m1.x1")
        s2.run("jacobi", interval=0.01, end=0.1)


def test_scheme_from_scenario_maps_every_algorithm():
    from robomould.master.cosim.system import Iterative, scheme_from_scenario
    from robomould.scenario.schema import Scenario
    alg, ival = scheme_from_scenario(Scenario().cosim)
    assert isinstance(alg, Jacobi) and alg.extrapolation == "zoh" and ival.interval == 2e-3
    sc = Scenario({"cosim": {"algorithm": "gauss_seidel_powder_first", "extrapolation": "linear",
                             "adaptive": True}})
    alg, ival = scheme_from_scenario(sc.cosim, robot="arm", powder="dem")
    assert list(alg.order) == ["dem", "arm"] and alg.extrapolation == "linear"
    assert isinstance(ival, Adaptive) and ival.h_min == 1e-4 and ival.h_max == 1e-2
    alg, _ = scheme_from_scenario(Scenario({"cosim": {"algorithm": "iterative", "max_iterations": 7}}).cosim)
    assert isinstance(alg, Iterative) and alg.max_iterations == 7


@pytest.mark.parametrize("propagate", [True, False])
def test_initialisation_propagates_the_sources_initial_outputs(fmus, propagate):
    """Mass 2 leaves initialisation after Mass 1 with x1(0) = 1 set on its input, so the coupling
    force at t0 is kc (x2 - x1) = -kc; without propagation it starts from its start value 0."""
    p1, p2 = oscillator.parameters(oscillator.DEFAULT)
    s = System()
    s.add_fmu("m1", fmus[0], p1)
    s.add_fmu("m2", fmus[1], p2)
    s.connect("m1.x1", "m2.x1")
    s.connect("m1.v1", "m2.v1")
    s.connect("m2.Fc", "m1.Fc")
    obs = MemoryObserver(["m2.Fc"])
    s.run(Jacobi(consistent_outputs=False), 0.01, 0.02, observers=[obs], propagate_initial_values=propagate)
    expected = -oscillator.DEFAULT["kc"] if propagate else 0.0
    assert obs["m2.Fc"][0] == pytest.approx(expected, abs=1e-12)


def test_calls_after_terminate_are_refused_not_a_crash(fmus):
    from robomould.master.cosim.slave import FMUError, FMUSlave
    s = FMUSlave(fmus[0], "m1")
    s.setup(0.0, {})
    s.terminate()
    with pytest.raises(FMUError, match="after terminate"):
        s.get_value("x1")
    with pytest.raises(FMUError, match="after terminate"):
        s.do_step(0.0, 0.01)
