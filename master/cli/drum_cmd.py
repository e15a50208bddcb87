"""robomould drum: the GranuDrum experiment in simulation (DAOR vs drum speed)."""
from __future__ import annotations

import argparse

from robomould.master.cli.options import add_set_argument, add_threads_argument, parse_sets

HELP = "simulate the GranuDrum cell at several speeds; DAOR from backlit images -> DIR/daor.csv and plots"
DESCRIPTION = (
    "Simulate the GranuDrum cell (82 mm x 20 mm, flat side walls, its own wall friction) half filled with "
    "spheres of radius 1 mm at each --rpm: run to a detected steady state, take --snapshots backlit images, "
    "fit the powder-air interface (central 60 percent of its chord) and report the dynamic angle of repose (DAOR). "
    "The powder material comes from --scenario FILE ([powder]; its particle radius is replaced by --radius-mm) "
    "or the defaults, overridden by --set powder.KEY=VALUE (material keys only; a rolling_friction or "
    "cohesion_energy_density > 0 switches its model on unless the model is set too).  --match-froude SCENARIO "
    "chooses speeds spanning the Froude numbers Fr = Omega^2 R / g of the scenario's mould, Omega its rotation "
    "rate about its own axis.  Writes DIR/daor.csv "
    "(rpm,froude,daor_deg,daor_std_deg,cohesive_index), DIR/daor_<rpm>rpm.png (image, interface, fitted "
    "line), DIR/daor_vs_rpm.png, DIR/drum.h5 (snapshots) and DIR/drum.json.  See docs/calibration.md.")


def add_cell_arguments(p: argparse.ArgumentParser, scenario: bool = True) -> None:
    """Drum cell, protocol and powder options shared by ``drum`` and ``calibrate``
    (master.studies.drum.CELL_OPTIONS, and --scenario / --set for the powder)."""
    g = p.add_argument_group("drum cell and protocol")
    g.add_argument("--diameter-mm", type=float, default=82.0, help="drum inner diameter [mm]")
    g.add_argument("--width-mm", type=float, default=20.0, help="drum width between the flat side walls [mm]")
    g.add_argument("--mu-wall", type=float, default=0.3, help="particle-drum wall sliding friction (the cell's own)")
    g.add_argument("--fill", type=float, default=0.5, help="fill level: bulk powder volume / drum volume")
    g.add_argument("--radius-mm", type=float, default=1.0, help="particle radius [mm]")
    g.add_argument("--snapshots", type=int, default=20, help="images per speed after steady state")
    g.add_argument("--interval-s", type=float, default=0.1, help="time between images [s]")
    g.add_argument("--interval-deg", type=float, default=None,
                   help="drum rotation between images [deg] instead of --interval-s (every speed then samples the "
                        "same turn of the bed)")
    g.add_argument("--ramp", choices=("up", "updown"), default="up",
                   help="'updown': visit the speeds increasing then decreasing, half the images on each pass")
    g.add_argument("--pixel-mm", type=float, default=0.2, help="image pixel size [mm]")
    g.add_argument("--central-fraction", type=float, default=0.6, help="central part of the interface chord fitted")
    g.add_argument("--probe-interval-s", type=float, default=0.05, help="steady-state probe interval [s]")
    g.add_argument("--window", type=int, default=10, help="steady-state window (probes per half)")
    g.add_argument("--max-spinup-s", type=float, default=20.0, help="longest spin-up before giving up steady state [s]")
    g.add_argument("--segments", type=int, default=96, help="triangles around the drum mesh")
    g.add_argument("--seed", type=int, default=1, help="random seed of the fill")
    add_threads_argument(g, what="per drum run (default: the cores this process may use, divided among the runs "
                                 "side by side)")
    w = p.add_argument_group("powder")
    if scenario:   # a parser that has its own --scenario (diagnose) leaves it out
        w.add_argument("--scenario", default=None, metavar="FILE", help="scenario TOML whose [powder] material is used")
    add_set_argument(w, example="powder.mu_pp=0.4", what="a [powder] material key (overrides --scenario's)")


def study_inputs(args: argparse.Namespace):
    """(powder scenario, DrumCell, DrumProtocol) from the shared options."""
    from robomould.master.studies.drum import CELL_OPTIONS, cell_and_protocol, drum_scenario
    sc = drum_scenario(args.scenario, parse_sets(args.set))
    cell, proto = cell_and_protocol(**{k: getattr(args, k) for k in CELL_OPTIONS})
    return sc, cell, proto


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rpm", nargs="+", type=float, default=[4.0, 15.0, 35.0], help="drum speeds [rpm]")
    p.add_argument("--match-froude", default=None, metavar="SCENARIO",
                   help="choose the speeds from the Froude numbers of SCENARIO's mould instead of --rpm")
    p.add_argument("--n-speeds", type=int, default=3, help="number of speeds with --match-froude")
    p.add_argument("--out", default="runs/drum", metavar="DIR", help="output directory")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    add_cell_arguments(p)


def run(args: argparse.Namespace) -> int:
    from robomould.dem.daor import flow_regimes
    from robomould.master.studies.drum import drum_powder, match_froude_rpm, run_study
    from robomould.scenario.provenance import provenance_attrs
    from robomould.scenario.schema import Scenario
    from robomould.master.cli.options import check_out_dir
    from robomould.scenario.errors import UserError
    check_out_dir(args.out)
    rpm = [] if args.match_froude else [float(r) for r in args.rpm]
    for i, r in enumerate(rpm):  # every speed before the first simulation (dem.drum's range)
        if not 0.0 < r <= 200.0:
            raise UserError(f"--rpm value {i + 1}: rpm = {r!r}: allowed (0, 200]")
    if len(set(rpm)) != len(rpm):
        raise UserError(f"--rpm {' '.join(f'{r:g}' for r in rpm)}: a speed is given twice")
    if args.match_froude and args.n_speeds < 1:
        raise UserError(f"--n-speeds = {args.n_speeds}: must be >= 1")
    sc, cell, proto = study_inputs(args)
    params = drum_powder(sc, 1e-3 * args.radius_mm)
    extra = {}
    if args.match_froude:
        rpm, mf = match_froude_rpm(Scenario.load(args.match_froude), cell.diameter_m, args.n_speeds)
        extra["match_froude"] = {"scenario": args.match_froude, "mould": mf.__dict__, "rpm": rpm}
        print(f"mould of {args.match_froude}: Fr {mf.fr_p05:.3g} (5th percentile) to {mf.fr_max:.3g} (max), "
              f"R = {mf.radius_m} m -> drum speeds {', '.join(f'{r:g}' for r in rpm)} rpm")
    progress = None if args.quiet else (lambda msg: print(msg, flush=True))
    rows = run_study(params, rpm, cell, proto, args.out, seed=args.seed, attrs=provenance_attrs(sc.to_toml()),
                     progress=progress, extra=extra, threads=args.threads)
    for r in rows:
        print(f"{r.rpm:6g} rpm  Fr {r.froude:.3g} ({', '.join(flow_regimes(r.froude))}): DAOR {r.daor_deg:.2f} +- "
              f"{r.daor_std_deg:.2f} deg, cohesive index {r.cohesive_index:.4f}"
              + ("" if r.steady else "  [no steady state]"))
    print(f"results in {args.out}: daor.csv, daor_vs_rpm.png, daor_<rpm>rpm.png, drum.h5, drum.json")
    return 0
