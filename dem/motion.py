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

``WallTrajectory.sample`` and ``pose_rows`` run the numba kernels below (one small scalar
function per law: quaternion product, exponential, the two SO(3) Jacobians); the NumPy functions
above them are the slow reference they are tested against (tests/test_dem_motion_kernels.py).
A coupling step samples its trajectory a few times: in NumPy that was ~0.5 ms per step, most of
the powder FMU's per-step fixed cost on the default bed.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from robomould.dem.errors import DemInputError

__all__ = ["WallTrajectory", "quat_to_matrix", "quat_mul", "quat_exp", "quat_log", "pose_array", "rotation_angle"]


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
    if a.shape != (n,) or not math.isfinite(a.sum()):  # a finite sum has no inf or nan term
        raise DemInputError(f"{name} = {a!r}: expected {n} finite numbers")
    return a


def _quat(name, q):
    q = _vec(name, q, 4)
    nq = math.sqrt(float(q @ q))
    if abs(nq - 1.0) > 1e-6:
        raise DemInputError(f"{name} = {q!r}: quaternion (w,x,y,z) must be normalised (|q| = {nq:.9g})")
    return q / nq


def _unit(q):
    """q / |q| as :func:`_quat` computes it, without its checks (``checked=False``)."""
    return q / math.sqrt(float(q @ q))


# ------------------------------------------------------------------ numba laws and kernels
@njit(cache=True, inline="always")
def _qmul(a0, a1, a2, a3, b0, b1, b2, b3):
    """Hamilton product a b of quaternions (w, x, y, z)."""
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3, a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1, a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@njit(cache=True, inline="always")
def _qexp(tx, ty, tz):
    """Unit quaternion of the rotation vector theta (series below 1e-12 rad, as quat_exp)."""
    ang = math.sqrt(tx * tx + ty * ty + tz * tz)
    half = 0.5 * ang
    k = math.sin(half) / ang if ang > 1e-12 else 0.5 - ang * ang / 48.0
    return math.cos(half), k * tx, k * ty, k * tz


@njit(cache=True, inline="always")
def _jl_apply(tx, ty, tz, x0, x1, x2):
    """Left Jacobian of SO(3) at theta applied to x (series below 1e-6 rad, as _jl)."""
    ang = math.sqrt(tx * tx + ty * ty + tz * tz)
    if ang < 1e-6:
        c1 = 0.5 - ang * ang / 24.0
        c2 = 1.0 / 6.0 - ang * ang / 120.0
    else:
        c1 = (1.0 - math.cos(ang)) / (ang * ang)
        c2 = (ang - math.sin(ang)) / (ang * ang * ang)
    u0 = ty * x2 - tz * x1; u1 = tz * x0 - tx * x2; u2 = tx * x1 - ty * x0
    w0 = ty * u2 - tz * u1; w1 = tz * u0 - tx * u2; w2 = tx * u1 - ty * u0
    return x0 + c1 * u0 + c2 * w0, x1 + c1 * u1 + c2 * w1, x2 + c1 * u2 + c2 * w2


@njit(cache=True, inline="always")
def _qlog(w, x, y, z):
    """Rotation vector of the unit quaternion (w, x, y, z), shortest rotation (as quat_log)."""
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        k = 2.0 / max(w, 1e-300)
    else:
        k = 2.0 * math.atan2(s, w) / s
    return k * x, k * y, k * z


@njit(cache=True, inline="always")
def _jl_inv_apply(tx, ty, tz, x0, x1, x2):
    """Inverse left Jacobian of SO(3) at theta applied to x (as _jl_inv)."""
    ang = math.sqrt(tx * tx + ty * ty + tz * tz)
    if ang < 1e-6:
        c = 1.0 / 12.0
    else:
        c = 1.0 / (ang * ang) - (1.0 + math.cos(ang)) / (2.0 * ang * math.sin(ang))
    u0 = ty * x2 - tz * x1; u1 = tz * x0 - tx * x2; u2 = tx * x1 - ty * x0
    w0 = ty * u2 - tz * u1; w1 = tz * u0 - tx * u2; w2 = tx * u1 - ty * u0
    return x0 - 0.5 * u0 + c * w0, x1 - 0.5 * u1 + c * w1, x2 - 0.5 * u2 + c * w2


