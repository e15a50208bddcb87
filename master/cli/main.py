"""The ``robomould`` command line.

Each command lives in its own module under ``master/cli/`` exposing
``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``; register it in
``COMMANDS`` below.  User errors (``ScenarioError``, ``UserError``) are printed as one
clear line and exit with status 2 — never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from robomould.dem.errors import DemInputError
from robomould.scenario.errors import UserError
from robomould.scenario.schema import ScenarioError
from robomould.robot.errors import RobotInputError

# name -> module under robomould.master.cli (order = order in --help)
COMMANDS: dict[str, str] = {
    "run": "run_cmd",
    "converge": "converge_cmd",
    "robot": "robot_cmd",
    "export-urdf": "urdf_cmd",
    "compare": "compare_cmd",
    "sweep": "sweep_cmd",
    "build-fmus": "build_fmus_cmd",
    "drum": "drum_cmd",
    "calibrate": "calibrate_cmd",
    "keys": "keys_cmd",
    "diagnose": "diagnose_cmd",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="robomould",
        description="FMI co-simulation of robotic rotational moulding (robot multibody model + DEM powder). "
                    "Units: SI unless the option name says otherwise (_deg, _rpm, _mm).",
    )
    from robomould.scenario.provenance import robomould_version
    parser.add_argument("--version", action="version", version=f"robomould {robomould_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, modname in COMMANDS.items():
        mod = importlib.import_module(f"robomould.master.cli.{modname}")
        p = sub.add_parser(name, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP),
                           formatter_class=argparse.ArgumentDefaultsHelpFormatter)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(args._run(args) or 0)
    except (ScenarioError, UserError, RobotInputError, DemInputError) as e:
        print(f"robomould {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"robomould {args.command}: interrupted; results written so far are kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
