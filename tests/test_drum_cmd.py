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
        "--pixel-mm", "0.25", "--youngs-modulus-pa", "1e6", "--mu-pp", "0.3"]


def test_mould_froude_from_the_kinematics_matches_the_joint_speeds():
    """|Omega_M| from differentiating the mould's orientation equals sqrt(q5'^2 + q6'^2) at cruise
    (J5 is perpendicular to J6 on this robot), and Fr = Omega^2 R / g."""
    for over in ({}, {"motion.roll_speed_rpm": 20.0, "motion.rocking_angle_deg": 80.0}):
        sc = Scenario().with_values(over)
        mf = mould_froude(sc)
        w5, w6 = make_motion(sc).peak_speeds()
        assert mf.omega_max_rad_s == pytest.approx(math.hypot(w5, w6), rel=2e-3)
        assert mf.fr_max == pytest.approx(math.hypot(w5, w6) ** 2 * sc.mould.liner_radius_m / 9.81, rel=4e-3)
        assert mf.fr_min < 1e-6 < mf.fr_p05 <= mf.fr_median <= mf.fr_max  # at rest at the reversals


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
    assert all(row["regimes"] for row in info["rows"])
    assert "drum speeds" in capsys.readouterr().out


@pytest.mark.parametrize("argv, words", [
    (["--rpm", "-4"], "rpm = -4.0: allowed (0, 200]"),
    (["--mu-pp", "-1"], "powder.mu_pp = -1.0"),
    (["--fill", "1.5"], "fill_level = 1.5"),
    (["--radius-mm", "0"], "--radius-mm = 0.0: must be > 0"),
    (["--scenario", "nope.toml"], "does not exist"),
])
def test_drum_command_bad_input_is_one_line(tmp_path, capsys, argv, words):
    rc = main(["drum", "--out", str(tmp_path / "o")] + argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and words in err and len(err.splitlines()) == 1, err
