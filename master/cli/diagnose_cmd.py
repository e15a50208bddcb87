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
    "improved_parameters.toml).  See docs/detective.md.")
KINDS = ("robot",)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("kind", metavar="KIND", help=f"what was recorded: {', '.join(KINDS)}")
    p.add_argument("recording", metavar="RECORDING.csv", help="the recording")
    p.add_argument("--scenario", default=None, help="scenario TOML of the nominal model (default: built-in defaults)")
    p.add_argument("--run", default=None, metavar="RUN_DIR",
                   help="a run whose powder wrench acts on the mould (aligned to the recording by its motion; "
                        "its scenario unless --scenario)")
    p.add_argument("--urdf", default=None, metavar="FILE", help="diagnose the serial revolute robot of this URDF")
    p.add_argument("--joint-convention", default="model", choices=("model", "fanuc"),
                   help="joint angles of the recording: the model's, or FANUC's (J3 from the horizontal)")
    p.add_argument("--torque-side", default="link", choices=("link", "motor"),
                   help="side of the gears the recorded torques are measured on")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")


def run(args) -> int:
    from robomould.master.detective import diagnose
    if args.kind not in KINDS:
        raise UserError(f"KIND {args.kind!r}: allowed {', '.join(KINDS)} (drum and thickness follow)")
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
    for g in d["indistinguishable"]:
        print(f"  indistinguishable on this recording: {' / '.join(g)}")
    if d["unexplained"]:
        print(f"  {d['unexplained']}")
    print(f"  -> {args.out}/verdict.json, report.md")
    return 0
