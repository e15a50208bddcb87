"""robomould run: the main job (robot + powder co-simulation of a scenario)."""
from __future__ import annotations

from pathlib import Path

from robomould.master.cli.options import add_set_argument, add_threads_argument, check_threads, parse_sets

HELP = "run the robot-powder co-simulation of a scenario (the main job)"
DESCRIPTION = (
    "Build the RobotArm and PowderDEM FMUs if needed, couple them (mould pose/twist/acceleration to the "
    "powder, the powder wrench back to the robot) and run the scenario: by default the 82 L liner, rocking "
    "angle 50 deg (full swing), 2 rotations per half-rock at 8 rpm, one period (30 s) from a settled bed of "
    "5 kg HDPE, Jacobi coupling every 2 ms. Writes results.h5, thickness.csv (240-point grid), ring.csv "
    "(36-point mid-section ring), pictures and timing.json into --out; checkpoints let --resume continue "
    "a killed run.")


def add_arguments(p) -> None:
    p.add_argument("scenario", nargs="?", default=None, help="scenario TOML file (default: built-in defaults)")
    p.add_argument("--out", default="runs/default", help="output directory")
    add_set_argument(p)
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint in --out")
    p.add_argument("--one-way", action="store_true", help="the robot ignores the powder wrench (comparison)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_threads_argument(p, what="(sets powder.threads; default: the scenario's, 'auto' = measured over the cores "
                                  "this process may use)")


def run(args) -> int:
    from robomould.master.cli.options import check_out_dir
    from robomould.master.job.run import run_scenario
    from robomould.scenario.build import preflight
    from robomould.scenario.schema import Scenario
    check_threads(args.threads)
    out = check_out_dir(args.out)
    sets = parse_sets(args.set)
    if args.threads is not None:
        if "powder.threads" in sets:
            from robomould.scenario.errors import UserError
            raise UserError(f"--threads {args.threads} and --set powder.threads={sets['powder.threads']}: give one")
        sets["powder.threads"] = args.threads
    sc = Scenario.load(args.scenario, sets)
    preflight(sc)
    from robomould.dem.kernel_cache import start_warmup
    # a cold kernel cache compiles on another core while the robot and FMUs are set up (after the
    # checks: a refused command starts no compile)
    start_warmup()
    out = run_scenario(sc, out, resume=args.resume, progress=not args.quiet, one_way=args.one_way)
    print(f"results in {out}: {written_files(Path(out))}")
    return 0


def written_files(out: Path) -> str:
    """The result files the run left in ``out`` (thickness.csv and ring.csv only when the powder
    reached the measured zone and the mould is the liner), for the success line."""
    names = [n for n in ("results.h5", "thickness.csv", "ring.csv") if (out / n).is_file()]
    if any(out.glob("*.png")):
        names.append("*.png")
    missing = [n for n in ("thickness.csv", "ring.csv") if not (out / n).is_file()]
    return ", ".join(names) + (f" (no {' or '.join(missing)}: see the warning above)" if missing else "")
