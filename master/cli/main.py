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


class _Parser(argparse.ArgumentParser):
    """argparse with its error line cut like ours: a huge bad option value is not echoed in full."""

    def error(self, message):
        line = " ".join(str(message).split())
        if len(line) > MAX_MESSAGE:
            line = line[:MAX_MESSAGE] + f"... ({len(line)} characters)"
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {line}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="robomould",
        description="FMI co-simulation of robotic rotational moulding (robot multibody model + DEM powder). "
                    "Units: SI unless the option name says otherwise (_deg, _rpm, _mm).",
    )
    from robomould.scenario.provenance import robomould_version
    parser.add_argument("--version", action="version", version=f"robomould {robomould_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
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
    _announce_engine_notices()
    try:
        return int(args._run(args) or 0)
    except (ScenarioError, UserError, RobotInputError, DemInputError) as e:
        return _fail(args.command, str(e))
    except IsADirectoryError as e:
        return _fail(args.command, f"{_name(e)} is a folder; give a file path")
    except NotADirectoryError as e:
        return _fail(args.command, f"{_name(e)}: a part of the path is a file, not a folder; give a folder path")
    except PermissionError as e:
        return _fail(args.command, f"{_name(e)}: permission denied; choose a path you may read or write (e.g. "
                                   "another --out)")
    except FileNotFoundError as e:
        return _fail(args.command, f"{_name(e)} does not exist; check the path")
    except OSError as e:  # disk full, read-only file system, ...
        return _fail(args.command, f"{_name(e)}: {e.strerror or type(e).__name__}; check the path and the disk")
    except UnicodeDecodeError as e:
        return _fail(args.command, f"an input file is not UTF-8 text ({e.reason} at byte {e.start}); save it as UTF-8")
    except KeyboardInterrupt:
        print(f"robomould {args.command}: interrupted; results written so far are kept", file=sys.stderr)
        return 130


def _announce_engine_notices() -> None:
    """The engines' notices (e.g. that the DEM kernels are compiling, and for how long) go to
    stderr as plain lines: a command is never silent for tens of seconds."""
    import logging

    class _CurrentStderr(logging.StreamHandler):
        """Writes to the sys.stderr of the moment: main() called again in one process (a notebook, a
        test) after stderr was replaced must not write into the stream of an earlier call."""

        @property
        def stream(self):
            return sys.stderr

        @stream.setter
        def stream(self, value):
            pass

    lg = logging.getLogger("robomould")
    if not any(getattr(h, "_robomould_cli", False) for h in lg.handlers):
        h = _CurrentStderr()
        h.setFormatter(logging.Formatter("robomould: %(message)s"))
        h._robomould_cli = True
        lg.addHandler(h)
        lg.setLevel(logging.INFO)


MAX_MESSAGE = 1000  # characters of an error line: a message quoting a huge value stays readable


def _fail(command: str, message: str) -> int:
    """Print one line ``robomould CMD: error: MESSAGE`` (newlines folded, cut to MAX_MESSAGE); status 2."""
    line = " ".join(message.split())
    if len(line) > MAX_MESSAGE:
        line = line[:MAX_MESSAGE] + f"... ({len(line)} characters)"
    print(f"robomould {command}: error: {line}", file=sys.stderr)
    return 2


def _name(e: OSError) -> str:
    name = e.filename if e.filename is not None else "a path"
    return repr(str(name)[:200])


if __name__ == "__main__":
    sys.exit(main())
