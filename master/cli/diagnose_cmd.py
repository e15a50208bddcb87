"""robomould diagnose: locate where a recording and the model differ, name the physics left out, fit it."""
from __future__ import annotations

import argparse

from robomould.scenario.errors import UserError

HELP = "diagnose a recording against the model: where it differs, which physics is missing, the fit improved"
DESCRIPTION = (
    "KIND robot: RECORDING.csv with time_s, q1_rad..qN_rad, tau1_Nm..tauN_Nm (optional qd1_rad_s..), any rate "
    ">= 50 Hz, irregular sampling and an unknown time origin tolerated.  The nominal model is the scenario's FANUC "
    "with its mould, or with --urdf any serial robot of revolute joints.  Writes DIR/verdict.json "
    "(master/detective/verdict.schema.json), report.md, residual figures and improved.toml (for --urdf "
    "improved_parameters.toml).  KIND drum: TABLE.csv with rpm,daor_deg[,daor_std_deg,cohesive_index] (the table "
    "'robomould calibrate' reads) against the scenario's [powder] in the drum cell of the drum options; names "
    "rolling_resistance, cohesion or sliding_friction, fits it, writes improved.toml and daor_vs_rpm.png.  "
    "KIND thickness: SCAN.csv with axial_m,angle_deg,thickness_mm (any points on the cylindrical part) against "
    "--run RUN_DIR: located residual, thermal candidates re-evaluated on the run's contact map, in-model ones "
    "re-simulated (--max-resims), verdict.json, report.md, improved.toml.  See docs/detective.md.")
