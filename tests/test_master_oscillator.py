"""Convergence of the coupling schemes in the coupling interval, on the two-mass oscillator
split into two FMUs (force-displacement), against the exact monolithic solution."""
import numpy as np
import pytest

from robomould.fmus import oscillator
from robomould.fmus.oscillator import DEFAULT, STIFF, exact_solution
from robomould.master.cosim.system import Adaptive, GaussSeidel, Iterative, Jacobi, System
from robomould.master.cosim.observers import MemoryObserver
from robomould.master.cosim.slave import StepDiscarded

INTERVALS = [1 / 100, 1 / 200, 1 / 400, 1 / 800]


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    return oscillator.build(tmp_path_factory.getbasetemp() / "oscillator_fmus")


def make_system(fmus, case=DEFAULT, rates=False, bond=False):
    p1, p2 = oscillator.parameters(case)
    s = System()
    s.add_fmu("m1", fmus[0], p1)
    s.add_fmu("m2", fmus[1], p2)
    s.connect("m1.x1", "m2.x1", rate="m2.x1_rate" if rates else None)
    s.connect("m1.v1", "m2.v1", rate="m2.v1_rate" if rates else None)
    s.connect("m2.Fc", "m1.Fc", rate="m1.Fc_rate" if rates else None)
    if bond:
        s.power_bond("m1.v1", "m1.Fc", "m2.Fc", "m2.v1", work=("m1.W1", "m2.W2"))
    return s


def global_error(system, algorithm, interval, end=1.0, case=DEFAULT):
    """max over communication points of |x1 - x1_exact| and |x2 - x2_exact| (m)."""
    obs = MemoryObserver(["m1.x1", "m2.x2"])
    res = system.run(algorithm, interval=interval, end=end, observers=[obs])
    ex = exact_solution(obs.t, case)
    err = max(np.max(np.abs(obs["m1.x1"] - ex[:, 0])), np.max(np.abs(obs["m2.x2"] - ex[:, 2])))
    return err, res


def fitted_order(system, make_alg):
    errs = [global_error(system, make_alg(), h)[0] for h in INTERVALS]
    return np.polyfit(np.log(INTERVALS), np.log(errs), 1)[0], errs


@pytest.mark.parametrize("scheme,extrapolation,expected", [
    ("jacobi", "zoh", 1.0), ("jacobi", "linear", 2.0),
    ("gauss_seidel_12", "zoh", 1.0), ("gauss_seidel_12", "linear", 2.0),
    ("gauss_seidel_21", "linear", 2.0)])
def test_fitted_order_of_global_error(fmus, scheme, extrapolation, expected):
    system = make_system(fmus)
    make = {"jacobi": lambda: Jacobi(extrapolation=extrapolation),
            "gauss_seidel_12": lambda: GaussSeidel(["m1", "m2"], extrapolation=extrapolation),
            "gauss_seidel_21": lambda: GaussSeidel(["m2", "m1"], extrapolation=extrapolation)}[scheme]
    order, errs = fitted_order(system, make)
    print(f"{scheme} {extrapolation}: errors {errs} -> fitted order {order:.3f}")
    assert order == pytest.approx(expected, abs=0.15)
    assert errs[-1] < errs[0]


def test_explicit_rate_inputs_also_give_order_two(fmus):
    order, errs = fitted_order(make_system(fmus, rates=True), lambda: Jacobi(extrapolation="linear"))
    print(f"jacobi linear with rate inputs: {errs} -> {order:.3f}")
    assert order == pytest.approx(2.0, abs=0.15)


def test_stiff_coupling_explicit_jacobi_diverges_where_iterative_converges(fmus):
    system = make_system(fmus, case=STIFF)
    # below the explicit stability limit Jacobi follows the exact solution ...
    err, _ = global_error(system, Jacobi(), 0.005, end=2.0, case=STIFF)
    assert err < 0.02
    # ... above it the coupling damper (dc h / m = 2) blows up until the FMU refuses its input
    with pytest.raises(StepDiscarded, match="Fc = .* out of range"):
        global_error(system, Jacobi(), 0.02, end=2.0, case=STIFF)
    for h in (0.02, 0.05):
        alg = Iterative(extrapolation="linear", strict=True)
        err, res = global_error(system, alg, h, end=2.0, case=STIFF)
        print(f"iterative h={h}: error {err:.3g}, iterations per step max {res.stats.max_iterations}, "
              f"mean {np.mean(res.stats.iterations):.2f}")
        assert res.stats.not_converged == 0 and res.stats.max_iterations < alg.max_iterations
        assert err < 0.06  # stable and accurate (trapezoidal-like implicit coupling)


