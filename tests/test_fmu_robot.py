"""RobotArm.fmu: valid FMI, runnable standalone, equal to RobotSim, kinematically consistent,
bit-identical state round trips, clean refusal of bad input."""
from __future__ import annotations

import math
import zipfile
from xml.etree import ElementTree as ET

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")

from robomould.master.cli.build_fmus_cmd import build_fmus  # noqa: E402
from robomould.scenario.errors import UserError  # noqa: E402
from robomould.scenario.schema import Scenario  # noqa: E402
from robomould.master.cosim.slave import FMUError, FMUSlave, StepDiscarded  # noqa: E402

H = 0.01
WRENCH = np.array([40.0, -25.0, -60.0, 3.0, -2.0, 5.0])   # N, N m: large enough to move the joints
FORCE_NAMES = [f"wrench.force.{c}" for c in "xyz"] + [f"wrench.torque.{c}" for c in "xyz"]
POS = [f"mould.position.{c}" for c in "xyz"]
QUAT = [f"mould.quaternion.{c}" for c in "wxyz"]
VEL = [f"mould.velocity.{c}" for c in "xyz"]
OMEGA = [f"mould.angular_velocity.{c}" for c in "xyz"]
ACC = [f"mould.acceleration.{c}" for c in "xyz"] + [f"mould.angular_acceleration.{c}" for c in "xyz"]
JOINT = [f"joint.{k}{j}" for k in ("q", "qd", "qdd", "tau") for j in range(1, 7)]
ALL_OUT = POS + QUAT + VEL + OMEGA + ACC + JOINT + ["interface_work"]


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return build_fmus(tmp_path_factory.mktemp("fmu"), ["RobotArm"])["RobotArm"]


def _run_slave(path, n, wrench, start=None):
    s = FMUSlave(path, "robot")
    s.setup(0.0, start or {})
    s.set(FORCE_NAMES, wrench)
    rows = [s.get(ALL_OUT)]
    for k in range(n):
        s.do_step(k * H, H)
        rows.append(s.get(ALL_OUT))
    return s, np.array(rows)


def test_valid_fmi_with_units(fmu):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(fmu)) == []
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    units = {sv.get("name"): sv.find("Real").get("unit") for sv in root.iter("ScalarVariable")
             if sv.find("Real") is not None}
    assert units["mould.position.x"] == "m" and units["wrench.torque.z"] == "N.m"
    assert units["joint.q5"] == "rad" and units["motion.roll_speed"] == "rad/s" and units["joint.tau2"] == "N.m"
    assert {u.get("name") for u in root.iter("Unit")} >= {"m", "N", "N.m", "rad", "rad/s", "J"}
    caus = {sv.get("name"): sv.get("causality") for sv in root.iter("ScalarVariable")}
    assert all(caus[n] == "input" for n in FORCE_NAMES)
    assert all(caus[n] == "output" for n in ALL_OUT)


def test_simulate_fmu_standalone_zero_wrench_equals_robotsim(fmu):
    """fmpy.simulate_fmu runs the FMU alone (zero wrench); its outputs are those of RobotSim
    stepped directly with the same communication steps, to the last bit."""
    from robomould.scenario.build import make_robot
    names = ["joint.q5", "joint.q6", "joint.tau5", "mould.position.z", "interface_work"]
    res = fmpy.simulate_fmu(str(fmu), stop_time=0.2, step_size=H, output_interval=H, output=names)
    sim = make_robot(Scenario(), warn=False)
    sim.reset(0.0)
    ref = []
    for k in range(len(res)):
        o = sim.outputs()
        ref.append([o["q"][4], o["q"][5], o["tau"][4], o["mould_position"][2], o["interface_work"]])
        sim.do_step(k * H, (k + 1) * H - k * H, np.zeros(6))   # fmpy's communication points
    got = np.column_stack([res[n] for n in names])
    assert np.array_equal(got, np.array(ref))
    assert np.all(got[:, 4] == 0.0)          # no wrench, no interface work
    assert abs(got[-1, 0] - got[0, 0]) > 1e-4  # the arm rocks


def test_outputs_equal_robotsim_under_wrench_and_are_consistent(fmu):
    """With a constant wrench: FMU == RobotSim for every output (component order included);
    the twist is the derivative of the pose; the work is the integral of F.v + T.w."""
    from robomould.scenario.build import make_robot
    n = 30
    s, rows = _run_slave(fmu, n, WRENCH)
    s.terminate()
    sim = make_robot(Scenario(), warn=False)
    sim.reset(0.0)
    ref = []
    for k in range(n + 1):
        if k:
            sim.do_step((k - 1) * H, H, WRENCH)
        o = sim.outputs()
        tw, acc = o["mould_twist"], o["mould_acceleration"]
        ref.append(np.concatenate([o["mould_position"], o["mould_quaternion"], tw[:3], tw[3:], acc, o["q"], o["qd"],
                                   o["qdd"], o["tau"], [o["interface_work"]]]))
    ref = np.array(ref)
    assert np.array_equal(rows[1:], ref[1:])
    # pose, twist and acceleration outputs belong together: over each step (after the first,
    # whose acceleration output predates the wrench) the Hermite quadrature
    # x1 - x0 = h/2 (v0 + v1) + h^2/12 (a0 - a1) holds to O(h^5); for the orientation, the
    # rotation vector of q1 q0^* with omega, alpha (up to the O(h^3) commutator term)
    p, q, v, w, a, al = rows[:, 0:3], rows[:, 3:7], rows[:, 7:10], rows[:, 10:13], rows[:, 13:16], rows[:, 16:19]
    k = slice(1, -1)
    k1 = slice(2, None)
    res_p = p[k1] - p[k] - 0.5 * H * (v[k] + v[k1]) - H * H / 12 * (a[k] - a[k1])
    assert np.max(np.abs(res_p)) < 1e-3 * H * np.max(np.abs(v))
    rot = np.array([_qlog(_qmul(b, a_ * np.array([1, -1, -1, -1]))) for a_, b in zip(q[k], q[k1])])
    res_r = rot - 0.5 * H * (w[k] + w[k1]) - H * H / 12 * (al[k] - al[k1])
    assert np.max(np.abs(res_r)) < 1e-3 * H * np.max(np.abs(w))
    # interface work: trapezoid of F.v + T.w over the sampled twist
    power = v @ WRENCH[:3] + w @ WRENCH[3:]
    work = np.concatenate([[0.0], np.cumsum(0.5 * H * (power[1:] + power[:-1]))])
    assert abs(rows[-1, -1]) > 1e-3
    assert np.max(np.abs(rows[:, -1] - work)) < 1e-3 * np.max(np.abs(work))


