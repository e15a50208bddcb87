"""Wall motion over one coupling step [t0, t0 + h]: pose (p, q wxyz) and twist (v, omega), world axes.

Two constructions, both evaluated at the DEM sub-step times so that no jump ever reaches the
particles:

* ``WallTrajectory.constant_acceleration``: from the start pose/twist and a constant
  acceleration (a, alpha): p = p0 + v0 s + a s^2/2, v = v0 + a s, omega = omega0 + alpha s, and
  the rotation from the Magnus expansion of R' = [omega]x R for linear omega(s):
  theta(s) = omega0 s + alpha s^2/2 + s^3/12 (alpha x omega0), R(s) = exp([theta]x) R0.
* ``WallTrajectory.hermite``: cubic Hermite between (p0, q0, v0, omega0) and (p1, q1, v1, omega1):
  position and its derivative; rotation vector theta(s) of q(s) q0^-1 Hermite-interpolated with
  end slopes omega0 and J^-1(Theta) omega1 (left Jacobian of SO(3)), omega = J(theta) theta'.
  Both end poses and twists are matched exactly.
"""
from __future__ import annotations

import numpy as np

from robomould.dem.errors import DemInputError

__all__ = ["WallTrajectory", "quat_to_matrix", "quat_mul", "quat_exp", "quat_log", "pose_array"]


def quat_mul(a, b):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)


def quat_exp(theta):
    """Unit quaternion of rotation vector theta (..., 3)."""
    th = np.asarray(theta, dtype=float)
    ang = np.linalg.norm(th, axis=-1, keepdims=True)
    half = 0.5 * ang
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(ang > 1e-12, np.sin(half) / np.where(ang > 0, ang, 1.0), 0.5 - ang ** 2 / 48.0)
    return np.concatenate([np.cos(half), k * th], axis=-1)


def quat_log(q):
    """Rotation vector of unit quaternion q (shortest rotation)."""
    q = np.asarray(q, dtype=float)
    if q[0] < 0:
        q = -q
    s = np.linalg.norm(q[1:])
    if s < 1e-12:
        return 2.0 * q[1:] / max(q[0], 1e-300)
    return 2.0 * np.arctan2(s, q[0]) * q[1:] / s


def quat_to_matrix(q):
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                     2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                     2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1)


def pose_array(p, q, v, w):
    """(..., 18) rows p, R (row-major), v, omega, as the kernels read them."""
    p = np.asarray(p, dtype=float)
    return np.concatenate([p, quat_to_matrix(q), np.asarray(v, float), np.asarray(w, float)], axis=-1)


def _skew_apply(a, b):
    return np.cross(a, b)


def _jl(theta, x):
    """Left Jacobian of SO(3) applied to x: J(theta) x (rows)."""
    ang = np.linalg.norm(theta, axis=-1, keepdims=True)
    small = ang < 1e-6
    a2 = np.where(small, 1.0, ang) ** 2
    c1 = np.where(small, 0.5 - ang ** 2 / 24.0, (1 - np.cos(ang)) / a2)
    c2 = np.where(small, 1.0 / 6.0 - ang ** 2 / 120.0, (ang - np.sin(ang)) / (a2 * np.where(small, 1.0, ang)))
    tx = np.cross(theta, x)
    return x + c1 * tx + c2 * np.cross(theta, tx)


def _jl_inv(theta, x):
    ang = float(np.linalg.norm(theta))
    tx = np.cross(theta, x)
    if ang < 1e-6:
        c = 1.0 / 12.0
    else:
        c = 1.0 / ang ** 2 - (1 + np.cos(ang)) / (2 * ang * np.sin(ang))
    return x - 0.5 * tx + c * np.cross(theta, tx)


def _vec(name, a, n):
    a = np.asarray(a, dtype=float)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise DemInputError(f"{name} = {a!r}: expected {n} finite numbers")
    return a