@njit(cache=True)
def _hermite_ends(q0, q1, w1, out):
    """out[:3] = Theta = log(q1 q0^-1), out[3:] = J^-1(Theta) omega1: the rotation's end slope."""
    d0, d1, d2, d3 = _qmul(q1[0], q1[1], q1[2], q1[3], q0[0], -q0[1], -q0[2], -q0[3])
    tx, ty, tz = _qlog(d0, d1, d2, d3)
    out[0], out[1], out[2] = tx, ty, tz
    out[3], out[4], out[5] = _jl_inv_apply(tx, ty, tz, w1[0], w1[1], w1[2])


@njit(cache=True)
def rotation_angle(qa, qb):
    """Angle [rad] of the rotation between unit quaternions qa and qb: |log(qa qb^-1)|."""
    d0, d1, d2, d3 = _qmul(qa[0], qa[1], qa[2], qa[3], qb[0], -qb[1], -qb[2], -qb[3])
    tx, ty, tz = _qlog(d0, d1, d2, d3)
    return math.sqrt(tx * tx + ty * ty + tz * tz)


@njit(cache=True)
def _const_acc_rows(s, p0, q0, v0, w0, a, al, out):
    """out[k] = (p, q, v, omega) at s[k] after the start, constant acceleration (module doc)."""
    cx = al[1] * w0[2] - al[2] * w0[1]; cy = al[2] * w0[0] - al[0] * w0[2]; cz = al[0] * w0[1] - al[1] * w0[0]
    for k in range(s.shape[0]):
        t = s[k]
        for i in range(3):
            out[k, i] = p0[i] + v0[i] * t + 0.5 * a[i] * t * t
            out[k, 7 + i] = v0[i] + a[i] * t
            out[k, 10 + i] = w0[i] + al[i] * t
        c3 = t * t * t / 12.0
        tx = w0[0] * t + 0.5 * al[0] * t * t + c3 * cx
        ty = w0[1] * t + 0.5 * al[1] * t * t + c3 * cy
        tz = w0[2] * t + 0.5 * al[2] * t * t + c3 * cz
        e0, e1, e2, e3 = _qexp(tx, ty, tz)
        out[k, 3], out[k, 4], out[k, 5], out[k, 6] = _qmul(e0, e1, e2, e3, q0[0], q0[1], q0[2], q0[3])


@njit(cache=True)
def _hermite_rows(s, h, p0, q0, v0, w0, p1, v1, th1, dth1, out):
    """out[k] = (p, q, v, omega) at s[k] after the start, cubic Hermite (module doc)."""
    for k in range(s.shape[0]):
        u = s[k] / h
        h00 = 2 * u ** 3 - 3 * u ** 2 + 1
        h10 = u ** 3 - 2 * u ** 2 + u
        h01 = -2 * u ** 3 + 3 * u ** 2
        h11 = u ** 3 - u ** 2
        g00 = (6 * u ** 2 - 6 * u) / h
        g10 = (3 * u ** 2 - 4 * u + 1) / h
        g01 = (-6 * u ** 2 + 6 * u) / h
        g11 = (3 * u ** 2 - 2 * u) / h
        th = np.empty(3)
        dth = np.empty(3)
        for i in range(3):
            out[k, i] = h00 * p0[i] + h10 * h * v0[i] + h01 * p1[i] + h11 * h * v1[i]
            out[k, 7 + i] = g00 * p0[i] + g10 * h * v0[i] + g01 * p1[i] + g11 * h * v1[i]
            th[i] = h10 * h * w0[i] + h01 * th1[i] + h11 * h * dth1[i]
            dth[i] = g10 * h * w0[i] + g01 * th1[i] + g11 * h * dth1[i]
        e0, e1, e2, e3 = _qexp(th[0], th[1], th[2])
        out[k, 3], out[k, 4], out[k, 5], out[k, 6] = _qmul(e0, e1, e2, e3, q0[0], q0[1], q0[2], q0[3])
        out[k, 10], out[k, 11], out[k, 12] = _jl_apply(th[0], th[1], th[2], dth[0], dth[1], dth[2])


