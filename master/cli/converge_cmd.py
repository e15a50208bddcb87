"""robomould converge: convergence of a scenario's co-simulation in the coupling interval."""
from __future__ import annotations

import math
from pathlib import Path

from robomould.master.cli.options import add_set_argument, parse_sets
from robomould.master.studies.converge import check_plan

HELP = "convergence study in the coupling interval (table + plot)"
DESCRIPTION = ("Run the scenario at halving coupling intervals (seconds), sampled at one fixed rate, plus "
               "extra seeds at the reference interval (the granular noise floor) and a one-way-coupled run; "
               "write converge.csv (metrics, successive differences, noise floor) and converge.png.")


def add_arguments(p) -> None:
    p.add_argument("scenario", nargs="?", default=None, help="scenario TOML file (default: built-in defaults)")
    p.add_argument("--intervals", nargs="+", type=float, default=[0.008, 0.004, 0.002, 0.001],
                   help="coupling intervals [s], halving")
    p.add_argument("--seeds", type=int, default=2, help="runs at the reference interval for the noise floor")
    p.add_argument("--reference", type=float, default=None,
                   help="reference interval [s] (default: the scenario's cosim.coupling_interval_s)")
    p.add_argument("--skip-s", type=float, default=0.0, help="ignore samples before this time [s]")
    p.add_argument("--no-one-way", action="store_true", help="skip the one-way-coupled comparison run")
    add_set_argument(p)
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="run side by side on a Dask LocalCluster of N workers (default: one after the other here)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on an existing Dask scheduler, tcp://HOST:PORT (--out on a file system the workers share)")
    p.add_argument("--connect-timeout-s", type=float, default=5.0, help="time to reach --scheduler [s]")
    p.add_argument("--out", default="runs/converge", help="output directory")


def run(args) -> int:
    import numpy as np

    from robomould.master.studies.converge import plot, study, write_table
    from robomould.scenario.errors import UserError
    from robomould.scenario.schema import Scenario
    from robomould.master.cli.options import check_out_dir, check_values
    if args.seeds < 1:
        raise UserError(f"--seeds = {args.seeds}: must be >= 1")
    # every interval checked (range, whole ticks, halving) before the first run
    intervals = check_values("--intervals", args.intervals, "cosim.coupling_interval_s")
    if args.reference is not None:
        check_values("--reference", [args.reference], "cosim.coupling_interval_s")
    if not (args.skip_s >= 0 and math.isfinite(args.skip_s)):
        raise UserError(f"--skip-s = {args.skip_s!r}: allowed [0, inf) s")
    out = check_out_dir(args.out)
    sc = Scenario.load(args.scenario, parse_sets(args.set))
    check_plan(sc, intervals, args.reference, args.seeds)
    from robomould.scenario.build import preflight
    preflight(sc)
    kw = dict(seeds=args.seeds, reference=args.reference, one_way=not args.no_one_way, skip_s=args.skip_s)
    if args.workers is None and args.scheduler is None:
        res = study(sc, intervals, out, progress=True, **kw)
    else:
        from robomould.master.studies.runner import Runner
        with Runner(scheduler=args.scheduler, n_workers=args.workers, threads=sc.powder.threads,
                    connect_timeout_s=args.connect_timeout_s) as runner:
            res = study(sc, intervals, out, runner=runner, **kw)
    write_table(res, out / "converge.csv")
    plot(res, out / "converge.png")
    for k, d in res.differences().items():
        print(f"{k:16s} diffs " + " ".join(f"{x:.3g}" for x in d) + f"   noise {res.noise.get(k, float('nan')):.3g}")
    conv = res.converged_from()
    print(f"converged from (interval): {conv}")
    ref = args.reference if args.reference is not None else sc.cosim.coupling_interval_s
    bad = [k for k, h in conv.items() if h is None or h < ref]
    print(f"reference interval {ref:g} s: " + ("inside the converged range of every metric" if not bad else
                                                "NOT converged (successive difference above 2 x sqrt(2) x the seed noise) for "
                                                + ", ".join(bad)))
    if res.one_way is not None:
        print("one-way minus two-way (finest interval): " + ", ".join(
            f"{k} {float(np.mean(np.asarray(res.one_way[k]) - np.asarray(res.metrics[-1][k]))):.3g}"
            for k in res.differences() if k != "ring_profile"))
    return 0
