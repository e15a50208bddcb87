"""Options shared by the commands: ``--set KEY=VALUE`` (one value of a scenario key) and
``--vary KEY=V1,V2,...`` (the values a sweep runs).

Values are parsed and validated by the scenario schema (``robomould.scenario.schema.parse_value``):
a bad option is a UserError / ScenarioError naming the key, the value and the allowed range,
which ``robomould`` prints as one line with exit status 2.
"""
from __future__ import annotations

import argparse
from typing import Any, Sequence

from robomould.scenario.errors import UserError
from robomould.scenario.schema import SCHEMA, ScenarioError, parse_value, short

__all__ = ["add_threads_argument", "add_set_argument", "check_threads", "add_vary_argument", "parse_sets", "parse_varies", "check_values", "check_out_dir"]

SET_EXAMPLE = "motion.rocking_angle_deg=70"


def add_set_argument(p: argparse.ArgumentParser, example: str = SET_EXAMPLE, what: str = "a scenario key") -> None:
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help=f"set {what} to one value, e.g. --set {example} (repeatable; 'robomould keys' lists "
                        "the keys, units and ranges)")


def add_threads_argument(p, what: str = "per run (default: the cores this process may use, divided among the "
                                         "runs side by side)") -> None:
    """``--threads N`` (None when not given; check it with :func:`check_threads`)."""
    p.add_argument("--threads", type=int, default=None, metavar="N", help=f"numba threads for the DEM kernels {what}")


def check_threads(threads) -> None:
    if threads is not None and threads < 1:
        raise UserError(f"--threads = {threads}: expected an integer >= 1")


def add_vary_argument(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument("--vary", action="append", required=required, default=None if required else [],
                   metavar="KEY=V1,V2,...",
                   help="a swept key and its values, e.g. --vary motion.rocking_angle_deg=40,50,70,80 "
                        "(repeatable: the product of all)")


def _known(key: str) -> bool:
    sec, _, name = key.partition(".")
    return name in SCHEMA.get(sec, {})


def parse_sets(items: Sequence[str], flag: str = "--set") -> dict[str, Any]:
    """``KEY=VALUE`` items -> {dotted key: validated value}.  No '=', an unknown key, a bad or
    out-of-range value, a key given twice or a list of values (that is ``--vary``) is an error
    naming the key and the value."""
    from robomould.master.studies.sweep import split_values
    out: dict[str, Any] = {}
    for it in items or []:
        key, sep, value = it.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key:
            raise UserError(f"{flag} {it!r}: expected KEY=VALUE, e.g. {flag} {SET_EXAMPLE}")
        if key in out:
            raise UserError(f"{flag} {key}: given twice ({out[key]!r} and {value!r}); give one value")
        if not _known(key):
            try:
                parse_value(key, value)  # the schema's message: unknown section or key, and the allowed ones
            except ScenarioError as e:
                raise ScenarioError(f"{flag} {it!r}: {e}") from None
        sec, _, name = key.partition(".")
        # several top-level values (brackets keep a list key's one list whole) are a sweep
        if len(split_values(value)) > 1:
            f = SCHEMA[sec][name]
            raise UserError(f"{flag} {key}={value}: one value per {flag} (allowed {f.range_text()} {f.unit}); "
                            f"to run several values use 'robomould sweep --vary {key}={value}'")
        out[key] = parse_value(key, value)
    return out


def parse_varies(items: Sequence[str]) -> list[tuple[str, list]]:
    """``--vary KEY=V1,V2,...`` items -> [(key, validated values)], in the given order."""
    from robomould.master.studies.sweep import parse_vary
    return [parse_vary(it) for it in items or []]


def check_values(flag: str, values: Sequence[float], key: str | None = None, *, lo: float | None = None,
                 hi: float | None = None, lo_open: bool = False, unit: str = "") -> list[float]:
    """Every value of a list-valued option, checked before any work: each against the scenario
    key ``key``'s field (its range and unit), or the bounds given; a bad one is a UserError naming
    the option, the value's position and the allowed range."""
    from robomould.scenario.schema import Field
    f = SCHEMA[key.partition(".")[0]][key.partition(".")[2]] if key else Field(0.0, "float", unit, "", lo=lo, hi=hi,
                                                                                lo_open=lo_open)
    if not values:
        raise UserError(f"{flag}: no value given")
    out = []
    for i, v in enumerate(values):
        try:
            out.append(f.validate(key or flag, v))
        except ScenarioError:
            raise UserError(f"{flag}: value {i + 1} = {short(v)} {f.unit}: allowed {f.range_text()}"
                            + (f" (as {key})" if key else "")) from None
    return out


def check_out_dir(path: str, flag: str = "--out") -> "Path":
    """An output folder, checked before any work and without creating anything: not empty, not an
    existing file, and (the folder or its nearest existing parent) writable."""
    import os
    from pathlib import Path
    if path is None or not str(path).strip():
        raise UserError(f"{flag} {short(path)}: empty; give an output folder (e.g. {flag} runs/mine)")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UserError(f"{flag} {short(str(p))}: exists and is a file, not a folder; give a folder")
    q = p
    while not q.exists():
        if q.parent == q:
            break
        q = q.parent
    if q.exists() and not q.is_dir():
        raise UserError(f"{flag} {short(str(p))}: {short(str(q))} is a file, so the folder cannot be created there")
    if q.exists() and not os.access(q, os.W_OK | os.X_OK):
        raise UserError(f"{flag} {short(str(p))}: folder {short(str(q))} is not writable; choose a folder you can "
                        "write to")
    return p
