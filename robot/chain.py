"""Serial chains of N revolute joints read from URDF, and their inverse dynamics.

The FANUC model of this package (robot/model.py) is six standard-DH joints.  A recording may come
from any serial robot, so this module builds the chain from a URDF instead: joint origins
(``<origin xyz rpy>``, parent link frame -> joint frame at q = 0), joint axes (in the joint frame)
and link inertials (mass, centre of mass and inertia about it, in the link frame).  Conventions
are URDF's: rpy are fixed-axis roll, pitch, yaw, R = Rz(yaw) Ry(pitch) Rx(roll); the child link's
frame is the joint frame rotated by q about the axis.  ``continuous`` joints are revolute joints
without limits; ``fixed`` joints are merged (their child links' inertia is lumped into the
moving link they hang from, their transforms composed into the next joint's origin);
``prismatic``, ``floating`` and ``planar`` joints, and two moving branches, are refused.
Geometry (``<visual>``, ``<collision>``, meshes) is ignored: dynamics needs none of it.

Inverse dynamics (``rnea_one``: recursive Newton-Euler, Luh, Walker & Paul 1980, all vectors in
world axes)::

    tau = M(q) q'' + c(q, q') + g(q)

with gravity entering as a base acceleration -g and the base pose ``base`` (world <- root link,
4x4) fixed.  ``Chain.inverse_dynamics`` applies it to (T, N) arrays of samples in parallel.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit, prange

from robomould.robot.errors import RobotInputError
from robomould.robot.kinematics import _cross

__all__ = ["Chain", "load_urdf", "rpy_matrix", "rnea_one", "rnea_batch"]

MOVING = ("revolute", "continuous")
REFUSED = ("prismatic", "floating", "planar")


def rpy_matrix(rpy) -> np.ndarray:
    """URDF's rotation of (roll, pitch, yaw): Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _transform(R, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


@dataclass(frozen=True, eq=False)
class Chain:
    """A fixed-base serial chain of ``n`` revolute joints (frozen parameters; see module doc).

    Arrays: ``origin`` (n, 4, 4) frame of link i-1 (the root link for i = 0) -> joint i's frame at
    q = 0 [m]; ``axis`` (n, 3) unit joint axes in the joint frame; ``mass`` (n,) [kg] of link i with
    its fixed descendants; ``com`` (n, 3) [m] and ``inertia`` (n, 3, 3) [kg m^2] (about the centre of
    mass) in link i's frame; ``base`` (4, 4) world <- root link.  ``joints``/``links``: names."""

    joints: tuple[str, ...]
    links: tuple[str, ...]
    origin: np.ndarray
    axis: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    base: np.ndarray = field(default_factory=lambda: np.eye(4))
    source: str = "<chain>"

    def __post_init__(self):
        n = len(self.joints)
        shapes = {"origin": (n, 4, 4), "axis": (n, 3), "mass": (n,), "com": (n, 3), "inertia": (n, 3, 3),
                  "base": (4, 4)}
        for name, shape in shapes.items():
            a = np.array(getattr(self, name), dtype=float)
            if a.shape != shape:
                raise RobotInputError(f"{self.source}: {name} has shape {a.shape}, expected {shape}")
            if not np.all(np.isfinite(a)):
                raise RobotInputError(f"{self.source}: {name} is not finite")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if n == 0:
            raise RobotInputError(f"{self.source}: the chain has no revolute joint")

    @property
    def n(self) -> int:
        return len(self.joints)

    def with_base(self, base) -> "Chain":
        """The same chain mounted at ``base`` (world <- root link, 4x4)."""
        return Chain(self.joints, self.links, self.origin, self.axis, self.mass, self.com, self.inertia,
                     np.asarray(base, float), self.source)

    def inverse_dynamics(self, q, qd, qdd, gravity=(0.0, 0.0, -9.81)) -> np.ndarray:
        """Joint torques [N m] for joint angles q [rad], rates qd [rad/s] and accelerations qdd
        [rad/s^2], each (n,) or (T, n); same shape out."""
        single = np.ndim(q) == 1
        q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, qd, qdd))
        for name, a in (("q", q), ("qd", qd), ("qdd", qdd)):
            if a.shape[1] != self.n or a.shape != q.shape:
                raise RobotInputError(f"{self.source}: {name} has shape {a.shape}; the chain has {self.n} joints "
                                      f"and q, qd, qdd must have one shape")
        tau = rnea_batch(np.ascontiguousarray(q), np.ascontiguousarray(qd), np.ascontiguousarray(qdd),
                         self.origin, self.axis, self.mass, self.com, self.inertia, self.base,
                         np.asarray(gravity, dtype=float))
        return tau[0] if single else tau

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) (n, n) [kg m^2], column j = inverse dynamics with q'' = e_j, q' = 0, no gravity."""
        q = np.asarray(q, dtype=float).reshape(1, self.n).repeat(self.n, axis=0)
        return rnea_batch(q, np.zeros_like(q), np.eye(self.n), self.origin, self.axis, self.mass, self.com,
                          self.inertia, self.base, np.zeros(3)).T