@njit(cache=True)
def _rows_to_poses(rows, out):
    """(k, 13) rows (p, q, v, omega) -> (k, 18) rows (p, R row-major, v, omega) as pose_array."""
    for k in range(rows.shape[0]):
        w, x, y, z = rows[k, 3], rows[k, 4], rows[k, 5], rows[k, 6]
        n = math.sqrt(w * w + x * x + y * y + z * z)
        w /= n; x /= n; y /= n; z /= n
        for i in range(3):
            out[k, i] = rows[k, i]
            out[k, 12 + i] = rows[k, 7 + i]
            out[k, 15 + i] = rows[k, 10 + i]
        out[k, 3] = 1 - 2 * (y * y + z * z); out[k, 4] = 2 * (x * y - w * z); out[k, 5] = 2 * (x * z + w * y)
        out[k, 6] = 2 * (x * y + w * z); out[k, 7] = 1 - 2 * (x * x + z * z); out[k, 8] = 2 * (y * z - w * x)
        out[k, 9] = 2 * (x * z - w * y); out[k, 10] = 2 * (y * z + w * x); out[k, 11] = 1 - 2 * (x * x + y * y)


@njit(cache=True)
def _step_offsets(t0, dt, n, t_ref):
    """(n,) offsets from t_ref of the sub-step times t0 + dt k, k = 1..n, as NumPy forms
    ``(t0 + dt * np.arange(1, n + 1)) - t_ref`` (bit for bit)."""
    s = np.empty(n)
    for k in range(n):
        s[k] = (t0 + dt * float(k + 1)) - t_ref
    return s


@njit(cache=True)
def _const_acc_step_poses(t0, dt, n, t_ref, p0, q0, v0, w0, a, al):
    """(n, 18) pose rows at the sub-step times t0 + dt k, k = 1..n, constant acceleration: one
    compiled call for what rows + _rows_to_poses do."""
    rows = np.empty((n, 13))
    _const_acc_rows(_step_offsets(t0, dt, n, t_ref), p0, q0, v0, w0, a, al, rows)
    out = np.empty((n, 18))
    _rows_to_poses(rows, out)
    return out


@njit(cache=True)
def _hermite_step_poses(t0, dt, n, t_ref, h, p0, q0, v0, w0, p1, v1, th1, dth1):
    """As :func:`_const_acc_step_poses` for the cubic Hermite."""
    rows = np.empty((n, 13))
    _hermite_rows(_step_offsets(t0, dt, n, t_ref), h, p0, q0, v0, w0, p1, v1, th1, dth1, rows)
    out = np.empty((n, 18))
    _rows_to_poses(rows, out)
    return out


@njit(cache=True)
def _const_acc_row_at(s, p0, q0, v0, w0, a, al):
    """(13,) row (p, q, v, omega) at s after the start, constant acceleration (_const_acc_rows)."""
    out = np.empty((1, 13))
    _const_acc_rows(np.full(1, s), p0, q0, v0, w0, a, al, out)
    return out[0]


@njit(cache=True)
def _hermite_row_at(s, h, p0, q0, v0, w0, p1, v1, th1, dth1):
    """(13,) row at s after the start, cubic Hermite (_hermite_rows)."""
    out = np.empty((1, 13))
    _hermite_rows(np.full(1, s), h, p0, q0, v0, w0, p1, v1, th1, dth1, out)
    return out[0]


