"""robomould drum: end to end on a tiny drum, the Froude match to a scenario's mould, CLI errors."""
import csv
import json
import math

import numpy as np
import pytest

from robomould.dem.daor import froude
from robomould.master.cli.main import main
from robomould.master.studies.drum import match_froude_rpm, mould_froude, rpm_for_froude
from robomould.scenario.build import make_motion
from robomould.scenario.schema import Scenario

TINY = ["--diameter-mm", "35", "--width-mm", "8", "--mu-wall", "0.5", "--segments", "48", "--snapshots", "5",
        "--interval-s", "0.06", "--probe-interval-s", "0.04", "--window", "5", "--max-spinup-s", "1.5",
        "--pixel-mm", "0.25", "--set", "powder.youngs_modulus_pa=1e6", "--set", "powder.mu_pp=0.3"]


def test_mould_froude_is_the_rate_about_the_mould_axis():
    """Fr = (omega_M . z_M)^2 R / g.  On this wrist J5's axis is perpendicular to J6 = z_M, so
    omega_M . z_M = q5' (z_5 . z_M) + q6' = q6': the rock adds nothing along the mould axis.  At cruise
    q6' = 2 pi N / L with L = T_h - T_b (1 - 2/pi), T_h = N / n (docs/robot.md); the rock rate A / L
    does not enter, so the norm |omega_M| = sqrt(q5'^2 + q6'^2) would be wrong."""
    from robomould.robot.kinematics import frames
    from robomould.scenario.build import make_model
    g = 9.81
    # large rock, slow roll: the rock rate (200 deg / L = 0.49 rad/s) is twice the roll rate (0.22 rad/s)
    A_deg, N, n_rpm, Tb = 200.0, 0.25, 2.0, 1.0
    sc = Scenario().with_values({"motion.rocking_angle_deg": A_deg, "motion.rotations_per_half_rock": N,
                                 "motion.roll_speed_rpm": n_rpm, "motion.blend_time_s": Tb})
    R = sc.mould.liner_radius_m
    Th = N / (n_rpm / 60.0)
    L = Th - Tb * (1.0 - 2.0 / math.pi)
    w6, w5 = 2.0 * math.pi * N / L, math.radians(A_deg) / L
    model, motion = make_model(sc, warn=False), make_motion(sc)
    for t in np.linspace(0.0, 2 * Th, 7):  # the fact the derivation rests on, along the motion
        Rf = frames(model, motion.reference(float(t))[0])[0]
        assert abs(Rf[4][:, 2] @ Rf[6][:, 2]) < 1e-12
    mf = mould_froude(sc)
    assert mf.omega_max_rad_s == pytest.approx(w6, rel=1e-9)
    assert mf.fr_max == pytest.approx(w6 ** 2 * R / g, rel=1e-9)
    assert mf.fr_median == pytest.approx(w6 ** 2 * R / g, rel=1e-9)  # cruise: (T_h - T_b) / T_h = 87 % of the time
    assert mf.fr_max < 0.3 * (w5 ** 2 + w6 ** 2) * R / g  # not the norm of the whole angular velocity
    # 5th percentile: in a reversal q6' = w6 sin(pi tau / T_b); the time share with sin < v is
    # 2 T_b asin(v) / (pi T_h), = 0.05 at v = sin(0.05 pi T_h / (2 T_b))
    v = math.sin(0.05 * math.pi * Th / (2 * Tb))
    assert mf.fr_p05 == pytest.approx((v * w6) ** 2 * R / g, rel=1e-2)
    assert mf.fr_min < 1e-6  # at rest at the reversals
    # (almost) no rock: the roll alone, from the scenario's roll speed
    for over in ({}, {"motion.roll_speed_rpm": 20.0, "motion.rocking_angle_deg": 80.0},
                 {"motion.rocking_angle_deg": 1e-6}):
        sc = Scenario().with_values(over)
        w5, w6 = make_motion(sc).peak_speeds()
        m = sc.motion
        L = m.rotations_per_half_rock / (m.roll_speed_rpm / 60.0) - m.blend_time_s * (1.0 - 2.0 / math.pi)
        assert w6 == pytest.approx(2 * math.pi * m.rotations_per_half_rock / L, rel=1e-12)
        mf = mould_froude(sc)
        assert mf.fr_max == pytest.approx(w6 ** 2 * sc.mould.liner_radius_m / g, rel=1e-9)
        assert mf.fr_min < 1e-6 < mf.fr_p05 <= mf.fr_median <= mf.fr_max


