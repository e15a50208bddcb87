"""robomould converge: convergence of a scenario's co-simulation in the coupling interval."""
from __future__ import annotations

import math
from pathlib import Path

from robomould.master.cli.options import add_set_argument, parse_sets
from robomould.master.studies.converge import check_plan

HELP = "convergence study in the coupling interval (ensemble per interval, 95 % CIs, table + plot)"
DESCRIPTION = ("Run the scenario at halving coupling intervals (seconds), sampled at one fixed rate, with --seeds "
               "runs at every interval and the DEM and robot steps held fixed, plus a one-way-coupled run; compare "
               "each interval's ensemble mean with the finest interval's (95 % CI, observed order, verdict per "
               "metric); write converge.csv, converge.json and converge.png.  Finished runs in --out are reused.")


def add_arguments(p) -> None:
    p.add_argument("scenario", nargs="?", default=None, help="scenario TOML file (default: built-in defaults)")
    p.add_argument("--intervals", nargs="+", type=float, default=[0.008, 0.004, 0.002, 0.001],
                   help="coupling intervals [s], halving")
    p.add_argument("--seeds", type=int, default=4,
                   help="runs at EVERY interval (powder.seed + 0 ... N-1), >= 2 (default 4: 16 runs for the default "
                        "4 intervals; the issue's study used 8)")
    p.add_argument("--reference", type=float, default=None,
                   help="the interval to judge and to run one-way (default: the scenario's cosim.coupling_interval_s)")
    p.add_argument("--skip-s", type=float, default=0.0, help="ignore samples before this time [s]")
    p.add_argument("--no-one-way", action="store_true", help="skip the one-way-coupled comparison run")
    p.add_argument("--free-steps", action="store_true",
                   help="let the DEM and robot sub-step each interval with ceil(h/dt) steps of h/N (the engines' "
                        "steps then change with h) instead of holding one dividing step fixed")
    add_set_argument(p)
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="run side by side on a Dask LocalCluster of N workers (default: one after the other here)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on an existing Dask scheduler, tcp://HOST:PORT (--out on a file system the workers share)")
    p.add_argument("--connect-timeout-s", type=float, default=5.0, help="time to reach --scheduler [s]")
    p.add_argument("--out", default="runs/converge", help="output directory")


def run(args) -> int:
    import numpy as np

    from robomould.master.studies.converge import format_table, plot, study, write_json, write_table
    from robomould.scenario.errors import UserError
    from robomould.scenario.schema import Scenario
    from robomould.master.cli.options import check_out_dir, check_values
    if args.seeds < 2:
        raise UserError(f"--seeds = {args.seeds}: must be >= 2 (a confidence interval needs two runs per interval)")
    # every interval checked (range, whole ticks, halving) before the first run
    intervals = check_values("--intervals", args.intervals, "cosim.coupling_interval_s")
    if args.reference is not None:
        check_values("--reference", [args.reference], "cosim.coupling_interval_s")
    if not (args.skip_s >= 0 and math.isfinite(args.skip_s)):
        raise UserError(f"--skip-s = {args.skip_s!r}: allowed [0, inf) s")
    out = check_out_dir(args.out)
    sc = Scenario.load(args.scenario, parse_sets(args.set))
    steps = check_plan(sc, intervals, args.reference, args.seeds, fix_steps=not args.free_steps)
    from robomould.scenario.build import preflight
    preflight(sc)
    if steps:
        print("engine steps held fixed in every run (they divide every interval): "
              + ", ".join(f"{k} = {v:.6g} s" for k, v in steps.items()))
    else:
        print("--free-steps: the DEM and robot sub-step each interval with ceil(h/dt) steps of h/N")
    kw = dict(seeds=args.seeds, reference=args.reference, one_way=not args.no_one_way, skip_s=args.skip_s,
              fix_steps=not args.free_steps)
    if args.workers is None and args.scheduler is None:
        res = study(sc, intervals, out, progress=True, **kw)
    else:
        from robomould.master.studies.runner import Runner
        with Runner(scheduler=args.scheduler, n_workers=args.workers, threads=sc.powder.threads,
                    connect_timeout_s=args.connect_timeout_s) as runner:
            res = study(sc, intervals, out, runner=runner, **kw)
    write_table(res, out / "converge.csv")
    write_json(res, out / "converge.json")
    plot(res, out / "converge.png")
    print(f"{len(res.seeds)} seeds per interval; differences D from the finest interval, +- the 95 % CI half-width "
          "(* resolved: the CI excludes 0)")
    print(format_table(res))
    ref = res.reference
    inside = res.in_converged_range(ref)
    bad = [k for k, ok in inside.items() if not ok]
    print(f"reference interval {ref:g} s: " + ("inside the converged range of every metric (its difference from "
                                                "the finest, and that of every finer interval, within the ensemble's "
                                                "uncertainty)" if not bad else
                                                "NOT inside the converged range for " + ", ".join(bad)))
    if "energy_residual_J" in bad:
        print("  (the energy residual is the coupling error itself, 0 for exact coupling: where the seeds barely "
              "move it, it is resolved at every interval; read its order and size)")
    if res.one_way is not None:
        print("one-way minus two-way (finest interval, ensemble mean): " + ", ".join(
            f"{k} {float(np.mean(np.asarray(res.one_way[k]) - np.asarray(res.metrics[-1][k]))):.3g}"
            for k in res.ensemble_metrics() if k not in ("ring_profile", "thickness_grid")))
    print(f"wrote {out / 'converge.csv'}, {out / 'converge.json'}, {out / 'converge.png'}")
    return 0
