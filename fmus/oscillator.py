"""The two-mass oscillator split into two FMUs (force-displacement coupling): a benchmark.

Monolithic system (x1, x2 displacements, all SI)::

    m1 x1'' = -k1 x1 - d1 x1' + Fc
    m2 x2'' = -k2 x2 - d2 x2' - Fc,     Fc = kc (x2 - x1) + dc (x2' - x1')

``Mass1`` (m1, k1, d1) receives the coupling force ``Fc`` and outputs ``x1, v1``; ``Mass2``
(m2, k2, d2 and the coupling spring-damper kc, dc) receives ``x1, v1`` and outputs ``Fc``
(direct feedthrough of x1, v1, declared in the model structure).  Each FMU integrates its
own linear ODE *exactly* over a step (matrix exponential of the system augmented with the
input ramp), so the coupling error is the only error.  Inputs are held over a step, or
ramp with the optional explicit rate inputs (``*_rate``: input(t) = u + rate (t - t_k)),
and the ramp moves the input's current value, so an output read after the step sees the
input at the step's end.  Interface work outputs (power bond, docs/conventions.md sign):
``W1 = ∫ Fc_in v1 dt`` into mass 1, ``W2 = -∫ Fc v1_in dt`` into the coupling side;
W1 + W2 = 0 for exact coupling.

:func:`exact_solution` is the monolithic reference (matrix exponential).
Parameters of the issue: m1=m2=1, k1=k2=4π², kc=16π², x1(0)=1 (rest 0); stiff case
k1=k2=1, kc=100, d1=1, d2=2, dc=100.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from robomould.fmus.base import RobomouldSlave

__all__ = ["Mass1", "Mass2", "exact_solution", "system_matrix", "DEFAULT", "STIFF"]

DEFAULT = dict(m1=1.0, m2=1.0, k1=4 * math.pi ** 2, k2=4 * math.pi ** 2, kc=16 * math.pi ** 2,
               d1=0.0, d2=0.0, dc=0.0, x1_0=1.0, v1_0=0.0, x2_0=0.0, v2_0=0.0)
STIFF = dict(DEFAULT, k1=1.0, k2=1.0, kc=100.0, d1=1.0, d2=2.0, dc=100.0)

# 3-point Gauss-Legendre on [0, 1] (exact for degree-5 polynomials) for the interface work
_GL_X = 0.5 + 0.5 * np.array([-math.sqrt(0.6), 0.0, math.sqrt(0.6)])
_GL_W = np.array([5.0, 8.0, 5.0]) / 18.0


def system_matrix(p: dict) -> np.ndarray:
    """A of z' = A z, z = (x1, v1, x2, v2), the monolithic coupled oscillator."""
    m1, m2, k1, k2, kc = p["m1"], p["m2"], p["k1"], p["k2"], p["kc"]
    d1, d2, dc = p["d1"], p["d2"], p["dc"]
    return np.array([[0, 1, 0, 0],
                     [-(k1 + kc) / m1, -(d1 + dc) / m1, kc / m1, dc / m1],
                     [0, 0, 0, 1],
                     [kc / m2, dc / m2, -(k2 + kc) / m2, -(d2 + dc) / m2]], dtype=float)


def exact_solution(t, p: dict | None = None) -> np.ndarray:
    """(len(t), 4) array of (x1, v1, x2, v2) at times t: z(t) = expm(A t) z0."""
    p = dict(DEFAULT, **(p or {}))
    a = system_matrix(p)
    z0 = np.array([p["x1_0"], p["v1_0"], p["x2_0"], p["v2_0"]])
    t = np.atleast_1d(np.asarray(t, dtype=float))
    lam, v = np.linalg.eig(a)
    if np.linalg.cond(v) < 1e8:  # diagonalisable (every case here): vectorised and exact
        c = np.linalg.solve(v, z0)
        return np.real((v[None, :, :] * (np.exp(np.outer(t, lam)) * c)[:, None, :]).sum(axis=2))
    return np.array([expm(a * ti) @ z0 for ti in t])


