"""The first run after an install against the second: compile cost and identical results.

Runs ``robomould run`` on the default scenario twice in a row with a fresh, empty numba cache
(``NUMBA_CACHE_DIR`` a new temporary folder, so every kernel of robot/ and dem/ compiles in the
first run and loads in the second), each in its own process, and prints the whole command's wall
time of each (the process as a user sees it), the compile wait each run's timing.json books
(``compile_s``), and whether the two runs' results are bit-identical (thickness.csv, the powder
wrench and the joint torques of results.h5).  ``--set KEY=VALUE`` is passed on (e.g.
``cosim.end_time_s=1`` for a smoke run).

Last lines: ``cold_minus_warm_s: X`` and ``identical: True|False``.
Run: ``python bench/cold_start.py`` (about 3 min on 2 cores).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import require_tree  # noqa: E402

require_tree()

import numpy as np  # noqa: E402


def one_run(out: Path, cache: Path, sets: list[str]) -> tuple[float, dict]:
    cmd = [sys.executable, "-m", "robomould.master.cli.main", "run", "--out", str(out), "--quiet"]
    for s in sets:
        cmd += ["--set", s]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, NUMBA_CACHE_DIR=str(cache)))
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"bench: run failed (rc {p.returncode}): {p.stderr[-2000:]}")
    return wall, json.loads((out / "timing.json").read_text())


def same_results(a: Path, b: Path) -> bool:
    import h5py
    if (a / "thickness.csv").read_bytes() != (b / "thickness.csv").read_bytes():
        return False
    with h5py.File(a / "results.h5", "r") as fa, h5py.File(b / "results.h5", "r") as fb:
        return all(np.array_equal(fa[k][()], fb[k][()]) for k in ("powder/wrench", "robot/tau"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a scenario key for both runs")
    args = ap.parse_args()
    print(f"load average before: {open('/proc/loadavg').read().split()[:3]}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cache = tmp / "numba_cache"
        cache.mkdir()
        runs = {}
        for k in ("cold", "warm"):
            wall, t = one_run(tmp / k, cache, args.set)
            runs[k] = wall
            print(f"{k}: {wall:.2f} s wall (compile wait {t['compile_s']:.1f} s, initialisation {t['init_s']:.1f} s, "
                  f"DEM {t['dem_s']:.1f} s)", flush=True)
        same = same_results(tmp / "cold", tmp / "warm")
    print(f"load average after: {open('/proc/loadavg').read().split()[:3]}")
    print(f"cold_minus_warm_s: {runs['cold'] - runs['warm']:.2f}")
    print(f"identical: {same}")


if __name__ == "__main__":
    main()
