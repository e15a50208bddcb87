"""Convergence of the robomould co-simulation in the coupling interval.

A deterministic case first: RobotArm coupled to the LumpedLoad FMU (a 5 kg point mass on a
spring-damper anchored in the mould, fmus/lumped_load.py) through exactly the connections
of the powder (master.run.connect_robomould).  Against a fine-interval reference, the error
of the J5/J6 drive torques and of the load's position falls as h^1 with zero-order hold and
h^2 with linear extrapolation; the adaptive (energy-residual) interval reaches a torque
error target with fewer steps than the fixed interval that reaches it.  Then the powder
itself: a tiny bed (see POWDER_TINY) at halving intervals against its seed noise floor.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from robomould.fmus.params import start_values
from robomould.master.cosim.system import Adaptive, Jacobi, System
from robomould.master.cosim.observers import MemoryObserver
from robomould.master.job.run import connect_robomould
from robomould.scenario.schema import Scenario

TORQUES = ["robot.joint.tau5", "robot.joint.tau6"]
LOAD_X = [f"load.load.position.{c}" for c in "xyz"]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    from robomould.fmus.build import build_fmu
    out = tmp_path_factory.mktemp("robot_load_fmus")
    return {"RobotArm": build_fmu("robomould.fmus.robot_arm:RobotArm", out),
            "LumpedLoad": build_fmu("robomould.fmus.lumped_load:LumpedLoad", out)}


def robot_load_system(fmus, scenario: Scenario, load: dict, one_way: bool = False) -> System:
    s = System()
    s.add_fmu("robot", fmus["RobotArm"], start_values(scenario, "RobotArm"), logging_on=False)
    s.add_fmu("load", fmus["LumpedLoad"], load)
    connect_robomould(s, powder="load", one_way=one_way)
    return s


def sampled(system, extrapolation, interval, end, sample):
    """(J5/J6 torques [N m], load position [m]) at a fixed sampling rate, and the run result."""
    obs = MemoryObserver(TORQUES + LOAD_X, interval=sample)
    res = system.run(Jacobi(extrapolation=extrapolation), interval=interval, end=end, observers=[obs])
    return np.column_stack([obs[n] for n in TORQUES]), np.column_stack([obs[n] for n in LOAD_X]), res


# --------------------------------------------------------------------------- the clean order
# The robot integrates with internal steps of 1/16 ms, a divisor of every interval, so its own
# discretisation is the same in every run and the coupling is the only error that changes.
H_ROBOT = 6.25e-5
ORDER_INTERVALS = [0.004, 0.002, 0.001, 0.0005]
FIT = slice(1, None)      # fitted over 2, 1, 0.5 ms (see test_lumped_load_clean_order)
END = 0.512               # 128 intervals of 4 ms, from the rest at the start of a half-rock
LOAD = {"load.initial_offset.x": 0.03, "load.initial_offset.z": 0.02}   # a free 2 Hz oscillation too


@pytest.fixture(scope="module")
def order_runs(fmus):
    sc = Scenario.load(overrides={"robot.internal_step_s": H_ROBOT})
    system = robot_load_system(fmus, sc, LOAD)
    ref = sampled(system, "linear", H_ROBOT, END, ORDER_INTERVALS[0])
    runs = {ex: [sampled(system, ex, h, END, ORDER_INTERVALS[0]) for h in ORDER_INTERVALS]
            for ex in ("zoh", "linear")}
    one_way = sampled(robot_load_system(fmus, sc, LOAD, one_way=True), "linear", 0.002, END, ORDER_INTERVALS[0])
    return ref, runs, one_way


def errors(run, ref):
    """max over the samples of |tau5 - ref|, |tau6 - ref| [N m] and |x_load - ref| [m]."""
    tau, x, _ = run
    return np.array([np.max(np.abs(tau[:, 0] - ref[0][:, 0])), np.max(np.abs(tau[:, 1] - ref[0][:, 1])),
                     np.max(np.linalg.norm(x - ref[1], axis=1))])


@pytest.mark.parametrize("extrapolation,expected", [("zoh", 1.0), ("linear", 2.0)])
def test_lumped_load_clean_order(order_runs, extrapolation, expected):
    """Global error order over halving intervals: 1 for zero-order hold, 2 for linear
    extrapolation (the FMUs hold inputs; linear = the extrapolated midpoint value), +-0.15 as
    for the oscillator.  The fit leaves out 4 ms: J5's servo (8 Hz, damping 1, closed-loop rate
    50 /s) keeps the J5 torque under linear extrapolation out of the asymptotic range above
    ~2 ms (its error / h^2 grows by 1.7, 1.2, 1.04 per halving from 8 ms: local orders 1.3,
    1.7, 1.9, then 2); everything else is asymptotic from 8 ms.  The reference interval is
    1/16 ms: its own zoh error biases the zoh fit by about +0.05."""
    ref, runs, _ = order_runs
    e = np.array([errors(r, ref) for r in runs[extrapolation]])
    h = np.array(ORDER_INTERVALS)
    orders = [np.polyfit(np.log(h[FIT]), np.log(e[FIT, j]), 1)[0] for j in range(3)]
    print(f"{extrapolation}: errors (tau5 N m, tau6 N m, load m) per interval {h.tolist()}:\n{e}\n"
          f"fitted orders {np.round(orders, 3)}")
    assert orders == pytest.approx([expected] * 3, abs=0.15)
    assert np.all(e[-1] < e[0])
    if extrapolation == "linear":
        assert np.all(e[-1] < np.array([errors(r, ref) for r in runs["zoh"]])[-1] / 10)


def test_two_way_coupling_changes_the_torques_beyond_the_coupling_error(order_runs):
    """One-way (robot ignores the load's wrench): J5 misses the load's weight times its lever
    (49 N x about 1 m), J6 its moment about the mould axis; the load itself barely moves
    differently (the servo holds the mould within a millimetre either way)."""
    ref, runs, one_way = order_runs
    coupling_err = errors(runs["linear"][1], ref)        # 2 ms, the default interval
    d = errors(one_way, ref)
    print(f"one-way vs two-way: tau5 {d[0]:.3g} N m, tau6 {d[1]:.3g} N m, load {d[2]:.3g} m; "
          f"coupling error at 2 ms {coupling_err}")
    assert d[0] > 20.0 and d[1] > 1.0                    # tens of N m on J5, N m on J6
    assert np.all(d[:2] > 1e3 * coupling_err[:2])
    assert d[2] < 2e-3


# --------------------------------------------------------------------------- adaptive vs fixed
ADAPT_LOAD = {"load.stiffness": 5.0 * (2 * math.pi * 5.0) ** 2,          # 5 Hz,
              "load.damping": 2 * 0.2 * 5.0 * 2 * math.pi * 5.0,        # damping ratio 0.2: a transient
              "load.initial_offset.x": 0.05, "load.initial_offset.z": 0.05}   # that decays in ~0.2 s
ADAPT_END, ADAPT_SAMPLE = 2.0, 0.032
TARGET = (0.1, 2.5e-6)    # max error of the J5/J6 torques [N m] and of the load's position [m]


def test_adaptive_interval_reaches_the_error_target_with_fewer_steps(fmus):
    """Target: max error of the J5 and J6 torques 0.1 N m and of the load's position 2.5 um
    over 2 s (linear extrapolation, reference 0.5 ms).  The fixed interval that reaches it is
    1 ms (2000 steps; 2 ms = 1000 steps misses both); the adaptive interval (energy residual
    1e-5 J per step, 0.5 ... 32 ms) reaches it with fewer steps than even the 2 ms run: small
    steps while the load rings, large ones once it has settled."""
    sc = Scenario.load()                          # robot internal step 0.5 ms
    system = robot_load_system(fmus, sc, ADAPT_LOAD)
    ref = sampled(system, "linear", 5e-4, ADAPT_END, ADAPT_SAMPLE)

    def error(run):
        return (float(np.max(np.abs(run[0] - ref[0]))), float(np.max(np.linalg.norm(run[1] - ref[1], axis=1))))
    fixed = {h: sampled(system, "linear", h, ADAPT_END, ADAPT_SAMPLE) for h in (0.002, 0.001)}
    ad = sampled(system, "linear", Adaptive(initial=1e-3, tolerance=1e-5, h_min=5e-4, h_max=ADAPT_SAMPLE),
                 ADAPT_END, ADAPT_SAMPLE)
    ef = {h: error(r) for h, r in fixed.items()}
    ea, n_ad = error(ad), ad[2].steps
    iv = ad[2].stats.intervals
    print(f"target {TARGET} (N m, m): fixed 2 ms {fixed[0.002][2].steps} steps error {ef[0.002]}, fixed 1 ms "
          f"{fixed[0.001][2].steps} steps error {ef[0.001]}; adaptive {n_ad} steps error {ea} "
          f"(intervals {min(iv) * 1e3:.3g} .. {max(iv) * 1e3:.3g} ms)")
    for k in range(2):      # 1 ms is the fixed interval that reaches the target, 2 ms does not
        assert ef[0.002][k] > TARGET[k] >= ef[0.001][k]
        assert ea[k] <= TARGET[k]
    assert n_ad < fixed[0.002][2].steps < fixed[0.001][2].steps
    assert ad[2].end_tick == 2_000_000_000


# --------------------------------------------------------------------------- the powder itself
#: ~10 spheres of 30 mm in a short coarse liner; DEM step 0.25 ms divides every interval, so
#: sub-stepping does not change the DEM step between runs (the robot's 0.5 ms does too)
POWDER_TINY = {"powder.particle_radius_m": 0.03, "powder.mass_kg": 1.0, "powder.restitution": 0.3,
               "powder.rolling_model": "epsd2", "powder.rolling_friction": 0.1, "cosim.settle_time_s": 0.1,
               "mould.liner_length_m": 0.2, "mould.mesh_segments": 12, "powder.time_step_s": 2.5e-4}


def powder_study(tmp_path, overrides, intervals, seeds):
    import functools

    from robomould.master.studies.converge import plot, study, write_table
    from robomould.master.job.run import run_scenario
    sc = Scenario.load(overrides=overrides)
    run = functools.partial(run_scenario, fmu_dir=tmp_path / "fmus", figures=False)  # as the study's own
    res = study(sc, intervals, tmp_path, seeds=seeds, run=run)
    write_table(res, tmp_path / "converge.csv")
    plot(res, tmp_path / "converge.png")
    for k, d in res.differences().items():
        vals = " ".join(f"{m[k]:.6g}" for m in res.metrics) if np.ndim(res.metrics[0][k]) == 0 else "(profile)"
        print(f"{k:15s} {vals} | diffs {' '.join(f'{x:.3g}' for x in d)} | seed noise {res.noise[k]:.3g}")
    return res


def check_powder_study(res, default=0.002, shrinking=()):
    diffs, conv = res.differences(), res.converged_from(noise_factor=2.0)
    print("converged from:", conv)
    # every metric (mean/RMS wrench, J5/J6 torque RMS, ring profile) has converged to within the
    # granular noise floor from the default interval on
    for k in diffs:
        assert conv[k] is not None and conv[k] >= default, (k, diffs[k], res.noise[k])
    # where a metric's differences are deterministic (below the noise but not noise-made, as
    # the J6 torque of a quasi-rigid tiny bed) they shrink with the interval
    for k in shrinking:
        assert all(a > b for a, b in zip(diffs[k], diffs[k][1:])), (k, diffs[k])
    # one-way coupling changes the powder's own metrics by less than their noise (the servo holds
    # the mould within a millimetre either way)
    fine = res.metrics[-1]
    assert abs(fine["force_mean_N"] - res.one_way["force_mean_N"]) < 2 * res.noise["force_mean_N"]
    assert abs(fine["tau5_rms_Nm"] - res.one_way["tau5_rms_Nm"]) > 100 * res.noise["tau5_rms_Nm"]


def check_servo_carries_the_powder(run_dir, one_way_dir):
    """Two-way minus one-way drive torque = -(J^T w)_j, the powder wrench mapped to the joints
    (quasi-static: M q'' + c + g = tau + J^T w, the servo cancels the extra load): means over
    the run after the servo's first 0.1 s, J5 and J6, within 5 %."""
    import h5py

    from robomould.scenario.build import make_model
    from robomould.robot.kinematics import jacobian
    model = make_model(Scenario.from_toml_text((run_dir / "scenario.toml").read_text()), warn=False)

    def series(d):
        with h5py.File(d / "results.h5", "r") as f:
            return f["time"][()], f["robot/q"][()], f["robot/tau"][()], f["powder/wrench"][()]
    t, q, tau2, w = series(run_dir)
    _, _, tau1, _ = series(one_way_dir)
    late = t > 0.1
    pred = -np.array([jacobian(model, qi).T @ wi for qi, wi in zip(q[late], w[late])]).mean(axis=0)
    meas = (tau2[late] - tau1[late]).mean(axis=0)
    print(f"two-way - one-way drive torque J5, J6: {meas[4]:.4g}, {meas[5]:.4g} N m; -(J^T w): {pred[4]:.4g}, "
          f"{pred[5]:.4g} N m")
    assert abs(pred[4]) > 1.0                                    # the powder's weight on J5's lever
    assert meas[4:] == pytest.approx(pred[4:], rel=0.05)


def check_ensemble_verdicts(res, deterministic=("energy_residual_J",), order=1.0):
    """The ensemble view of the same runs: every granular metric's difference from the finest interval
    is inside the 95 % CI at every interval (h* = the coarsest), none grows; the interface energy
    residual, which exact coupling makes 0 and the seeds barely move, is resolved at every interval
    and converges at the scheme's order (Jacobi, zero-order hold: first)."""
    from robomould.master.studies.converge import format_table
    ver = res.verdicts()
    print(format_table(res))
    for k, v in ver.items():
        assert not v.growing, (k, v.text())
        if k not in deterministic:
            assert v.converged_from == res.intervals[0], (k, v.text())
    for k in deterministic:
        assert all(d.resolved for d in ver[k].against_finest), k
        assert ver[k].order[0] == pytest.approx(order, abs=0.15), ver[k].order


def test_tiny_powder_converges_in_the_interval_to_the_seed_noise_floor(tmp_path):
    """8, 4, 2, 1 ms on the tiny bed for 0.4 s (the start of a half-rock), 3 seeds at every interval,
    one-way run."""
    res = powder_study(tmp_path, dict(POWDER_TINY, **{"cosim.end_time_s": 0.4}), [0.008, 0.004, 0.002, 0.001], 3)
    check_powder_study(res, shrinking=("tau6_rms_Nm",))
    check_ensemble_verdicts(res)
    check_servo_carries_the_powder(tmp_path / "interval_2ms", tmp_path / "one_way")
    assert (tmp_path / "converge.png").is_file()
    assert (tmp_path / "converge.csv").read_text().splitlines()[-2].startswith("noise_floor")
    # the runs wrote every data file and no pictures (the study draws its own)
    run = tmp_path / "interval_2ms"
    assert {"results.h5", "powder.h5", "thickness.csv", "ring.csv", "timing.json"} <= {p.name for p in run.iterdir()}
    assert not list(run.glob("*.png"))


@pytest.mark.slow
def test_small_powder_bed_converges_over_two_seconds(tmp_path):
    """The same study on a bed of ~270 spheres of 10 mm (default material, 1 kg) in the default
    liner over 2 s (DEM step 1/8 ms, 17 % of the Rayleigh time, divides every interval)."""
    small = {"powder.mass_kg": 1.0, "powder.time_step_s": 1.25e-4, "cosim.end_time_s": 2.0}
    res = powder_study(tmp_path, small, [0.008, 0.004, 0.002, 0.001], 3)
    check_powder_study(res)
    check_servo_carries_the_powder(tmp_path / "interval_2ms", tmp_path / "one_way")


def test_example_lumped_load_order_runs(tmp_path, capsys):
    """examples/lumped_load_order.py on a short horizon (CI runs every example)."""
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "examples" / "lumped_load_order.py"
    spec = importlib.util.spec_from_file_location("lumped_load_order", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--end", "0.064", "--out", str(tmp_path)]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "fitted order" in ln]
    orders = [[float(x.split()[-1].rstrip(",")) for x in ln.split(":")[1].split(",")] for ln in lines]
    print(lines)
    assert orders[0] == pytest.approx([1.0, 1.0], abs=0.15) and orders[1] == pytest.approx([2.0, 2.0], abs=0.15)


# --------------------------------------------------------------------------- the load's own physics
def _load_slave(params, pose):
    from robomould.fmus.lumped_load import LumpedLoad, POSE_INPUTS
    from robomould.master.cosim.slave import PythonSlave
    s = PythonSlave(LumpedLoad, "load")
    s.setup(0.0, dict(params, **dict(zip(POSE_INPUTS, pose))))
    return s


def test_lumped_load_is_an_exact_damped_oscillator_about_its_sag():
    """Mould held still (rotated 90 deg about z, anchor 0.1 m along x_M -> world +y): released
    40 mm off its static sag, the load follows e(t) = e0 exp(-zeta w t) (cos wd t + zeta w / wd
    sin wd t) to round-off for any step (exact integration); the sag is m g / k below the anchor;
    the wrench on the mould is its weight plus the spring's pull; no work flows in (mould at rest)."""
    m, k, zeta = 5.0, 800.0, 0.1
    w = math.sqrt(k / m)
    c, wd = 2 * zeta * m * w, w * math.sqrt(1 - zeta ** 2)
    p_m = np.array([2.0, 0.5, 1.5])
    pose = np.concatenate([p_m, [math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)], np.zeros(6)])
    s = _load_slave({"load.mass": m, "load.stiffness": k, "load.damping": c, "load.initial_offset.z": 0.04}, pose)
    anchor = p_m + np.array([0.0, 0.1, 0.0])
    sag = anchor + np.array([0.0, 0.0, -m * 9.81 / k])
    x = [f"load.position.{a}" for a in "xyz"]
    assert s.get(x) == pytest.approx(sag + [0, 0, 0.04], abs=1e-14)
    h = 0.0137
    for n in range(1, 60):
        s.do_step((n - 1) * h, h)
        t = n * h
        e = 0.04 * math.exp(-zeta * w * t) * (math.cos(wd * t) + zeta * w / wd * math.sin(wd * t))
        pos = np.array(s.get(x))
        assert pos == pytest.approx(sag + [0, 0, e], abs=1e-13)
    f_end = np.array(s.get([f"wrench_end.force.{a}" for a in "xyz"]))
    v_z = s.get(["load.velocity.z"])[0]
    assert f_end == pytest.approx([0.0, 0.0, -m * 9.81 + k * e + c * v_z], abs=1e-9)
    t_end = np.array(s.get([f"wrench_end.torque.{a}" for a in "xyz"]))
    assert t_end == pytest.approx(np.cross([0.0, 0.1, 0.0], f_end), abs=1e-9)
    assert s.get(["interface_work"])[0] == 0.0
    s.terminate()


def test_lumped_load_step_mean_wrench_is_the_impulse_over_the_step():
    """wrench.* after one 50 ms step = the time average of wrench_end over the same step (from
    400 steps of 0.125 ms, Simpson's rule), the mould moving and turning with held inputs."""
    pose = np.concatenate([[1.0, 0.0, 1.0], [1.0, 0, 0, 0], [0.05, 0.0, 0.02], [0.0, 0.0, 0.8], np.zeros(6)])
    params = {"load.initial_offset.x": 0.02, "load.initial_offset.z": -0.01}
    big = _load_slave(params, pose)
    big.do_step(0.0, 0.05)
    mean = np.array(big.get([f"wrench.{q}.{a}" for q in ("force", "torque") for a in "xyz"]))
    fine = _load_slave(params, pose)
    names = [f"wrench_end.{q}.{a}" for q in ("force", "torque") for a in "xyz"]
    samples = [fine.get(names)]
    for n in range(400):
        fine.do_step(n * 1.25e-4, 1.25e-4)
        samples.append(fine.get(names))
    y = np.array(samples)
    simpson = (y[0] + y[-1] + 4 * y[1:-1:2].sum(axis=0) + 2 * y[2:-1:2].sum(axis=0)) / (3 * 400)
    assert mean == pytest.approx(simpson, rel=1e-9, abs=1e-9)
    assert np.array(fine.get([f"load.position.{a}" for a in "xyz"])) == pytest.approx(
        big.get([f"load.position.{a}" for a in "xyz"]), abs=1e-13)
    big.terminate()
    fine.terminate()