KINDS = ("robot", "drum", "thickness")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("kind", metavar="KIND", help=f"what was recorded: {', '.join(KINDS)}")
    p.add_argument("recording", metavar="RECORDING.csv", help="the recording (robot) or the scan (thickness)")
    p.add_argument("--scenario", default=None, help="scenario TOML of the nominal model (default: built-in defaults)")
    p.add_argument("--run", default=None, metavar="RUN_DIR",
                   help="a run whose powder wrench acts on the mould (aligned to the recording by its motion; "
                        "its scenario unless --scenario)")
    p.add_argument("--urdf", default=None, metavar="FILE", help="diagnose the serial revolute robot of this URDF")
    p.add_argument("--joint-convention", default="model", choices=("model", "fanuc"),
                   help="joint angles of the recording: the model's, or FANUC's (J3 from the horizontal)")
    p.add_argument("--torque-side", default="link", choices=("link", "motor"),
                   help="side of the gears the recorded torques are measured on")
    g = p.add_argument_group("thickness")
    g.add_argument("--angle-offset", type=float, default=0.0, metavar="DEG",
                   help="thickness: angle about z_M of the scan's mark (as robomould compare)")
    g.add_argument("--mirror", action="store_true", help="thickness: the scan's angles run the other way round")
    g.add_argument("--registration-window", type=float, default=10.0, metavar="DEG",
                   help="thickness: the mark's uncertainty, fitted as a nuisance within +-DEG")
    g.add_argument("--design-dem", type=int, default=3, metavar="N",
                   help="thickness: values per re-simulated candidate, the run's own among them (N - 1 "
                        "re-simulations each; 3..9)")
    g.add_argument("--outlier-sigmas", type=float, default=5.0, metavar="Z",
                   help="thickness: readings beyond Z robust sigmas of their neighbours are screened out and "
                        "listed (at most 5 %% of the points; 0 = keep every reading; 3..20)")
    g.add_argument("--max-resims", type=int, default=10, metavar="N",
                   help="thickness: cap on re-simulations of the in-model candidates: their designs, then the named "
                        "one's design made twice as dense (default 10 = 4 x 2 + 2; 0 = thermal candidates only)")
    g.add_argument("--candidates", default=None, metavar="A,B",
                   help="thickness: only these candidates (comma-separated)")
    g.add_argument("--replicate", action="append", default=None, metavar="RUN_DIR",
                   help="thickness: a run of the same scenario with another seed (the simulator's scatter; "
                        "repeat for more: each adds a degree of freedom to the CIs)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    from robomould.master.cli.drum_cmd import add_cell_arguments
    g = p.add_argument_group("drum kind")
    g.add_argument("--replicates", type=int, default=3,
                   help="seeds of the nominal powder and of the fitted one (their run-to-run scatter; the CI "
                        "rests on the fit's)")
    g.add_argument("--design", type=int, default=5, help="design values per candidate, each run at every speed")
    g.add_argument("--refine", type=int, default=2,
                   help="rounds in which each promising candidate is run at its fitted value and refitted")
    g.add_argument("--cache", default=None, metavar="DIR",
                   help="drum simulations, content-addressed (default: OUT/../drum-cache); re-used by any diagnosis")
    g.add_argument("--measured-images", type=int, default=None,
                   help="images behind each measured DAOR (default: --snapshots)")
    g.add_argument("--workers", type=int, default=None, help="LocalCluster workers (default: one per core)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS", help="existing Dask scheduler tcp://HOST:PORT")
    g.add_argument("--screen-cell", default=None, metavar="D_MM,W_MM",
                   help="screen every candidate in this smaller drum first (same Froude numbers), then run only the "
                        "kept ones around the screen's fit in the cell of the table (docs/detective.md, Screening)")
    add_cell_arguments(p, scenario=False)


def run(args) -> int:
    from robomould.master.detective import diagnose
    if args.kind not in KINDS:
        raise UserError(f"KIND {args.kind!r}: allowed {', '.join(KINDS)}")
    if args.kind == "drum":
        return _drum(args)
    if args.kind == "thickness":
        return _thickness(args)
    if args.urdf is not None and args.scenario is not None:
        raise UserError("--urdf and --scenario: give one nominal model")
    v = diagnose(args.recording, scenario=args.scenario, urdf=args.urdf, joint_convention=args.joint_convention,
                 torque_side=args.torque_side, out=args.out, figures=not args.no_figures, run=args.run)
    d = v.data
    if not d["mismatch"]:
        print(f"robomould diagnose: no mismatch beyond noise (5 % false-alarm rate) -> {args.out}/verdict.json")
        return 0
    print(f"robomould diagnose: mismatch at J{', J'.join(str(j) for j in d['located']['joints'])}")
    for f in d["findings"]:
        print(f"  {f['effect']}: hold-out whitened RMS {f['holdout_rms_before']:.3g} -> {f['holdout_rms_after']:.3g}")
    for k, x in d.get("recording_channel", {}).items():
        print(f"  the recording channel: {k} = {x:.4g} (not robot physics; not in improved.toml)")
    _print_findings(dict(d, findings=[]), "this recording")
    print(f"  -> {args.out}/verdict.json, report.md")
    return 0


def _drum(args) -> int:
    from robomould.master.cli.drum_cmd import study_inputs
    from robomould.master.cli.options import check_out_dir
    from robomould.master.detective.drum import diagnose_drum
    for flag, v in (("--urdf", args.urdf), ("--run", args.run)):
        if v is not None:
            raise UserError(f"{flag}: a robot option; the drum kind takes --scenario and the drum options")
    check_out_dir(args.out)
    for flag, v, lo in (("--workers", args.workers, 1), ("--measured-images", args.measured_images, 2)):
        if v is not None and v < lo:
            raise UserError(f"{flag} = {v}: must be >= {lo}")
    sc, cell, proto = study_inputs(args)
    screen = _screen_cell(args.screen_cell, cell) if args.screen_cell is not None else None
    v = diagnose_drum(args.recording, sc, cell=cell, protocol=proto, radius_m=1e-3 * args.radius_mm, out=args.out,
                      cache=args.cache, replicates=args.replicates, design=args.design, refine=args.refine,
                      seed=args.seed,
                      measured_images=args.measured_images, scheduler=args.scheduler, n_workers=args.workers,
                      threads=args.threads, figures=not args.no_figures, progress=lambda m: print(m, flush=True),
                      screen_cell=screen)
    d = v.data
    c = d["cost"]
    cost = (f"cost: {c['simulations']} drum runs ({c['simulations_run']} run, {c['simulations_from_cache']} from the "
            f"cache), {c['wall_s']:.0f} s wall, {c['worker_cpu_s']:.0f} CPU s in the runs")
    if "screening" in c:
        cost += (f" (screening cell {c['screening']['simulations']} runs, this cell {c['final_cell']['simulations']}; "
                 f"worker seconds {c['screening']['worker_s']:.0f} / {c['final_cell']['worker_s']:.0f})")
    if not d["mismatch"]:
        print(f"robomould diagnose drum: no mismatch beyond the nominal powder's scatter; {cost} -> {args.out}/verdict.json")
        return 0
    print(f"robomould diagnose drum: {d['located']['words']}")
    _print_findings(d, "these speeds", "separating_measurement")
    print(f"  {cost} -> {args.out}/verdict.json, report.md")
    return 0


def _screen_cell(text: str, cell):
    """--screen-cell D_MM,W_MM: the table's cell at another diameter and width (the same wall friction,
    fill and mesh), smaller than it."""
    from dataclasses import replace

    from robomould.dem.errors import DemInputError
    parts = text.split(",")
    try:
        d_mm, w_mm = (float(x) for x in parts)
    except ValueError:
        raise UserError(f"--screen-cell = {text!r}: give DIAMETER_MM,WIDTH_MM, e.g. 30,6") from None
    if not (0 < d_mm < 1e3 * cell.diameter_m and 0 < w_mm <= 1e3 * cell.width_m):
        raise UserError(f"--screen-cell = {text!r}: diameter allowed (0, {1e3 * cell.diameter_m:g}) mm and width "
                        f"(0, {1e3 * cell.width_m:g}] mm (smaller than the table's cell, --diameter-mm/--width-mm)")
    try:
        return replace(cell, diameter_m=1e-3 * d_mm, width_m=1e-3 * w_mm)
    except DemInputError as e:
        raise UserError(f"--screen-cell = {text!r}: {e}") from None


def _thickness(args) -> int:
    from robomould.master.detective.thickness import diagnose_thickness
    if args.run is None:
        raise UserError("diagnose thickness needs --run RUN_DIR (the run the scan is compared with)")
    names = [c.strip() for c in args.candidates.split(",") if c.strip()] if args.candidates else None
    v = diagnose_thickness(args.recording, args.run, out=args.out, angle_offset_deg=args.angle_offset,
                           mirror=args.mirror, window_deg=args.registration_window, max_resims=args.max_resims,
                           candidates=names, replicate=args.replicate, figures=not args.no_figures,
                           design_dem=args.design_dem, outlier_z=args.outlier_sigmas)
    d, c = v.data, v.data["cost"]
    if args.replicate is None or len(args.replicate) < 2:
        print("robomould diagnose: " + ("no --replicate run: the DEM's run-to-run scatter is unknown, so a real part's "
                                        "own realisation of the flow counts as a mismatch" if not args.replicate else
                                        "one --replicate run: one sample of the scatter per mode; give two or more "
                                        "for a false-alarm rate near 5 %"))
    o = d["located"]["outliers"]
    if o["count"]:
        print(f"robomould diagnose: {o['count']} reading(s) screened out as outliers ({o['rule']}): "
              + ", ".join(f"axial {q['axial_m']:+.3f} m angle {q['angle_deg']:.1f} deg" for q in o["points"][:5])
              + (" ..." if o["count"] > 5 else ""))
    if not d["mismatch"]:
        print(f"robomould diagnose: no mismatch beyond noise ({d['located']['p_value']:.3g} >= 0.05) -> "
              f"{args.out}/verdict.json")
    else:
        print(f"robomould diagnose: mismatch: {d['located']['words']}")
        _print_findings(d, "this scan", "separating_motion")
    print(f"  cost: {c['resimulations']} re-simulations ({c['resimulation_wall_s']:.1f} s), "
          f"{c['thermal_evaluations']} thermal cycles ({c['thermal_wall_s']:.1f} s), total {c['wall_s']:.1f} s")
    print(f"  -> {args.out}/verdict.json, report.md" + (", improved.toml" if v.improved is not None else ""))
    return 0


def _print_findings(d: dict, on: str, separate_key: str | None = None) -> None:
    """The findings with their parameters, CIs and hold-out RMS, the indistinguishable groups (with
    what separates them) and what is left unexplained: the lines every kind prints."""
    for f in d["findings"]:
        for k, x in f["parameters"].items():
            ci = f["ci95"][k]
            span = (f" (95 % CI {ci[0]:.4g}..{ci[1]:.4g})" if isinstance(x, float) and ci and not isinstance(ci[0], list)
                    else "")
            shown = f"{x:.4g}" if isinstance(x, float) else str(x)
            print(f"  {f['effect']}: {k} = {shown}{span}, hold-out RMS {f['holdout_rms_before']:.3g} -> "
                  f"{f['holdout_rms_after']:.3g}" + (f"; mould: {f['mould']['keys']}" if "mould" in f else ""))
    seps = d.get(separate_key, []) if separate_key else []
    for i, g in enumerate(d["indistinguishable"]):
        print(f"  indistinguishable on {on}: {' / '.join(g)}" + (f"; to separate them: {seps[i]}" if i < len(seps)
                                                                  else ""))
    if d["unexplained"]:
        print(f"  {d['unexplained']}")
