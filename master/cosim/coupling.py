"""Coupling schemes of the master: Jacobi, Gauss-Seidel, iterative (strong) coupling,
fixed or adaptive (energy-residual, ECCO-like) coupling interval.  They work for any
slaves and connections (master/slave.py), not only robomould's.

Input approximation (per connection).  An FMI 2 slave built with pythonfmu takes no input
derivatives and holds each input over a step, so:

- ``zoh``: the input is held at the source's value at the step start (Jacobi, or the
  upstream side of Gauss-Seidel) or at the newest value (the downstream side of
  Gauss-Seidel, iterative coupling).  Global error order 1 in the interval.
- ``linear``: the source is extrapolated linearly from its last two communication points
  (or interpolated between the step start and the value just computed, downstream in
  Gauss-Seidel and in iterative coupling).  Without a rate input the FMU receives the
  polynomial's value at the step's **midpoint** (a held value with the same integral over
  the step as the ramp); with an explicit rate input (``connect(..., rate="B.u_rate")``,
  our own FMUs) it receives the start value and the slope and follows the ramp.  Both give
  global order 2 (tests/test_master_oscillator.py).

Communication-point consistency: a slave whose outputs depend directly on its inputs
(``Slave.feedthrough``, from the model structure) is re-read after its inputs are set to
the values at the end of the step, so the outputs recorded and exchanged at t_{k+1} are
consistent with the inputs at t_{k+1} (``consistent_outputs=True``, default).  With
``False`` the master reads outputs straight after the step, as OSP's libcosim fixed-step
algorithm does (the libcosim comparison test uses that).

Time is in integer ticks (master/ticks.py); steps never accumulate round-off.
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from robomould.scenario.errors import UserError
from robomould.master.cosim.slave import Slave
from robomould.scenario.ticks import to_seconds, to_ticks

__all__ = ["Connection", "PowerBond", "Jacobi", "GaussSeidel", "Iterative", "Fixed", "Adaptive",
           "Coupling", "StepStats", "APPROXIMATIONS"]

APPROXIMATIONS = ("zoh", "linear")


@dataclass(frozen=True)
class Connection:
    """``src.src_var`` (output) -> ``dst.dst_var`` (input); ``approx`` None = the scheme's default;
    ``rate``: the destination's rate input (slope of the ramp), optional; ``mean``: the output
    is the mean over the step just taken (an impulse / h, as PowderDEM's wrench), not a value
    at the communication point (see ``Coupling._held``)."""

    src: str
    src_var: str
    dst: str
    dst_var: str
    approx: str | None = None
    rate: str | None = None
    mean: bool = False


@dataclass(frozen=True)
class PowerBond:
    """A power port pair between slaves a and b (ECCO's power bond).

    Power into a: ``effort_in · flow_out`` (a's input effort, e.g. force, times its own flow
    output, e.g. velocity); into b: ``-effort_out · flow_in``.  Exact coupling: they sum to
    zero; the per-step energy residual is δE = ΔW_a + ΔW_b.  With ``work_a``/``work_b``
    (interface-work outputs integrated inside the FMUs) the residual uses them; else the
    works are estimated from the port values (held input × trapezoidal output).
    """

    a: str
    flow_out: tuple[str, ...]
    effort_in: tuple[str, ...]
    b: str
    effort_out: tuple[str, ...]
    flow_in: tuple[str, ...]
    work_a: str | None = None
    work_b: str | None = None


# --------------------------------------------------------------------------- schemes
@dataclass
class Jacobi:
    """All slaves step in parallel from the same communication point (explicit)."""

    extrapolation: str = "zoh"
    consistent_outputs: bool = True


@dataclass
class GaussSeidel:
    """Slaves step one after the other in ``order``; later ones use the earlier ones' new outputs."""

    order: Sequence[str]
    extrapolation: str = "zoh"
    consistent_outputs: bool = True


@dataclass
class Iterative:
    """Strong coupling: each step is repeated from saved FMU states until the exchanged
    end-of-step values converge (|Δy| <= atol + rtol |y| for every connection).

    The held inputs are built from the step-start value and the current end-value guess
    with each connection's approximation (zoh: end value, i.e. implicit Euler; linear: the
    midpoint or ramp, i.e. trapezoidal).  Relaxation ``omega`` (fixed) or Aitken's dynamic
    relaxation (``accelerator="aitken"``) or, by default, the interface quasi-Newton
    IQN-ILS (``"iqn"``, Degroote et al. 2009: exact for linear couplings after as many
    iterations as there are exchanged values, plus one).  A step not converged after
    ``max_iterations`` is counted in the stats (``strict=True``: an error).
    """

    extrapolation: str = "zoh"
    max_iterations: int = 30
    rtol: float = 1e-8
    atol: float = 1e-10
    omega: float = 1.0
    accelerator: str = "iqn"
    strict: bool = False
    consistent_outputs: bool = True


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


@dataclass
class StepStats:
    steps: int = 0
    iterations: list[int] = field(default_factory=list)
    not_converged: int = 0
    intervals: list[float] = field(default_factory=list)
    residuals: list[float] = field(default_factory=list)
    slave_time_s: dict[str, float] = field(default_factory=dict)
    wall_s: float = 0.0
    init_s: float = 0.0      # instantiation + initialisation (e.g. filling and settling a bed)
    loop_s: float = 0.0      # the stepping loop: first step to last (observers, checkpoints included)

    @property
    def max_iterations(self) -> int:
        return max(self.iterations, default=0)


def _check_scheme(alg) -> None:
    if not isinstance(alg, (Jacobi, GaussSeidel, Iterative)):
        raise UserError(f"algorithm = {alg!r}: expected Jacobi, GaussSeidel or Iterative")
    if alg.extrapolation not in APPROXIMATIONS:
        raise UserError(f"extrapolation = {alg.extrapolation!r}: allowed {', '.join(APPROXIMATIONS)}")


class Coupling:
    """The stepping engine shared by all schemes: connection values, history, stepping."""

    def __init__(self, slaves: dict[str, Slave], connections: Sequence[Connection], algorithm,
                 bonds: Sequence[PowerBond] = ()):
        _check_scheme(algorithm)
        self.slaves, self.alg = slaves, algorithm
        self.conns = list(connections)
        self.bonds = list(bonds)
        for c in self.conns:
            if (c.approx or algorithm.extrapolation) not in APPROXIMATIONS:
                raise UserError(f"connection {c.src}.{c.src_var} -> {c.dst}.{c.dst_var}: approx = "
                                f"{c.approx!r}, allowed {', '.join(APPROXIMATIONS)}")
        if isinstance(algorithm, GaussSeidel):
            order = list(algorithm.order)
            if sorted(order) != sorted(slaves):
                raise UserError(f"GaussSeidel order = {order!r}: must list every slave once ({', '.join(slaves)})")
        self.approx = np.array([(c.approx or algorithm.extrapolation) == "linear" for c in self.conns], dtype=bool)
        self._has_rate = np.array([c.rate is not None for c in self.conns], dtype=bool)
        self._mean = np.array([c.mean for c in self.conns], dtype=bool)
        self._conn_of = {(c.dst, c.dst_var): i for i, c in enumerate(self.conns)}
        self.held_used = np.zeros(len(self.conns))  # mean input value each connection gave over the last step
        # per source slave: the output names read in one get per step (connected outputs, then the
        # bonds' interface-work outputs), and where each connection's value sits in that read
        self._src_names: dict[str, list[str]] = {}
        src_pos: list[tuple[str, int]] = []
        for c in self.conns:
            names = self._src_names.setdefault(c.src, [])
            if c.src_var not in names:
                names.append(c.src_var)
            src_pos.append((c.src, names.index(c.src_var)))
        self._work_at: dict[tuple[str, str], int] = {}   # (slave, work output) -> index in its read
        for b in self.bonds:
            for s, v in ((b.a, b.work_a), (b.b, b.work_b)):
                if b.work_a and b.work_b and slaves[s].var(v).type == "Real":
                    names = self._src_names.setdefault(s, [])
                    if v not in names:
                        names.append(v)
                    self._work_at[(s, v)] = names.index(v)
        # vectorised scatter of each slave's read into the connection vector
        self._scatter = {s: (np.array([i for i, (src, _) in enumerate(src_pos) if src == s], dtype=np.intp),
                             np.array([j for src, j in src_pos if src == s], dtype=np.intp))
                         for s in self._src_names}
        self._src_read = {s: tuple(names) for s, names in self._src_names.items()}
        self._last_read: dict[str, np.ndarray] = {}
        # per destination slave: its inputs (values, then rate inputs) in one set per step
        self._dst: dict[str, list[int]] = {}
        for i, c in enumerate(self.conns):
            self._dst.setdefault(c.dst, []).append(i)
        self._dst_plan = {}
        for s, idx in self._dst.items():
            with_rate = [i for i in idx if self.conns[i].rate is not None]
            names = tuple([self.conns[i].dst_var for i in idx] + [self.conns[i].rate for i in with_rate])
            self._dst_plan[s] = (names, np.array(idx, dtype=np.intp), np.array(with_rate, dtype=np.intp))
        self._any_linear = bool(self.approx.any())
        self._feedthrough = [s for s, sl in slaves.items() if sl.feedthrough and self._dst.get(s)]
        n = len(self.conns)
        self.y0 = np.zeros(n)         # connection values at the current communication point
        self.yprev = np.zeros(n)      # ... at the previous one
        self.hprev = 0.0              # previous interval (s); 0 = no history yet
        self.hprev2 = 0.0             # the one before (spacing of step means: (hprev + hprev2) / 2)
        self.stats = StepStats(slave_time_s={s: 0.0 for s in slaves})
        self._bond_work_prev: list[tuple[float, float]] = []
        self._bond_ports_prev: list[tuple[np.ndarray, ...]] = []

    # ----------------------------------------------------------------- checkpoints
    _STATE_FIELDS = ("y0", "yprev", "hprev", "hprev2", "held_used", "_bond_work_prev", "_bond_ports_prev")

    def get_master_state(self) -> dict:
        """Everything the next step depends on besides the slaves' own states (deep copy)."""
        import copy
        st = {k: copy.deepcopy(getattr(self, k)) for k in self._STATE_FIELDS}
        st["stats"] = copy.deepcopy(self.stats)
        return st

    def set_master_state(self, st: dict) -> None:
        import copy
        for k in self._STATE_FIELDS:
            if k == "hprev2" and k not in st:   # a checkpoint written before step means were known
                st = dict(st, hprev2=st["hprev"])
            setattr(self, k, copy.deepcopy(st[k]))
        self.stats = copy.deepcopy(st["stats"])

    # ----------------------------------------------------------------- values
    def read_outputs(self, only: Sequence[str] | None = None, into: np.ndarray | None = None) -> np.ndarray:
        """Connection values from one get per source slave (``only``: these slaves; the others'
        entries are kept from ``into`` or the current values).  The same get reads the bonds'
        interface-work outputs, kept for :meth:`energy_residual`."""
        y = np.array(self.y0) if into is None else into
        for s, names in self._src_read.items():
            if only is None or s in only:
                vals = self.slaves[s].get(names)
                self._last_read[s] = vals
                dst, src = self._scatter[s]
                y[dst] = vals[src]
        return y

    def _set_inputs(self, slave: str, value: np.ndarray, rate: np.ndarray | None) -> None:
        plan = self._dst_plan.get(slave)
        if plan is None:
            return
        names, idx, with_rate = plan
        vals = value[idx]
        if len(with_rate):
            vals = np.concatenate([vals, np.zeros(len(with_rate)) if rate is None else rate[with_rate]])
        self.slaves[slave].set(names, vals)

    def _held(self, h: float, y1: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(value, rate) per connection for a step of h seconds.

        y1 None: extrapolate from (yprev, y0); else interpolate between y0 and y1.
        With a rate input the value is the start value and the rate the slope; without it,
        the polynomial's midpoint value (same integral over the step as the ramp).

        Step means (``Connection.mean``): y0 is the mean over the last step, located at its
        midpoint, so the line through the last two means is evaluated at the new step's
        midpoint, (h + hprev)/2 ahead (a point-value reading lags by h/2 and is first order);
        interpolating, y1 already is the mean over this very step and is given as it is.
        """
        if not self._any_linear:   # every connection holds its value: no slope to form
            return (self.y0 if y1 is None else y1), np.zeros_like(self.y0)
        mean = self._mean
        if y1 is None:
            spacing = np.where(mean, 0.5 * (self.hprev + self.hprev2), self.hprev)
            slope = ((self.y0 - self.yprev) / np.where(spacing > 0, spacing, 1.0) if self.hprev > 0
                     else np.zeros_like(self.y0))
            zoh = self.y0
        else:
            spacing = np.where(mean, 0.5 * (h + self.hprev), h)
            slope = (y1 - self.y0) / spacing
            zoh = y1
        slope = np.where(self.approx, slope, 0.0)
        # the line's value at the step start (the last mean lies hprev/2 before it)
        start = self.y0 + np.where(mean, 0.5 * self.hprev, 0.0) * slope
        linear = np.where(self._has_rate, start, start + 0.5 * h * slope)
        return np.where(self.approx, linear, zoh), slope

    def _end_values(self, h: float, value: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """Value of each input's approximation at the step's end (for feedthrough reads)."""
        end_linear = np.where(self._has_rate, value + rate * h,
                              np.where(self._mean, value + 0.5 * h * rate, 2.0 * value - self.y0))
        return np.where(self.approx, end_linear, value)

    def _step_slave(self, name: str, t: float, h: float, value, rate) -> None:
        self._set_inputs(name, value, rate)
        plan = self._dst_plan.get(name)
        if plan is not None:
            idx = plan[1]
            self.held_used[idx] = value[idx] + np.where(self._has_rate[idx], 0.5 * h * rate[idx], 0.0)
        t0 = _time.perf_counter()
        self.slaves[name].do_step(t, h)
        self.stats.slave_time_s[name] += _time.perf_counter() - t0
        if self.slaves[name].feedthrough and self._dst.get(name):
            # outputs read after the step see the inputs at the step's end
            self._set_inputs(name, self._end_values(h, value, rate), None)

    def settle(self, y: np.ndarray) -> np.ndarray:
        """Consistency pass at a communication point: feedthrough slaves get the current
        connection values as inputs and are re-read (repeated for chains of feedthrough)."""
        ft = self._feedthrough
        if not ft:
            return y
        for _ in range(len(ft)):
            for s in ft:
                self._set_inputs(s, y, None)
            y_new = self.read_outputs(only=ft, into=np.array(y))
            if np.array_equal(y_new, y):
                break
            y = y_new
        return y

    # ----------------------------------------------------------------- initialisation
    def initialize(self) -> None:
        y = self.read_outputs()
        if getattr(self.alg, "consistent_outputs", True):
            y = self.settle(y)
        self.y0 = y
        self.yprev = y.copy()
        self.hprev = self.hprev2 = 0.0
        self._bond_start()

    # ----------------------------------------------------------------- one step
    def step(self, t_tick: int, h_tick: int) -> None:
        t, h = to_seconds(t_tick), to_seconds(h_tick)
        alg = self.alg
        if isinstance(alg, Jacobi):
            value, rate = self._held(h, None)
            for s in self.slaves:
                self._step_slave(s, t, h, value, rate)
            y1 = self.read_outputs()
            self.stats.iterations.append(1)
        elif isinstance(alg, GaussSeidel):
            y1 = np.array(self.y0)
            done: set[str] = set()
            ext_v, ext_r = self._held(h, None)
            for s in alg.order:
                int_v, int_r = self._held(h, y1)
                from_done = np.array([c.src in done for c in self.conns], dtype=bool)
                value = np.where(from_done, int_v, ext_v)
                rate = np.where(from_done, int_r, ext_r)
                self._step_slave(s, t, h, value, rate)
                self.read_outputs(only=[s], into=y1)
                done.add(s)
            self.stats.iterations.append(1)
        else:
            y1 = self._iterate(t, h)
        if alg.consistent_outputs:
            y1 = self.settle(y1)
        self.yprev, self.y0, self.hprev, self.hprev2 = self.y0, y1, h, self.hprev
        self.stats.steps += 1
        self.stats.intervals.append(h)

    def _iterate(self, t: float, h: float) -> np.ndarray:
        alg: Iterative = self.alg
        states = {s: sl.get_state() for s, sl in self.slaves.items()}
        try:
            _, slope = self._held(h, None)
            # initial guess of the end values: the extrapolation's end point
            y = np.where(self.approx, self.y0 + slope * np.where(self._mean, 0.5 * (h + self.hprev), h), self.y0)
            scale = alg.atol + alg.rtol * np.abs(self.y0)  # residuals in units of the tolerance
            omega = alg.omega
            r_prev = g_prev = None
            dr_hist: list[np.ndarray] = []
            dg_hist: list[np.ndarray] = []
            for it in range(1, alg.max_iterations + 1):
                if it > 1:
                    for s, sl in self.slaves.items():
                        sl.set_state(states[s])
                value, rate = self._held(h, y)
                for s in self.slaves:
                    self._step_slave(s, t, h, value, rate)
                g = self.read_outputs()
                if alg.consistent_outputs:
                    g = self.settle(g)
                r = g - y
                if np.all(np.abs(r) <= alg.atol + alg.rtol * np.abs(g)):
                    self.stats.iterations.append(it)
                    return g
                rs = r / scale
                if alg.accelerator == "iqn" and r_prev is not None:
                    # IQN-ILS (Degroote et al. 2009): least-squares model of the inverse
                    # Jacobian from the residual/output differences of this step's iterations
                    dr_hist.append(rs - r_prev)
                    dg_hist.append(g - g_prev)
                    v = np.array(dr_hist).T
                    w = np.array(dg_hist).T
                    alpha = np.linalg.lstsq(v, -rs, rcond=None)[0]
                    y_new = g + w @ alpha
                elif alg.accelerator == "aitken" and r_prev is not None:
                    dr = rs - r_prev
                    denom = float(dr @ dr)
                    if denom > 0:
                        omega = -omega * float(r_prev @ dr) / denom
                    y_new = y + omega * r
                else:
                    y_new = y + omega * r
                r_prev, g_prev = rs, g
                y = y_new
            self.stats.iterations.append(alg.max_iterations)
            self.stats.not_converged += 1
            if alg.strict:
                raise UserError(f"iterative coupling did not converge at t = {t:.9g} s (h = {h:.3g} s) in "
                                f"{alg.max_iterations} iterations; max residual {np.max(np.abs(r)):.3g}")
            return g
        finally:
            for s, sl in self.slaves.items():
                sl.free_state(states[s])

    # ----------------------------------------------------------------- energy residual
    def _bond_values(self, b: PowerBond):
        sa, sb = self.slaves[b.a], self.slaves[b.b]
        return (sa.get(list(b.flow_out)), sa.get(list(b.effort_in)),
                sb.get(list(b.effort_out)), sb.get(list(b.flow_in)))

    def _bond_start(self) -> None:
        self._bond_work_prev = []
        self._bond_ports_prev = []
        for b in self.bonds:
            if b.work_a and b.work_b:
                self._bond_work_prev.append(self._works(b))
            else:
                self._bond_work_prev.append((0.0, 0.0))
            # the port values are needed only where no side reports its own interface work
            self._bond_ports_prev.append(None if (b.work_a and b.work_b) else self._bond_values(b))

    def _work(self, slave: str, var: str) -> float:
        """An interface-work output: from the step's read of the slave (read_outputs reads it along
        with the connected outputs, so the end-of-step work costs no FMI call of its own)."""
        j = self._work_at.get((slave, var))
        last = self._last_read.get(slave)
        if j is None or last is None:
            return float(self.slaves[slave].get_value(var))
        return float(last[j])

    def _works(self, b: PowerBond) -> tuple[float, float]:
        return self._work(b.a, b.work_a), self._work(b.b, b.work_b)

    def _held_or(self, slave: str, names, fallback: np.ndarray) -> np.ndarray:
        idx = [self._conn_of.get((slave, n)) for n in names]
        return np.array([fallback[k] if i is None else self.held_used[i] for k, i in enumerate(idx)])

    def energy_residual(self, h: float, held: list[tuple[np.ndarray, np.ndarray]] | None = None) -> list[float]:
        """δE of each bond over the step just taken (J), and update the bond history."""
        out = []
        for i, b in enumerate(self.bonds):
            if b.work_a and b.work_b:
                wa, wb = self._works(b)
                wa0, wb0 = self._bond_work_prev[i]
                out.append((wa - wa0) + (wb - wb0))
                self._bond_work_prev[i] = (wa, wb)
            else:
                ports = self._bond_values(b)
                fo0, _, eo0, _ = self._bond_ports_prev[i]
                fo1, ei1, eo1, fi1 = ports
                ei = self._held_or(b.a, b.effort_in, ei1)
                fi = self._held_or(b.b, b.flow_in, fi1)
                wa = h * float(ei @ (0.5 * (fo0 + fo1)))     # held input x trapezoidal output
                wb = -h * float((0.5 * (eo0 + eo1)) @ fi)
                out.append(wa + wb)
                self._bond_ports_prev[i] = ports
        return out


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