# --------------------------------------------------------------------------- dynamics
@njit(cache=True)
def rnea_one(q, qd, qdd, origin, axis, mass, com, inertia, base, grav, tau):
    """Inverse dynamics of one sample (see module doc); writes tau (n,)."""
    n = q.shape[0]
    T = base.copy()                 # world <- current link
    w = np.zeros(3)
    al = np.zeros(3)
    acc = -grav.copy()              # acceleration of the current joint origin (base: -g)
    p_prev = base[:3, 3].copy()
    z = np.zeros((n, 3))
    p = np.zeros((n, 3))
    c = np.zeros((n, 3))
    f = np.zeros((n, 3))
    nm = np.zeros((n, 3))
    r = np.zeros(3)
    t1 = np.zeros(3)
    t2 = np.zeros(3)
    Rl = np.zeros((3, 3))
    Iw = np.zeros((3, 3))
    for i in range(n):
        J = T @ origin[i]           # world <- joint i frame at q_i = 0
        for k in range(3):
            z[i, k] = J[k, 0] * axis[i, 0] + J[k, 1] * axis[i, 1] + J[k, 2] * axis[i, 2]
            p[i, k] = J[k, 3]
            r[k] = p[i, k] - p_prev[k]
        # joint origin p_i is a point of link i-1: a_i = a_{i-1} + al x r + w x (w x r)
        _cross(al, r, t1)
        _cross(w, r, t2)
        _cross(w, t2, r)
        for k in range(3):
            acc[k] += t1[k] + r[k]
        # link i turns about z_i: w_i = w + z qd, al_i = al + z qdd + w x z qd
        _cross(w, z[i], t1)
        for k in range(3):
            al[k] += z[i, k] * qdd[i] + t1[k] * qd[i]
            w[k] += z[i, k] * qd[i]
        # link frame: joint frame rotated by q_i about the axis (Rodrigues, in the joint frame)
        ax, ay, az = axis[i, 0], axis[i, 1], axis[i, 2]
        cq, sq = math.cos(q[i]), math.sin(q[i])
        v = 1.0 - cq
        Rl[0, 0] = cq + ax * ax * v
        Rl[0, 1] = ax * ay * v - az * sq
        Rl[0, 2] = ax * az * v + ay * sq
        Rl[1, 0] = ay * ax * v + az * sq
        Rl[1, 1] = cq + ay * ay * v
        Rl[1, 2] = ay * az * v - ax * sq
        Rl[2, 0] = az * ax * v - ay * sq
        Rl[2, 1] = az * ay * v + ax * sq
        Rl[2, 2] = cq + az * az * v
        Tn = J.copy()
        for a in range(3):
            for b in range(3):
                Tn[a, b] = J[a, 0] * Rl[0, b] + J[a, 1] * Rl[1, b] + J[a, 2] * Rl[2, b]
        T = Tn
        # centre of mass and the link's Newton-Euler terms
        for k in range(3):
            r[k] = T[k, 0] * com[i, 0] + T[k, 1] * com[i, 1] + T[k, 2] * com[i, 2]
            c[i, k] = T[k, 3] + r[k]
        _cross(al, r, t1)
        _cross(w, r, t2)
        _cross(w, t2, r)
        for k in range(3):
            f[i, k] = mass[i] * (acc[k] + t1[k] + r[k])
        for a in range(3):
            for b in range(3):
                s = 0.0
                for u in range(3):
                    for vv in range(3):
                        s += T[a, u] * inertia[i, u, vv] * T[b, vv]
                Iw[a, b] = s
        for k in range(3):
            t1[k] = Iw[k, 0] * w[0] + Iw[k, 1] * w[1] + Iw[k, 2] * w[2]
            nm[i, k] = Iw[k, 0] * al[0] + Iw[k, 1] * al[1] + Iw[k, 2] * al[2]
        _cross(w, t1, t2)
        for k in range(3):
            nm[i, k] += t2[k]
            p_prev[k] = p[i, k]
    # backward: force F and moment N about p_i that link i and its successors need
    F = np.zeros(3)
    N = np.zeros(3)
    for i in range(n - 1, -1, -1):
        if i < n - 1:
            for k in range(3):
                r[k] = p[i + 1, k] - p[i, k]
            _cross(r, F, t1)
            for k in range(3):
                N[k] += t1[k]
        for k in range(3):
            r[k] = c[i, k] - p[i, k]
        _cross(r, f[i], t1)
        for k in range(3):
            N[k] += t1[k] + nm[i, k]
            F[k] += f[i, k]
        tau[i] = z[i, 0] * N[0] + z[i, 1] * N[1] + z[i, 2] * N[2]


