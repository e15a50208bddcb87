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
