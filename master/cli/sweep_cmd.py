"""robomould sweep: a parameter study, one full run per Dask worker process."""
from __future__ import annotations

import argparse

from robomould.master.cli.options import (add_set_argument, add_threads_argument, add_vary_argument, parse_sets,
                                          parse_varies)

HELP = "run the product of scenario values (--vary KEY=V1,V2,...) on Dask workers; writes sweep.csv and figures"
DESCRIPTION = (
    "Run every combination of the --vary values (dotted scenario keys) over the base scenario with the --set "
    "values (one value each), each a full co-simulation in its own "
    "Dask worker process with single-threaded numba: on a LocalCluster with one worker per core, or on an "
    "existing cluster (--scheduler tcp://HOST:PORT; start it with 'dask scheduler' and "
    "'dask worker tcp://HOST:PORT --nthreads 1').  Writes DIR/runs/run-<key>/ per run, DIR/sweep.csv (one row "
    "per run: parameters, status, metrics), DIR/sweep_summary.csv (with --seeds: mean and std per setting), "
    "DIR/sweep_heatmaps.png and DIR/sweep_rings.png.  A failed run is retried once and reported; re-running "
    "skips finished runs (keyed by scenario hash and robomould version).  See docs/studies.md.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default=None, help="base scenario TOML file (default: built-in defaults)")
    add_vary_argument(p, required=False)
    add_set_argument(p, example="powder.mass_kg=2", what="a key of the base scenario (not swept)")
    p.add_argument("--seeds", type=int, default=None, metavar="N",
                   help="repeat every setting with N seeds (powder.seed = base seed + 0..N-1); metrics get a spread")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="existing Dask scheduler, tcp://HOST:PORT (default: a LocalCluster on this machine)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="LocalCluster workers (default: one per core)")
    p.add_argument("--connect-timeout-s", type=float, default=5.0, help="time to reach --scheduler [s]")
    add_threads_argument(p)
    p.add_argument("--measured", default=None, metavar="DIR",
                   help="folder of measured thickness CSVs, one per setting (see docs/studies.md): adds cmp_* metrics")
    p.add_argument("--angle-offset", type=float, default=0.0, metavar="DEG",
                   help="angle about z_M of the measured parts' mark [deg] (with --measured)")
    p.add_argument("--mirror", action="store_true", help="measured scans ran the other way round (with --measured)")
    p.add_argument("--run-function", default="robomould.master.job.run:run_scenario", metavar="MODULE:FUNCTION",
                   help="function(scenario, run_dir) doing one run (importable on the workers)")
    p.add_argument("--out", required=True, metavar="DIR", help="sweep folder (created; re-use it to resume)")


def run(args: argparse.Namespace) -> int:
    from robomould.scenario.errors import UserError
    from robomould.scenario.schema import Scenario
    from robomould.master.studies.sweep import run_sweep
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers = {args.workers}: expected an integer >= 1")
    from robomould.master.cli.options import check_threads
    check_threads(args.threads)
    from robomould.master.cli.options import check_out_dir
    check_out_dir(args.out)
    fixed = parse_sets(args.set)
    varies = parse_varies(args.vary)
    if not varies:
        raise UserError("sweep: no swept key; give its values with --vary KEY=V1,V2,... (e.g. --vary "
                        "motion.rocking_angle_deg=40,50,70,80)")
    both = sorted(set(fixed) & {k for k, _ in varies})
    if both:
        raise UserError(f"--set and --vary both give {', '.join(both)}: a key is fixed (--set) or swept (--vary)")
    base = Scenario.load(args.scenario, fixed)
    res = run_sweep(base, varies, args.out, seeds=args.seeds, scheduler=args.scheduler, n_workers=args.workers,
                    run_fn=args.run_function, measured_dir=args.measured, angle_offset_deg=args.angle_offset,
                    mirror=args.mirror, connect_timeout_s=args.connect_timeout_s, threads=args.threads)
    n = len(res.outcomes)
    print(f"{n - len(res.failed)} of {n} runs complete; results in {res.csv_path}")
    for o in res.outcomes:
        if o.status == "no_thickness":
            print(f"  no thickness: run {o.spec.index} ({o.spec.label()}): {o.error}")
    for o in res.failed:
        print(f"  failed: run {o.spec.index} ({o.spec.label()}): {o.error}")
    return 1 if res.failed else 0
