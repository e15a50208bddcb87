"""Reading user tables (CSV): one rule for a numeric cell, so every table names a bad cell alike."""
from __future__ import annotations

import math

from robomould.scenario.errors import UserError


def number(cell: str, where: str) -> float:
    """``cell`` as a finite float; else UserError ``where + repr(cell) + ' is not a number'``
    (or ``' is not finite'``), ``where`` naming the file, line and column."""
    try:
        x = float(cell)
    except ValueError:
        raise UserError(f"{where}{cell!r} is not a number") from None
    if not math.isfinite(x):
        raise UserError(f"{where}{cell!r} is not finite")
    return x


def csv_rows(path, what: str) -> list[tuple[int, list[str]]]:
    """(line number, cells) of every non-blank, non-comment ('#') row of a comma-separated UTF-8
    file.  A file that is not text, starts with a byte-order mark or separates its header by ';'
    or tabs is a UserError naming that cause (``what`` names the file's role)."""
    import csv
    from pathlib import Path
    p = Path(path)
    if p.is_dir():
        raise UserError(f"{what} {str(p)[:200]!r} is a folder; give the CSV file")
    if not p.is_file():
        if p.exists():  # a device or a pipe: reading it may never end (/dev/zero)
            raise UserError(f"{what} {str(p)[:200]!r} is not a regular file (a device or pipe); give the CSV file")
        raise UserError(f"{what} {str(p)[:200]!r} does not exist")
    raw = p.read_bytes()
    if raw.startswith(b"\xef\xbb\xbf"):
        raise UserError(f"{what} {p}: starts with a UTF-8 byte-order mark (BOM, as Excel writes 'CSV UTF-8'); "
                        "save it as plain UTF-8 CSV without BOM")
    if b"\x00" in raw:
        raise UserError(f"{what} {p}: a binary file (or UTF-16 text), not a UTF-8 CSV text file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise UserError(f"{what} {p}: not UTF-8 text (byte {e.start}); save it as UTF-8 CSV") from None
    lines = text.splitlines()
    try:
        rows = [(n, r) for n, r in zip(range(1, len(lines) + 1), csv.reader(lines))
                if any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    except csv.Error as e:
        raise UserError(f"{what} {p}: not a readable CSV file ({e})") from None
    if rows:
        n, head = rows[0]
        if len(head) == 1:
            for sep, name in ((";", "';'"), ("\t", "tabs")):
                if sep in head[0]:
                    raise UserError(f"{what} {p}: line {n} separates its columns by {name}; columns must be "
                                    "separated by ',' (and decimals written with '.')")
    return rows
