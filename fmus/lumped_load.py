"""LumpedLoad: a point mass on a spring-damper to the moving mould, a deterministic stand-in for the powder.

Physics (world axes, SI, gravity g = (0, 0, -9.81) m/s² as the DEM)::

    anchor   r = R(q_M) a,   p_a = p_M + r,   v_a = v_M + ω_M × r      (a: anchor in frame M)
    load     m x'' = -k (x - p_a) - c (x' - v_a) + m g
    wrench   F = k (x - p_a) + c (x' - v_a)     (the spring-damper pulls the mould towards the mass)
             T = r × F                          (torque about M's origin, docs/conventions.md)

It has the **same interface as PowderDEM** for the coupling: the 19 mould inputs
``mould.position.*``, ``mould.quaternion.{w,x,y,z}``, ``mould.velocity.*``,
``mould.angular_velocity.*``, ``mould.acceleration.*``, ``mould.angular_acceleration.*``
(the accelerations are accepted and unused: the load's dynamics needs only the anchor's
position and velocity) and, as PowderDEM, ``wrench.force.*``, ``wrench.torque.*`` = the
**mean over the last step** (impulse / h; before the first step the value at t0) and
``wrench_end.*`` = the value at the communication point (computed from the state and the
current inputs when read: direct feedthrough, declared in the model structure).  So
``master.run.connect_robomould(system, powder="load")`` couples it to RobotArm exactly as the
powder is coupled (step-mean connections, see master/algorithms.py).  Within a step the
inputs are held (as every pythonfmu FMU holds them) and the linear ODE is integrated
exactly (matrix exponential about the held anchor's fixed point), so the coupling is the
only error source.

Other outputs: ``load.position.*``, ``load.velocity.*`` [world], ``interface_work`` =
-∫ F·v_a dt (work flowing into the load through the mould, the power-bond sign of PowderDEM).
Initial state: at rest relative to the anchor, in static equilibrium (sag m g / k) plus
``load.initial_offset.*`` [m, world].  In initialisation mode the outputs already show that
state for the current inputs (initial unknowns are computed in initialisation mode), so an
importer that propagates initial values inside initialisation mode (libcosim) sees the same
start as ours.
"""
from __future__ import annotations

import math

import numpy as np

from robomould.fmus.base import RobomouldSlave

__all__ = ["LumpedLoad", "GRAVITY", "POSE_INPUTS", "DEFAULTS"]

GRAVITY = np.array([0.0, 0.0, -9.81])
XYZ = ("x", "y", "z")
WXYZ = ("w", "x", "y", "z")
POSE_INPUTS = ([f"mould.position.{c}" for c in XYZ] + [f"mould.quaternion.{c}" for c in WXYZ]
               + [f"mould.velocity.{c}" for c in XYZ] + [f"mould.angular_velocity.{c}" for c in XYZ])
#: 5 kg on a 2 Hz, 5 %-damped spring, anchored 0.1 m off the J6 axis
DEFAULTS = {"load.mass": 5.0, "load.stiffness": 5.0 * (2 * math.pi * 2.0) ** 2,
            "load.damping": 2 * 0.05 * math.sqrt(5.0 * 5.0 * (2 * math.pi * 2.0) ** 2),
            "load.anchor.x": 0.1, "load.anchor.y": 0.0, "load.anchor.z": 0.0}


