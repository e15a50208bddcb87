"""robomould sweep on Dask distributed (master/sweep.py).

The run function here is cheap but real: it deposits a per-face impulse map on the
scenario's mould mesh (a powder pool whose thick side turns with the rocking angle, with
seed-dependent noise) and maps it to thickness.csv / ring.csv through master.thickness.
It counts its calls in the run folder, so retries and skips are checked, not assumed.
"""
from __future__ import annotations

import csv
import json
import os
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from robomould.master.cli.main import main
from robomould.scenario.errors import UserError
from robomould.scenario.schema import Scenario, ScenarioError
from robomould.master.studies.sweep import parse_vary, plan_sweep, run_key, run_sweep

REPO = Path(__file__).resolve().parents[1]
FAIL_AT = 66.0


def thick_side_deg(rocking_angle_deg: float) -> float:
    return (2.0 * rocking_angle_deg) % 360.0


def light_run(scenario, out_dir):
    from robomould.scenario.build import mould_mesh
    from robomould.master.analysis.thickness import write_points_csv
    from robomould.scenario.thickness import ThicknessResolutionWarning, thickness_tables
    out = Path(out_dir)
    with open(out / "calls.txt", "a") as fh:
        fh.write(f"{os.getpid()}\n")
    a = scenario.motion.rocking_angle_deg
    if a == FAIL_AT:
        raise RuntimeError(f"deliberate failure at rocking angle {a}")
    mesh = mould_mesh(scenario)
    c = mesh.triangles_center
    th = np.arctan2(c[:, 1], c[:, 0])
    rng = np.random.default_rng(scenario.powder.seed)
    imp = mesh.area_faces * (1 + 0.3 * np.cos(th - np.radians(thick_side_deg(a)))) \
        * (1 + 0.05 * rng.standard_normal(len(th)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ThicknessResolutionWarning)
        tabs = thickness_tables(mesh, np.clip(imp, 0, None), radius_m=scenario.mould.liner_radius_m,
                                length_m=scenario.mould.liner_length_m)
    for name, fname in (("grid", "thickness.csv"), ("ring", "ring.csv")):
        write_points_csv(out / fname, *tabs[name])
    return out


def calls(run_dir: Path) -> int:
    f = run_dir / "calls.txt"
    return len(f.read_text().split()) if f.is_file() else 0


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def circ(a, b):
    return abs((a - b + 180) % 360 - 180)


def test_set_parsing_and_plan():
    assert parse_vary("motion.rocking_angle_deg=40,50,70,80") == ("motion.rocking_angle_deg", [40.0, 50.0, 70.0, 80.0])
    assert parse_vary("robot.home_pose_deg=[0,0,0,0,0,0],[0,10,0,0,0,0]")[1][1] == [0, 10, 0, 0, 0, 0]
    with pytest.raises(ScenarioError, match="unknown scenario key 'motion.rocking'"):
        parse_vary("motion.rocking=40,50")
    with pytest.raises(ScenarioError, match=r"motion.rocking_angle_deg = -5.*out of range"):
        parse_vary("motion.rocking_angle_deg=40,-5")
    with pytest.raises(UserError, match="expected KEY=V1,V2"):
        parse_vary("motion.rocking_angle_deg")
    base = Scenario()
    specs = plan_sweep(base, [parse_vary("motion.rocking_angle_deg=40,50"), parse_vary("motion.periods=1,2")], seeds=3)
    assert len(specs) == 12 and len({s.key for s in specs}) == 12
    assert [s.params["powder.seed"] for s in specs[:3]] == [1, 2, 3]
    # the key follows the scenario and the version, nothing else
    sc = base.with_values({"motion.rocking_angle_deg": 40.0, "motion.periods": 1.0, "powder.seed": 1})
    assert specs[0].key == run_key(sc) != run_key(sc, "9.9.9")
    with pytest.raises(UserError, match="both choose the seeds"):
        plan_sweep(base, [parse_vary("powder.seed=1,2")], seeds=2)


def test_local_cluster_sweep_failure_retry_resume_and_measured(tmp_path, capsys):
    """Real LocalCluster of 2 single-threaded workers: 2 angles x 2 seeds + one failing setting;
    the failure is reported with its parameters, retried once, the others finish; a re-run
    skips every finished run; measurements add compare metrics."""
    from distributed import Client, LocalCluster
    meas = tmp_path / "measured"
    meas.mkdir()
    # a part measured from its mark at the field's thick side for angle 40 -> right zones
    from robomould.scenario.thickness import grid_points
    g = grid_points(0.80)
    t = 3.0 * (1 + 0.3 * np.cos(np.radians(g.angle_deg - thick_side_deg(40.0))))
    (meas / "rocking_angle_deg=40.csv").write_text(
        "axial_m,angle_deg,thickness_mm\n" + "".join(f"{z},{a},{x}\n" for z, a, x in zip(g.axial_m, g.angle_deg, t)))

    sets = [parse_vary(f"motion.rocking_angle_deg=40,{FAIL_AT},80")]
    out = tmp_path / "sweep"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      env={"NUMBA_NUM_THREADS": "1"}) as cluster, Client(cluster) as client:
        res = run_sweep(Scenario(), sets, out, seeds=2, client=client, run_fn=light_run, measured_dir=meas)
        err = capsys.readouterr().err
        rows = read_csv(out / "sweep.csv")
        assert len(rows) == 6
        status = {(float(r["motion.rocking_angle_deg"]), int(r["powder.seed"])): r for r in rows}
        for (a, seed), r in status.items():
            d = out / r["run_dir"]
            if a == FAIL_AT:
                assert r["status"] == "failed" and "deliberate failure at rocking angle 66" in r["error"]
                assert r["attempts"] == "2" and calls(d) == 2  # retried once
            else:
                assert r["status"] == "done" and calls(d) == 1
                assert circ(float(r["thick_side_deg"]), thick_side_deg(a)) < 5.0
                assert 0 < float(r["min_max_ratio"]) < 1 and float(r["cv"]) > 0.1
                assert json.loads((d / "done.json").read_text())["key"] == r["run_dir"].split("run-")[1]
        assert "motion.rocking_angle_deg=66.0, powder.seed=1) failed" in err and "retrying" in err
        assert "FAILED after 2 attempts" in err
        # the two worker processes did the work, none of it in this process
        pids = {int(p) for r in rows for p in (out / r["run_dir"] / "calls.txt").read_text().split()}
        assert len(pids) == 2 and os.getpid() not in pids
        # measurement of setting 40 compared (right zones), setting 80 has none
        for seed in (1, 2):
            r40, r80 = status[(40.0, seed)], status[(80.0, seed)]
            assert r40["cmp_swapped"] == "False" and float(r40["cmp_correlation"]) > 0.9
            assert r80["cmp_rms_diff"] == ""
        # spread over seeds: mean and std of every metric per setting
        summ = {float(r["motion.rocking_angle_deg"]): r for r in read_csv(out / "sweep_summary.csv")}
        assert set(summ) == {40.0, 80.0} and summ[40.0]["n_seeds"] == "2"
        assert 0 < float(summ[40.0]["cv_std"]) < 0.05 and circ(float(summ[80.0]["thick_side_deg_mean"]), 160.0) < 5
        for f in ("sweep_heatmaps.png", "sweep_rings.png"):
            assert (out / f).stat().st_size > 5000
        assert len(res.failed) == 2

        # re-run: finished runs are skipped (no new calls), the failing one is tried again
        res2 = run_sweep(Scenario(), sets, out, seeds=2, client=client, run_fn=light_run, progress=False)
        rows2 = read_csv(out / "sweep.csv")
        assert sorted(r["status"] for r in rows2) == ["failed"] * 2 + ["skipped"] * 4
        for r in rows2:
            assert calls(out / r["run_dir"]) == (4 if r["status"] == "failed" else 1)
        assert [o.metrics.get("cv") for o in res2.outcomes if o.status == "skipped"] == \
               [o.metrics.get("cv") for o in res.outcomes if o.status == "done"]


