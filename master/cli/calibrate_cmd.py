"""robomould calibrate: fit the powder to measured DAOR vs drum speed."""
from __future__ import annotations

import argparse

HELP = "fit powder parameters to measured DAOR vs rpm (GP surrogate, Dask); writes DIR/powder.toml"
DESCRIPTION = (
    "Fit the powder to a measured GranuDrum table MEASURED.csv (columns rpm,daor_deg; optional "
    "daor_std_deg,cohesive_index).  Free parameters (--fit, default mu_pp rolling_friction): mu_pp, mu_pw "
    "(the drum wall), rolling_friction (epsd2), cohesion_energy_density (sjkr); at most one per measured speed.  "
    "Each candidate is a drum simulation at every measured speed (the same cell and protocol options as "
    "'robomould drum'), run on Dask workers (a LocalCluster, or --scheduler ADDRESS); a Gaussian-process "
    "surrogate per speed over a Latin-hypercube design, then rounds of surrogate-chosen candidates.  Writes "
    "DIR/powder.toml (a scenario [powder] table: material only, no particle radius, no wall friction; "
    "'robomould run DIR/powder.toml' accepts it), DIR/calibration.json (best values, 1-sigma uncertainty from "
    "the curvature of the surrogate objective, residual per speed from a confirmation run), DIR/candidates.csv "
    "(every candidate, appended as it finishes; re-running resumes) and DIR/calibration.png.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from robomould.master.cli.drum_cmd import add_cell_arguments
    p.add_argument("measured", metavar="MEASURED.csv", help="measured DAOR table: rpm,daor_deg[,daor_std_deg,...]")
    p.add_argument("--fit", nargs="+", default=None, metavar="NAME",
                   help="free parameters: mu_pp, mu_pw, rolling_friction, cohesion_energy_density "
                        "(default: mu_pp rolling_friction)")
    p.add_argument("--bounds", nargs="+", default=[], metavar="NAME=LO:HI",
                   help="search range of a fitted parameter (defaults: mu_pp, mu_pw 0.05:1, rolling_friction 0:0.3, "
                        "cohesion_energy_density 0:2e5 J/m^3)")
    p.add_argument("--out", default="runs/calibrate", metavar="DIR", help="output directory (re-use it to resume)")
    p.add_argument("--initial", type=int, default=None, help="space-filling design size (default max(6, 4 d + 2))")
    p.add_argument("--rounds", type=int, default=3, help="surrogate-guided rounds after the design")
    p.add_argument("--batch", type=int, default=None, help="candidates per round (default: the number of workers)")
    p.add_argument("--replicates", type=int, default=3,
                   help="runs (other seeds) of the first design point: the simulator's run-to-run scatter")
    p.add_argument("--measured-images", type=int, default=20,
                   help="images behind each measured DAOR (its standard error = daor_std_deg / sqrt(N))")
    p.add_argument("--sigma-floor-deg", type=float, default=0.5, help="smallest measurement uncertainty [deg]")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="existing Dask scheduler tcp://HOST:PORT (default: a LocalCluster on this machine)")
    p.add_argument("--workers", type=int, default=None, help="LocalCluster workers (default: one per core)")
    p.add_argument("--connect-timeout-s", type=float, default=5.0, help="time to reach --scheduler [s]")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    add_cell_arguments(p)


def run(args: argparse.Namespace) -> int:
    from robomould.master.cli.drum_cmd import study_inputs
    from robomould.master.cli.options import parse_sets
    from robomould.master.studies.calibrate import calibrate, parse_bounds, parse_fit, read_measured
    from robomould.scenario.errors import UserError
    from robomould.master.cli.options import check_out_dir
    check_out_dir(args.out)
    meas = read_measured(args.measured)
    names = parse_fit(args.fit, len(meas.rpm))
    bounds = parse_bounds(args.bounds, names)
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers = {args.workers}: must be >= 1")
    if args.batch is not None and args.batch < 1:
        raise UserError(f"--batch = {args.batch}: must be >= 1")
    if args.sigma_floor_deg <= 0:
        raise UserError(f"--sigma-floor-deg = {args.sigma_floor_deg}: must be > 0")
    fitted = sorted(set(parse_sets(args.set)) & {f"powder.{n}" for n in names})
    if fitted:
        raise UserError(f"--set {', '.join(fitted)}: fitted (--fit {' '.join(names)}); set its search range with "
                        "--bounds NAME=LO:HI instead")
    sc, cell, proto = study_inputs(args)
    progress = None if args.quiet else (lambda msg: print(msg, flush=True))
    res = calibrate(meas, names, args.out, base_scenario=sc, radius_m=1e-3 * args.radius_mm, cell=cell,
                    protocol=proto, bounds=bounds, n_initial=args.initial, rounds=args.rounds, batch=args.batch,
                    seed=args.seed, scheduler=args.scheduler, n_workers=args.workers,
                    connect_timeout_s=args.connect_timeout_s, sigma_floor_deg=args.sigma_floor_deg,
                    measured_images=args.measured_images, replicates=args.replicates, threads=args.threads,
                    progress=progress)
    def note(k):
        lo, hi = bounds[k]
        return ((" (at its bound)" if res.at_bound[k] else "")
                + (" (not constrained by the data: sigma exceeds the search range)" if res.sigma[k] > hi - lo else ""))
    print("fitted: " + ", ".join(f"{k} = {v:.4g} +- {res.sigma[k]:.2g}" + note(k) for k, v in res.best.items()))
    n = len(res.names)
    for i in range(n):
        for j in range(i + 1, n):
            rho = res.correlation[i][j]
            if abs(rho) > 0.9:
                print(f"  {res.names[i]} and {res.names[j]} are strongly correlated (rho = {rho:+.2f}): the measured "
                      "DAOR constrains a combination of them better than either")
    for r, m, c, e in zip(res.rpm, res.measured_deg, res.confirmed_deg, res.residual_deg):
        print(f"  {r:6g} rpm: measured {m:.2f} deg, simulated at the fit {c:.2f} deg, residual {e:+.2f} deg")
    print(f"{res.n_evaluations} candidates; results in {args.out}: powder.toml, calibration.json, candidates.csv, "
          "calibration.png")
    return 0