def _quat_matrix(q) -> np.ndarray:
    """Rotation matrix of a (w, x, y, z) quaternion, normalised first (an extrapolated one is not)."""
    w, x, y, z = np.asarray(q, dtype=float) / math.sqrt(float(np.dot(q, q)))
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class LumpedLoad(RobomouldSlave):
    """Point mass on a spring-damper to the mould (a rigid lumped load): mould pose and twist in,
    wrench on the mould out (same names as PowderDEM)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = DEFAULTS
        self.real("load.mass", causality="parameter", unit="kg", start=d["load.mass"], lo=1e-9, hi=1e6,
                  description="mass of the lumped load")
        self.real("load.stiffness", causality="parameter", unit="N/m", start=d["load.stiffness"], lo=1e-9,
                  hi=1e12, description="isotropic spring between the load and its anchor on the mould")
        self.real("load.damping", causality="parameter", unit="N.s/m", start=d["load.damping"], lo=0.0,
                  hi=1e12, description="isotropic damper between the load and its anchor")
        self.vector("load.anchor", causality="parameter", unit="m", start=(0.1, 0.0, 0.0), lo=-100.0, hi=100.0,
                    description="anchor point of the spring in frame M")
        self.vector("load.initial_offset", causality="parameter", unit="m", start=0.0, lo=-100.0, hi=100.0,
                    description="initial displacement of the load from its static equilibrium, world axes")
        self.vector("mould.position", causality="input", unit="m", lo=-1e3, hi=1e3,
                    description="position of M's origin, world")
        self.vector("mould.quaternion", WXYZ, causality="input", unit="1", start=(1.0, 0.0, 0.0, 0.0),
                    lo=-2.0, hi=2.0, description="orientation of M (w,x,y,z)")
        self.vector("mould.velocity", causality="input", unit="m/s", lo=-1e4, hi=1e4,
                    description="velocity of M's origin, world")
        self.vector("mould.angular_velocity", causality="input", unit="rad/s", lo=-1e4, hi=1e4,
                    description="angular velocity of M, world axes")
        self.vector("mould.acceleration", causality="input", unit="m/s2", lo=-1e6, hi=1e6,
                    description="acceleration of M's origin (accepted for PowderDEM's interface; unused)")
        self.vector("mould.angular_acceleration", causality="input", unit="rad/s2", lo=-1e6, hi=1e6,
                    description="angular acceleration of M (accepted for PowderDEM's interface; unused)")
        self.vector("wrench.force", causality="output", unit="N",
                    description="force of the load on the mould, mean over the last step, world")
        self.vector("wrench.torque", causality="output", unit="N.m",
                    description="torque of the load on the mould about M's origin, mean over the last step")
        self.vector("wrench_end.force", causality="output", unit="N", depends_on=POSE_INPUTS,
                    description="force of the load on the mould at the communication point, world")
        self.vector("wrench_end.torque", causality="output", unit="N.m", depends_on=POSE_INPUTS,
                    description="torque of the load on the mould about M's origin at the communication point")
        self.vector("load.position", causality="output", unit="m", description="position of the load, world")
        self.vector("load.velocity", causality="output", unit="m/s", description="velocity of the load, world")
        self.real("interface_work", causality="output", unit="J",
                  description="work flowing into the load through the mould, -int F.v_anchor dt")
        self.x = self.v = None
        self._stepped = False      # before the first step, wrench.* shows the value at t0
        self._phi: dict[float, np.ndarray] = {}
        # feedthrough outputs are computed from the current state and inputs whenever read
        live = {f"wrench_end.force.{c}": ("F", i) for i, c in enumerate(XYZ)}
        live.update({f"wrench_end.torque.{c}": ("T", i) for i, c in enumerate(XYZ)})
        live.update({f"wrench.force.{c}": ("F", i, "mean") for i, c in enumerate(XYZ)})
        live.update({f"wrench.torque.{c}": ("T", i, "mean") for i, c in enumerate(XYZ)})
        live.update({f"load.position.{c}": ("x", i) for i, c in enumerate(XYZ)})
        live.update({f"load.velocity.{c}": ("v", i) for i, c in enumerate(XYZ)})
        for vr, var in self.vars.items():
            if var.name in live:
                var.getter = (lambda what=live[var.name]: self._live_value(*what))

    # ---------------------------------------------------------------- physics
    def _params(self):
        return self["load.mass"], self["load.stiffness"], self["load.damping"]

    def _anchor(self):
        """(r, p_a, v_a) of the current (held) inputs."""
        r = _quat_matrix(self.vec("mould.quaternion", WXYZ)) @ self.vec("load.anchor")
        p = self.vec("mould.position") + r
        v = self.vec("mould.velocity") + np.cross(self.vec("mould.angular_velocity"), r)
        return r, p, v

    def _equilibrium(self):
        """Initial state for the current inputs: static sag below the anchor, moving with it."""
        m, k, _ = self._params()
        _, p, v = self._anchor()
        return p + m * GRAVITY / k + self.vec("load.initial_offset"), v.copy()

    def _live(self) -> dict:
        x, v = (self.x, self.v) if self.x is not None else self._equilibrium()
        _, k, c = self._params()
        r, pa, va = self._anchor()
        f = k * (x - pa) + c * (v - va)
        return {"F": f, "T": np.cross(r, f), "x": x, "v": v}

    def _live_value(self, what: str, i: int, mean: str | None = None) -> float:
        if mean and self._stepped:
            return self[f"wrench.{'force' if what == 'F' else 'torque'}.{XYZ[i]}"]
        try:  # a getter must never raise into pythonfmu (fmus/base.py)
            return float(self._live()[what][i])
        except Exception:
            return math.nan

    def _propagator(self, h: float) -> np.ndarray:
        """exp(B h) for (e, e', E) with e'' = -(k/m) e - (c/m) e', E' = e (E: the integral of e)."""
        hit = self._phi.get(h)
        if hit is None:
            from robomould.fmus.oscillator import _expm
            m, k, c = self._params()
            b = np.array([[0.0, 1.0, 0.0], [-k / m, -c / m, 0.0], [1.0, 0.0, 0.0]])
            if len(self._phi) > 64:
                self._phi.clear()
            hit = self._phi[h] = _expm(b * h)
        return hit

    def model_setup(self, t0):
        self.x, self.v = self._equilibrium()
        self._phi.clear()

    def model_step(self, t, h):
        m, k, c = self._params()
        r, pa, va = self._anchor()
        # with the anchor held, the fixed point is x* = p_a + (c v_a + m g)/k, v = 0; e = x - x*
        xs = pa + (c * va + m * GRAVITY) / k
        z = np.vstack([self.x - xs, self.v, np.zeros(3)])   # rows: e, e', E; one column per axis
        z1 = self._propagator(h) @ z
        x1, v1 = xs + z1[0], z1[1]
        impulse = k * (z1[2] + h * (xs - pa)) + c * (x1 - self.x - h * va)   # int F dt over the step
        fm = impulse / h
        self.set_vec("wrench.force", fm)
        self.set_vec("wrench.torque", np.cross(r, fm))
        self._stepped = True
        self["interface_work"] -= float(impulse @ va)
        self.x, self.v = x1, v1

    def model_state(self):
        return None if self.x is None else (self.x.copy(), self.v.copy(), self._stepped)

    def set_model_state(self, s):
        if s is not None:
            self.x, self.v, self._stepped = s
