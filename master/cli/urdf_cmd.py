"""robomould export-urdf: the robot with the mould (link 'mould' at frame M) as URDF."""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

HELP = "write the robot + mould (link 'mould' at frame M) as URDF (Pinocchio, MuJoCo, ROS)"
DESCRIPTION = ("Write the FANUC R-2000iA/165F with the scenario's mould as URDF: joints joint1..joint6 in our "
               "joint coordinates (rad, limits from robot/data), fixed marker links dh1..dh5 and flange (DH frames), "
               "and the mould payload as link 'mould' at frame M (mould.flange_offset_m along J6). SI units.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="URDF file to write")
    p.add_argument("--scenario", default=None, help="scenario TOML for the mould (default: built-in defaults)")


def run(args) -> int:
    from robomould.scenario.build import make_model
    from robomould.scenario.schema import Scenario
    from robomould.robot.urdf import urdf_text

    from robomould.scenario.errors import UserError
    path = Path(args.file)
    if not args.file.strip():
        raise UserError("FILE '': empty; give the URDF file to write, e.g. robot.urdf")
    if path.is_dir():
        raise UserError(f"FILE {str(path)[:200]!r} is a folder; give the URDF file to write, e.g. "
                        f"{str(path / 'robot.urdf')!r}")
    for q in path.parents:
        if q.exists() and not q.is_dir():
            raise UserError(f"FILE {str(path)[:200]!r}: {str(q)[:200]!r} is a file, so the URDF cannot be written "
                            "inside it; give a path in a folder")
    sc = Scenario.load(args.scenario)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = make_model(sc)
    for w in caught:
        print(f"robomould export-urdf: warning: {w.message}", file=sys.stderr)
    try:
        if path.parent and not path.parent.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(urdf_text(model))
    except OSError as e:  # a write error carries no file name of its own (disk full, /dev/full)
        raise UserError(f"FILE {str(path)[:200]!r} cannot be written: {e.strerror or type(e).__name__}; check the "
                        "path and the disk") from None
    m = model.payload.mass_kg if model.payload is not None else 0.0
    print(f"robomould export-urdf: {path} ({model.name}, mould {m:g} kg at {model.flange_offset_m:g} m from the "
          f"flange)")
    return 0
