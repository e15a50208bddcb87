"""The CLI's vocabulary: --set KEY=VALUE is one value in every command, --vary KEY=V1,V2,... the
values of a sweep, 'robomould keys' lists the keys.  Every bad option is one line on stderr naming
the key, the value and what is allowed, exit status 2, and nothing runs."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from robomould.master.cli.main import build_parser, main
from robomould.scenario.schema import Scenario, ScenarioError


def _one_line_error(capsys, rc, *words):
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err
    return err


@pytest.fixture()
def measured(tmp_path):
    p = tmp_path / "measured.csv"
    p.write_text("rpm,daor_deg\n20,30\n40,33\n")
    return p


def _base(cmd, tmp_path, measured):
    out = str(tmp_path / "out")
    return {"run": ["run", "--out", out], "converge": ["converge", "--out", out], "robot": ["robot", "--out", out],
            "sweep": ["sweep", "--vary", "motion.periods=1,2", "--out", out],
            "drum": ["drum", "--out", out], "calibrate": ["calibrate", str(measured), "--out", out]}[cmd]


SCENARIO_CMDS = ("run", "converge", "robot", "sweep")
BAD_SETS = [
    ("motion.rocking_angle_deg", ["expected KEY=VALUE", "motion.rocking_angle_deg"]),
    ("motion.rocking=40", ["unknown scenario key 'motion.rocking'", "rocking_angle_deg"]),
    ("motion.rocking_angle_deg=400", ["motion.rocking_angle_deg = 400 deg: out of range, allowed (0.0, 300.0]"]),
    ("motion.rocking_angle_deg=abc", ["motion.rocking_angle_deg = 'abc'", "allowed (0.0, 300.0]"]),
    ("motion.rocking_angle_deg=40,50", ["motion.rocking_angle_deg=40,50: one value per --set",
                                        "allowed (0.0, 300.0] deg", "--vary motion.rocking_angle_deg=40,50"]),
]
BAD_POWDER_SETS = [
    ("powder.mu_pp", ["expected KEY=VALUE"]),
    ("powder.mu_ppp=0.3", ["unknown scenario key 'powder.mu_ppp'"]),
    ("powder.mu_pp=20", ["powder.mu_pp = 20 -: out of range, allowed [0.0, 10.0]"]),
    ("powder.mu_pp=0.3,0.4", ["powder.mu_pp=0.3,0.4: one value per --set"]),
    ("motion.roll_speed_rpm=3", ["--set motion.roll_speed_rpm", "only powder material keys", "powder.mu_pp"]),
    ("powder.particle_radius_m=0.002", ["--set powder.particle_radius_m", "--radius-mm"]),
    ("powder.mass_kg=2", ["--set powder.mass_kg", "--fill"]),
    ("powder.mu_pw=0.2", ["--set powder.mu_pw", "--mu-wall"]),
]


@pytest.mark.parametrize("cmd", SCENARIO_CMDS)
@pytest.mark.parametrize("item, words", BAD_SETS)
def test_bad_set_is_one_line_naming_key_value_range(tmp_path, capsys, measured, cmd, item, words):
    rc = main(_base(cmd, tmp_path, measured) + ["--set", item])
    _one_line_error(capsys, rc, *words)
    assert not (tmp_path / "out").exists()  # refused before anything ran


@pytest.mark.parametrize("cmd", ("drum", "calibrate"))
@pytest.mark.parametrize("item, words", BAD_POWDER_SETS)
def test_bad_powder_set_in_drum_and_calibrate(tmp_path, capsys, measured, cmd, item, words):
    rc = main(_base(cmd, tmp_path, measured) + ["--set", item])
    _one_line_error(capsys, rc, *words)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("cmd", SCENARIO_CMDS + ("drum", "calibrate"))
def test_set_twice_is_refused(tmp_path, capsys, measured, cmd):
    rc = main(_base(cmd, tmp_path, measured) + ["--set", "powder.restitution=0.4", "--set", "powder.restitution=0.6"])
    _one_line_error(capsys, rc, "--set powder.restitution: given twice")


def test_calibrate_refuses_to_set_a_fitted_parameter(tmp_path, capsys, measured):
    rc = main(["calibrate", str(measured), "--out", str(tmp_path / "o"), "--set", "powder.mu_pp=0.3"])
    _one_line_error(capsys, rc, "--set powder.mu_pp", "fitted", "--bounds")


def test_drum_and_calibrate_set_reaches_the_powder():
    """--set powder.KEY=V over --scenario's powder; a rolling coefficient switches its model on."""
    from robomould.master.cli.drum_cmd import study_inputs
    for cmd in (["drum"], ["calibrate", "m.csv"]):
        args = build_parser().parse_args(cmd + ["--set", "powder.restitution=0.7", "--set",
                                                "powder.rolling_friction=0.1", "--diameter-mm", "50"])
        sc, cell, proto = study_inputs(args)
        assert sc.powder.restitution == 0.7 and sc.powder.rolling_friction == 0.1
        assert sc.powder.rolling_model == "epsd2" and sc.powder.cohesion_model == "off"
        assert cell.diameter_m == pytest.approx(0.05)
    args = build_parser().parse_args(["drum", "--set", "powder.rolling_friction=0.1", "--set",
                                      "powder.rolling_model=off"])
    # an explicit model is kept, so the coefficient has no effect: refused, naming the switch (issue 17 part 5)
    with pytest.raises(ScenarioError, match="powder.rolling_model"):
        study_inputs(args)