@njit(parallel=True, cache=True)
def rnea_batch(Q, QD, QDD, origin, axis, mass, com, inertia, base, grav):
    """rnea_one over the rows of (T, n) arrays, in parallel; returns (T, n)."""
    out = np.empty_like(Q)
    for t in prange(Q.shape[0]):
        rnea_one(Q[t], QD[t], QDD[t], origin, axis, mass, com, inertia, base, grav, out[t])
    return out


# --------------------------------------------------------------------------- URDF
def _floats(el, attr: str, default: str, where: str, n: int = 3) -> np.ndarray:
    text = el.get(attr, default) if el is not None else default
    try:
        v = np.array([float(x) for x in text.split()], dtype=float)
    except ValueError:
        raise RobotInputError(f"{where}: {attr}={text!r} is not {n} numbers") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise RobotInputError(f"{where}: {attr}={text!r} must be {n} finite numbers")
    return v


def _origin(el, where: str) -> np.ndarray:
    o = el.find("origin") if el is not None else None
    return _transform(rpy_matrix(_floats(o, "rpy", "0 0 0", where)), _floats(o, "xyz", "0 0 0", where))


def _inertial(link, where: str):
    """(mass, com (3,), inertia about com (3, 3)) of a <link> in its own frame."""
    el = link.find("inertial")
    if el is None:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    m_el = el.find("mass")
    try:
        m = float(m_el.get("value")) if m_el is not None else 0.0
    except (TypeError, ValueError):
        raise RobotInputError(f"{where}: <mass value> is not a number") from None
    if not (m >= 0 and math.isfinite(m)):
        raise RobotInputError(f"{where}: mass = {m!r} kg; must be a finite number >= 0")
    T = _origin(el, where)
    i_el = el.find("inertia")
    vals = {}
    for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
        try:
            vals[k] = float(i_el.get(k, "0")) if i_el is not None else 0.0
        except ValueError:
            raise RobotInputError(f"{where}: <inertia {k}> is not a number") from None
    I = np.array([[vals["ixx"], vals["ixy"], vals["ixz"]], [vals["ixy"], vals["iyy"], vals["iyz"]],
                  [vals["ixz"], vals["iyz"], vals["izz"]]])
    R = T[:3, :3]
    return m, T[:3, 3].copy(), R @ I @ R.T


