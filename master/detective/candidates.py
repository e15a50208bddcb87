"""Candidate effects: what physics the nominal model may have left out (one class each + a registry line).

Each candidate adds a torque ``contribution(ctx, x)`` (Nd, n) [N m] to the nominal rigid model at
the analysis samples, for parameter values ``x`` (their scenario keys, or for ``--urdf`` the
parameter file's names, docs/detective.md); the value ``Param.off`` gives no contribution.  Linear
candidates also give their regressor (the contribution's Jacobian is then constant); the others
are fitted by bounded nonlinear least squares with re-evaluation of their model (finite-difference
Jacobian).  Only the joints a recording moves get friction and rotor parameters: a joint at rest
shows none of them.  Effect names are the contract (``robot.extra_physics``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robomould.robot.chain import Chain

__all__ = ["Param", "Context", "Candidate", "CANDIDATES", "EXTENSIONS", "candidate", "lookup"]


@dataclass(frozen=True)
class Param:
    """One fitted number: key (scenario key / parameter name), index into a per-joint list or None,
    bounds [lo, hi], ``off`` (no effect), ``scale`` (typical magnitude, for steps and reports)."""

    key: str
    index: int | None
    lo: float
    hi: float
    off: float
    scale: float
    inverse: bool = False   # the fitted number is 1 / the key's value (a compliance for a stiffness key)

    @property
    def label(self) -> str:
        return self.key if self.index is None else f"{self.key}[J{self.index + 1}]"


class Context:
    """What candidates see: plant, conditioned data, the motion (q, qd, qdd) on the evaluation grid
    (data.ev), the recorded torque ``tau`` at the analysis samples, and there the smoothed nominal
    rigid torque ``tau_rigid`` and the nominal model's ``tau_nominal`` (rigid + effects already on).
    Every contribution is a model torque on the evaluation grid passed through ``data.smooth``: the
    filter the recorded torque went through (stages.py)."""

    def __init__(self, plant, data):
        self.plant, self.data = plant, data
        self.cache: dict = {}
        ev = data.ev
        self.q, self.qd, self.qdd = data.q[ev], data.qd[ev], data.qdd[ev]
        self.tau = data.at("tau")
        self.rigid_ev = plant.rigid_torque(self.q, self.qd, self.qdd)
        if plant.external is not None:   # loads beyond the chain (the powder wrench of --run)
            self.rigid_ev = self.rigid_ev + plant.external(data.t[ev], self.q)
        self.tau_rigid = data.smooth(self.rigid_ev)
        self.moving = np.sqrt(np.mean(self.qd ** 2, axis=0)) > 1e-3
        self.nominal_extension = "joint_friction" in plant.on and \
            any(v > 0 for v in plant.values.get(plant.key("stribeck_Nm"), []))
        # tau_true: what the arm needs; tau_nominal: what the nominal model says is recorded (x gain)
        self.tau_true = self.tau_rigid.copy()
        for name in sorted(plant.on - {"drive_gain"}):
            c = CANDIDATES.get(name)
            if name == "joint_friction" and self.nominal_extension:
                c = EXTENSIONS["joint_friction"]
            if c is not None and c.applicable(self) is None:
                self.tau_true += c.contribution(self, self.x_nominal(c))
        self.tau_nominal = self.tau_true.copy()
        if "drive_gain" in plant.on:
            c = CANDIDATES["drive_gain"]
            self.tau_nominal += c.contribution(self, self.x_nominal(c))

    def value(self, p: Param) -> float:
        v = self.plant.values.get(p.key)
        if v is None:
            return p.off
        v = float(v if p.index is None else v[p.index])
        return 1.0 / v if p.inverse else v

    def x_nominal(self, cand) -> np.ndarray:
        """The candidate's parameters as the nominal model has them (``off`` where it is switched off)."""
        on = cand.effect in self.plant.on or cand.always_on
        return np.array([self.value(p) if on else p.off for p in cand.params(self)])


class Candidate:
    """Base class: name, doc, ``linear``; subclasses give params, contribution (and regressor)."""

    name = ""
    doc = ""
    linear = True
    always_on = False   # in-model quantities (payload): their nominal values always act
    channel = False     # a property of the recording channel, not of the robot: never in improved.toml
    subsumes: tuple = ()   # candidates this one contains (a set never holds both)

    @property
    def effect(self) -> str:
        """The robot.extra_physics name of the effect (an extension shares its base's)."""
        return self.name

    def applicable(self, ctx) -> str | None:
        return None

    def params(self, ctx) -> list[Param]:
        raise NotImplementedError

    def regressor(self, ctx) -> tuple[np.ndarray, np.ndarray]:
        """(Phi (Nd, n, k), phi0 (Nd, n)): contribution = Phi x + phi0 (linear candidates)."""
        raise NotImplementedError

    def cached_regressor(self, ctx):
        """regressor(ctx), computed once per context (it depends on the recording only)."""
        key = ("regressor", self.name)
        if key not in ctx.cache:
            ctx.cache[key] = self.regressor(ctx)
        return ctx.cache[key]

    def contribution(self, ctx, x) -> np.ndarray:
        Phi, phi0 = self.cached_regressor(ctx)
        return Phi @ np.asarray(x, float) + phi0

    def jacobian(self, ctx, x) -> np.ndarray:
        if self.linear:
            return self.cached_regressor(ctx)[0]
        x = np.asarray(x, float)
        out = []
        for i, p in enumerate(self.params(ctx)):
            h = 1e-4 * max(abs(x[i]), p.scale)
            xp, xm = x.copy(), x.copy()
            xp[i] += h
            xm[i] -= h
            out.append((self.contribution(ctx, xp) - self.contribution(ctx, xm)) / (2 * h))
        return np.stack(out, axis=2)

    def initial(self, ctx, target) -> np.ndarray:
        """A start for the fit (default: the nominal values) given the torque it should explain."""
        return ctx.x_nominal(self)

    def joints_of(self, ctx) -> list[int]:
        return sorted({p.index for p in self.params(ctx) if p.index is not None})


