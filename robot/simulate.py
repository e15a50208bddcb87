"""Time integration of the servo-driven arm under a held powder wrench: RobotSim.

State x (25,): q, q' (link), theta_m, theta_m' (motor side, link units; used with
joint_elasticity, else equal to q, q'), W (interface work).  Plus the cascade's integrator
(6,) and the sensor-history ring buffer.  Each internal step (<= internal_step_s) samples
the servo once (torque held, as a digital drive) and advances the plant by classical RK4
with the wrench held; the interface work W' = F.v + T.w (twist of M from the same state)
is integrated as part of the state.  All of it runs in numba kernels.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from robomould.robot.drives import EXTRA_PHYSICS, Drive, balancer_torque, friction_torque
from robomould.robot.dynamics import fd_kernel, rnea_kernel
from robomould.robot.errors import RobotInputError
from robomould.robot.kinematics import fk_kernel, jacobian_kernel, jdqd_kernel, mould_origin_kernel, rot_to_quat
from robomould.robot.motion import motion_ref

__all__ = ["RobotSim", "SimOptions", "RobotState"]

NX = 25
F_ELASTIC, F_FRICTION, F_BALANCER, F_DELAY, F_GAIN, F_ROTOR = 0, 1, 2, 3, 4, 5


@dataclass(frozen=True)
class SimOptions:
    """internal_step_s: largest integrator step (s); extra_physics: names from EXTRA_PHYSICS;
    sensor_delay_s: delay with 'sensor_delay' (s)."""

    internal_step_s: float = 5e-4
    extra_physics: tuple = ()
    sensor_delay_s: float = 0.002
    stribeck_Nm: tuple = ()                # per joint, with joint_friction (empty: none)
    stribeck_velocity_rad_s: tuple = ()    # per joint (empty: 0.2 rad/s)

    def __post_init__(self):
        object.__setattr__(self, "extra_physics", tuple(self.extra_physics))
        for name in ("stribeck_Nm", "stribeck_velocity_rad_s"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) not in (0, 6):
                raise RobotInputError(f"robot.{name}: {len(v)} values; expected 6 (one per joint) or none")
            object.__setattr__(self, name, v)
        for name in self.extra_physics:
            if name not in EXTRA_PHYSICS:
                raise RobotInputError(f"robot.extra_physics: unknown option {name!r}, allowed "
                                      f"{', '.join(EXTRA_PHYSICS)}")
        if not (1e-6 <= self.internal_step_s <= 1e-2):
            raise RobotInputError(f"robot.internal_step_s = {self.internal_step_s!r} s: allowed [1e-06, 0.01]")
        if not (0.0 <= self.sensor_delay_s <= 0.1):
            raise RobotInputError(f"robot.sensor_delay_s = {self.sensor_delay_s!r} s: allowed [0, 0.1]")
        if "rotor_inertia" in self.extra_physics and "joint_elasticity" in self.extra_physics:
            raise RobotInputError("robot.extra_physics: rotor_inertia (rigid rotor) and joint_elasticity (rotor "
                                  "behind the gear spring) model the same rotor; choose one")


@dataclass
class RobotState:
    """Mutable state arrays of a RobotSim (see module doc)."""

    t: float
    x: np.ndarray
    zi: np.ndarray
    hist_t: np.ndarray
    hist_y: np.ndarray
    hinfo: np.ndarray
    wrench: np.ndarray


# --- kernels -----------------------------------------------------------------------------

@njit(cache=True)
def _stribeck(ep, v, fr):
    """Adds the Stribeck term tau_s exp(-(v/v_st)^2) tanh(v/v_s) of each joint to fr."""
    for i in range(6):
        if ep[7, i] != 0.0:
            fr[i] += ep[7, i] * math.exp(-(v[i] / ep[8, i]) ** 2) * math.tanh(v[i] / ep[5, 0])


@njit(cache=True)
def _rhs(x, tau_m, wrench, flags, dh, mass, com, inertia, grav, off, ep, dx):
    """dx/dt of the plant with the drive torque tau_m and the wrench held.
    ep rows: 0 K, 1 D, 2 Jm, 3 coulomb, 4 viscous, 5 [v_s, b, r, F0, k, 0], 6 drive gain,
    7 Stribeck excess, 8 Stribeck velocity."""
    R = np.empty((7, 3, 3))
    p = np.empty((7, 3))
    q = x[0:6]
    qd = x[6:12]
    tl = np.empty(6)
    fr = np.zeros(6)
    ts = np.zeros(6)
    if flags[F_ELASTIC]:
        for i in range(6):
            ts[i] = ep[0, i] * (x[12 + i] - q[i]) + ep[1, i] * (x[18 + i] - qd[i])
            tl[i] = ts[i]
    else:
        if flags[F_FRICTION]:
            friction_torque(ep[3], ep[4], ep[5, 0], qd, fr)
            _stribeck(ep, qd, fr)
        for i in range(6):
            tl[i] = tau_m[i] - fr[i]
    if flags[F_BALANCER]:
        tl[1] += balancer_torque(ep[5, 1:5], q[1])
    fk_kernel(dh, q, R, p)
    qdd = np.empty(6)
    jadd = np.zeros(6)
    if flags[F_ROTOR]:
        for i in range(6):
            jadd[i] = ep[2, i]
    fd_kernel(R, p, mass, com, inertia, grav, off, qd, tl, wrench, jadd, qdd)
    for i in range(6):
        dx[i] = qd[i]
        dx[6 + i] = qdd[i]
    if flags[F_ELASTIC]:
        if flags[F_FRICTION]:
            friction_torque(ep[3], ep[4], ep[5, 0], x[18:24], fr)
            _stribeck(ep, x[18:24], fr)
        for i in range(6):
            dx[12 + i] = x[18 + i]
            dx[18 + i] = (tau_m[i] - fr[i] - ts[i]) / ep[2, i]
    else:
        for i in range(12, 24):
            dx[i] = 0.0
    pm = np.empty(3)
    mould_origin_kernel(R, p, off, pm)
    J = np.empty((6, 6))
    jacobian_kernel(R, p, pm, J)
    pw = 0.0
    for r in range(6):
        v = 0.0
        for c in range(6):
            v += J[r, c] * qd[c]
        pw += wrench[r] * v
    dx[24] = pw


@njit(cache=True)
def _measure(t, x, flags, delay, hist_t, hist_y, hinfo, y):
    """What the servo sees at t: (position, velocity) of the motor side (link side when rigid),
    delayed by `delay` with linear interpolation in the history (newest = current state)."""
    src = 12 if flags[F_ELASTIC] else 0
    for i in range(6):
        y[i] = x[src + i]
        y[6 + i] = x[src + 6 + i]
    if not flags[F_DELAY] or delay <= 0.0:
        return
    target = t - delay
    cap = hist_t.shape[0]
    head = hinfo[0]
    count = hinfo[1]
    t_new = t
    idx = head
    for n in range(count):
        ts = hist_t[idx]
        if ts <= target:
            if t_new - ts > 0.0:
                wgt = (target - ts) / (t_new - ts)
            else:
                wgt = 0.0
            for i in range(12):
                y[i] = (1.0 - wgt) * hist_y[idx, i] + wgt * y[i]
            return
        for i in range(12):
            y[i] = hist_y[idx, i]
        t_new = ts
        idx = (idx - 1) % cap
    # history shorter than the delay: the oldest sample (already in y)


@njit(cache=True)
def _store(t, x, flags, min_gap, hist_t, hist_y, hinfo):
    if not flags[F_DELAY]:
        return
    cap = hist_t.shape[0]
    if hinfo[1] > 0 and t - hist_t[hinfo[0]] < min_gap:
        return
    head = (hinfo[0] + 1) % cap
    hinfo[0] = head
    if hinfo[1] < cap:
        hinfo[1] += 1
    hist_t[head] = t
    src = 12 if flags[F_ELASTIC] else 0
    for i in range(12):
        hist_y[head, i] = x[src + i]


@njit(cache=True)
def _control(t, x, zi, flags, delay, hist_t, hist_y, hinfo, mp, dkind, gains,
             dh, mass, com, inertia, grav, off, tau, ev):
    """Servo torque at t (held over the next internal step) and the cascade's velocity error."""
    y = np.empty(12)
    _measure(t, x, flags, delay, hist_t, hist_y, hinfo, y)
    qr = np.empty(6)
    qdr = np.empty(6)
    qddr = np.empty(6)
    motion_ref(mp, t, qr, qdr, qddr)
    for i in range(6):
        ev[i] = 0.0
        tau[i] = 0.0
    if dkind == 0:
        return
    R = np.empty((7, 3, 3))
    p = np.empty((7, 3))
    fk_kernel(dh, qr, R, p)
    ff = np.empty(6)
    rnea_kernel(R, p, mass, com, inertia, grav, off, qdr, qddr, np.zeros(6), True, ff)
    if dkind == 1:
        for i in range(6):
            tau[i] = ff[i] + gains[0, i] * (qr[i] - y[i]) + gains[1, i] * (qdr[i] - y[6 + i])
    else:
        for i in range(6):
            e = qdr[i] + gains[2, i] * (qr[i] - y[i]) - y[6 + i]
            ev[i] = e
            tau[i] = ff[i] + gains[1, i] * e + gains[3, i] * zi[i]