def test_adaptive_interval_reaches_target_with_fewer_steps_than_fixed(fmus):
    # a damped case: the coupling activity decays, so the interval can grow as it does
    case = dict(DEFAULT, d1=3.0, d2=3.0)
    system = make_system(fmus, case=case, bond=True)
    target, end = 0.0125, 3.0
    fixed = {h: global_error(system, Jacobi(), h, end=end, case=case) for h in (1 / 400, 1 / 800)}
    assert fixed[1 / 400][0] > target >= fixed[1 / 800][0]  # 1/800 s is the fixed interval that reaches it
    err, res = global_error(system, Jacobi(), Adaptive(initial=1e-3, tolerance=1e-2, h_min=1e-5, h_max=0.05),
                            end=end, case=case)
    n_fixed = fixed[1 / 800][1].steps
    print(f"target {target} m: fixed 1/800 s -> {n_fixed} steps (error {fixed[1 / 800][0]:.4g}); "
          f"adaptive -> {res.steps} steps (error {err:.4g}), interval {min(res.stats.intervals):.2g}.."
          f"{max(res.stats.intervals):.2g} s")
    assert err <= target
    assert res.steps < 0.8 * n_fixed
    assert res.end_tick == 3_000_000_000  # lands on the end time exactly


def test_interface_energy_residual_shrinks_with_the_interval(fmus):
    system = make_system(fmus, bond=True)
    r = [abs(sum(global_error(system, Jacobi(), h)[1].stats.residuals)) for h in (1 / 200, 1 / 400)]
    assert r[1] < 0.6 * r[0]  # first order: about halves


def test_libcosim_fixed_step_gives_the_same_results_as_our_jacobi(fmus):
    libcosim = pytest.importorskip("libcosimpy")  # noqa: F841
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    h, n = 10_000_000, 100  # 10 ms in ns
    ex = CosimExecution.from_step_size(h)
    i1 = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus[0]), instance_name="lc_m1"))
    i2 = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus[1]), instance_name="lc_m2"))

    def vr(i, name):
        return next(v.reference for v in ex.slave_variables(i) if v.name.decode() == name)
    ex.connect_real_variables(i1, vr(i1, "x1"), i2, vr(i2, "x1"))
    ex.connect_real_variables(i1, vr(i1, "v1"), i2, vr(i2, "v1"))
    ex.connect_real_variables(i2, vr(i2, "Fc"), i1, vr(i1, "Fc"))
    obs = CosimObserver.create_time_series()
    ex.add_observer(obs)
    series = [(i1, "x1"), (i1, "v1"), (i2, "x2"), (i2, "Fc")]
    for i, name in series:
        obs.start_time_series(i, vr(i, name), CosimVariableType.REAL)
    assert ex.simulate_until(n * h)
    theirs = np.array([obs.time_series_real_samples(i, vr(i, name), 0, n + 1)[2] for i, name in series]).T

    ours_obs = MemoryObserver(["m1.x1", "m1.v1", "m2.x2", "m2.Fc"])
    # libcosim reads outputs straight after each step (our Jacobi without the consistency pass)
    # and initialises every slave on its inputs' start values (no initial value propagation)
    make_system(fmus).run(Jacobi(consistent_outputs=False), interval=h / 1e9, end=n * h / 1e9,
                          observers=[ours_obs], propagate_initial_values=False)
    ours = np.column_stack([ours_obs[k] for k in ours_obs.names])[: len(theirs)]
    assert len(theirs) >= n
    scale = np.max(np.abs(ours), axis=0)
    assert np.max(np.abs(ours - theirs) / scale) < 1e-13
    assert np.max(np.abs(ours[:, 0])) > 0.5  # it did move
