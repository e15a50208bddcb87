"""The main job end to end on a tiny scenario: both FMUs built and coupled through fmpy,
results written as documented, a killed run resumed to the same result."""
import csv
import json
import os
import signal
import subprocess
import sys

import h5py
import numpy as np
import pytest

from robomould.scenario.schema import Scenario

# a nearly level mould (4 deg full swing) so the short run's bed lies along the whole cylinder
TINY = {"powder.mass_kg": 1.0, "motion.rocking_angle_deg": 4.0, "cosim.end_time_s": 0.06, "cosim.settle_time_s": 0.2,
        "cosim.checkpoint_interval_s": 0.03, "cosim.output_interval_s": 0.01}


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory):
    from robomould.master.job.run import ensure_fmus
    d = tmp_path_factory.mktemp("run_fmus")
    ensure_fmus(d)
    return d


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, fmu_dir):
    from robomould.master.job.run import run_scenario
    out = tmp_path_factory.mktemp("tiny_run")
    run_scenario(Scenario.load(overrides=TINY), out, progress=False, fmu_dir=fmu_dir)
    return out


def test_results_file_has_the_shared_names_units_and_provenance(tiny_run):
    with h5py.File(tiny_run / "results.h5", "r") as f:
        n = f["time"].shape[0]
        assert n == 7  # 0, 0.01, ..., 0.06 s
        for name, cols in [("robot/q", 6), ("robot/qd", 6), ("robot/qdd", 6), ("robot/tau", 6),
                           ("mould/position", 3), ("mould/quaternion", 4), ("mould/twist", 6),
                           ("powder/wrench", 6)]:
            assert f[name].shape == (n, cols), name
            for a in ("unit", "shape", "frame"):
                assert a in f[name].attrs, (name, a)
        assert f["mould/twist"].attrs["frame"] == "world"
        assert "scenario" in f.attrs and "git_revision" in f.attrs and "version.robomould" in f.attrs
        q = f["mould/quaternion"][()]
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
        nf = f["wall_contact/faces"].shape[0]
        assert f["wall_contact/face_impulse"].shape == (nf,)
        assert f["wall_contact/face_impulse"][()].sum() > 0
        # the powder's weight is carried by the robot: mean vertical force on the mould ~ -m g
        fz = f["powder/wrench"][1:, 2]
        assert -1.5 * 9.81 < fz.mean() < -0.5 * 9.81
        # the interface works of the two sides are recorded and nearly cancel (exact coupling: 0)
        wr, wp = f["interface/work_robot"][()], f["interface/work_powder"][()]
        assert np.all(np.isfinite(wr + wp))


def test_thickness_tables_on_the_documented_points(tiny_run):
    rows = list(csv.DictReader(open(tiny_run / "thickness.csv")))
    assert len(rows) == 240 and set(rows[0]) == {"axial_m", "angle_deg", "relative_thickness", "thickness_mm"}
    vals = np.array([float(r["relative_thickness"]) for r in rows])
    assert vals.mean() == pytest.approx(1.0, rel=1e-9)
    ring = list(csv.DictReader(open(tiny_run / "ring.csv")))
    assert len(ring) == 36 and all(float(r["axial_m"]) == 0.0 for r in ring)
    for png in ("thickness_heatmap.png", "ring_profile.png", "joint_torques.png", "interface_energy.png"):
        assert (tiny_run / png).stat().st_size > 1000


def test_killed_run_resumes_to_the_same_result(tiny_run, tmp_path, fmu_dir):
    from robomould.master.job import run as run_mod

    class Killed(Exception):
        pass

    sc = Scenario.load(overrides=TINY)
    orig = run_mod.Progress.__call__

    def die(self, t, t_end):
        if t > 0.045:
            raise Killed
    run_mod.Progress.__call__ = die
    try:
        with pytest.raises(Killed):
            run_mod.run_scenario(sc, tmp_path, progress=True, fmu_dir=fmu_dir)
    finally:
        run_mod.Progress.__call__ = orig
    with h5py.File(tmp_path / "results.h5", "r") as f:  # readable after the kill
        assert f["time"].shape[0] >= 4
    run_mod.run_scenario(sc, tmp_path, resume=True, progress=False, fmu_dir=fmu_dir)
    with h5py.File(tiny_run / "results.h5", "r") as a, h5py.File(tmp_path / "results.h5", "r") as b:
        for k in ("time_ticks", "robot/q", "robot/tau", "powder/wrench", "wall_contact/face_impulse"):
            np.testing.assert_array_equal(a[k][()], b[k][()], err_msg=k)