@njit(cache=True)
def _advance(t0, h, nsub, wrench, x, zi, hist_t, hist_y, hinfo, delay, min_gap, mp, dkind, gains, flags,
             dh, mass, com, inertia, grav, off, ep):
    hs = h / nsub
    tau = np.empty(6)
    ev = np.empty(6)
    k1 = np.empty(NX)
    k2 = np.empty(NX)
    k3 = np.empty(NX)
    k4 = np.empty(NX)
    xs = np.empty(NX)
    for k in range(nsub):
        tk = t0 + k * hs
        _control(tk, x, zi, flags, delay, hist_t, hist_y, hinfo, mp, dkind, gains,
                 dh, mass, com, inertia, grav, off, tau, ev)
        _rhs(x, tau, wrench, flags, dh, mass, com, inertia, grav, off, ep, k1)
        for i in range(NX):
            xs[i] = x[i] + 0.5 * hs * k1[i]
        _rhs(xs, tau, wrench, flags, dh, mass, com, inertia, grav, off, ep, k2)
        for i in range(NX):
            xs[i] = x[i] + 0.5 * hs * k2[i]
        _rhs(xs, tau, wrench, flags, dh, mass, com, inertia, grav, off, ep, k3)
        for i in range(NX):
            xs[i] = x[i] + hs * k3[i]
        _rhs(xs, tau, wrench, flags, dh, mass, com, inertia, grav, off, ep, k4)
        for i in range(NX):
            x[i] += hs / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if dkind == 2:
            for i in range(6):
                zi[i] += ev[i] * hs
        _store(t0 + (k + 1) * hs, x, flags, min_gap, hist_t, hist_y, hinfo)