def _quat(name, q):
    q = _vec(name, q, 4)
    nq = np.linalg.norm(q)
    if abs(nq - 1.0) > 1e-6:
        raise DemInputError(f"{name} = {q!r}: quaternion (w,x,y,z) must be normalised (|q| = {nq:.9g})")
    return q / nq


class WallTrajectory:
    """Pose and twist of one wall over [t0, t0 + h]; ``sample(times)`` -> (p, q, v, omega)."""

    def __init__(self, kind, t0, h, data):
        self.kind, self.t0, self.h, self._d = kind, float(t0), float(h), data

    @classmethod
    def static(cls, p=(0, 0, 0), q=(1, 0, 0, 0), t0=0.0, h=np.inf):
        return cls.constant_acceleration(t0, h, p, q, (0, 0, 0), (0, 0, 0))

    @classmethod
    def constant_acceleration(cls, t0, h, p0, q0, v0, w0, a=(0, 0, 0), alpha=(0, 0, 0)):
        d = dict(p0=_vec("p0", p0, 3), q0=_quat("q0", q0), v0=_vec("v0", v0, 3), w0=_vec("omega0", w0, 3),
                 a=_vec("a", a, 3), alpha=_vec("alpha", alpha, 3))
        return cls("const_acc", t0, h, d)

    @classmethod
    def hermite(cls, t0, h, p0, q0, v0, w0, p1, q1, v1, w1):
        if not h > 0:
            raise DemInputError(f"hermite trajectory h = {h!r}: must be > 0")
        q0 = _quat("q0", q0)
        q1 = _quat("q1", q1)
        theta_end = quat_log(quat_mul(q1, np.array([q0[0], -q0[1], -q0[2], -q0[3]])))
        d = dict(p0=_vec("p0", p0, 3), q0=q0, v0=_vec("v0", v0, 3), w0=_vec("omega0", w0, 3),
                 p1=_vec("p1", p1, 3), q1=q1, v1=_vec("v1", v1, 3), w1=_vec("omega1", w1, 3),
                 th1=theta_end, dth1=_jl_inv(theta_end, _vec("omega1", w1, 3)))
        return cls("hermite", t0, h, d)

    def sample(self, times):
        """Pose and twist at absolute times (k,): p (k,3), q (k,4), v (k,3), omega (k,3)."""
        s = np.asarray(times, dtype=float) - self.t0
        d = self._d
        if self.kind == "const_acc":
            S = s[:, None]
            p = d["p0"] + d["v0"] * S + 0.5 * d["a"] * S ** 2
            v = d["v0"] + d["a"] * S
            w = d["w0"] + d["alpha"] * S
            th = d["w0"] * S + 0.5 * d["alpha"] * S ** 2 + S ** 3 / 12.0 * np.cross(d["alpha"], d["w0"])
            q = quat_mul(quat_exp(th), d["q0"])
            return p, q, v, w
        h = self.h
        u = (s / h)[:, None]
        h00 = 2 * u ** 3 - 3 * u ** 2 + 1
        h10 = u ** 3 - 2 * u ** 2 + u
        h01 = -2 * u ** 3 + 3 * u ** 2
        h11 = u ** 3 - u ** 2
        g00 = (6 * u ** 2 - 6 * u) / h
        g10 = (3 * u ** 2 - 4 * u + 1) / h
        g01 = (-6 * u ** 2 + 6 * u) / h
        g11 = (3 * u ** 2 - 2 * u) / h
        p = h00 * d["p0"] + h10 * h * d["v0"] + h01 * d["p1"] + h11 * h * d["v1"]
        v = g00 * d["p0"] + g10 * h * d["v0"] + g01 * d["p1"] + g11 * h * d["v1"]
        th = h10 * h * d["w0"] + h01 * d["th1"] + h11 * h * d["dth1"]
        dth = g10 * h * d["w0"] + g01 * d["th1"] + g11 * h * d["dth1"]
        q = quat_mul(quat_exp(th), d["q0"])
        w = _jl(th, dth)
        return p, q, v, w