class WallTrajectory:
    """Pose and twist of one wall over [t0, t0 + h]; ``sample(times)`` -> (p, q, v, omega)."""

    def __init__(self, kind, t0, h, data):
        self.kind, self.t0, self.h, self._d = kind, float(t0), float(h), data

    @classmethod
    def static(cls, p=(0, 0, 0), q=(1, 0, 0, 0), t0=0.0, h=np.inf):
        return cls.constant_acceleration(t0, h, p, q, (0, 0, 0), (0, 0, 0))

    # ``checked=False`` (both constructors): the caller guarantees float64 arrays of the right
    # shapes with finite values and unit quaternions within 1e-6 (an FMU whose inputs were
    # range-checked before the step); the checks' cost (~2 us per argument, a communication step
    # builds two trajectories) is skipped, the quaternions are still normalised as with them.
    @classmethod
    def constant_acceleration(cls, t0, h, p0, q0, v0, w0, a=(0, 0, 0), alpha=(0, 0, 0), *, checked: bool = True):
        if not checked:
            return cls("const_acc", t0, h, dict(p0=p0, q0=_unit(q0), v0=v0, w0=w0, a=a, alpha=alpha))
        d = dict(p0=_vec("p0", p0, 3), q0=_quat("q0", q0), v0=_vec("v0", v0, 3), w0=_vec("omega0", w0, 3),
                 a=_vec("a", a, 3), alpha=_vec("alpha", alpha, 3))
        return cls("const_acc", t0, h, d)

    @classmethod
    def hermite(cls, t0, h, p0, q0, v0, w0, p1, q1, v1, w1, *, checked: bool = True):
        if not h > 0:
            raise DemInputError(f"hermite trajectory h = {h!r}: must be > 0")
        if checked:
            q0, q1 = _quat("q0", q0), _quat("q1", q1)
            w1 = _vec("omega1", w1, 3)
            p0, v0, w0, p1, v1 = (_vec(n, x, 3) for n, x in (("p0", p0), ("v0", v0), ("omega0", w0), ("p1", p1),
                                                              ("v1", v1)))
        else:
            q0, q1 = _unit(q0), _unit(q1)
        ends = np.empty(6)
        _hermite_ends(q0, q1, w1, ends)
        d = dict(p0=p0, q0=q0, v0=v0, w0=w0, p1=p1, q1=q1, v1=v1, w1=w1, th1=ends[:3], dth1=ends[3:])
        return cls("hermite", t0, h, d)

    def hermite_ends_reference(self):
        """(Theta, J^-1(Theta) omega1) of a Hermite trajectory in NumPy (the kernels' reference)."""
        d = self._d
        q0 = d["q0"]
        theta_end = quat_log(quat_mul(d["q1"], np.array([q0[0], -q0[1], -q0[2], -q0[3]])))
        return theta_end, _jl_inv(theta_end, d["w1"])

    def rows(self, times) -> np.ndarray:
        """(k, 13) rows (p, q (w,x,y,z), v, omega) at absolute times (k,) [m, -, m/s, rad/s], world."""
        s = np.ascontiguousarray(np.asarray(times, dtype=float) - self.t0)
        d = self._d
        out = np.empty((s.shape[0], 13))
        if self.kind == "const_acc":
            _const_acc_rows(s, d["p0"], d["q0"], d["v0"], d["w0"], d["a"], d["alpha"], out)
        else:
            _hermite_rows(s, self.h, d["p0"], d["q0"], d["v0"], d["w0"], d["p1"], d["v1"], d["th1"], d["dth1"], out)
        return out

    def pose_rows(self, times) -> np.ndarray:
        """(k, 18) pose rows (p, R row-major, v, omega) at absolute times, as :func:`pose_array`."""
        r = self.rows(times)
        out = np.empty((r.shape[0], 18))
        _rows_to_poses(r, out)
        return out

    def row_at(self, t: float) -> np.ndarray:
        """``rows([t])[0]`` (a new (13,) array, bit for bit) in one compiled call: the FMU samples
        the step's end twice per communication step."""
        d = self._d
        s = float(t) - self.t0
        if self.kind == "const_acc":
            return _const_acc_row_at(s, d["p0"], d["q0"], d["v0"], d["w0"], d["a"], d["alpha"])
        return _hermite_row_at(s, self.h, d["p0"], d["q0"], d["v0"], d["w0"], d["p1"], d["v1"], d["th1"], d["dth1"])

    def step_poses(self, t0: float, dt: float, n: int) -> np.ndarray:
        """:meth:`pose_rows` at the sub-step times t0 + dt k, k = 1..n (an advance's), bit for bit
        as ``pose_rows(t0 + dt * np.arange(1, n + 1))``, in one compiled call (a communication
        step pays ~1 us per NumPy call it makes, more after the DEM kernels have run)."""
        d = self._d
        if self.kind == "const_acc":
            return _const_acc_step_poses(t0, dt, n, self.t0, d["p0"], d["q0"], d["v0"], d["w0"], d["a"], d["alpha"])
        return _hermite_step_poses(t0, dt, n, self.t0, self.h, d["p0"], d["q0"], d["v0"], d["w0"], d["p1"], d["v1"],
                                   d["th1"], d["dth1"])

    def sample(self, times):
        """Pose and twist at absolute times (k,): p (k,3), q (k,4), v (k,3), omega (k,3)."""
        r = self.rows(times)
        return r[:, :3], r[:, 3:7], r[:, 7:10], r[:, 10:13]

    def sample_reference(self, times):
        """:meth:`sample` in NumPy (the reference the kernels are tested against)."""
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