@njit(cache=True)
def _outputs(t, x, zi, hist_t, hist_y, hinfo, delay, mp, dkind, gains, flags,
             dh, mass, com, inertia, grav, off, ep, wrench, tau, qdd, pos, quat, twist, acc, ysens):
    ev = np.empty(6)
    _control(t, x, zi, flags, delay, hist_t, hist_y, hinfo, mp, dkind, gains,
             dh, mass, com, inertia, grav, off, tau, ev)
    _measure(t, x, flags, delay, hist_t, hist_y, hinfo, ysens)
    dx = np.empty(NX)
    _rhs(x, tau, wrench, flags, dh, mass, com, inertia, grav, off, ep, dx)
    if flags[F_GAIN]:
        for i in range(6):
            tau[i] *= ep[6, i]
    for i in range(6):
        qdd[i] = dx[6 + i]
    R = np.empty((7, 3, 3))
    p = np.empty((7, 3))
    fk_kernel(dh, x[0:6], R, p)
    mould_origin_kernel(R, p, off, pos)
    rot_to_quat(R[6], quat)
    J = np.empty((6, 6))
    jacobian_kernel(R, p, pos, J)
    jd = np.empty(6)
    jdqd_kernel(R, p, pos, x[6:12], jd)
    for r in range(6):
        v = 0.0
        a = 0.0
        for c in range(6):
            v += J[r, c] * x[6 + c]
            a += J[r, c] * qdd[c]
        twist[r] = v
        acc[r] = a + jd[r]