# ------------------------------------------------------------------ good use, through main()
def test_run_set_reaches_the_scenario(tmp_path, monkeypatch, capsys):
    seen = {}

    def fake_run_scenario(sc, out, **kw):
        seen["sc"], seen["out"] = sc, out
        return out
    monkeypatch.setattr("robomould.master.job.run.run_scenario", fake_run_scenario)
    rc = main(["run", "--out", str(tmp_path / "r"), "--set", "motion.rocking_angle_deg=70", "--set",
               "robot.home_pose_deg=[10,0,0,0,0,0]", "--set", "cosim.algorithm=gauss_seidel_robot_first"])
    assert rc == 0, capsys.readouterr().err
    sc = seen["sc"]
    assert sc.motion.rocking_angle_deg == 70.0 and sc.robot.home_pose_deg == [10, 0, 0, 0, 0, 0]
    assert sc.cosim.algorithm == "gauss_seidel_robot_first"
    assert sc == Scenario().with_values({"motion.rocking_angle_deg": 70.0, "robot.home_pose_deg": [10, 0, 0, 0, 0, 0],
                                         "cosim.algorithm": "gauss_seidel_robot_first"})


def test_converge_set_reaches_every_run(tmp_path, monkeypatch, capsys):
    from robomould.master.analysis.thickness import write_points_csv
    from robomould.scenario.thickness import ring_points
    seen = []

    def fake_run_scenario(sc, out, progress=False, one_way=False, fmu_dir=None, figures=True):
        seen.append(sc)
        out.mkdir(parents=True, exist_ok=True)
        level = 10.0 + 1e2 * sc.cosim.coupling_interval_s ** 2 + 1e-3 * sc.powder.seed
        with h5py.File(out / "results.h5", "w") as f:
            f["time"] = np.arange(20) * sc.cosim.output_interval_s
            f["powder/wrench"] = np.tile([0, 0, -level, 0, 0, 0], (20, 1))
            f["robot/tau"] = np.full((20, 6), level)
        write_points_csv(out / "ring.csv", ring_points(), np.ones(36))
    monkeypatch.setattr("robomould.master.job.run.run_scenario", fake_run_scenario)
    rc = main(["converge", "--out", str(tmp_path / "c"), "--intervals", "0.004", "0.002", "0.001",
               "--set", "powder.mass_kg=2", "--set", "motion.roll_speed_rpm=6"])
    assert rc == 0, capsys.readouterr().err
    assert len(seen) == 3 * 4 + 1  # intervals x the default 4 seeds, one-way
    assert all(s.powder.mass_kg == 2.0 and s.motion.roll_speed_rpm == 6.0 for s in seen)
    assert (tmp_path / "c" / "converge.csv").is_file()


def test_robot_set_reaches_the_results(tmp_path, capsys):
    out = tmp_path / "rb"
    rc = main(["robot", "--out", str(out), "--set", "motion.rocking_angle_deg=20", "--set", "cosim.end_time_s=0.05",
               "--output-interval-s", "0.01"])
    assert rc == 0, capsys.readouterr().err
    with h5py.File(out / "results.h5", "r") as f:
        sc = Scenario.from_toml_text(f.attrs["scenario"])
        assert f["time"][-1] == pytest.approx(0.05)
        q5 = f["robot/q_ref"][0, 4]
    assert sc.motion.rocking_angle_deg == 20.0
    assert np.degrees(q5) == pytest.approx(-10.0, abs=1e-9)  # t = 0: home - A/2


