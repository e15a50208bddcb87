"""Accelerators of the iterative (strong) coupling's fixed-point iteration, chosen by name.

Within one coupling step the iterative scheme looks for the end-of-step connection values y
with y = G(y) (G: step every slave from the saved states with inputs built from y, read the
outputs).  After each evaluation g = G(y), r = g - y, an accelerator proposes the next y:

- ``relaxation``: y + ω r (ω = 1: plain fixed-point iteration);
- ``aitken``: Aitken's dynamic relaxation, ω updated from the last two residuals;
- ``iqn``: IQN-ILS (Degroote et al. 2009), a least-squares model of the inverse Jacobian
  from this step's iterates; exact for a linear coupling after n + 1 iterations (n exchanged
  values).

``rs`` is r in units of each value's tolerance (scale-free for the least squares).  Every
accelerator starts afresh at each step (:meth:`Accelerator.reset`).  A new one is a small
subclass and a line in :data:`ACCELERATORS` (or :func:`register_accelerator`).
"""
from __future__ import annotations

import math

import numpy as np

from robomould.scenario.errors import UserError

__all__ = ["Accelerator", "Relaxation", "Aitken", "IQNILS", "ACCELERATORS", "register_accelerator",
           "make_accelerator"]


class Accelerator:
    """Interface: ``reset()`` at the start of a step, ``update(y, g, r, rs)`` -> the next guess."""

    def __init__(self, omega: float = 1.0):
        if isinstance(omega, bool) or not isinstance(omega, (int, float)) or not (math.isfinite(omega)
                                                                                 and omega > 0):
            raise UserError(f"Iterative.omega = {omega!r}: must be a positive number (1 = no relaxation)")
        self.omega = float(omega)
        self.reset()

    def reset(self) -> None:
        pass

    def update(self, y: np.ndarray, g: np.ndarray, r: np.ndarray, rs: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class Relaxation(Accelerator):
    """Constant relaxation: y + ω r."""

    def update(self, y, g, r, rs):
        return y + self.omega * r


class Aitken(Accelerator):
    """Aitken's dynamic relaxation: ω_k = -ω_{k-1} (r_{k-1} · Δr) / |Δr|², from ω at each step."""

    def reset(self) -> None:
        self.omega_k = self.omega
        self.r_prev = None

    def update(self, y, g, r, rs):
        if self.r_prev is not None:
            dr = rs - self.r_prev
            denom = float(dr @ dr)
            if denom > 0:
                self.omega_k = -self.omega_k * float(self.r_prev @ dr) / denom
        self.r_prev = rs
        return y + self.omega_k * r


class IQNILS(Accelerator):
    """Interface quasi-Newton with an inverse-Jacobian least-squares model (IQN-ILS): the next
    guess is g + W α, α the least-squares solution of V α = -rs, V and W the differences of
    the scaled residuals and of the outputs over this step's iterations; the first iteration
    relaxes with ω."""

    def reset(self) -> None:
        self.r_prev = self.g_prev = None
        self.dr: list[np.ndarray] = []
        self.dg: list[np.ndarray] = []

    def update(self, y, g, r, rs):
        if self.r_prev is None:
            y_new = y + self.omega * r
        else:
            self.dr.append(rs - self.r_prev)
            self.dg.append(g - self.g_prev)
            alpha = np.linalg.lstsq(np.array(self.dr).T, -rs, rcond=None)[0]
            y_new = g + np.array(self.dg).T @ alpha
        self.r_prev, self.g_prev = rs, g
        return y_new


#: accelerators by name (``Iterative(accelerator=...)``)
ACCELERATORS: dict[str, type[Accelerator]] = {"relaxation": Relaxation, "aitken": Aitken, "iqn": IQNILS}


def register_accelerator(name: str, cls: type[Accelerator] | None = None):
    """Add an accelerator class under ``name`` (usable as a decorator)."""
    def add(c):
        if name in ACCELERATORS and ACCELERATORS[name] is not c:
            raise ValueError(f"accelerator name {name!r} is taken by {ACCELERATORS[name].__name__}")
        ACCELERATORS[name] = c
        return c
    return add if cls is None else add(cls)


def make_accelerator(name: str, omega: float = 1.0) -> Accelerator:
    """The accelerator registered as ``name``, with relaxation factor ``omega``."""
    cls = ACCELERATORS.get(name) if isinstance(name, str) else None
    if cls is None:
        raise UserError(f"Iterative.accelerator = {name!r}: allowed {', '.join(sorted(ACCELERATORS))}")
    return cls(omega)
