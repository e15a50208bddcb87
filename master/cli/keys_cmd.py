"""robomould keys: the scenario keys with their units, allowed ranges, defaults and meaning."""
from __future__ import annotations

import argparse

HELP = "list the scenario keys (for scenario files, --set and --vary) with units, ranges and defaults"
DESCRIPTION = ("List every scenario key, or those of one SECTION (robot, mould, motion, powder, cosim): "
               "'KEY = DEFAULT [UNIT] ALLOWED' and its meaning.  The keys are what scenario files, --set "
               "KEY=VALUE and --vary KEY=V1,V2,... take (docs/scenario.md has the same list).")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("section", nargs="?", default=None, metavar="SECTION", help="one section only")


def run(args: argparse.Namespace) -> int:
    from robomould.scenario.errors import UserError
    from robomould.scenario.schema import SCHEMA, describe_schema
    if args.section is not None and args.section not in SCHEMA:
        raise UserError(f"unknown section {args.section!r}; sections: {', '.join(SCHEMA)}")
    print(describe_schema(args.section))
    return 0