def _smoothed(ctx, Phi):
    """(Phi, phi0) of a regressor on the evaluation grid, at the analysis samples after the filter."""
    S = ctx.data.smooth(Phi)
    return S, np.zeros(S.shape[:2])


def _moving(ctx):
    return [j for j in range(ctx.plant.n) if ctx.moving[j]]


class JointFriction(Candidate):
    name = "joint_friction"
    doc = ("Coulomb + viscous friction per moving joint, link side: tau_f = tau_c tanh(q'/v_s) + b q' "
           "(v_s the data file's coulomb_smoothing_rad_s)")

    def applicable(self, ctx):
        return None if _moving(ctx) else "no joint moves"

    def params(self, ctx):
        k1, k2 = ctx.plant.key("coulomb_Nm"), ctx.plant.key("viscous_Nm_s_rad")
        tr = np.sqrt(np.mean(ctx.tau ** 2, axis=0)) + 1.0
        out = []
        for j in _moving(ctx):
            vmax = float(np.max(np.abs(ctx.qd[:, j]))) + 1e-6
            out += [Param(k1, j, 0.0, 1e5, 0.0, float(tr[j])), Param(k2, j, 0.0, 1e6, 0.0, float(tr[j]) / vmax)]
        return out

    def regressor(self, ctx):
        N, n = ctx.qd.shape
        mv = _moving(ctx)
        Phi = np.zeros((N, n, 2 * len(mv)))
        for i, j in enumerate(mv):
            Phi[:, j, 2 * i] = np.tanh(ctx.qd[:, j] / ctx.plant.smoothing)
            Phi[:, j, 2 * i + 1] = ctx.qd[:, j]
        return _smoothed(ctx, Phi)


class GravityBalancer(Candidate):
    name = "gravity_balancer"
    doc = ("J2 spring balancer of the data file's geometry (anchor b, arm r): drive torque lowered by "
           "F(l) b r sin(q2) / l, F = F0 + k (l - |b - r|); linear in preload F0 and rate k")

    def applicable(self, ctx):
        if ctx.plant.balancer is None or ctx.plant.n < 2:
            return "the model has no J2 balancer geometry (robot data file)"
        return None

    def params(self, ctx):
        return [Param(ctx.plant.key("balancer_preload_N"), None, 0.0, 1e6, 0.0, 3000.0),
                Param(ctx.plant.key("balancer_stiffness_N_m"), None, 0.0, 1e8, 0.0, 2e4)]

    def regressor(self, ctx):
        b, r = ctx.plant.balancer
        q2 = ctx.q[:, 1]
        l = np.sqrt(b * b + r * r - 2 * b * r * np.cos(q2))
        lever = b * r * np.sin(q2) / l
        N, n = ctx.q.shape
        Phi = np.zeros((N, n, 2))
        # the spring helps the drive: recorded = rigid - balancer torque = rigid + F lever
        Phi[:, 1, 0] = lever
        Phi[:, 1, 1] = (l - abs(b - r)) * lever
        return _smoothed(ctx, Phi)


class RotorInertia(Candidate):
    name = "rotor_inertia"
    doc = "reflected rotor inertia on each moving rigid joint: tau += rotor x ratio^2 q''"

    def applicable(self, ctx):
        return None if _moving(ctx) else "no joint moves"

    def _ratio2(self, ctx):
        g = ctx.plant.gear_ratio
        return np.ones(ctx.plant.n) if g is None else g ** 2

    def params(self, ctx):
        key = ctx.plant.key("rotor_inertia_kgm2" if ctx.plant.gear_ratio is not None else "rotor_inertia_link_kgm2")
        r2 = self._ratio2(ctx)
        out = []
        for j in _moving(ctx):
            amax = float(np.max(np.abs(ctx.qdd[:, j]))) + 1e-9
            tr = float(np.sqrt(np.mean(ctx.tau[:, j] ** 2))) + 1.0
            out.append(Param(key, j, 0.0, 10.0 if ctx.plant.gear_ratio is not None else 1e5, 0.0, tr / amax / r2[j]))
        return out

    def regressor(self, ctx):
        N, n = ctx.q.shape
        r2 = self._ratio2(ctx)
        mv = _moving(ctx)
        Phi = np.zeros((N, n, len(mv)))
        for i, j in enumerate(mv):
            Phi[:, j, i] = r2[j] * ctx.qdd[:, j]
        return _smoothed(ctx, Phi)