def test_real_cosimulation_sweep_on_two_workers(tmp_path):
    """The default run function, the full co-simulation (both FMUs through fmpy), on a
    LocalCluster of 2 single-threaded workers: a tiny liner (1 kg of powder, 60 ms) at two
    rocking angles.  Each run folder is a complete main-job result, made in its own worker."""
    import h5py
    from distributed import Client, LocalCluster

    from robomould.fmus import oscillator
    from robomould.master.cosim.slave import FMUSlave
    # an FMU loaded in this process puts its resources/ (with a binary-less copy of pythonfmu)
    # on sys.path, which spawned workers inherit: their FMU builds must not pick that copy up
    s = FMUSlave(oscillator.build(tmp_path / "osc")[0], "m1")
    s.setup(0.0, {"x1_0": 0.2})
    s.terminate()
    tiny = {"powder.mass_kg": 1.0, "cosim.end_time_s": 0.06, "cosim.settle_time_s": 0.2,
            "cosim.output_interval_s": 0.01, "cosim.checkpoint_interval_s": 0.03}
    base = Scenario.load(overrides=tiny)
    out = tmp_path / "real"
    sets = [parse_vary("motion.rocking_angle_deg=4,8")]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        res = run_sweep(base, sets, out, client=client, progress=False)
    assert not res.failed, [o.error for o in res.failed]
    # figures on: the short runs leave grid points at 0 (below), which the figures must take
    assert [f.name for f in res.figures] == ["sweep_heatmaps.png", "sweep_rings.png"]
    assert all(f.stat().st_size > 5000 for f in res.figures)
    rows = read_csv(out / "sweep.csv")
    assert [r["status"] for r in rows] == ["done", "done"]
    pids, q5 = set(), {}
    for r in rows:
        d = out / r["run_dir"]
        done = json.loads((d / "done.json").read_text())
        pids.add(done["pid"])
        assert done["numba_threads"] == 1
        # 60 ms: the bed has touched only the lower wall, so some grid points read 0
        assert 0 <= float(r["min_max_ratio"]) < 1 and 0 < float(r["cv"]) < 10
        with h5py.File(d / "results.h5", "r") as f:
            t = f["time"][:]
            assert t[-1] == pytest.approx(0.06)
            assert f["robot/tau"].shape == (len(t), 6) and np.all(np.isfinite(f["powder/wrench"][:]))
            # the bed's weight is on the mould: |F| near 1 kg x g after settling
            assert np.linalg.norm(f["powder/wrench"][-1, :3]) == pytest.approx(9.81, rel=0.3)
            sc = Scenario.from_toml_text(f.attrs["scenario"], "results")
            q5[sc.motion.rocking_angle_deg] = f["robot/q"][:, 4]
    assert os.getpid() not in pids and len(pids) == 2  # both workers ran one each
    assert not np.allclose(q5[4.0], q5[8.0])  # the swept key reached the robot FMU


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def loopback_cluster(tmp_path):
    """`dask scheduler` and `dask worker` as separate processes on 127.0.0.1, killed afterwards."""
    sched_file = tmp_path / "scheduler.json"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), str(REPO / "tests"),
                                                       os.environ.get("PYTHONPATH", "")]),
               NUMBA_NUM_THREADS="1")
    procs = []
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                       "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)],
                                      env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        t0 = time.time()
        while not sched_file.is_file() or not sched_file.read_text().strip():
            if time.time() - t0 > 30 or procs[0].poll() is not None:
                pytest.fail("dask scheduler did not start within 30 s")
            time.sleep(0.1)
        time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                                       "--nworkers", "1", "--no-dashboard"], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path))
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=3)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)