def _lump(parts):
    """One rigid body of several (mass, com, inertia about com), all in one frame."""
    m = sum(p[0] for p in parts)
    if m <= 0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    c = sum(p[0] * p[1] for p in parts) / m
    I = np.zeros((3, 3))
    for mi, ci, Ii in parts:
        d = ci - c
        I += Ii + mi * (d @ d * np.eye(3) - np.outer(d, d))
    return m, c, I


def load_urdf(source: str | Path, tip_link: str | None = None, base=None) -> Chain:
    """The serial chain of a URDF file (or URDF text starting with '<'), from its root link to
    ``tip_link`` (default: the end of the chain).  What hangs beyond ``tip_link`` (a gripper's
    fingers, say) is a rigid load on it, every joint there held at 0.  Raises RobotInputError
    naming the joint or link when the robot is not a serial chain of revolute joints."""
    text = str(source)
    is_text = text.lstrip().startswith("<")
    where = "text" if is_text else str(source)
    if not is_text:
        try:
            text = Path(source).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise RobotInputError(f"URDF {where}: cannot read it ({e})") from None
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise RobotInputError(f"URDF {where}: not valid XML ({e})") from None
    if root.tag != "robot":
        raise RobotInputError(f"URDF {where}: the root element is <{root.tag}>, expected <robot>")
    links = {l.get("name"): l for l in root.findall("link")}
    children: dict[str, list] = {}
    parents = {}
    for j in root.findall("joint"):
        name, kind = j.get("name"), j.get("type")
        p, c = j.find("parent"), j.find("child")
        if p is None or c is None:
            raise RobotInputError(f"URDF {where}: joint {name!r} lacks <parent> or <child>")
        pl, cl = p.get("link"), c.get("link")
        for ln in (pl, cl):
            if ln not in links:
                raise RobotInputError(f"URDF {where}: joint {name!r} names link {ln!r}, which is not defined")
        if cl in parents:
            raise RobotInputError(f"URDF {where}: link {cl!r} is the child of two joints")
        parents[cl] = name
        children.setdefault(pl, []).append(j)
    roots = [ln for ln in links if ln not in parents]
    if len(roots) != 1:
        raise RobotInputError(f"URDF {where}: expected one root link, found {len(roots)} ({', '.join(roots)})")
    if tip_link is not None and tip_link not in links:
        raise RobotInputError(f"URDF {where}: tip_link {tip_link!r} is not a link of this robot")

    joints, link_names, origins, axes, inertials = [], [], [], [], []
    link = roots[0]  # the current moving link (the root link first)
    while True:
        # lump the current link and its fixed-joint descendants; find the next moving joint
        nxt = None
        stack = [(link, np.eye(4), link == tip_link)]
        parts = []
        while stack:
            ln, T, locked = stack.pop()
            m, c, I = _inertial(links[ln], f"URDF {where}: link {ln!r}")
            R = T[:3, :3]
            parts.append((m, R @ c + T[:3, 3], R @ I @ R.T))
            for j in children.get(ln, []):
                kind, jn = j.get("type"), j.get("name")
                cl = j.find("child").get("link")
                if locked:  # beyond the tip every joint is held at 0: a rigid load on the tip link
                    stack.append((cl, T @ _origin(j, f"URDF {where}: joint {jn!r}"), True))
                    continue
                if kind in REFUSED:
                    raise RobotInputError(f"URDF {where}: joint {jn!r} is {kind}; only revolute, continuous and "
                                          "fixed joints are supported (a serial revolute chain; give tip_link to "
                                          "stop before it)")
                Tj = T @ _origin(j, f"URDF {where}: joint {jn!r}")
                if kind == "fixed":
                    stack.append((cl, Tj, cl == tip_link))
                elif kind in MOVING:
                    if nxt is not None:
                        raise RobotInputError(f"URDF {where}: not a serial chain: link {link!r} carries two "
                                              f"moving branches (joints {nxt[0].get('name')!r} and {jn!r}); "
                                              "give tip_link to choose one")
                    nxt = (j, Tj)
                else:
                    raise RobotInputError(f"URDF {where}: joint {jn!r} has unknown type {kind!r}")
        if joints:
            inertials.append(_lump(parts))
        if nxt is None:
            break
        j, Tj = nxt
        jn = j.get("name")
        a = _floats(j.find("axis"), "xyz", "1 0 0", f"URDF {where}: joint {jn!r} axis")
        na = float(np.linalg.norm(a))
        if na < 1e-12:
            raise RobotInputError(f"URDF {where}: joint {jn!r} has a zero axis")
        joints.append(jn)
        link = j.find("child").get("link")
        link_names.append(link)
        origins.append(Tj)
        axes.append(a / na)
    if not joints:
        raise RobotInputError(f"URDF {where}: no revolute or continuous joint between the root link "
                              f"{roots[0]!r} and the tip")
    m, c, I = (np.array([x[k] for x in inertials]) for k in range(3))
    return Chain(tuple(joints), tuple(link_names), np.array(origins), np.array(axes), m, c, I,
                 np.eye(4) if base is None else np.asarray(base, float), f"URDF {where}")