class DriveGain(Candidate):
    name = "drive_gain"
    doc = "per joint recorded / true torque g: the recorded torque is g x the model's"

    def params(self, ctx):
        # a gain is testable only on a channel whose model torque is signal, not q's noise
        key = ctx.plant.key("drive_gain")
        base = getattr(ctx, "tau_true", None)
        if base is None or getattr(ctx, "sigma", None) is None:
            return [Param(key, j, 0.2, 5.0, 1.0, 1.0) for j in range(ctx.plant.n)]
        from robomould.master.detective.stages import noise_dominated
        bad = noise_dominated(base)
        return [Param(key, j, 0.2, 5.0, 1.0, 1.0) for j in range(ctx.plant.n) if not bad[j]]

    def regressor(self, ctx):
        N, n = ctx.tau.shape
        js = [p.index for p in self.params(ctx)]
        base = ctx.tau_true      # the torque the gain scales
        Phi = np.zeros((N, n, len(js)))
        phi0 = np.zeros((N, n))
        for i, j in enumerate(js):
            Phi[:, j, i] = base[:, j]
            phi0[:, j] = -base[:, j]
        return Phi, phi0


def _linear_start(cand, ctx, target) -> np.ndarray:
    """Start of a one-parameter time-shift candidate: the whitened least-squares value of its
    contribution linearised at 1 ms (Jacobian column J), x = <J, y> / <J, J>, inside its bounds."""
    (p,) = cand.params(ctx)
    J = cand.jacobian(ctx, np.array([1e-3]))[:, :, 0]
    s = ctx.sigma[None, :]
    x = float(np.sum(J / s * target / s) / max(1e-300, np.sum((J / s) ** 2)))
    return np.array([min(p.hi, max(p.lo, x))])

class SensorDelay(Candidate):
    name = "sensor_delay"
    doc = ("the recorded positions lag the recorded torques by d: tau(t) = ID(q_rec(t + d)); fitted by "
           "re-evaluating the model at shifted samples")
    linear = False

    def applicable(self, ctx):
        return None if _moving(ctx) else "no joint moves"

    def params(self, ctx):
        return [Param(ctx.plant.key("sensor_delay_s"), None, 0.0, 0.1, 0.0, 0.002)]

    def contribution(self, ctx, x):
        # ID(q(t + d), q'(t + d), q''(t + d)) is the rigid-torque series itself at t + d: interpolate it
        d = float(x[0])
        if d == 0.0:
            return np.zeros_like(ctx.tau_rigid)
        if "rigid_spline" not in ctx.cache:
            from scipy.interpolate import CubicSpline
            ctx.cache["rigid_spline"] = CubicSpline(ctx.data.t[ctx.data.ev], ctx.rigid_ev, axis=0)
        return ctx.data.smooth(ctx.cache["rigid_spline"](ctx.data.t[ctx.data.ev] + d)) - ctx.tau_rigid

    def initial(self, ctx, target):
        # linearised: contribution ~ d * d/dt tau_rigid
        return _linear_start(self, ctx, target)


class TorqueFilter(Candidate):
    """The recording channel, not the robot: the recorded torques went through a first-order low-pass
    of time constant T (a drive's current filter), T tau_rec' + tau_rec = tau.  Its contribution is
    (L_T - 1) applied to the rigid torque on the evaluation grid, L_T the filter's exact response to a
    piecewise-linear input: y_k = a y_{k-1} + (1 - a) u_{k-1} + (u_k - u_{k-1}) (1 - (T/h)(1 - a)),
    a = exp(-h/T), started settled (y_0 = u_0).  For slow torques L_T ~ a lag of T, so it is the
    torque-side twin of a sensor delay (which makes the positions lag); the two part where the
    torque has content near 1/(2 pi T), where the filter also attenuates.  A channel finding is kept
    out of improved.toml (it is no robot physics); verdict.json reports it under
    ``recording_channel``, and the re-evaluation of improved.toml filters the model's torques by it."""

    name = "torque_filter"
    doc = ("the recorded torques are low-passed by the drive (first order, time constant T): a property of the "
           "recording channel, not of the robot")
    linear = False
    channel = True

    def applicable(self, ctx):
        return None if _moving(ctx) else "no joint moves"

    def params(self, ctx):
        return [Param("recording.torque_filter_s", None, 0.0, 0.1, 0.0, 0.002)]

    @staticmethod
    def lowpass(u, h: float, T: float) -> np.ndarray:
        """First-order low-pass of samples u (k, ...) spaced h apart (class doc); T <= 0: u itself."""
        if T <= 0.0:
            return np.array(u, dtype=float)
        from scipy.signal import lfilter, lfilter_zi
        a = np.exp(-h / T)
        b1 = 1.0 - (T / h) * (1.0 - a)        # weight of u_k
        b0 = (1.0 - a) - b1                   # weight of u_{k-1}
        u = np.asarray(u, dtype=float)
        b, den = [b1, b0], [1.0, -a]
        # y_k - a y_{k-1} = b1 u_k + b0 u_{k-1}, its state set so that y_0 = u_0 (settled)
        zi = lfilter_zi(b, den).reshape((1,) + (1,) * (u.ndim - 1)) * u[:1]
        y, _ = lfilter(b, den, u, axis=0, zi=zi)
        return y

    def contribution(self, ctx, x):
        T = float(x[0])
        if T == 0.0:
            return np.zeros_like(ctx.tau_rigid)
        t = ctx.data.t[ctx.data.ev]
        h = float(np.median(np.diff(t)))
        return ctx.data.smooth(self.lowpass(ctx.rigid_ev, h, T)) - ctx.tau_rigid

    def acts_on(self, ctx, series, x) -> np.ndarray:
        """(L_T - 1) of another contribution ``series`` (Nd, n[, k]) on the analysis samples: the
        filter acts on every torque the recording carries, so a set that holds it filters the
        other effects' torques too (explain.fit_set)."""
        T = float(x[0])
        if T == 0.0:
            return np.zeros_like(series)
        ta = ctx.data.t[ctx.data.idx]
        h = float(np.median(np.diff(ta)))
        sh = series.shape
        flat = series.reshape(sh[0], -1)
        return (self.lowpass(flat, h, T) - flat).reshape(sh)

    def initial(self, ctx, target):
        # linearised: contribution ~ -T d/dt tau_rigid (a lag)
        return _linear_start(self, ctx, target)