def test_match_froude_speeds_span_the_mould():
    """Drum speeds have the mould's Froude numbers: rpm_for_froude inverts dem.daor.froude, the
    span covers [Fr_05, Fr_max], widened to a factor 4 when narrower (the default scenario)."""
    assert froude(rpm_for_froude(0.0103, 0.082), 0.082) == pytest.approx(0.0103, rel=1e-12)
    sc = Scenario().with_values({"motion.roll_speed_rpm": 30.0, "motion.rocking_angle_deg": 120.0,
                                 "motion.blend_time_s": 0.6})
    rpm, mf = match_froude_rpm(sc, 0.082, n_speeds=3)
    fr = froude(rpm, 0.082)
    assert fr[0] <= mf.fr_p05 * 1.02 and fr[-1] >= mf.fr_max * 0.98
    assert np.all(np.diff(rpm) > 0)
    rpm0, mf0 = match_froude_rpm(Scenario(), 0.082, n_speeds=3)
    fr0 = froude(rpm0, 0.082)
    assert fr0[-1] / fr0[0] == pytest.approx(4.0, rel=0.03)
    assert fr0[0] < mf0.fr_p05 and fr0[-1] > mf0.fr_max


def test_drum_command_end_to_end_with_match_froude(tmp_path, capsys):
    """Two speeds chosen from a scenario's mould, the tiny drum simulated: daor.csv with the issue's
    columns and Fr = Omega^2 R / g, one image per speed, the DAOR-vs-rpm plot, drum.json."""
    sc = tmp_path / "fast.toml"
    sc.write_text("[motion]\nroll_speed_rpm = 30.0\nrocking_angle_deg = 120.0\nblend_time_s = 0.6\n")
    out = tmp_path / "drum"
    rc = main(["drum", "--match-froude", str(sc), "--n-speeds", "2", "--out", str(out), "--quiet"] + TINY)
    assert rc == 0
    rows = list(csv.DictReader(open(out / "daor.csv")))
    assert list(rows[0]) == ["rpm", "froude", "daor_deg", "daor_std_deg", "cohesive_index"]
    expect, _ = match_froude_rpm(Scenario.load(sc), 0.035, n_speeds=2)
    assert [float(r["rpm"]) for r in rows] == pytest.approx(expect)
    for r in rows:
        assert float(r["froude"]) == pytest.approx((2 * math.pi * float(r["rpm"]) / 60) ** 2 * 0.0175 / 9.81, rel=1e-4)
        assert 10.0 < float(r["daor_deg"]) < 60.0 and float(r["daor_std_deg"]) > 0
        assert (out / f"daor_{float(r['rpm']):g}rpm.png").stat().st_size > 0
    assert (out / "daor_vs_rpm.png").stat().st_size > 0
    info = json.loads((out / "drum.json").read_text())
    assert info["match_froude"]["rpm"] == pytest.approx(expect) and len(info["rows"]) == 2
    assert info["powder"]["mu_pp"] == 0.3 and info["powder"]["youngs_modulus"] == 1e6  # TINY's --set
    assert all(row["regimes"] for row in info["rows"])
    assert "drum speeds" in capsys.readouterr().out


@pytest.mark.parametrize("argv, words", [
    (["--rpm", "-4"], "rpm = -4.0: allowed (0, 200]"),
    (["--set", "powder.mu_pp=-1.0"], "powder.mu_pp = -1.0"),
    (["--fill", "1.5"], "fill_level = 1.5"),
    (["--radius-mm", "0"], "--radius-mm = 0.0: must be > 0"),
    (["--scenario", "nope.toml"], "does not exist"),
])
def test_drum_command_bad_input_is_one_line(tmp_path, capsys, argv, words):
    rc = main(["drum", "--out", str(tmp_path / "o")] + argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and words in err and len(err.splitlines()) == 1, err