# --------------------------------------------------------------------------- inertial parameters
#: order of a body's ten inertial parameters pi: mass, first moment h = m c, inertia about the frame origin
INERTIAL_NAMES = ("m", "hx", "hy", "hz", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz")
_SYM = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def _sym(v) -> np.ndarray:
    I = np.zeros((3, 3))
    for k, (a, b) in enumerate(_SYM):
        I[a, b] = I[b, a] = v[k]
    return I


def inertial_vector(m, c, I_com) -> np.ndarray:
    """pi (10,) of a body of mass m [kg], centre c (3,) [m] and inertia about it I_com (3, 3)
    [kg m^2], all in one frame: (m, m c, I_o) with I_o = I_com + m (c.c 1 - c c^T) about the origin.
    Inverse dynamics is linear in pi (Atkeson, An & Hollerbach 1986)."""
    c = np.asarray(c, float)
    Io = np.asarray(I_com, float) + m * (c @ c * np.eye(3) - np.outer(c, c))
    return np.concatenate([[m], m * c, [Io[a, b] for a, b in _SYM]])


def inertial_from_vector(pi):
    """(m, c, I_com) of pi (see inertial_vector); m must not be 0."""
    pi = np.asarray(pi, float)
    m = float(pi[0])
    c = pi[1:4] / m
    return m, c, _sym(pi[4:]) - m * (c @ c * np.eye(3) - np.outer(c, c))


def transform_inertial(pi, R, t) -> np.ndarray:
    """pi given in frame B -> the same body's pi in frame A, where x_A = R x_B + t.  Linear in pi
    (so it maps parameter corrections too): h_A = R h_B + m t; about A's origin
    I_A = R I_B R^T + m (t.t 1 - t t^T) + 2 (h'.t) 1 - h' t^T - t h'^T with h' = R h_B."""
    pi = np.asarray(pi, float)
    R, t = np.asarray(R, float), np.asarray(t, float)
    m, hb = pi[0], R @ pi[1:4]
    I = R @ _sym(pi[4:]) @ R.T + m * (t @ t * np.eye(3) - np.outer(t, t)) + 2 * (hb @ t) * np.eye(3) \
        - np.outer(hb, t) - np.outer(t, hb)
    return np.concatenate([[m], hb + m * t, [I[a, b] for a, b in _SYM]])


def physically_consistent(pi, tol: float = 1e-9) -> str | None:
    """None when pi is a real rigid body (m > 0, inertia about the centre positive definite and its
    principal moments obeying the triangle inequality), else the reason in words."""
    if not pi[0] > 0:
        return f"mass {pi[0]:.4g} kg is not positive"
    _, _, I = inertial_from_vector(pi)
    ev = np.linalg.eigvalsh(0.5 * (I + I.T))
    scale = max(1e-12, float(np.abs(ev).max()))
    if ev[0] < -tol * scale:
        return f"inertia about the centre of mass not positive (principal moments {', '.join(f'{e:.4g}' for e in ev)})"
    if ev[0] + ev[1] < ev[2] * (1 - 1e-9) - tol * scale:
        return f"principal moments {', '.join(f'{e:.4g}' for e in ev)} break the triangle inequality"
    return None


def chain_parameters(chain: Chain) -> np.ndarray:
    """(n, 10): every link's pi in its own link frame."""
    return np.array([inertial_vector(chain.mass[i], chain.com[i], chain.inertia[i]) for i in range(chain.n)])


def with_parameters(chain: Chain, pis) -> Chain:
    """The chain with its links' inertial parameters replaced by ``pis`` (n, 10), link frames; raises
    RobotInputError naming the link when a body is not physically consistent."""
    mass, com, inertia = np.zeros(chain.n), np.zeros((chain.n, 3)), np.zeros((chain.n, 3, 3))
    for i, pi in enumerate(np.asarray(pis, float)):
        why = physically_consistent(pi)
        if why is not None:
            raise RobotInputError(f"{chain.source}: link {chain.links[i]!r}: {why}")
        mass[i], com[i], inertia[i] = inertial_from_vector(pi)
    return Chain(chain.joints, chain.links, chain.origin, chain.axis, mass, com, inertia, chain.base, chain.source)


def regressor(chain: Chain, q, qd, qdd, gravity=(0.0, 0.0, -9.81)) -> np.ndarray:
    """Y (T, n, 10 n) with inverse_dynamics(q, qd, qdd) = Y @ pi, pi the links' parameters stacked
    (chain_parameters(chain).ravel(), link frames).  Exact, from the RNEA itself: per link ten probe
    bodies of known pi (a unit mass at the origin and at each unit axis, and with each unit inertia),
    their torques T = Y_i P solved for Y_i (torque is linear in pi)."""
    q = np.atleast_2d(np.asarray(q, float))
    n = chain.n
    E = np.eye(3)
    probes = [(1.0, np.zeros(3), np.zeros((3, 3)))] + [(1.0, E[k], np.zeros((3, 3))) for k in range(3)] + \
             [(1.0, np.zeros(3), _sym(np.eye(6)[k])) for k in range(6)]
    P = np.array([inertial_vector(*p) for p in probes]).T      # (10, 10): columns the probes' pi
    Pinv = np.linalg.inv(P)
    Y = np.zeros(q.shape + (10 * n,))
    for i in range(n):
        T = []
        for m, c, I in probes:
            mass, com, inertia = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3, 3))
            mass[i], com[i], inertia[i] = m, c, I
            ch = Chain(chain.joints, chain.links, chain.origin, chain.axis, mass, com, inertia, chain.base,
                       chain.source)
            T.append(ch.inverse_dynamics(q, qd, qdd, gravity))
        Y[:, :, 10 * i:10 * i + 10] = np.stack(T, axis=2) @ Pinv
    return Y


