"""Rock-and-roll generator (definition, smoothness, feasibility) and clear errors for bad input."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from robomould.master.cli.main import main as cli_main
from robomould.scenario.build import make_model, make_motion, make_robot
from robomould.scenario.schema import Scenario, ScenarioError
from robomould.robot.errors import RobotInputError
from robomould.robot.motion import RockRoll


@pytest.fixture(scope="module")
def model():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return make_model(Scenario())


def _motion(**kw):
    return make_motion(Scenario().with_values({f"motion.{k}": v for k, v in kw.items()}))


def test_rocking_angle_is_full_swing_and_j6_turns_n_rotations_per_half_rock():
    mo = _motion(rocking_angle_deg=70.0, rotations_per_half_rock=1.5, roll_speed_rpm=6.0)
    Th = mo.half_rock_time
    assert Th == pytest.approx(1.5 / (6.0 / 60))
    q_start, qd_start, _ = mo.reference(0.0)
    q_end, qd_end, _ = mo.reference(Th)
    assert math.degrees(q_end[4] - q_start[4]) == pytest.approx(70.0, abs=1e-9)     # full swing
    assert math.degrees(q_start[4]) == pytest.approx(-35.0, abs=1e-9)               # symmetric about home
    assert (q_end[5] - q_start[5]) / (2 * math.pi) == pytest.approx(1.5, abs=1e-12)
    assert np.allclose(qd_start[4:], 0.0) and np.allclose(qd_end[4:], 0.0)          # at rest at reversals
    q_back, _, _ = mo.reference(2 * Th)
    assert np.allclose(q_back, q_start, atol=1e-12)                                   # alternating: turns back
    # the mean J6 speed over a half-rock is the roll speed
    assert (q_end[5] - q_start[5]) / Th == pytest.approx(6.0 * 2 * math.pi / 60)


def test_reference_is_consistent_and_acceleration_continuous():
    mo = _motion(blend_time_s=2.0)
    Th = mo.half_rock_time
    ts = np.linspace(-3.0, 2.5 * Th, 20001)
    Q = np.array([mo.reference(t)[0] for t in ts])
    QD = np.array([mo.reference(t)[1] for t in ts])
    QDD = np.array([mo.reference(t)[2] for t in ts])
    dt = ts[1] - ts[0]
    # velocity and acceleration are the derivatives of position and velocity (central differences)
    assert np.max(np.abs((Q[2:] - Q[:-2]) / (2 * dt) - QD[1:-1])) < 1e-5
    assert np.max(np.abs((QD[2:] - QD[:-2]) / (2 * dt) - QDD[1:-1])) < 1e-3
    # continuous acceleration: per sample (dt = 2 ms) the change stays at jerk x dt (<= 0.4 % of the peak
    # here); a jump at a reversal or blend end would be of the order of the peak itself
    jumps = np.max(np.abs(np.diff(QDD, axis=0)), axis=0)
    amax = np.max(np.abs(QDD), axis=0)
    assert np.all(jumps[4:] < 1e-2 * amax[4:])
    for t in (0.0, Th, 2 * Th, mo.blend_time / 2, Th - mo.blend_time / 2):
        a_lo = mo.reference(t - 1e-9)[2]
        a_hi = mo.reference(t + 1e-9)[2]
        assert np.allclose(a_lo, a_hi, atol=1e-6 * amax.max())


def test_continuous_roll_keeps_turning_with_unlimited_j6():
    sc = Scenario().with_values({"motion.alternate": False, "robot.j6_unlimited": True})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = make_robot(sc)
    mo = sim.motion
    Th = mo.half_rock_time
    q0, q1, q2 = (mo.reference(t)[0] for t in (0.0, Th, 2 * Th))
    assert (q2[5] - q0[5]) / (2 * math.pi) == pytest.approx(2 * 2.0)
    assert mo.reference(0.3 * Th)[1][5] == pytest.approx(8.0 * 2 * math.pi / 60)
    assert q2[4] == pytest.approx(q0[4]) and q1[4] > q0[4]


@pytest.mark.parametrize("angle", [40.0, 50.0, 70.0, 80.0])
def test_paper_rocking_angles_are_feasible(model, angle):
    _motion(rocking_angle_deg=angle).check(model)


@pytest.mark.parametrize("values, pattern", [
    ({"motion.rocking_angle_deg": 260.0}, r"J5 would reach -130\.00 deg, beyond its position limit -125\.0 deg"),
    ({"motion.rotations_per_half_rock": 3.0}, r"J6 .* would reach -540\.0 deg, beyond its position limit -360\.0"),
    ({"motion.roll_speed_rpm": 40.0}, r"J6 peak speed 27\d\.\d deg/s exceeds its velocity limit 210\.0 deg/s"),
    ({"motion.rocking_angle_deg": 200.0, "motion.rotations_per_half_rock": 0.02, "motion.roll_speed_rpm": 1.0,
      "motion.blend_time_s": 1.0}, r"J5 speed .* exceeds its velocity limit 130\.0 deg/s"),
    ({"motion.alternate": False}, r"continuous roll\) needs an unlimited J6"),
    ({"motion.blend_time_s": 20.0}, r"motion.blend_time_s = 20 s: longer than the half-rock time 15 s"),
    ({"robot.home_pose_deg": [0.0, 0.0, 0.0, 0.0, 30.0, 0.0]}, r"mould axis \(J6\) is tilted 30\.00 deg"),
    ({"robot.home_pose_deg": [0.0, 80.0, 0.0, 0.0, 0.0, 0.0]}, r"J2 = 80\.000 deg outside its limit \[-60\.0, 75\.0\]"),
])
def test_infeasible_motion_is_refused_naming_joint_limit_and_value(values, pattern):
    sc = Scenario().with_values(values)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(RobotInputError, match=pattern):
            make_robot(sc)


def test_infeasible_motion_from_cli_is_one_line_error(tmp_path, capsys):
    rc = cli_main(["robot", "--out", str(tmp_path), "--set", "motion.rocking_angle_deg=260"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "J5 would reach" in err and "Traceback" not in err
    assert not (tmp_path / "results.h5").exists()


@pytest.mark.parametrize("text, pattern", [
    ("[motion]\nrocking_angel_deg = 50\n", r"unknown scenario key motion.rocking_angel_deg"),
    ("[motion]\nrocking_angle_deg = -5\n", r"motion.rocking_angle_deg = -5.*out of range, allowed \(0.0, 300.0\]"),
    ("[robot]\nhome_pose_deg = [0, 0, 0]\n", r"robot.home_pose_deg .* expected 6 values, got 3"),
    ("[robot]\nextra_physics = ['backlash']\n", r"robot.extra_physics: unknown option 'backlash'"),
    ("[mould]\nmass_kg = 'heavy'\n", r"mould.mass_kg = 'heavy': expected a number"),
    ("[motion\nrocking_angle_deg = 50\n", r"is not valid TOML"),
    ("[robot]\nj6_unlimited = 1\n", r"robot.j6_unlimited = 1: expected true or false"),
])
def test_malformed_scenario_file_gives_clear_error(tmp_path, capsys, text, pattern):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=pattern):
        Scenario.load(path)
    rc = cli_main(["robot", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_bad_mould_inertia_and_wrench_are_refused(model):
    from robomould.robot.payload import direct_payload
    with pytest.raises(RobotInputError, match=r"mould.inertia_kgm2 = \[1.0, 1.0, 5.0\]: violates the triangle"):
        direct_payload(80.0, [1.0, 1.0, 5.0], 0.75)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = make_robot(Scenario())
    with pytest.raises(RobotInputError, match=r"powder wrench .* expected 6 finite numbers"):
        sim.do_step(0.0, 0.01, [0.0, 0.0, float("nan"), 0.0, 0.0, 0.0])


def test_export_urdf_command_and_help_state_the_rocking_angle_reading(tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli_main(["robot", "--help"])
    out = capsys.readouterr().out
    assert "FULL swing" in out and "--wrench" in out
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert cli_main(["export-urdf", str(tmp_path / "r.urdf")]) == 0
    text = (tmp_path / "r.urdf").read_text()
    assert '<link name="mould">' in text and text.count('type="revolute"') == 6