def _qlog(q):
    q = q if q[0] >= 0 else -q
    s = np.linalg.norm(q[1:])
    return 2 * math.atan2(s, q[0]) * q[1:] / s if s > 0 else np.zeros(3)


def _qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def test_state_round_trip_and_serialisation_bit_identical(fmu):
    s = FMUSlave(fmu, "robot")
    s.setup(0.0, {"robot.extra_physics": "joint_friction,sensor_delay"})
    s.set(FORCE_NAMES, WRENCH)
    for k in range(5):
        s.do_step(k * H, H)
    saved = s.get_state()
    blob = s.serialize_state(saved)

    def on(k0):
        out = []
        for k in range(k0, k0 + 6):
            s.do_step(k * H, H)
            out.append(s.get(ALL_OUT))
        return np.array(out)

    a = on(5)
    s.set_state(saved)
    b = on(5)
    s.set_state(s.deserialize_state(blob))
    c = on(5)
    assert np.array_equal(a, b) and np.array_equal(a, c)
    s.free_state(saved)
    s.terminate()


def test_nan_input_refuses_the_step_with_a_readable_log(fmu):
    s = FMUSlave(fmu, "robot")
    s.setup(0.0, {})
    s.do_step(0.0, H)
    before = s.get(ALL_OUT)
    s.set(["wrench.force.y"], [math.nan])
    with pytest.raises(StepDiscarded) as e:
        s.do_step(H, H)
    msg = str(e.value)
    assert "wrench.force.y" in msg and "not finite" in msg and "t=0.01" in msg
    assert np.array_equal(s.get(ALL_OUT), before)   # nothing moved
    s.set(["wrench.force.y"], [0.0])                 # a good input is accepted again
    s.do_step(H, H)
    s.terminate()


def test_bad_parameter_is_an_error_naming_it(fmu):
    s = FMUSlave(fmu, "robot")
    with pytest.raises(FMUError) as e:
        s.setup(0.0, {"robot.drive": "turbo"})
    assert "robot.drive" in str(e.value) and "turbo" in str(e.value)
    s.terminate()
    s = FMUSlave(fmu, "robot")
    with pytest.raises(FMUError) as e:   # 200 deg full swing drives J5 beyond its limit
        s.setup(0.0, {"motion.rocking_angle": math.radians(290.0)})
    assert "rocking_angle" in str(e.value)
    s.terminate()


def test_version_mismatch_refused(tmp_path):
    from robomould.fmus.build import build_fmu
    path = build_fmu("robomould.fmus.robot_arm:RobotArm", tmp_path, model_name="RobotArm", robomould_version="0.0.0-other")
    s = FMUSlave(path, "robot")
    with pytest.raises(UserError) as e:
        s.setup(0.0, {})
    assert "0.0.0-other" in str(e.value) or "refusing" in " ".join(s.log_lines)


def test_the_robot_fmus_compile_clock_books_numba_compiling_only():
    """timing.compile_s (booked apart in timing.json, not in 'other'): the clock counts numba's own
    compile events, the outermost ones only, and nothing when the kernel is already compiled."""
    import logging
    import time

    import numba

    from robomould.fmus.robot_arm import _CompileClock

    @numba.njit
    def inner(x):
        return x * 2.0

    @numba.njit
    def outer(x):
        return inner(x) + 1.0

    said = []

    class Catch(logging.Handler):
        def emit(self, record):
            said.append(record.getMessage())

    lg = logging.getLogger("robomould.robot")
    h, level = Catch(), lg.level
    lg.addHandler(h)
    lg.setLevel(logging.INFO)
    try:
        fmu = {"timing.compile_s": 0.0}
        t0 = time.perf_counter()
        with _CompileClock(fmu) as first:
            outer(1.0)
            n_said_inside = len(said)
        wall = time.perf_counter() - t0
        assert 0.0 < first.seconds <= wall                      # nested compiles are not counted twice
        # announced once while compiling (inside the block, before it ends), the time said after
        assert n_said_inside == 1 and said[0].startswith("compiling the robot's kernels")
        assert len(said) == 2 and said[1].startswith("compiled the robot's kernels in")
        with _CompileClock(fmu) as again:
            time.sleep(0.05)
            outer(2.0)
        assert again.seconds == 0.0
        assert len(said) == 2                                   # a cached kernel: nothing said
        assert fmu["timing.compile_s"] == first.seconds
    finally:
        lg.removeHandler(h)
        lg.setLevel(level)
