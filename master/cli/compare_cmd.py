"""robomould compare: a run's predicted wall thickness against a measured part."""
from __future__ import annotations

import argparse

HELP = "compare a run's relative wall thickness with measured thickness (axial_m,angle_deg,thickness_mm)"
DESCRIPTION = (
    "Compare RUN_DIR/thickness.csv (and ring.csv) with MEASURED.csv (columns axial_m,angle_deg,thickness_mm; "
    "points on the cylindrical part).  Both are normalised by their means over the measured points.  The "
    "measured angle counts from the part's mark: angle_M = offset + angle (offset - angle with --mirror).  "
    "Reports RMS difference, correlation, thick/thin zones and whether they swap, plus a diagnostic best "
    "offset/mirror from circular cross-correlation (reported only, never applied).  Writes compare.json, "
    "compare_points.csv, compare_heatmaps.png and compare_profiles.png into --out.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="folder written by 'robomould run'")
    p.add_argument("measured", metavar="MEASURED.csv", help="measured thickness: axial_m,angle_deg,thickness_mm")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="output folder (default: RUN_DIR/compare_<MEASURED stem>)")
    p.add_argument("--angle-offset", type=float, default=0.0, metavar="DEG",
                   help="angle about z_M of the part's mark [deg]")
    p.add_argument("--mirror", action="store_true", help="the scan ran the other way round (angle_M = offset - a)")


def run(args: argparse.Namespace) -> int:
    from robomould.master.analysis.compare import compare_run, summary_text
    from robomould.master.cli.options import check_out_dir
    if args.out is not None:
        check_out_dir(args.out)
    cmp_, out = compare_run(args.run_dir, args.measured, args.out, args.angle_offset, args.mirror)
    print(summary_text(cmp_))
    print(f"written to {out}")
    return 0
