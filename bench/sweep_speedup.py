"""Sweep speed-up: 4 runs on 2 single-threaded Dask workers against the same runs one after
another single-threaded (target >= 1.8x) and one after another with two numba threads each.

    python bench/sweep_speedup.py [--real [--end-time-s 10]] [--work-s 8]

Each run goes through master.sweep.execute_run (the very function the workers call: thread
setting, run, metrics, done.json).  The run itself is, by default, a stand-in with the
co-simulation's cost profile: a numba prange soft-sphere pair-force loop (all pairs, as a DEM
step without a neighbour grid) sized to take about --work-s seconds on one thread, followed by
the real thickness mapping of a per-face map on the liner mesh.  --real uses
master.run.run_scenario on the default scenario cut to --end-time-s (default 10 s) instead.

Printed: wall times, the speed-up of the Dask sweep with the cluster already started (the
sweep phase) and including the cluster's start, and the ratio of two threads to one.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from numba import njit, prange

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench import require_tree  # noqa: E402

require_tree()

N_PARTICLES = 2500


@njit(cache=True)
def _pair_force(dx: float, dy: float, dz: float, r_contact: float, k: float) -> float:
    """Linear spring normal force magnitude / distance for overlapping spheres (0 otherwise)."""
    d2 = dx * dx + dy * dy + dz * dz
    if d2 >= r_contact * r_contact or d2 == 0.0:
        return 0.0
    d = math.sqrt(d2)
    return k * (r_contact - d) / d


@njit(parallel=True, cache=True)
def _step(x, v, f, dt, r_contact, k):
    n = x.shape[0]
    for i in prange(n):
        fx = 0.0
        fy = 0.0
        fz = -9.81
        for j in range(n):
            if j != i:
                s = _pair_force(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], r_contact, k)
                fx += s * (x[i, 0] - x[j, 0])
                fy += s * (x[i, 1] - x[j, 1])
                fz += s * (x[i, 2] - x[j, 2])
        f[i, 0] = fx
        f[i, 1] = fy
        f[i, 2] = fz
    for i in prange(n):
        for c in range(3):
            v[i, c] += dt * f[i, c]
            x[i, c] += dt * v[i, c]


def _steps_for(work_s: float) -> int:
    """Steps of the pair loop that take ``work_s`` on one thread on this machine."""
    import numba
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    x, v, f = _state(0)
    _step(x, v, f, 1e-5, 0.02, 1e3)  # compile / load from cache
    t = time.perf_counter()
    n = 0
    while time.perf_counter() - t < 0.5:
        _step(x, v, f, 1e-5, 0.02, 1e3)
        n += 1
    numba.set_num_threads(old)
    return max(1, int(work_s * n / (time.perf_counter() - t)))


def _state(seed: int):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.15, 0.15, (N_PARTICLES, 3))
    return x, np.zeros_like(x), np.zeros_like(x)


def stand_in_run(scenario, out_dir):
    """Stand-in run: STEPS pair-loop steps (env ROBOMOULD_BENCH_STEPS), then the real thickness
    mapping of a per-face map built from the final particle positions' angles."""
    from robomould.scenario.build import mould_mesh
    from robomould.master.analysis.thickness import write_points_csv
    from robomould.scenario.thickness import ThicknessResolutionWarning, thickness_tables
    steps = int(os.environ.get("ROBOMOULD_BENCH_STEPS", "100"))
    x, v, f = _state(scenario.powder.seed)
    for _ in range(steps):
        _step(x, v, f, 1e-5, 0.02, 1e3)
    mesh = mould_mesh(scenario)
    c = mesh.triangles_center
    th = np.arctan2(c[:, 1], c[:, 0])
    side = np.radians(2.0 * scenario.motion.rocking_angle_deg) + float(np.mean(x[:, 0]))
    imp = mesh.area_faces * (1.0 + 0.3 * np.cos(th - side))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ThicknessResolutionWarning)
        tabs = thickness_tables(mesh, imp, radius_m=scenario.mould.liner_radius_m,
                                length_m=scenario.mould.liner_length_m)
    out = Path(out_dir)
    write_points_csv(out / "thickness.csv", *tabs["grid"])
    write_points_csv(out / "ring.csv", *tabs["ring"])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--real", action="store_true", help="use master.run.run_scenario (short scenario)")
    ap.add_argument("--work-s", type=float, default=8.0, help="single-threaded seconds per stand-in run")
    ap.add_argument("--end-time-s", type=float, default=10.0,
                    help="--real: simulated seconds per run (the bed must reach the mid-section ring, whose "
                         "thickness metrics every run reports; 0.5 s is too short at 40 deg)")
    args = ap.parse_args()

    from distributed import Client, LocalCluster

    from robomould.scenario.schema import Scenario
    from robomould.master.studies.sweep import THREAD_ENV, execute_run, parse_vary, plan_sweep, run_sweep

    if args.real:
        run_fn = "robomould.master.job.run:run_scenario"
        base = Scenario().with_values({"cosim.end_time_s": args.end_time_s})
    else:
        run_fn = "sweep_speedup:stand_in_run"
        os.environ["ROBOMOULD_BENCH_STEPS"] = str(_steps_for(args.work_s))
    sets = [parse_vary("motion.rocking_angle_deg=40,50,70,80")]
    base = base if args.real else Scenario()
    specs = plan_sweep(base, sets)
    tmp = Path(tempfile.mkdtemp(prefix="robomould-bench-"))
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"{len(specs)} runs; run function {run_fn}"
          + ("" if args.real else f" ({os.environ['ROBOMOULD_BENCH_STEPS']} steps of {N_PARTICLES} particles)"))
    print("load average before (1/5/15 min): " + " / ".join(f"{x:.2f}" for x in os.getloadavg())
          + "  (other processes on the machine distort every ratio below)")
    # warm the numba cache so every process loads, not compiles
    execute_run(run_fn, specs[0].scenario_toml, str(tmp / "warm"), "warm", threads=1)

    def sequential(runs, threads: int, name: str) -> float:
        t = time.perf_counter()
        for s in runs:
            r = execute_run(run_fn, s.scenario_toml, str(tmp / name / s.dir_name), s.key, threads=threads)
            if not r["ok"]:
                raise SystemExit(f"run failed: {r['error']}")
        return time.perf_counter() - t

    t_seq1 = sequential(specs, 1, "seq1")
    print(f"sequential, 1 thread each : {t_seq1:7.2f} s")
    # the powder FMU sets numba's thread count from powder.threads at every step
    specs2 = plan_sweep(base.with_values({"powder.threads": 2}), sets) if args.real else specs
    t_seq2 = sequential(specs2, 2, "seq2")
    print(f"sequential, 2 threads each: {t_seq2:7.2f} s")

    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                           env={v: "1" for v in THREAD_ENV} | {"ROBOMOULD_BENCH_STEPS":
                                                              os.environ.get("ROBOMOULD_BENCH_STEPS", "")})
    client = Client(cluster)
    client.run(lambda: __import__("robomould.master.studies.sweep"))  # workers import the package before timing
    t_start = time.perf_counter() - t0
    # each worker does the warm-up run the sequential baseline did before its timing (imports,
    # numba kernels loaded from the cache, first FMU instantiation), so both are timed warm
    t0 = time.perf_counter()
    warm = specs[0]  # single-threaded, as the workers run
    client.run(lambda: execute_run(run_fn, warm.scenario_toml, str(tmp / f"warm-{os.getpid()}"), "warm", threads=1))
    t_warm = time.perf_counter() - t0
    t1 = time.perf_counter()
    res = run_sweep(base, sets, tmp / "dask", client=client, run_fn=run_fn, progress=False, figures=False)
    t_dask = time.perf_counter() - t1
    client.close()
    cluster.close()
    if res.failed:
        raise SystemExit(f"dask runs failed: {[o.error for o in res.failed]}")
    print(f"dask, 2 workers x 1 thread: {t_dask:7.2f} s (+ {t_start:.2f} s cluster start, + {t_warm:.2f} s "
          f"warm-up run per worker, side by side)")
    print(f"speed-up dask vs sequential 1-thread (sweep phase)      : {t_seq1 / t_dask:5.2f}x  (target >= 1.8)")
    print(f"speed-up dask vs sequential 1-thread (with cluster start): {t_seq1 / (t_dask + t_start):5.2f}x")
    print(f"speed-up dask vs sequential 2-thread (sweep phase)      : {t_seq2 / t_dask:5.2f}x")
    print(f"2 threads vs 1 thread, sequential                        : {t_seq1 / t_seq2:5.2f}x")
    print("load average after (1/5/15 min): " + " / ".join(f"{x:.2f}" for x in os.getloadavg()))
    if t_seq1 / t_seq2 < 1.5:
        print("NOTE: two numba threads ran less than 1.5x faster than one: this process did not get two free "
              "cores, so the parallel ratios above measure the machine's load, not the sweep. Rerun when idle.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