# A child process that runs TINY and kills itself with SIGKILL once it has simulated past
# 0.045 s: after the checkpoint at 0.03 s, before the end at 0.06 s.  SIGKILL runs no Python
# clean-up (no finally, no atexit, no file close): what survives is what was flushed.
_KILLER = """
import os, signal, sys, json
from robomould.master.job import run as run_mod
from robomould.scenario.schema import Scenario
def die(self, t, t_end):
    if t > 0.045:
        os.kill(os.getpid(), signal.SIGKILL)
run_mod.Progress.__call__ = die
run_mod.run_scenario(Scenario.load(overrides=json.loads(sys.argv[1])), sys.argv[2], progress=True,
                     fmu_dir=sys.argv[3])
"""


def test_sigkilled_run_keeps_its_checkpoint_and_resumes_to_the_same_result(tiny_run, tmp_path, fmu_dir):
    from robomould.master.cli.main import main
    out = tmp_path / "killed"
    proc = subprocess.run([sys.executable, "-c", _KILLER, json.dumps(TINY), str(out), str(fmu_dir)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    assert not (out / "timing.json").exists()  # it really died before the end
    # readable after the kill (SWMR read: the writer never closed it), rows to the checkpoint kept
    with h5py.File(out / "results.h5", "r", swmr=True) as f:
        assert f["time"].shape[0] >= 4 and f["time"][3] == pytest.approx(0.03)
    assert main(["run", str(out / "scenario.toml"), "--out", str(out), "--resume"]) == 0
    with h5py.File(tiny_run / "results.h5", "r") as a, h5py.File(out / "results.h5", "r") as b:
        for k in ("time_ticks", "robot/q", "robot/tau", "powder/wrench", "wall_contact/face_impulse"):
            np.testing.assert_array_equal(a[k][()], b[k][()], err_msg=k)
    for name in ("thickness.csv", "ring.csv"):
        assert (tiny_run / name).read_text() == (out / name).read_text()


def test_resume_without_checkpoint_is_a_clear_error(tmp_path, fmu_dir):
    from robomould.scenario.errors import UserError
    from robomould.master.job.run import run_scenario
    with pytest.raises(UserError, match="no checkpoint"):
        run_scenario(Scenario.load(overrides=TINY), tmp_path, resume=True, progress=False, fmu_dir=fmu_dir)


def test_timing_books_each_cost_where_it_is_spent(tiny_run):
    """timing.json: initialisation split into compile, fill, settle and the rest; the stepping
    loop into the models' own stepping (robot, DEM sub-steps), the powder FMU's per-step fixed
    cost, the FMI layer and the master -- the parts add up to the measured totals."""
    t = json.loads((tiny_run / "timing.json").read_text())
    assert t["fill_s"] > 0 and t["settle_s"] > 0 and t["compile_s"] >= 0
    assert t["compile_s"] == pytest.approx(t["compile_dem_wait_s"] + t["compile_robot_s"], rel=1e-12)
    assert t["compile_robot_s"] >= 0 and t["compile_dem_wait_s"] >= 0
    assert t["compile_s"] + t["fill_s"] + t["settle_s"] + t["init_other_s"] == pytest.approx(t["init_s"], rel=1e-9)
    parts = t["robot_s"] + t["dem_s"] + t["powder_step_fixed_s"] + t["fmi_layer_s"] + t["master_s"]
    assert parts == pytest.approx(t["loop_s"], rel=1e-6)
    assert 0 < t["dem_s"] < t["loop_s"] and 0 < t["robot_s"] < t["loop_s"]
    # settling's DEM steps are booked as settling: the stepping's sub-steps fit in the loop
    assert t["overhead_fraction"] == pytest.approx(1 - (t["robot_s"] + t["dem_s"]) / t["loop_s"], rel=1e-9)


def test_the_eta_is_the_stepping_rate_not_the_initialisation(monkeypatch):
    """A run that spent 100 s initialising and then steps at 2 wall s per simulated s reports,
    at t = 1 s of 10 s, an ETA of 18 s (not the 1000 s that counting the initialisation gives)."""
    import io

    from robomould.master.job import run as R
    clock = iter([0.0, 100.0, 100.0 + 2.0 * 0.9])  # created; first step (t = 0.1 s); t = 1 s
    monkeypatch.setattr(R.time, "perf_counter", lambda: next(clock))
    out = io.StringIO()
    p = R.Progress(True, out)
    p(0.1, 10.0)
    p(1.0, 10.0)
    eta = float(out.getvalue().rsplit("ETA", 1)[1].split()[0])
    assert eta == pytest.approx(18.0, abs=0.05)
