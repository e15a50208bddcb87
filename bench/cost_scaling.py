"""How the main job's cost grows: wall time per simulated second against particle count and time.

Runs ``robomould run`` (the main job, thermal stage off: it does not depend on the particle count)
on the default scenario with the same powder mass in k times as many spheres (radius r0 / k^(1/3);
k = 1, 4, 8, 30 by default), each for ``--time`` simulated seconds, and on the default bed for
1, 2 and 4 x ``--time``; reads each run's timing.json.  Cost per simulated second = the stepping
loop's wall time (``loop_s``: robot, DEM, FMI layer and master) / simulated time; fill and settle
are printed apart (they are a one-off of each run).  The DEM step is "auto" (a fixed fraction of the
Rayleigh time, proportional to the radius), so at equal mass the expected exponent of the cost in
the particle count N is 1 + 1/3 (N spheres x N^(1/3) more steps) where the per-particle rate is
flat.  Fitted exponents (least squares in log-log) are printed, and the plot is written to
``--plot`` (docs/figures/cost_scaling.png).

Last lines: ``cost_exponent_particles: X`` and ``cost_exponent_time: Y``.
Run: ``python bench/cost_scaling.py`` (about 10 min on 2 cores); ``--factors 1 4 --time 0.2`` for a smoke run.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import require_tree  # noqa: E402

require_tree()

import numpy as np  # noqa: E402


def one_run(out: Path, sets: dict) -> dict:
    cmd = [sys.executable, "-m", "robomould.master.cli.main", "run", "--out", str(out), "--quiet"]
    for k, v in sets.items():
        cmd += ["--set", f"{k}={v}"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"bench: run {sets} failed (rc {p.returncode}): {p.stderr[-2000:]}")
    t = json.loads((out / "timing.json").read_text())
    import h5py
    with h5py.File(out / "powder.h5", "r") as f:
        t["particles"] = int(f["snapshots/radius"].shape[-1])
    return t


def fit_exponent(x, y) -> float:
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--factors", type=float, nargs="+", default=[1, 4, 8, 30], help="particle-count factors k")
    ap.add_argument("--time", type=float, default=1.0, help="simulated seconds of each particle-count run")
    ap.add_argument("--plot", default=str(ROOT / "docs" / "figures" / "cost_scaling.png"))
    args = ap.parse_args()
    from robomould.scenario.schema import Scenario
    sc = Scenario.load()
    r0, mass = sc.powder.particle_radius_m, sc.powder.mass_kg
    print(f"load average before: {open('/proc/loadavg').read().split()[:3]}", flush=True)
    base = {"thermal.enabled": "false"}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in args.factors:
            r = r0 / k ** (1.0 / 3.0)
            t = one_run(Path(tmp) / f"k{k:g}", {**base, "powder.particle_radius_m": f"{r:.6g}",
                                                 "cosim.end_time_s": args.time})
            per_s = t["loop_s"] / args.time
            rows.append((k, t["particles"], r, per_s, t["dem_s"] / args.time, t["fill_s"] + t["settle_s"],
                         t.get("dem_threads_mean", 0.0)))
            print(f"k = {k:g}: {t['particles']} spheres of {1e3 * r:.2f} mm: {per_s:.2f} s wall per simulated s "
                  f"(DEM {t['dem_s'] / args.time:.2f} s, {t.get('dem_threads_mean', 0.0):.2g} threads), fill + settle "
                  f"{t['fill_s'] + t['settle_s']:.1f} s", flush=True)
        times = [args.time, 2 * args.time, 4 * args.time]
        trow = []
        for T in times:
            t = one_run(Path(tmp) / f"T{T:g}", {**base, "cosim.end_time_s": T})
            trow.append(t["loop_s"])
            print(f"default bed, {T:g} s simulated: stepping {t['loop_s']:.2f} s wall", flush=True)
    print(f"load average after: {open('/proc/loadavg').read().split()[:3]}")
    n = np.array([r[1] for r in rows], float)
    cost = np.array([r[3] for r in rows])
    ep = fit_exponent(n, cost)
    et = fit_exponent(times, trow)
    plot(n, cost, times, trow, mass, args.plot)
    print(f"plot: {args.plot}")
    print(f"cost_exponent_particles: {ep:.3f}")
    print(f"cost_exponent_time: {et:.3f}")


def plot(n, cost, times, trow, mass, path) -> None:
    """Cost per simulated second against particles (log-log, with the N^(4/3) line) and stepping
    time against simulated time, each with its fitted exponent."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter, ScalarFormatter
    n, cost = np.asarray(n, float), np.asarray(cost, float)
    ep, et = fit_exponent(n, cost), fit_exponent(times, trow)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.loglog(n, cost, "o-", label=f"measured (exponent {ep:.2f})")
    a.loglog(n, cost[0] * (n / n[0]) ** (4 / 3), "k:", label="N^(4/3) (flat rate, dt ~ r)")
    a.set_xticks(n)
    a.xaxis.set_major_formatter(ScalarFormatter())
    a.xaxis.set_minor_formatter(NullFormatter())
    a.set_xlabel("particles (equal powder mass)")
    a.set_ylabel("wall time per simulated second [s]")
    a.legend()
    b.plot(times, trow, "o-", label=f"measured (exponent {et:.2f})")
    b.set_xlabel("simulated time [s]")
    b.set_ylabel("stepping wall time [s]")
    b.legend()
    fig.suptitle(f"robomould run, default scenario ({mass:g} kg)")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