class Payload(Candidate):
    name = "payload"
    doc = ("in-model: a point mass m at c (flange frame) beyond the nominal payload (m < 0: the nominal is "
           "too heavy); exact re-evaluation of the chain's inverse dynamics")
    linear = False
    always_on = True

    def params(self, ctx):
        km, kc = ctx.plant.key("payload_extra_mass_kg"), ctx.plant.key("payload_extra_com_m")
        if ctx.plant.keyspace == "urdf":
            km, kc = "payload_mass_kg", "payload_com_m"
        return [Param(km, None, -1000.0, 1000.0, 0.0, 10.0)] + [Param(kc, i, -3.0, 3.0, 0.0, 0.1) for i in range(3)]

    def _point(self, ctx, m, c_flange):
        ch = ctx.plant.chain
        F = ctx.plant.flange
        n = ch.n
        mass = np.zeros(n)
        com = np.zeros((n, 3))
        mass[-1] = m
        com[-1] = F[:3, :3] @ np.asarray(c_flange, float) + F[:3, 3]
        pt = Chain(ch.joints, ch.links, ch.origin, ch.axis, mass, com, np.zeros((n, 3, 3)), ch.base, ch.source)
        return ctx.data.smooth(pt.inverse_dynamics(ctx.q, ctx.qd, ctx.qdd, ctx.plant.gravity))

    def _basis(self, ctx):
        """A point mass's torque is m (A + sum c_i B_i + sum_{i<=j} c_i c_j C_ij) (its acceleration and
        Jacobian are linear in c): the ten smoothed series, from ten exact evaluations, once."""
        if "payload_basis" not in ctx.cache:
            E = np.eye(3)
            A = self._point(ctx, 1.0, np.zeros(3))
            P = {i: self._point(ctx, 1.0, E[i]) for i in range(3)}
            M = {i: self._point(ctx, 1.0, -E[i]) for i in range(3)}
            B = [(P[i] - M[i]) / 2 for i in range(3)]
            C = {(i, i): (P[i] + M[i]) / 2 - A for i in range(3)}
            for i in range(3):
                for j in range(i + 1, 3):
                    C[(i, j)] = self._point(ctx, 1.0, E[i] + E[j]) - A - B[i] - B[j] - C[(i, i)] - C[(j, j)]
            ctx.cache["payload_basis"] = (A, B, C)
        return ctx.cache["payload_basis"]

    def _poly(self, ctx, m, c):
        A, B, C = self._basis(ctx)
        out = A + sum(c[i] * B[i] for i in range(3))
        for (i, j), Cij in C.items():
            out = out + c[i] * c[j] * Cij
        return m * out

    def contribution(self, ctx, x):
        x0 = ctx.x_nominal(self)
        return self._poly(ctx, x[0], x[1:4]) - self._poly(ctx, x0[0], x0[1:4])

    def jacobian(self, ctx, x):
        x = np.asarray(x, float)
        if abs(x[0]) < 1e-3:   # at zero mass the centre is undefined: use the first moments
            x = x.copy()
            x[0] = 1e-3
        return super().jacobian(ctx, x)

    def initial(self, ctx, target):
        # linear in (m, m c): unit mass at the flange origin and unit first moments
        x0 = ctx.x_nominal(self)
        A0, B, _ = self._basis(ctx)
        cols = [A0] + list(B)
        s = ctx.sigma[None, :]
        A = np.stack([(c / s).ravel() for c in cols], axis=1)
        sol = np.linalg.lstsq(A, (target / s).ravel(), rcond=None)[0]
        m = x0[0] + sol[0]
        c = sol[1:] / sol[0] if abs(sol[0]) > 1e-6 else np.zeros(3)
        return np.concatenate([[np.clip(m, -1000, 1000)], np.clip(c, -3, 3)])


