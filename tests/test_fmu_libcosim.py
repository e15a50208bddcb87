"""The robomould FMUs in another importer: OSP's libcosim (libcosimpy, fixed step) gives the same
outputs as fmpy for the same communication steps."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("libcosimpy")

from libcosimpy.CosimExecution import CosimExecution  # noqa: E402
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level  # noqa: E402
from libcosimpy.CosimObserver import CosimObserver  # noqa: E402
from libcosimpy.CosimSlave import CosimLocalSlave  # noqa: E402

from robomould.master.cli.build_fmus_cmd import build_fmus  # noqa: E402
from robomould.master.cosim.slave import FMUSlave  # noqa: E402

from tests.test_fmu_powder import OUT as DEM_OUT, TINY, POSE_IN, at_rest  # noqa: E402

STEP_NS = 5_000_000           # 5 ms: libcosim counts time in integer nanoseconds
H = STEP_NS * 1e-9
N = 12
ROBOT_OUT = ([f"mould.position.{c}" for c in "xyz"] + [f"mould.quaternion.{c}" for c in "wxyz"]
             + [f"joint.q{j}" for j in range(1, 7)] + [f"joint.tau{j}" for j in range(1, 7)] + ["interface_work"])


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    log_output_level(CosimLogLevel.WARNING)
    return build_fmus(tmp_path_factory.mktemp("fmus"))


def _libcosim(path, name, start, outputs):
    ex = CosimExecution.from_step_size(step_size=STEP_NS)
    idx = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(path), instance_name=name))
    info = {v.name.decode(): v for v in ex.slave_variables(idx)}
    for k, v in start.items():
        ref = info[k].reference
        if isinstance(v, bool):
            ex.boolean_initial_value(idx, ref, v)
        elif isinstance(v, int):
            ex.integer_initial_value(idx, ref, v)
        elif isinstance(v, str):
            ex.string_initial_value(idx, ref, v)
        else:
            ex.real_initial_value(idx, ref, float(v))
    obs = CosimObserver.create_last_value()
    ex.add_observer(observer=obs)
    assert ex.step(step_count=N)
    st = ex.status()
    assert st.current_time == N * STEP_NS
    return np.array(obs.last_real_values(slave_index=idx, variable_references=[info[n].reference for n in outputs]))


def _fmpy(path, name, start, outputs):
    s = FMUSlave(path, name)
    s.setup(0.0, start)
    for k in range(N):
        s.do_step(k * STEP_NS * 1e-9, H)
    out = s.get(outputs)
    s.terminate()
    return out


def test_robot_arm_same_under_libcosim_and_fmpy(fmus):
    a = _libcosim(fmus["RobotArm"], "robot", {}, ROBOT_OUT)
    b = _fmpy(fmus["RobotArm"], "robot", {}, ROBOT_OUT)
    assert np.allclose(a, b, rtol=1e-12, atol=1e-12)
    assert abs(a[ROBOT_OUT.index("joint.q5")] - (-np.radians(25.0))) > 1e-6   # it moved


def test_powder_dem_same_under_libcosim_and_fmpy(fmus):
    start = dict(TINY, **dict(zip(POSE_IN, map(float, at_rest()))))
    a = _libcosim(fmus["PowderDEM"], "dem", start, DEM_OUT)
    b = _fmpy(fmus["PowderDEM"], "dem", start, DEM_OUT)
    assert np.allclose(a, b, rtol=1e-9, atol=1e-12)
    assert a[DEM_OUT.index("wrench.force.z")] < 0    # the bed presses on the mould


# ------------------------------------------------------------------ coupled robomould runs
def _libcosim_coupled(robot_fmu, other_fmu, robot_start, other_start, series, step_ns, n):
    """RobotArm + a mould-side FMU (PowderDEM or LumpedLoad) coupled by libcosim's fixed-step
    algorithm with the connections of master.run.connect_robomould; time series of ``series``
    ((0 = robot | 1 = other, name), ...) at the first n communication points from t0 on."""
    from libcosimpy.CosimEnums import CosimVariableType

    from robomould.master.job.run import MOULD_SIGNALS, WRENCH_SIGNALS
    ex = CosimExecution.from_step_size(step_size=step_ns)
    idx = [ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(p), instance_name=f"lc_{i}"))
           for i, p in enumerate((robot_fmu, other_fmu))]
    info = [{v.name.decode(): v.reference for v in ex.slave_variables(i)} for i in idx]
    for i, start in zip(idx, (robot_start, other_start)):
        for k, v in start.items():
            if isinstance(v, bool):
                ex.boolean_initial_value(i, info[i][k], v)
            elif isinstance(v, int):
                ex.integer_initial_value(i, info[i][k], v)
            elif isinstance(v, str):
                ex.string_initial_value(i, info[i][k], v)
            else:
                ex.real_initial_value(i, info[i][k], float(v))
    for s in MOULD_SIGNALS:
        ex.connect_real_variables(idx[0], info[0][s], idx[1], info[1][s])
    for s in WRENCH_SIGNALS:
        ex.connect_real_variables(idx[1], info[1][s], idx[0], info[0][s])
    obs = CosimObserver.create_time_series()
    ex.add_observer(observer=obs)
    for who, name in series:
        obs.start_time_series(idx[who], info[who][name], CosimVariableType.REAL)
    assert ex.simulate_until(n * step_ns)
    # the series starts at t0 (the values after initialisation), as ours
    out = np.array([obs.time_series_real_samples(idx[who], info[who][name], 0, n + 1)[2] for who, name in series]).T
    assert len(out) >= n
    return out[:n]


def _ours_coupled(robot_fmu, other_fmu, robot_start, other_start, series, step_ns, n, **run_kw):
    """The same with our master: Jacobi, outputs read straight after each step (libcosim's
    fixed-step algorithm), initial values propagated (libcosim does it inside initialisation mode)."""
    from robomould.master.cosim.system import Jacobi, System
    from robomould.master.cosim.observers import MemoryObserver
    from robomould.master.job.run import connect_robomould
    s = System()
    s.add_fmu("robot", robot_fmu, robot_start, logging_on=False)
    s.add_fmu("other", other_fmu, other_start)
    connect_robomould(s, powder="other")
    names = [f"{('robot', 'other')[who]}.{name}" for who, name in series]
    obs = MemoryObserver(names)
    s.run(Jacobi(consistent_outputs=False), interval=step_ns * 1e-9, end=n * step_ns * 1e-9, observers=[obs],
          **run_kw)
    return np.column_stack([obs[k] for k in names])[:n]


def test_robot_arm_outputs_its_initial_state_in_initialisation_mode(fmus):
    """Initial unknowns are computed in initialisation mode: what libcosim reads there to
    propagate initial values is the pose the robot really starts in, not the declared start."""
    from robomould.fmus.params import start_values
    from robomould.scenario.schema import Scenario
    start = start_values(Scenario.load(overrides={"motion.rocking_angle_deg": 70.0}), "RobotArm")
    s = FMUSlave(fmus["RobotArm"], "robot_init")
    s.enter_init(0.0, start)
    during = s.get(ROBOT_OUT)
    s.exit_init()
    after = s.get(ROBOT_OUT)
    s.terminate()
    assert np.array_equal(during, after)
    assert during[ROBOT_OUT.index("joint.q5")] == pytest.approx(-np.radians(35.0), abs=1e-12)
    assert np.linalg.norm(during[:3]) > 1.0      # M's origin is metres from the robot base, not at 0


def test_robot_and_lumped_load_same_under_libcosim_and_our_jacobi(tmp_path):
    """A short coupled robomould run (RobotArm + LumpedLoad, 2 ms, 0.2 s): libcosim and our
    Jacobi agree to round-off; the position signals bit for bit."""
    from robomould.fmus.build import build_fmu
    from robomould.fmus.params import start_values
    from robomould.scenario.schema import Scenario
    robot = build_fmu("robomould.fmus.robot_arm:RobotArm", tmp_path)
    load = build_fmu("robomould.fmus.lumped_load:LumpedLoad", tmp_path)
    rs = start_values(Scenario.load(), "RobotArm")
    ls = {"load.initial_offset.x": 0.03, "load.initial_offset.z": 0.02}
    series = [(0, "joint.tau5"), (0, "joint.tau6"), (0, "mould.position.z"), (1, "load.position.x"),
              (1, "load.position.z"), (1, "wrench.force.z"), (1, "wrench.torque.z")]
    theirs = _libcosim_coupled(robot, load, rs, ls, series, 2_000_000, 100)
    ours = _ours_coupled(robot, load, rs, ls, series, 2_000_000, 100)
    scale = np.max(np.abs(ours), axis=0)
    rel = np.max(np.abs(ours - theirs), axis=0) / scale
    print("libcosim vs ours, max relative difference per signal:", rel)
    assert rel.max() < 1e-13
    from robomould.fmus.lumped_load import DEFAULTS
    # starts at rest on its spring, 20 mm above its static sag: F_z = -m g + k 0.02
    assert theirs[0, 5] == pytest.approx(-5.0 * 9.81 + DEFAULTS["load.stiffness"] * 0.02, rel=1e-12)
    assert np.ptp(theirs[:, 3]) > 1e-3                                 # and swings
    # the start matters: our master initialising each FMU on its inputs' start values (the
    # load at the world origin) is not what libcosim does
    wrong = _ours_coupled(robot, load, rs, ls, series, 2_000_000, 100, propagate_initial_values=False)
    assert np.max(np.abs(wrong - theirs) / scale) > 0.1


def test_robot_and_powder_same_under_libcosim_and_our_jacobi(fmus, tmp_path):
    """RobotArm + PowderDEM (tiny bed) by libcosim and by our Jacobi, 2 ms steps, 20 ms: the
    bed is filled and settled where RobotArm holds the mould in both (libcosim propagates the
    robot's initial-mode outputs), and the results agree: the robot's to round-off, the
    powder's to 1e-9 relative.  The DEM outputs are bit-identical for the first 8 steps and
    then differ by ~1e-11 N (2e-12 relative) for a reason not found (not the inputs, which are
    bit-identical; not threads); a granular flow amplifies any such difference over time."""
    from robomould.fmus.params import start_values
    from robomould.master.cosim import Jacobi
    from robomould.master.job.run import powder_interpolation
    from robomould.scenario.schema import Scenario
    rs = start_values(Scenario.load(), "RobotArm")
    ps = dict(TINY, interpolation=powder_interpolation(Jacobi()))
    series = [(0, "joint.tau5"), (0, "joint.tau6"), (0, "mould.position.z"), (1, "wrench.force.x"),
              (1, "wrench.force.z"), (1, "wrench.torque.z"), (1, "kinetic_energy")]
    theirs = _libcosim_coupled(fmus["RobotArm"], fmus["PowderDEM"], rs,
                               dict(ps, **{"results.file": str(tmp_path / "lc.h5")}), series, 2_000_000, 10)
    ours = _ours_coupled(fmus["RobotArm"], fmus["PowderDEM"], rs,
                         dict(ps, **{"results.file": str(tmp_path / "ours.h5")}), series, 2_000_000, 10)
    rel = np.abs(ours - theirs) / np.max(np.abs(ours), axis=0)
    print("libcosim vs ours, max relative difference per signal:", rel.max(axis=0))
    assert rel[:, :3].max() < 1e-13
    assert rel.max() < 1e-9
    n_particles_weight = -theirs[0, 4]
    assert 5.0 < n_particles_weight < 15.0      # the settled bed presses on the mould (~1 kg), no explosion


def test_the_documented_variable_tables_are_the_built_fmus(fmus):
    """docs/using_fmus.md's generated tables equal those of FMUs built from this tree (regenerate
    with ``robomould build-fmus --doc docs/using_fmus.md`` when this fails): a key added to the
    schema or an FMU shows up in the user's reference, with its unit, range and version."""
    from robomould.master.cli.build_fmus_cmd import variables_markdown
    doc = (Path(__file__).resolve().parents[1] / "docs" / "using_fmus.md").read_text()
    for name, path in fmus.items():
        table = variables_markdown(path)
        assert table in doc, f"docs/using_fmus.md: the table of {name} is stale; regenerate it"