def base_parameters(chain: Chain, gravity=(0.0, 0.0, -9.81), samples: int = 120, seed: int = 0):
    """The identifiable (base) combinations of the links' inertial parameters: a regressor of random
    postures, rates and accelerations, QR with column pivoting (Gautier 1990).  Returns (cols (r,)
    indices of the independent parameters, beta (r, 10 n)) with Y @ pi = Y[:, cols] @ (beta @ pi)
    for every motion: pi_B = beta @ pi are the base parameters."""
    from scipy.linalg import qr
    rng = np.random.default_rng(seed)
    n = chain.n
    q = rng.uniform(-math.pi, math.pi, (samples, n))
    W = regressor(chain, q, rng.uniform(-2, 2, (samples, n)), rng.uniform(-5, 5, (samples, n)), gravity)
    W = W.reshape(-1, 10 * n)
    norm = np.linalg.norm(W, axis=0)
    _, Rm, piv = qr(W / np.maximum(norm, 1e-300) * (norm > 1e-9 * norm.max()), mode="economic", pivoting=True)
    d = np.abs(np.diag(Rm))
    r = int(np.sum(d > 1e-8 * d[0]))
    cols = piv[:r]
    # dependent columns as combinations of the base columns, in the unscaled regressor
    beta, *_ = np.linalg.lstsq(W[:, cols], W, rcond=None)
    beta[np.abs(beta) < 1e-10] = 0.0
    return np.asarray(cols), beta