class JointFrictionStribeck(JointFriction):
    """joint_friction with a Stribeck term: tried only once joint_friction is kept, kept only when it
    lowers the hold-out criterion by GAIN again (explain.greedy): "Stribeck only if the data ask"."""

    name = "joint_friction+stribeck"
    doc = ("Coulomb + viscous + Stribeck friction per moving joint, link side: tau_f = (tau_c + tau_s "
           "exp(-(q'/v_st)^2)) tanh(q'/v_s) + b q'; tau_s the static excess over Coulomb, v_st the Stribeck "
           "velocity")
    linear = False

    @property
    def effect(self) -> str:
        return "joint_friction"

    def params(self, ctx):
        base = super().params(ctx)
        k1, k2 = ctx.plant.key("stribeck_Nm"), ctx.plant.key("stribeck_velocity_rad_s")
        vs = ctx.plant.smoothing
        out = list(base)
        for j in _moving(ctx):
            tr = float(np.sqrt(np.mean(ctx.tau[:, j] ** 2))) + 1.0
            out += [Param(k1, j, 0.0, 1e5, 0.0, tr), Param(k2, j, vs, 10.0, STRIBECK_V, STRIBECK_V)]
        return out

    def _parts(self, ctx, x):
        mv = _moving(ctx)
        nb = 2 * len(mv)
        Phi, _ = self.cached_regressor(ctx)
        return mv, nb, Phi, x[nb:].reshape(-1, 2)

    def contribution(self, ctx, x):
        x = np.asarray(x, float)
        mv, nb, Phi, sv = self._parts(ctx, x)
        N, n = ctx.qd.shape
        st = np.zeros((N, n))
        for i, j in enumerate(mv):
            v = ctx.qd[:, j]
            st[:, j] = sv[i, 0] * np.exp(-(v / sv[i, 1]) ** 2) * np.tanh(v / ctx.plant.smoothing)
        return Phi @ x[:nb] + ctx.data.smooth(st)

    def jacobian(self, ctx, x):
        x = np.asarray(x, float)
        mv, nb, Phi, sv = self._parts(ctx, x)
        N, n = ctx.qd.shape
        J = np.zeros((N, n, 2 * len(mv)))
        for i, j in enumerate(mv):
            v = ctx.qd[:, j]
            e = np.exp(-(v / sv[i, 1]) ** 2) * np.tanh(v / ctx.plant.smoothing)
            J[:, j, 2 * i] = e
            J[:, j, 2 * i + 1] = sv[i, 0] * e * 2 * v ** 2 / sv[i, 1] ** 3
        return np.concatenate([Phi, ctx.data.smooth(J)], axis=2)

    def initial(self, ctx, target):
        # the plain friction's least squares, then a small Stribeck excess to start the gradient in v_st
        Phi, _ = self.cached_regressor(ctx)
        s = ctx.sigma[None, :, None]
        A = (Phi / s).reshape(-1, Phi.shape[2])
        sol = np.clip(np.linalg.lstsq(A, (target / ctx.sigma[None, :]).ravel(), rcond=None)[0], 0.0, None)
        extra = []
        for i, _ in enumerate(_moving(ctx)):
            extra += [0.1 * sol[2 * i] + 1e-6, STRIBECK_V]
        return np.concatenate([sol, extra])


def _pseudo_basis():
    """A_k (10, 4, 4): the pseudo-inertia J(pi) = sum_k pi_k A_k (LinkInertials._pseudo_min_eig)."""
    A = np.zeros((10, 4, 4))
    A[0, 3, 3] = 1.0
    for k in range(3):
        A[1 + k, k, 3] = A[1 + k, 3, k] = 1.0
    for k, (a, b) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
        E = np.zeros((3, 3))
        E[a, b] = E[b, a] = 1.0
        A[4 + k, :3, :3] = 0.5 * np.trace(E) * np.eye(3) - E
    return A


_PSEUDO_BASIS = _pseudo_basis()
STRIBECK_V = 0.2   # rad/s: start and 'off' value of the Stribeck velocity (the scenario key's default)


class JointElasticity(Candidate):
    """The gear spring between motor and link (robot/simulate.py's joint_elasticity): the recording
    holds the MOTOR-side position theta (what the servo measures) and the drive torque,

        tau_rec = J_m theta'' + tau_s,   tau_s = ID(q_link),   q_link = theta - tau_s / K,

    with J_m the reflected rotor (robot.rotor_inertia_kgm2 x ratio^2) and K the gear stiffness
    (robot.gear_stiffness_Nm_rad); gear damping neglected (D w / K < 1e-3 at the motion's
    frequencies for the data file's 3 % damping ratio).  To first order in the compliance c = 1/K,
    with tau_0 = ID(theta) and its time derivatives (a quintic Savitzky-Golay filter),
    ID(q_link) - ID(theta) = -sum_j c_j [dID/dq_j tau_0j + dID/dq'_j tau_0j' + dID/dq''_j tau_0j'']
    (directional derivatives by central differences of the chain's RNEA; the neglected term is
    O((c tau)^2)).  Linear in (rotor, compliance); contains rotor_inertia (c -> 0)."""

    name = "joint_elasticity"
    doc = ("gear spring K between the motor (recorded position) and the link: tau = J_m theta'' + ID(theta - "
           "tau_s/K), linearised in the compliance 1/K; the rotor J_m behind the spring")
    subsumes = ("rotor_inertia",)

    def applicable(self, ctx):
        return None if _moving(ctx) else "no joint moves"

    def params(self, ctx):
        rot = RotorInertia.params(CANDIDATES["rotor_inertia"], ctx)
        k = ctx.plant.key("gear_stiffness_Nm_rad")
        out = []
        for p, j in zip(rot, _moving(ctx)):
            out += [p, Param(k, j, 1e-10, 1e-3, 1e-10, 1e-7, inverse=True)]
        return out

    def regressor(self, ctx):
        from scipy.signal import savgol_filter
        from robomould.master.detective.stages import SG_WINDOW_S
        rot, _ = CANDIDATES["rotor_inertia"].cached_regressor(ctx)
        data = ctx.data
        dt = float(data.t[data.ev[1]] - data.t[data.ev[0]])
        w = max(11, int(round(2 * SG_WINDOW_S / dt)) | 1)
        t0 = ctx.rigid_ev
        d1 = savgol_filter(t0, w, 5, deriv=1, delta=dt, axis=0, mode="interp")
        d2 = savgol_filter(t0, w, 5, deriv=2, delta=dt, axis=0, mode="interp")
        mv = _moving(ctx)
        N, n = ctx.tau.shape
        Phi = np.zeros((N, n, 2 * len(mv)))
        for i, j in enumerate(mv):
            Phi[:, :, 2 * i] = rot[:, :, i]
            eps = 1e-4 / max(1e-9, float(np.max(np.abs(t0[:, j]))))   # a 1e-4 rad probe deflection
            dq, dqd, dqdd = (np.zeros_like(ctx.q) for _ in range(3))
            dq[:, j], dqd[:, j], dqdd[:, j] = eps * t0[:, j], eps * d1[:, j], eps * d2[:, j]
            up = ctx.plant.rigid_torque(ctx.q - dq, ctx.qd - dqd, ctx.qdd - dqdd)
            dn = ctx.plant.rigid_torque(ctx.q + dq, ctx.qd + dqd, ctx.qdd + dqdd)
            Phi[:, :, 2 * i + 1] = data.smooth((up - dn) / (2 * eps))
        return Phi, np.zeros((N, n))