# --- the simulator -------------------------------------------------------------------------

class RobotSim:
    """Servo-driven robot carrying the mould, stepped by a master under a held powder wrench.

    RobotSim(model, motion, drive, options): motion has params()/check(model)/reference(t)
    (RockRoll or HoldMotion), drive a Drive, options a SimOptions.  The interface (reset,
    do_step, outputs, get_state, set_state) is what the robot FMU wraps.
    """

    def __init__(self, model, motion, drive: Drive | None = None, options: SimOptions | None = None):
        self.model = model
        self.motion = motion
        self.drive = drive if drive is not None else Drive()
        self.options = options if options is not None else SimOptions()
        motion.check(model)
        ex = self.options.extra_physics
        self._flags = np.array([int(n in ex) for n in ("joint_elasticity", "joint_friction", "gravity_balancer",
                                                       "sensor_delay", "drive_gain", "rotor_inertia")],
                               dtype=np.int64)
        self.elastic = bool(self._flags[F_ELASTIC])
        self._mp = motion.params()
        # the rotor inertia the servo moves (behind the spring or rigidly) is in its loop gains
        self._gains = self.drive.gains(model, np.asarray(motion.home, dtype=float),
                                       elastic=self.elastic or bool(self._flags[F_ROTOR]))
        ep = np.zeros((9, 6))
        ep[0] = model.gear_stiffness
        ep[1] = model.gear_damping
        ep[2] = model.motor_inertia
        ep[3] = model.coulomb
        ep[4] = model.viscous
        ep[5, 0] = model.coulomb_smoothing
        ep[5, 1:5] = model.balancer
        ep[6] = model.drive_gain
        ep[7] = self.options.stribeck_Nm or np.zeros(6)
        ep[8] = self.options.stribeck_velocity_rad_s or np.full(6, 0.2)
        self._ep = ep
        self._delay = float(self.options.sensor_delay_s) if self._flags[F_DELAY] else 0.0
        self._min_gap = 0.5 * self.options.internal_step_s
        cap = int(math.ceil(self._delay / self._min_gap)) + 4 if self._flags[F_DELAY] else 1
        self._cap = cap
        self._m = (model.dh, model.mass, model.com, model.inertia, model.gravity, float(model.flange_offset_m))
        self.reset(0.0)

    # -- state --------------------------------------------------------------------------
    def reset(self, t0: float = 0.0) -> None:
        """Put the robot on its reference at t0 (with joint elasticity: motor on the reference,
        link deflected by the gear torque that carries it)."""
        from robomould.robot.dynamics import inverse_dynamics
        q, qd, qdd = self.motion.reference(t0)
        x = np.zeros(NX)
        ql = q.copy()
        if self.elastic:
            for _ in range(8):
                ts = inverse_dynamics(self.model, ql, qd, qdd)
                if self._flags[F_BALANCER]:
                    ts[1] -= balancer_torque(self._ep[5, 1:5], ql[1])
                ql = q - ts / self.model.gear_stiffness
        x[0:6], x[6:12], x[12:18], x[18:24] = ql, qd, q, qd
        self.t = float(t0)
        self.x = x
        self.zi = np.zeros(6)
        self.hist_t = np.zeros(self._cap)
        self.hist_y = np.zeros((self._cap, 12))
        self.hinfo = np.zeros(2, dtype=np.int64)
        if self._flags[F_DELAY]:
            n = self._cap
            for k in range(n):   # the robot was on its reference before t0
                tk = t0 - (n - 1 - k) * self._min_gap
                qk, qdk, _ = self.motion.reference(tk)
                self.hist_t[k] = tk
                self.hist_y[k, :6] = qk
                self.hist_y[k, 6:] = qdk
            self.hinfo[:] = (n - 1, n)
        self.wrench = np.zeros(6)
        self._out = None

    def do_step(self, t: float, h: float, wrench) -> None:
        """Integrate [t, t+h] with the 6-vector wrench (F, T about M's origin, world axes) held."""
        w = np.asarray(wrench, dtype=float)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise RobotInputError(f"powder wrench = {wrench!r}: expected 6 finite numbers (N, N m)")
        if not (h > 0 and math.isfinite(h)):
            raise RobotInputError(f"robot step h = {h!r} s: must be > 0")
        self.wrench = w.copy()
        nsub = max(1, int(math.ceil(h / self.options.internal_step_s - 1e-9)))
        dh, mass, com, inertia, grav, off = self._m
        _advance(float(t), float(h), nsub, self.wrench, self.x, self.zi, self.hist_t, self.hist_y, self.hinfo,
                 self._delay, self._min_gap, self._mp, self.drive.code, self._gains, self._flags,
                 dh, mass, com, inertia, grav, off, self._ep)
        self.t = float(t) + float(h)
        self._out = None
        if not np.all(np.isfinite(self.x)):
            raise FloatingPointError(f"robot state not finite at t = {self.t:g} s (step {h:g} s)")

    def set_wrench(self, wrench) -> None:
        """Hold a new wrench without stepping (what outputs()' q'' uses until the next do_step)."""
        w = np.asarray(wrench, dtype=float)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise RobotInputError(f"powder wrench = {wrench!r}: expected 6 finite numbers (N, N m)")
        self.wrench = w.copy()
        self._out = None

    def outputs(self) -> dict:
        """Mould pose/twist/acceleration and joint q, q', q'', tau at the current time.

        tau: drive (motor-side) torque the servo applies from now on, as recorded (x drive_gain
        with 'drive_gain'); q'' the resulting link acceleration with the held wrench (so
        M q'' + c + g = tau + J^T w when rigid).  q_sensor, qd_sensor: what the servo measures
        (motor side with elasticity, delayed with sensor_delay): the controller's recorded q.
        """
        if self._out is None:
            tau, qdd, pos, quat, tw, acc = (np.empty(6), np.empty(6), np.empty(3), np.empty(4), np.empty(6),
                                            np.empty(6))
            ysens = np.empty(12)
            dh, mass, com, inertia, grav, off = self._m
            _outputs(self.t, self.x, self.zi, self.hist_t, self.hist_y, self.hinfo, self._delay, self._mp,
                     self.drive.code, self._gains, self._flags, dh, mass, com, inertia, grav, off, self._ep,
                     self.wrench, tau, qdd, pos, quat, tw, acc, ysens)
            self._out = {
                "mould_position": pos, "mould_quaternion": quat, "mould_twist": tw, "mould_acceleration": acc,
                "q": self.x[0:6].copy(), "qd": self.x[6:12].copy(), "qdd": qdd, "tau": tau,
                "interface_work": float(self.x[24]), "q_sensor": ysens[:6].copy(), "qd_sensor": ysens[6:].copy(),
            }
        return {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self._out.items()}

    def motor_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Motor-side position and velocity (link units); equal to q, q' without elasticity."""
        return self.x[12:18].copy(), self.x[18:24].copy()

    def get_state(self) -> dict:
        """Deep copy of everything that determines the future (bit-identical round trip)."""
        return {"t": float(self.t), "x": self.x.copy(), "zi": self.zi.copy(), "hist_t": self.hist_t.copy(),
                "hist_y": self.hist_y.copy(), "hinfo": self.hinfo.copy(), "wrench": self.wrench.copy()}

    def set_state(self, state: dict) -> None:
        s = copy.deepcopy(state)
        if s["x"].shape != (NX,) or s["hist_t"].shape != self.hist_t.shape:
            raise RobotInputError("robot state: does not belong to this RobotSim (array shapes differ)")
        self.t = float(s["t"])
        self.x = np.array(s["x"], dtype=float)
        self.zi = np.array(s["zi"], dtype=float)
        self.hist_t = np.array(s["hist_t"], dtype=float)
        self.hist_y = np.array(s["hist_y"], dtype=float)
        self.hinfo = np.array(s["hinfo"], dtype=np.int64)
        self.wrench = np.array(s["wrench"], dtype=float)
        self._out = None

    def state(self) -> RobotState:
        """The state arrays as a RobotState (views, not copies)."""
        return RobotState(self.t, self.x, self.zi, self.hist_t, self.hist_y, self.hinfo, self.wrench)