def _expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a degree-18 Taylor series.

    For the tiny matrices here this is ~50x cheaper than scipy.linalg.expm (whose
    per-call overhead dominates when the adaptive interval changes h every step) and
    agrees with it to round-off (truncation < 1e-20 after scaling to norm <= 1/2).
    """
    norm = float(np.max(np.sum(np.abs(a), axis=0)))
    s = max(0, int(math.ceil(math.log2(norm / 0.5)))) if norm > 0.5 else 0
    b = a / (2.0 ** s)
    eye = np.eye(a.shape[0])
    term, out = eye, eye.copy()
    for k in range(1, 19):
        term = term @ b / k
        out += term
        if np.max(np.abs(term)) < 1e-18:  # converged (terms shrink like 0.5^k / k!)
            break
    for _ in range(s):
        out = out @ out
    return out


class _ExactLTI:
    """Exact propagator of z' = A z over a step h, with cached expm(A h) and quadrature nodes."""

    def __init__(self, a: np.ndarray):
        self.a = a
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def propagators(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        hit = self._cache.get(h)
        if hit is None:
            if len(self._cache) > 64:  # adaptive runs: bounded memory
                self._cache.clear()
            hit = (_expm(self.a * h), np.array([_expm(self.a * (h * x)) for x in _GL_X]))
            self._cache[h] = hit
        return hit


def _param(slave: RobomouldSlave, name: str, unit: str, doc: str, start: float, lo: float = -math.inf,
           hi: float = math.inf) -> None:
    slave.real(name, causality="parameter", unit=unit, description=doc, start=start, lo=lo, hi=hi)


class Mass1(RobomouldSlave):
    """Mass 1 of the two-mass oscillator: m1 x1'' = -k1 x1 - d1 x1' + Fc (Fc an input)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        _param(self, "m1", "kg", "mass 1", 1.0, lo=1e-12)
        _param(self, "k1", "N/m", "spring of mass 1 to ground", DEFAULT["k1"], lo=0.0)
        _param(self, "d1", "N.s/m", "damper of mass 1 to ground", 0.0, lo=0.0)
        _param(self, "x1_0", "m", "initial displacement of mass 1", 1.0)
        _param(self, "v1_0", "m/s", "initial velocity of mass 1", 0.0)
        self.real("Fc", causality="input", unit="N", description="coupling force on mass 1", lo=-1e12, hi=1e12)
        self.real("Fc_rate", causality="input", unit="N/s", lo=-1e15, hi=1e15,
                  description="slope of Fc over the step (0 = hold; for linear extrapolation)")
        self.real("x1", causality="output", unit="m", description="displacement of mass 1")
        self.real("v1", causality="output", unit="m/s", description="velocity of mass 1")
        self.real("W1", causality="output", unit="J",
                  description="interface work into mass 1, integral of Fc v1 dt")

    def model_setup(self, t0):
        m, k, d = self["m1"], self["k1"], self["d1"]
        # z = (x, v, u, r): x' = v, v' = (-k x - d v + u)/m, u' = r, r' = 0
        a = np.array([[0, 1, 0, 0], [-k / m, -d / m, 1 / m, 0], [0, 0, 0, 1], [0, 0, 0, 0]], dtype=float)
        self._lti = _ExactLTI(a)
        self["x1"], self["v1"] = self["x1_0"], self["v1_0"]

    def model_step(self, t, h):
        z = np.array([self["x1"], self["v1"], self["Fc"], self["Fc_rate"]])
        ph, nodes = self._lti.propagators(h)
        zq = nodes @ z  # states at the Gauss nodes
        self["W1"] += h * float(_GL_W @ (zq[:, 2] * zq[:, 1]))
        z = ph @ z
        self["x1"], self["v1"] = float(z[0]), float(z[1])
        self["Fc"] = float(z[2])  # the ramp moves the input's current value to the step's end

    def model_state(self):
        return None  # everything lives in registered variables


class Mass2(RobomouldSlave):
    """Mass 2 with the coupling spring-damper: outputs Fc = kc (x2 - x1) + dc (v2 - v1)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        _param(self, "m2", "kg", "mass 2", 1.0, lo=1e-12)
        _param(self, "k2", "N/m", "spring of mass 2 to ground", DEFAULT["k2"], lo=0.0)
        _param(self, "d2", "N.s/m", "damper of mass 2 to ground", 0.0, lo=0.0)
        _param(self, "kc", "N/m", "coupling spring", DEFAULT["kc"], lo=0.0)
        _param(self, "dc", "N.s/m", "coupling damper", 0.0, lo=0.0)
        _param(self, "x2_0", "m", "initial displacement of mass 2", 0.0)
        _param(self, "v2_0", "m/s", "initial velocity of mass 2", 0.0)
        self.real("x1", causality="input", unit="m", description="displacement of mass 1", lo=-1e9, hi=1e9)
        self.real("v1", causality="input", unit="m/s", description="velocity of mass 1", lo=-1e12, hi=1e12)
        self.real("x1_rate", causality="input", unit="m/s", lo=-1e12, hi=1e12,
                  description="slope of x1 over the step (0 = hold)")
        self.real("v1_rate", causality="input", unit="m/s2", lo=-1e15, hi=1e15,
                  description="slope of v1 over the step (0 = hold)")
        self.real("Fc", causality="output", unit="N", description="coupling force on mass 1",
                  depends_on=("x1", "v1"))
        self.real("x2", causality="output", unit="m", description="displacement of mass 2")
        self.real("v2", causality="output", unit="m/s", description="velocity of mass 2")
        self.real("W2", causality="output", unit="J",
                  description="interface work into the coupling side, -integral of Fc v1 dt")
        # Fc is computed from the current inputs whenever it is read (feedthrough)
        self.vars[self._vr("Fc")].getter = self._force

    def _vr(self, name):
        return next(vr for vr, v in self.vars.items() if v.name == name)

    def _force(self) -> float:
        return self["kc"] * (self["x2"] - self["x1"]) + self["dc"] * (self["v2"] - self["v1"])

    def model_setup(self, t0):
        m, k, d, kc, dc = self["m2"], self["k2"], self["d2"], self["kc"], self["dc"]
        # z = (x2, v2, x1, v1, rx, rv)
        a = np.zeros((6, 6))
        a[0, 1] = 1.0
        a[1] = [-(k + kc) / m, -(d + dc) / m, kc / m, dc / m, 0, 0]
        a[2, 4] = 1.0
        a[3, 5] = 1.0
        self._lti = _ExactLTI(a)
        self["x2"], self["v2"] = self["x2_0"], self["v2_0"]

    def model_step(self, t, h):
        z = np.array([self["x2"], self["v2"], self["x1"], self["v1"], self["x1_rate"], self["v1_rate"]])
        kc, dc = self["kc"], self["dc"]
        ph, nodes = self._lti.propagators(h)
        zq = nodes @ z
        fq = kc * (zq[:, 0] - zq[:, 2]) + dc * (zq[:, 1] - zq[:, 3])
        self["W2"] -= h * float(_GL_W @ (fq * zq[:, 3]))
        z = ph @ z
        self["x2"], self["v2"] = float(z[0]), float(z[1])
        self["x1"], self["v1"] = float(z[2]), float(z[3])


def build(out_dir, rebuild: bool = False):
    """Build (or reuse) ``Mass1.fmu`` and ``Mass2.fmu`` in out_dir; returns their paths."""
    from pathlib import Path

    from robomould.fmus.build import build_fmu
    out = Path(out_dir)
    paths = []
    for name in ("Mass1", "Mass2"):
        p = out / f"{name}.fmu"
        paths.append(p if p.is_file() and not rebuild else build_fmu(f"fmus.oscillator:{name}", out))
    return tuple(paths)


def parameters(case: dict) -> tuple[dict, dict]:
    """(Mass1 parameters, Mass2 parameters) of a case dict such as DEFAULT or STIFF."""
    return ({k: case[k] for k in ("m1", "k1", "d1", "x1_0", "v1_0")},
            {k: case[k] for k in ("m2", "k2", "d2", "kc", "dc", "x2_0", "v2_0")})