class LinkInertials(Candidate):
    """In-model: the identifiable (base) inertial parameters of the links.  Inverse dynamics is linear
    in the links' ten inertial parameters each, tau = Y(q, q', q'') pi (robot/chain.py: regressor);
    the base combinations pi_B = beta pi (QR of a random-excitation regressor, chain.base_parameters)
    are what any motion can identify, and of those the recording excites a subset (QR of its whitened
    regressor).  Fitted: corrections d pi_B of the excited ones, each bounded by +-(|pi_B| + a link
    scale) (a rough inertial may be wrong by its own size, not more).  The correction of the full
    parameters is the scale-weighted least-norm d pi with beta d pi = d pi_B; it is reported as the
    keys link_mass_delta_kg (per link), link_first_moment_delta_kg_m (3 per link), link_inertia_delta_kgm2
    (6 per link, xx xy xz yy yz zz about the link frame's origin), in the chain's link frames (for a
    scenario the exported URDF's, docs/detective.md), and checked physically consistent."""

    name = "link_inertials"
    doc = ("in-model: corrections of the links' base inertial parameters (mass, first moments, inertias in "
           "the identifiable combinations), linear")
    always_on = True
    KEYS = ("link_mass_delta_kg", "link_first_moment_delta_kg_m", "link_inertia_delta_kgm2")

    def _setup(self, ctx):
        if "link_base" in ctx.cache:
            return ctx.cache["link_base"]
        from scipy.linalg import qr
        from robomould.robot.chain import base_parameters, chain_parameters, regressor
        ch = ctx.plant.chain
        cols, beta = base_parameters(ch, ctx.plant.gravity)
        Yev = regressor(ch, ctx.q, ctx.qd, ctx.qdd, ctx.plant.gravity)[:, :, cols]
        YB = ctx.data.smooth(Yev)
        W = (YB / ctx.sigma[None, :, None]).reshape(-1, cols.size)
        norm = np.linalg.norm(W, axis=0)
        _, Rm, piv = qr(W / np.maximum(norm, 1e-300), mode="economic", pivoting=True)
        d = np.abs(np.diag(Rm))
        # excited: base parameters whose direction the recording resolves (relative 1e-3 of the best)
        ex = np.sort(piv[:int(np.sum(d > 1e-3 * d[0]))])
        pi0 = chain_parameters(ch)
        n = ch.n
        # a scale per full parameter: m, m L, m L^2 with L the link's reach (joint-to-joint distance, >= 0.1 m)
        L = np.array([max(0.1, float(np.linalg.norm(ch.origin[i + 1][:3, 3])) if i + 1 < n else 0.3)
                      for i in range(n)])
        mref = np.maximum(pi0[:, 0], 0.05 * max(1e-3, float(pi0[:, 0].max())))
        S = np.concatenate([np.r_[m, m * l * np.ones(3), m * l * l * np.ones(6)] for m, l in zip(mref, L)])
        K = beta[ex]
        KS = K * S[None, :]
        G = (S[:, None] * KS.T) @ np.linalg.pinv(KS @ KS.T)   # least-norm d pi for d pi_B (S-weighted)
        piB0 = beta @ pi0.ravel()
        ctx.cache["link_base"] = dict(cols=cols, beta=beta, ex=ex, Phi=YB[:, :, ex], G=G, pi0=pi0, S=S,
                                      scaleB=np.abs(K) @ S, piB0=piB0[ex])
        return ctx.cache["link_base"]

    def params(self, ctx):
        b = self._setup(ctx)
        return [Param(f"base_{int(k) + 1}", None, -(abs(v) + s), abs(v) + s, 0.0, abs(v) + s)
                for k, v, s in zip(range(b["ex"].size), b["piB0"], b["scaleB"])]

    def regressor(self, ctx):
        b = self._setup(ctx)
        return b["Phi"], np.zeros(ctx.tau.shape)

    def combination(self, ctx, k) -> str:
        """The base parameter k (of the excited ones) in words: sum of coefficient x link parameter."""
        from robomould.robot.chain import INERTIAL_NAMES
        b = self._setup(ctx)
        row = b["beta"][b["ex"][k]]
        terms = []
        for i in np.flatnonzero(np.abs(row) > 1e-9):
            nm = f"{INERTIAL_NAMES[i % 10]}[{ctx.plant.chain.links[i // 10]}]"
            terms.append(nm if abs(row[i] - 1) < 1e-9 else f"{row[i]:.4g} {nm}")
        return " + ".join(terms)

    def report(self, ctx, x, cov):
        """(values, ci, identifiable, extra) of the scenario keys / parameter-file names for the base
        corrections x with covariance cov (see class doc)."""
        from robomould.robot.chain import physically_consistent
        from robomould.master.detective.explain import IDENTIFIABLE
        b = self._setup(ctx)
        n = ctx.plant.n
        dpi, how = self._consistent(b, np.asarray(x, float), ctx=ctx)
        hw = 1.96 * np.sqrt(np.maximum(0.0, np.diag(b["G"] @ cov @ b["G"].T)))
        D, H = dpi.reshape(n, 10), hw.reshape(n, 10)
        names = [ctx.plant.key(k) for k in self.KEYS]
        sl = (slice(0, 1), slice(1, 4), slice(4, 10))
        values = {nm: [float(v) + float(v0) for v, v0 in zip(D[:, s].ravel(), ctx.plant.values[nm])]
                  for nm, s in zip(names, sl)}
        ci = {nm: [[v - float(h), v + float(h)] for v, h in zip(values[nm], H[:, s].ravel())]
              for nm, s in zip(names, sl)}
        ident = {nm: [None] * len(values[nm]) for nm in names}
        hb = 1.96 * np.sqrt(np.maximum(0.0, np.diag(cov)))
        base = []
        for k in range(x.size):
            v = float(b["piB0"][k] + x[k])
            base.append({"combination": self.combination(ctx, k), "nominal": float(b["piB0"][k]), "value": v,
                         "ci95": [v - float(hb[k]), v + float(hb[k])],
                         "identifiable": bool(hb[k] < IDENTIFIABLE * abs(v)) if v != 0 else False})
        bad = {}
        for i in range(n):
            why = physically_consistent(b["pi0"][i] + D[i])
            if why is not None:
                bad[ctx.plant.chain.links[i]] = why
        return values, ci, ident, {"base_parameters": base, "physically_consistent": not bad,
                                   "inconsistent_links": bad, "correction": how}

    @staticmethod
    def _pseudo_min_eig(pi):
        """Smallest eigenvalue of the pseudo-inertia [[tr(I)/2 1 - I, h], [h^T, m]] (I about the frame
        origin): >= 0 exactly when pi is a real body (Wensing, Kim & Slotine 2017)."""
        from robomould.robot.chain import _sym
        I = _sym(pi[4:])
        J = np.zeros((4, 4))
        J[:3, :3] = 0.5 * np.trace(I) * np.eye(3) - I
        J[:3, 3] = J[3, :3] = pi[1:4]
        J[3, 3] = pi[0]
        return float(np.linalg.eigvalsh(J)[0])

    def project(self, ctx, x, cov):
        """The physically consistent base corrections nearest to the fit x in the fit's own metric
        (Mahalanobis, cov^-1: directions the recording does not resolve move freely), the unexcited
        base parameters held, a 1e-3 S-weighted ridge fixing the null space.  Every link is a real
        body by construction: its pseudo-inertia J = U U^T with U upper triangular of positive
        (exponentiated) diagonal (log-Cholesky, Rucker & Wensing 2022), m = J33, h = J[:3, 3],
        I = tr(S) 1 - S with S = J[:3, :3]; solved by unconstrained least squares from the nominal
        bodies.  Returns x itself when the least-norm correction is already consistent."""
        from scipy.optimize import least_squares
        b = self._setup(ctx)
        x = np.asarray(x, float)
        d0, how = self._consistent(b, x, search=False)
        if how == "least-norm":
            return x
        beta, ex, S, pi0 = b["beta"], b["ex"], b["S"], b["pi0"]
        n = pi0.shape[0]
        K = beta[ex]
        rest = np.setdiff1d(np.arange(beta.shape[0]), ex)
        w, V = np.linalg.eigh(0.5 * (cov + cov.T))
        Lm = (V / np.sqrt(np.maximum(w, 1e-300 * max(1e-300, w.max())))).T     # Lm^T Lm = cov^-1
        iu = np.triu_indices(4)

        di = np.arange(4)

        def pi_of(J):   # (..., 4, 4) pseudo-inertias -> (..., 10) parameters (linear)
            Sg = J[..., :3, :3]
            I = np.trace(Sg, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) - Sg
            return np.stack([J[..., 3, 3], J[..., 0, 3], J[..., 1, 3], J[..., 2, 3], I[..., 0, 0], I[..., 0, 1],
                             I[..., 0, 2], I[..., 1, 1], I[..., 1, 2], I[..., 2, 2]], axis=-1)

        def factor(u):
            U = np.zeros((n, 4, 4))
            U[:, iu[0], iu[1]] = u.reshape(n, 10)
            U[:, di, di] = np.exp(np.clip(U[:, di, di], -30.0, 30.0))
            return U

        def to_pi(u):
            U = factor(u)
            return pi_of(U @ np.transpose(U, (0, 2, 1)))

        def dpi_du(u):   # block diagonal (10 n, 10 n): d pi_i / d u_i from dJ = dU U^T + U dU^T
            U = factor(u)
            out = np.zeros((10 * n, 10 * n))
            for k, (a, c) in enumerate(zip(*iu)):
                E = np.zeros((n, 4, 4))
                E[:, a, c] = U[:, a, a] if a == c else 1.0
                dJ = E @ np.transpose(U, (0, 2, 1)) + U @ np.transpose(E, (0, 2, 1))
                d = pi_of(dJ)                       # (n, 10)
                for i in range(n):
                    out[10 * i:10 * i + 10, 10 * i + k] = d[i]
            return out

        def from_pi(pis):
            u = np.zeros(10 * n)
            for i, pi in enumerate(pis):
                J = np.tensordot(pi, _PSEUDO_BASIS, axes=1)
                # J = U U^T with U upper triangular: the Cholesky factor of the index-reversed J
                R = np.linalg.cholesky(J[::-1, ::-1] + 1e-12 * np.trace(J) * np.eye(4))[::-1, ::-1]
                R[np.diag_indices(4)] = np.log(np.diag(R))
                u[10 * i:10 * i + 10] = R[iu]
            return u

        def resid(u):
            d = (to_pi(u) - pi0).ravel()
            r = [Lm @ (K @ d - x), 1e-3 * d / S]
            if rest.size:
                r.append(1e3 * (beta[rest] @ d) / np.maximum(1e-12, np.abs(beta[rest]) @ S))
            return np.concatenate(r)
        def jac(u):
            D = dpi_du(u)
            r = [Lm @ (K @ D), 1e-3 * D / S[:, None]]
            if rest.size:
                r.append(1e3 * (beta[rest] @ D) / np.maximum(1e-12, np.abs(beta[rest]) @ S)[:, None])
            return np.vstack(r)
        try:
            u0 = from_pi(pi0)
        except np.linalg.LinAlgError:
            return x
        sol = least_squares(resid, u0, jac=jac, method="trf", max_nfev=100, xtol=1e-8, ftol=1e-8)
        d = (to_pi(sol.x) - pi0).ravel()
        xc = K @ d
        ctx.cache[("link_dpi", xc.tobytes())] = d
        return xc

    def _consistent(self, b, x, search=True, ctx=None):
        """The full correction d pi of the base corrections x: every base parameter the recording does not
        excite kept, the excited ones equal to x, and among those the one nearest (S-weighted) to no
        change that leaves every link a real body (SLSQP over the null space of beta, pseudo-inertia
        constraints).  Returns (d pi, 'least-norm' | 'consistent' | 'no consistent correction found')."""
        from scipy.linalg import null_space
        from scipy.optimize import minimize
        beta, ex, S, pi0 = b["beta"], b["ex"], b["S"], b["pi0"]
        n = pi0.shape[0]
        target = np.zeros(beta.shape[0])
        target[ex] = x
        BS = beta * S[None, :]
        d0 = S * (np.linalg.pinv(BS) @ target)            # least-norm correction meeting every base value
        eig = lambda d: np.array([self._pseudo_min_eig(pi0[i] + d.reshape(n, 10)[i]) for i in range(n)])  # noqa: E731
        margin = 1e-6 * np.array([max(1e-9, self._pseudo_min_eig(pi0[i])) for i in range(n)])
        if np.all(eig(d0) >= margin):
            return d0, "least-norm"
        if ctx is not None and ("link_dpi", x.tobytes()) in ctx.cache:
            return ctx.cache[("link_dpi", x.tobytes())], "consistent (nearest in the fit's metric)"
        if not search:
            return d0, "none"
        N = S[:, None] * null_space(BS)
        res = minimize(lambda z: float(np.sum(((d0 + N @ z) / S) ** 2)), np.zeros(N.shape[1]), method="SLSQP",
                       constraints=[{"type": "ineq", "fun": lambda z: eig(d0 + N @ z) - margin}],
                       options={"maxiter": 200, "ftol": 1e-10})
        d = d0 + N @ res.x
        if np.all(eig(d) >= 0.0):
            return d, "consistent"
        return d0, "no consistent correction found"


CANDIDATES: dict[str, Candidate] = {c.name: c for c in (
    JointFriction(), GravityBalancer(), RotorInertia(), JointElasticity(), DriveGain(), SensorDelay(), TorqueFilter(),
    Payload(), LinkInertials())}
#: refinements of a kept candidate, tried after the greedy search (explain.greedy)
EXTENSIONS: dict[str, Candidate] = {"joint_friction": JointFrictionStribeck()}


def lookup(name: str) -> Candidate:
    """A candidate or an extension by name."""
    if name in CANDIDATES:
        return CANDIDATES[name]
    return next(e for e in EXTENSIONS.values() if e.name == name)


def candidate(name: str) -> Candidate:
    return CANDIDATES[name]