def test_sweep_vary_and_set(tmp_path, capsys):
    """--vary gives the swept values (product of all), --set one fixed value of the base."""
    out = tmp_path / "sw"
    rc = main(["sweep", "--vary", "motion.rocking_angle_deg=40,80", "--vary", "motion.periods=1,2",
               "--set", "powder.seed=7", "--workers", "1", "--out", str(out), "--run-function", "test_sweep:light_run"])
    assert rc == 0, capsys.readouterr().err
    with open(out / "sweep.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(float(r["motion.rocking_angle_deg"]), float(r["motion.periods"])) for r in rows] == \
        [(40.0, 1.0), (40.0, 2.0), (80.0, 1.0), (80.0, 2.0)]
    for r in rows:
        sc = Scenario.from_toml_text((out / r["run_dir"] / "scenario.toml").read_text())
        assert sc.powder.seed == 7 and r["status"] == "done"
        assert sc.motion.rocking_angle_deg == float(r["motion.rocking_angle_deg"])


@pytest.mark.parametrize("argv, words", [
    ([], ["no swept key", "--vary KEY=V1,V2"]),
    (["--set", "motion.rocking_angle_deg=40,80"], ["one value per --set", "--vary motion.rocking_angle_deg=40,80"]),
    (["--vary", "motion.rocking_angle_deg"], ["--vary 'motion.rocking_angle_deg': expected KEY=V1,V2"]),
    (["--vary", "motion.rocking=40,80"], ["unknown scenario key 'motion.rocking'"]),
    (["--vary", "motion.rocking_angle_deg=40,400"], ["motion.rocking_angle_deg = 400 deg: out of range"]),
    (["--vary", "motion.rocking_angle_deg=40,,80"], ["empty value in the list"]),
    (["--vary", "motion.periods=1,2", "--vary", "motion.periods=3"], ["--vary given twice for motion.periods"]),
    (["--vary", "motion.periods=1,2", "--set", "motion.periods=3"], ["--set and --vary both give motion.periods"]),
])
def test_sweep_bad_vary(tmp_path, capsys, argv, words):
    rc = main(["sweep", "--out", str(tmp_path / "o")] + argv)
    _one_line_error(capsys, rc, *words)
    assert not (tmp_path / "o").exists()


def test_keys_lists_units_ranges_defaults(capsys):
    assert main(["keys", "motion"]) == 0
    out = capsys.readouterr().out
    assert "[motion]" in out and "[powder]" not in out
    assert "rocking_angle_deg = 50.0  [deg] (0.0, 300.0]" in out
    assert main(["keys"]) == 0
    out = capsys.readouterr().out
    from robomould.scenario.schema import SCHEMA
    for sec, fields in SCHEMA.items():
        assert f"[{sec}]" in out and all(f"  {k} = " in out for k in fields)
    _one_line_error(capsys, main(["keys", "motio"]), "unknown section 'motio'", "motion")


@pytest.mark.parametrize("argv, words", [
    (["--workers", "0"], ["--workers = 0: expected an integer >= 1"]),
    (["--scheduler", "127.0.0.1:8786"], ["--scheduler '127.0.0.1:8786': expected an address like tcp://HOST:PORT"]),
])
def test_converge_bad_dask_options(tmp_path, capsys, argv, words):
    rc = main(["converge", "--out", str(tmp_path / "c")] + argv)
    _one_line_error(capsys, rc, *words)


@pytest.mark.parametrize("cmd", ("drum", "calibrate"))
@pytest.mark.parametrize("value", ("0", "-12", "400"))
def test_interval_deg_out_of_range_is_one_line(tmp_path, capsys, measured, cmd, value):
    rc = main(_base(cmd, tmp_path, measured) + ["--interval-deg", value])
    _one_line_error(capsys, rc, f"--interval-deg = {float(value)}", "allowed (0, 360]")
    assert not (tmp_path / "out").exists()


def test_interval_deg_reaches_the_protocol():
    from robomould.master.cli.drum_cmd import study_inputs
    _, _, proto = study_inputs(build_parser().parse_args(["drum", "--interval-deg", "12"]))
    assert proto.snapshot_angle_deg == 12.0 and proto.image_interval_s(20.0) == pytest.approx(0.1)
    _, _, proto = study_inputs(build_parser().parse_args(["drum"]))
    assert proto.snapshot_angle_deg is None and proto.image_interval_s(20.0) == 0.1


def test_run_refuses_a_motion_beyond_the_joint_limits_before_any_fmu(tmp_path, capsys):
    """2.4 turns per half-rock swing J6 to +-432 deg: refused in the pre-flight, by name, not inside the
    robot FMU's initialisation."""
    rc = main(["run", "--out", str(tmp_path / "out"), "--set", "motion.rotations_per_half_rock=2.4"])
    _one_line_error(capsys, rc, "motion.rotations_per_half_rock = 2.4", "J6", "position limit -360.0 deg")
    assert not (tmp_path / "out").exists()


def test_a_refused_run_starts_no_compile_and_notices_follow_stderr(tmp_path, monkeypatch):
    """A run refused on its options starts no kernel warm-up (a cold cache compiled in the background
    for a typo); the engines' notices go to the sys.stderr of the moment, also when main() is called
    again in one process after the first call's stream was closed (a notebook, a test)."""
    import io
    import logging
    import sys

    from robomould.dem import kernel_cache
    started = []
    monkeypatch.setattr(kernel_cache, "start_warmup", lambda: started.append(1))
    first = io.StringIO()
    monkeypatch.setattr(sys, "stderr", first)
    assert main(["run", "--set", "motion.rocking_angle_deg", "--out", str(tmp_path / "o")]) == 2
    assert started == [] and "expected KEY=VALUE" in first.getvalue()
    logging.getLogger("robomould.dem").info("a notice")
    assert "robomould: a notice" in first.getvalue()
    first.close()
    second = io.StringIO()
    monkeypatch.setattr(sys, "stderr", second)
    assert main(["run", "--set", "motion.rocking_angle_deg=1000", "--out", str(tmp_path / "o")]) == 2
    logging.getLogger("robomould.dem").info("another notice")
    assert started == [] and "robomould: another notice" in second.getvalue()
    assert "Logging error" not in second.getvalue()
