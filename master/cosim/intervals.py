"""Coupling intervals: fixed, or adapted to the interface energy residual (ECCO-like).

The interval is independent of the scheme: every scheme runs with either.  ``System.run``
takes seconds (fixed), :class:`Fixed` or :class:`Adaptive`; a :class:`PIController` turns the
residual of each step (master/cosim/energy.py) into the next interval, in integer ticks.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from robomould.scenario.errors import UserError
from robomould.scenario.ticks import to_ticks

__all__ = ["Fixed", "Adaptive", "PIController", "make_interval"]


@dataclass
class Fixed:
    interval: float


@dataclass
class Adaptive:
    """Interval adapted to the interface energy residual of the power bonds (ECCO idea).

    ε_n = max_bonds |δE_n| / tol (tol in J per step).  PI controller:
    h_{n+1} = h_n · clip(safety · ε_n^(-k_i) · (ε_{n-1}/ε_n)^(k_p), min_change, max_change),
    then bounded to [h_min, h_max].  Non-iterative (steps are not rejected), as ECCO.
    """

    initial: float
    tolerance: float
    h_min: float
    h_max: float
    k_i: float = 0.15
    k_p: float = 0.2
    safety: float = 0.8
    min_change: float = 0.2
    max_change: float = 1.5


def make_interval(interval) -> Fixed | Adaptive:
    if isinstance(interval, (Fixed, Adaptive)):
        return interval
    if isinstance(interval, (int, float)) and not isinstance(interval, bool):
        return Fixed(float(interval))
    raise UserError(f"interval = {interval!r}: expected seconds (float), Fixed(...) or Adaptive(...)")


class PIController:
    """The adaptive interval's PI controller (see :class:`Adaptive`), in ticks."""

    def __init__(self, a: Adaptive):
        for name in ("initial", "tolerance", "h_min", "h_max"):
            v = getattr(a, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise UserError(f"Adaptive.{name} = {v!r}: must be a positive number")
        if a.h_min > a.h_max:
            raise UserError(f"Adaptive.h_min = {a.h_min} exceeds Adaptive.h_max = {a.h_max}")
        self.a = a
        self.h = min(max(a.initial, a.h_min), a.h_max)
        self.err_prev = 1.0

    def next(self, residual_j: float) -> float:
        a = self.a
        err = max(abs(residual_j) / a.tolerance, 1e-10)
        fac = a.safety * err ** (-a.k_i) * (self.err_prev / err) ** a.k_p
        fac = min(max(fac, a.min_change), a.max_change)
        self.err_prev = err
        self.h = min(max(self.h * fac, a.h_min), a.h_max)
        return self.h

    def ticks(self) -> int:
        return max(1, to_ticks(self.h))