def test_external_scheduler_and_worker_via_cli(loopback_cluster, tmp_path, capsys):
    out = tmp_path / "ext"
    rc = main(["sweep", "--vary", "motion.rocking_angle_deg=40,80", "--scheduler", loopback_cluster,
               "--out", str(out), "--run-function", "test_sweep:light_run"])
    assert rc == 0, capsys.readouterr().err
    rows = read_csv(out / "sweep.csv")
    assert [r["status"] for r in rows] == ["done", "done"]
    assert circ(float(rows[1]["thick_side_deg"]), 160.0) < 5.0
    # the worker is another process than this one
    pids = {int(p) for r in rows for p in (out / r["run_dir"] / "calls.txt").read_text().split()}
    assert os.getpid() not in pids and len(pids) == 1


def test_unreachable_scheduler_and_bad_keys_are_clear(tmp_path, capsys):
    port = _free_port()
    t0 = time.time()
    rc = main(["sweep", "--vary", "motion.rocking_angle_deg=40,80", "--scheduler", f"tcp://127.0.0.1:{port}",
               "--connect-timeout-s", "2", "--out", str(tmp_path / "x"), "--run-function", "test_sweep:light_run"])
    err = capsys.readouterr().err
    assert rc == 2 and f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port} within 2 s" in err
    assert time.time() - t0 < 20
    assert main(["sweep", "--vary", "motion.rocking=40", "--out", str(tmp_path / "y")]) == 2
    assert "unknown scenario key 'motion.rocking'" in capsys.readouterr().err
    assert main(["sweep", "--vary", "motion.rocking_angle_deg=40", "--scheduler", "127.0.0.1:8786",
                 "--out", str(tmp_path / "z")]) == 2
    assert "expected an address like tcp://HOST:PORT" in capsys.readouterr().err


def test_measured_index_matches_settings(tmp_path):
    """index.csv maps a two-key setting to its file (with its own offset/mirror); files are
    validated before anything runs."""
    from robomould.master.studies.sweep import load_measured_dir
    base = Scenario()
    specs = plan_sweep(base, [parse_vary("motion.rocking_angle_deg=40,80"), parse_vary("motion.periods=1,2")], seeds=2)
    d = tmp_path / "m"
    d.mkdir()
    (d / "a.csv").write_text("axial_m,angle_deg,thickness_mm\n0,0,1\n0,120,2\n0,240,3\n")
    (d / "index.csv").write_text("motion.rocking_angle_deg,motion.periods,file,angle_offset_deg,mirror\n"
                                 "80,2,a.csv,12.5,true\n")
    ms = load_measured_dir(d, specs, base, seeded=True)
    hits = [s for s in specs if ms.lookup(s)]
    assert [(s.params["motion.rocking_angle_deg"], s.params["motion.periods"]) for s in hits] == [(80.0, 2.0)] * 2
    assert ms.lookup(hits[0])[1:] == (12.5, True)
    (d / "a.csv").write_text("axial_m,angle_deg,thickness_mm\n0,0,1\n0.7,120,2\n")
    with pytest.raises(UserError, match=r"a.csv: line 3, column axial_m: 0.7 m lies outside"):
        load_measured_dir(d, specs, base, seeded=True)
    (d / "index.csv").write_text("motion.rocking_angle_deg,file\n80,a.csv\n")
    with pytest.raises(UserError, match=r"lacks column\(s\) motion.periods"):
        load_measured_dir(d, specs, base, seeded=True)
