"""Integer time of the master: ticks of 1 ns (as OSP's libcosim).

The master counts time in whole ticks so fixed and adaptive steps land on the end time
exactly and a long run never accumulates round-off: a communication point is
``t0 + k*h`` in ticks, and seconds are computed from ticks (never ``t += dt``).
Models receive ``t`` and ``h`` in seconds from :func:`to_seconds`.
"""
from __future__ import annotations

import math

from robomould.scenario.errors import UserError

__all__ = ["TICKS_PER_SECOND", "to_ticks", "to_seconds", "exact_ticks", "ticks_grid"]

TICKS_PER_SECOND = 1_000_000_000


def to_ticks(seconds: float, what: str = "time") -> int:
    """Nearest whole tick of ``seconds`` (error on a non-finite value)."""
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not math.isfinite(seconds):
        raise UserError(f"{what} = {seconds!r}: expected a finite number of seconds")
    if isinstance(seconds, int):
        return seconds * TICKS_PER_SECOND
    return int(round(seconds * TICKS_PER_SECOND))


def exact_ticks(seconds: float, what: str = "time", rel_tol: float = 1e-9) -> int:
    """Ticks of ``seconds``, refusing a value that is not a whole number of nanoseconds.

    Used for user-given intervals, so that "1e-3" is exactly 1_000_000 ticks and a value
    like 1.5e-10 s (not representable) is an error instead of a silent rounding.
    """
    ticks = to_ticks(seconds, what)
    exact = seconds * TICKS_PER_SECOND
    if abs(ticks - exact) > max(rel_tol * abs(exact), 1e-3):
        raise UserError(f"{what} = {seconds!r} s is not a whole number of 1 ns ticks")
    return ticks


def to_seconds(ticks: int) -> float:
    """Seconds of an integer tick count (one rounding, no accumulation)."""
    return ticks / TICKS_PER_SECOND


def ticks_grid(t0: int, step: int, end: int) -> list[int]:
    """Communication points t0, t0+step, ..., with the last one clipped to ``end`` exactly."""
    if step <= 0:
        raise UserError(f"step = {step} ticks: must be positive")
    n_full = (end - t0) // step
    pts = [t0 + k * step for k in range(n_full + 1)]
    if pts[-1] != end:
        pts.append(end)
    return pts
