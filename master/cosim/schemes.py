"""Coupling schemes: a base class that drives the step, and the schemes by name.

:class:`Scheme` owns everything the schemes share: the connection vector (read and written
through master/cosim/connections.py), the history for extrapolation, the inputs held over a
step, the consistency pass, the energy monitor (master/cosim/energy.py), the statistics and
the saved master state.  A scheme implements :meth:`Scheme.advance`: step every slave from t
to t + h in its own way and return the connection values at t + h.  :data:`SCHEMES` names
them; a new scheme is a small subclass and one :func:`register_scheme` line (docs/master.md).

Input approximation (per connection).  An FMI 2 slave built with pythonfmu takes no input
derivatives and holds each input over a step, so:

- ``zoh``: the input is held at the source's value at the step start (extrapolating: Jacobi,
  the upstream side of Gauss-Seidel) or at the newest value (interpolating: the downstream
  side of Gauss-Seidel, iterative coupling).  Global error order 1 in the interval.
- ``linear``: the source is extrapolated linearly from its last two communication points
  (or interpolated between the step start and the value just computed).  Without a rate
  input the FMU receives the polynomial's value at the step's **midpoint** (a held value with
  the same integral over the step as the ramp); with an explicit rate input
  (``connect(..., rate="B.u_rate")``, our own FMUs) it receives the start value and the slope
  and follows the ramp.  Both give global order 2 (tests/test_master_oscillator.py).

Communication-point consistency: a slave whose outputs depend directly on its inputs
(``Slave.feedthrough``) is re-read after its inputs are set to the values at the end of the
step, so the outputs recorded and exchanged at t_{k+1} are consistent with the inputs at
t_{k+1} (``consistent_outputs=True``, default).  With ``False`` the master reads outputs
straight after the step, as OSP's libcosim fixed-step algorithm does.

Time is in integer ticks (scenario/ticks.py); steps never accumulate round-off.
"""
from __future__ import annotations

import copy
import dataclasses
import time as _time
from dataclasses import dataclass, field
from typing import Iterable, Mapping, NamedTuple, Sequence

import numpy as np

from robomould.master.cosim.acceleration import make_accelerator
from robomould.master.cosim.connections import APPROXIMATIONS, Connection, Exchange, PowerBond
from robomould.master.cosim.energy import EnergyMonitor
from robomould.master.cosim.slave import Slave
from robomould.scenario.errors import UserError
from robomould.scenario.schema import SCHEMA
from robomould.scenario.ticks import to_seconds

__all__ = ["Scheme", "Jacobi", "GaussSeidel", "Iterative", "Inputs", "Advance", "StepStats", "SCHEMES",
           "register_scheme", "make_scheme"]

_COSIM = SCHEMA["cosim"]   # the scenario schema holds the defaults the schemes share with it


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
    #: per slave its wall-clock counters (variables timing.*, name without the prefix) at the end
    slave_timing: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def max_iterations(self) -> int:
        return max(self.iterations, default=0)


class Inputs(NamedTuple):
    """What each connection gives its input over one step (arrays over the connections)."""

    value: np.ndarray    # the held value (or, with a rate input, the ramp's start value)
    rate: np.ndarray     # the ramp's slope (0 where held)
    linear: np.ndarray   # bool: the approximation is linear (for the end-of-step value)


class Advance(NamedTuple):
    """What :meth:`Scheme.advance` returns."""

    values: np.ndarray        # connection values at the step's end (before the consistency pass)
    iterations: int = 1
    converged: bool = True


@dataclass
class Scheme:
    """Base of the coupling schemes (the options are dataclass fields; the run state is not).

    ``System.run`` calls :meth:`start` (a bound copy for one run: the options object itself is
    never changed), :meth:`initialize`, then :meth:`step` per communication interval.  For a
    subclass: :meth:`advance` (required), :meth:`prepare` (checks and precomputation at start),
    :meth:`inputs_at_step_end`; build inputs with :meth:`held`, step with :meth:`step_slave`,
    read with :meth:`read_outputs`.
    """

    extrapolation: str = field(default=_COSIM["extrapolation"].default, kw_only=True)
    consistent_outputs: bool = field(default=True, kw_only=True)

    # ----------------------------------------------------------------- subclass interface
    def prepare(self) -> None:
        """Check the options against the slaves and precompute (called once per run)."""

    def advance(self, t: float, h: float) -> Advance:
        """Step every slave from t to t + h (s); the connection values at t + h."""
        raise NotImplementedError

    def inputs_at_step_end(self, slave: str, sources: Iterable[str]) -> bool:
        """True if ``slave``'s inputs from ``sources`` are built from the sources' end-of-step
        values (interpolated or iterated), False if extrapolated from the step start."""
        raise NotImplementedError

    # ----------------------------------------------------------------- run set-up
    def start(self, slaves: Mapping[str, Slave], connections: Sequence[Connection],
              bonds: Sequence[PowerBond] = ()) -> "Scheme":
        """A copy of this scheme bound to one run's slaves, connections and power bonds."""
        if self.extrapolation not in APPROXIMATIONS:
            raise UserError(f"extrapolation = {self.extrapolation!r}: allowed {', '.join(APPROXIMATIONS)}")
        run = copy.copy(self)
        run._bind(slaves, connections, bonds)
        return run

    def _bind(self, slaves, connections, bonds) -> None:
        self.slaves = slaves
        self.conns = list(connections)
        for c in self.conns:
            if (c.approx or self.extrapolation) not in APPROXIMATIONS:
                raise UserError(f"connection {c.src}.{c.src_var} -> {c.dst}.{c.dst_var}: approx = "
                                f"{c.approx!r}, allowed {', '.join(APPROXIMATIONS)}")
        self.linear = np.array([(c.approx or self.extrapolation) == "linear" for c in self.conns], dtype=bool)
        self._has_rate = np.array([c.rate is not None for c in self.conns], dtype=bool)
        self._any_linear, self._any_rate = bool(self.linear.any()), bool(self._has_rate.any())
        self._no_rate = np.zeros(len(self.conns))  # the rates of held inputs (read-only: shared by every step)
        self._no_rate.flags.writeable = False
        self._mean = np.array([c.mean for c in self.conns], dtype=bool)
        self.exchange = Exchange(slaves, self.conns, EnergyMonitor.work_outputs(slaves, bonds))
        self.energy = EnergyMonitor(slaves, bonds, self.exchange)
        n = len(self.conns)
        self.held_used = np.zeros(n)  # mean input value each connection gave over the last step
        self.y0 = np.zeros(n)         # connection values at the current communication point
        self.yprev = np.zeros(n)      # ... at the previous one
        self.hprev = 0.0              # previous interval (s); 0 = no history yet
        self.hprev2 = 0.0             # the one before (spacing of step means: (hprev + hprev2) / 2)
        self.stats = StepStats(slave_time_s={s: 0.0 for s in slaves})
        self.prepare()

    def initialize(self) -> None:
        """Read the connection values at the first communication point."""
        y = self.read_outputs()
        if self.consistent_outputs:
            y = self.exchange.settle(y)
        self.y0 = y
        self.yprev = y.copy()
        self.hprev = self.hprev2 = 0.0
        self.energy.start()

    # ----------------------------------------------------------------- one step
    def step(self, t_tick: int, h_tick: int) -> list[float]:
        """One communication step from tick t over h ticks; returns each bond's energy residual (J)."""
        t, h = to_seconds(t_tick), to_seconds(h_tick)
        y1, iterations, converged = self.advance(t, h)
        if self.consistent_outputs:
            y1 = self.exchange.settle(y1)
        self.yprev, self.y0, self.hprev, self.hprev2 = self.y0, y1, h, self.hprev
        st = self.stats
        st.steps += 1
        st.intervals.append(h)
        st.iterations.append(iterations)
        st.not_converged += not converged
        res = self.energy.residual(h, self.held_used)
        st.residuals.append(float(sum(res)) if res else 0.0)
        return res

    # ----------------------------------------------------------------- helpers for the schemes
    def read_outputs(self, only: Sequence[str] | None = None, into: np.ndarray | None = None) -> np.ndarray:
        """Connection values from one get per source slave (``only``: these slaves; the others'
        entries are kept from ``into`` or the current values)."""
        return self.exchange.read(np.array(self.y0) if into is None else into, only)

    def held(self, h: float, y1: np.ndarray | None = None, linear=None) -> Inputs:
        """The inputs per connection for a step of h seconds.

        y1 None: extrapolate from the last two communication points; else interpolate
        between the step start and y1.  ``linear``: override the connections' approximations
        (a bool or a mask).  With a rate input the value is the start value and the rate the
        slope; without it, the polynomial's midpoint value (same integral over the step).

        Step means (``Connection.mean``): y0 is the mean over the last step, located at its
        midpoint, so the line through the last two means is evaluated at the new step's
        midpoint, (h + hprev)/2 ahead (a point-value reading lags by h/2 and is first order);
        interpolating, y1 already is the mean over this very step and is given as it is.
        """
        if linear is None:
            if not self._any_linear:   # every connection holds its value: no slope to form
                return Inputs(self.y0 if y1 is None else y1, self._no_rate, self.linear)
            lin = self.linear
        else:
            lin = np.broadcast_to(np.asarray(linear, dtype=bool), self.y0.shape)
            if not lin.any():
                return Inputs(self.y0 if y1 is None else y1, np.zeros_like(self.y0), lin)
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
        slope = np.where(lin, slope, 0.0)
        # the line's value at the step start (the last mean lies hprev/2 before it)
        start = self.y0 + np.where(mean, 0.5 * self.hprev, 0.0) * slope
        linear_value = np.where(self._has_rate, start, start + 0.5 * h * slope)
        return Inputs(np.where(lin, linear_value, zoh), slope, lin)

    def end_guess(self, h: float) -> np.ndarray:
        """The extrapolation's value at the step's end (zoh: the current value)."""
        slope = self.held(h).rate
        return np.where(self.linear, self.y0 + slope * np.where(self._mean, 0.5 * (h + self.hprev), h), self.y0)

    def _end_values(self, h: float, u: Inputs) -> np.ndarray:
        """Value of each input's approximation at the step's end (for feedthrough reads)."""
        end_linear = np.where(self._has_rate, u.value + u.rate * h,
                              np.where(self._mean, u.value + 0.5 * h * u.rate, 2.0 * u.value - self.y0))
        return np.where(u.linear, end_linear, u.value)

    def step_slave(self, name: str, t: float, h: float, u: Inputs) -> None:
        """Set ``name``'s inputs from ``u``, step it from t by h, and (feedthrough) set the
        inputs' end-of-step values so that its outputs read next belong to t + h."""
        self.exchange.write(name, u.value, u.rate)
        idx = self.exchange.inputs_of(name)
        if len(idx):
            if self._any_rate:
                self.held_used[idx] = u.value[idx] + np.where(self._has_rate[idx], 0.5 * h * u.rate[idx], 0.0)
            else:  # (the same sum: no input follows a ramp)
                self.held_used[idx] = u.value[idx] + 0.0
        t0 = _time.perf_counter()
        self.slaves[name].do_step(t, h)
        self.stats.slave_time_s[name] += _time.perf_counter() - t0
        if name in self.exchange.feedthrough:
            self.exchange.write(name, self._end_values(h, u), None)

    # ----------------------------------------------------------------- checkpoints
    _STATE_FIELDS = ("y0", "yprev", "hprev", "hprev2", "held_used")

    def get_master_state(self) -> dict:
        """Everything the next step depends on besides the slaves' own states (deep copy, only
        plain Python and numpy objects, so a saved state does not depend on module paths)."""
        st = {k: copy.deepcopy(getattr(self, k)) for k in self._STATE_FIELDS}
        st.update(copy.deepcopy(self.energy.get_state()))
        st["stats"] = dataclasses.asdict(self.stats)
        return st

    def set_master_state(self, st: dict) -> None:
        if "hprev2" not in st:   # a checkpoint written before step means were known
            st = dict(st, hprev2=st["hprev"])
        for k in self._STATE_FIELDS:
            setattr(self, k, copy.deepcopy(st[k]))
        self.energy.set_state(copy.deepcopy(st))
        stats = st["stats"]
        self.stats = copy.deepcopy(stats) if isinstance(stats, StepStats) else StepStats(**copy.deepcopy(stats))


# --------------------------------------------------------------------------- the registry
#: coupling schemes by name (``System.run(algorithm="...")``, the scenario's cosim.algorithm)
SCHEMES: dict[str, type[Scheme]] = {}


def register_scheme(name: str, cls: type[Scheme] | None = None):
    """Add a :class:`Scheme` subclass under ``name`` (usable as a decorator)."""
    def add(c):
        if not (isinstance(c, type) and issubclass(c, Scheme)):
            raise TypeError(f"register_scheme({name!r}): {c!r} is not a Scheme subclass")
        if name in SCHEMES and SCHEMES[name] is not c:
            raise ValueError(f"scheme name {name!r} is taken by {SCHEMES[name].__name__}")
        SCHEMES[name] = c
        return c
    return add if cls is None else add(cls)


def make_scheme(algorithm, **options) -> Scheme:
    """A scheme from a registered name and its options, or a :class:`Scheme` object as it is."""
    if isinstance(algorithm, Scheme):
        if options:
            raise UserError(f"give {', '.join(options)} inside the algorithm object, not both")
        return algorithm
    cls = SCHEMES.get(algorithm) if isinstance(algorithm, str) else None
    if cls is None:
        raise UserError(f"algorithm = {algorithm!r}: allowed {', '.join(repr(n) for n in SCHEMES)} "
                        "or a Scheme object (Jacobi, GaussSeidel, Iterative, ...)")
    return cls(**options)


# --------------------------------------------------------------------------- the schemes
@register_scheme("jacobi")
@dataclass
class Jacobi(Scheme):
    """All slaves step in parallel from the same communication point (explicit)."""

    def advance(self, t, h):
        u = self.held(h)
        for s in self.slaves:
            self.step_slave(s, t, h, u)
        return Advance(self.read_outputs())

    def inputs_at_step_end(self, slave, sources):
        return False


@register_scheme("gauss_seidel")
@dataclass
class GaussSeidel(Scheme):
    """Slaves step one after the other in ``order`` (None: the order they were added); a later
    one gets the values the earlier ones have just computed (interpolated), the others
    extrapolated."""

    order: Sequence[str] | None = None

    def prepare(self):
        order = list(self.slaves) if self.order is None else list(self.order)
        if sorted(order) != sorted(self.slaves):
            raise UserError(f"GaussSeidel order = {order!r}: must list every slave once ({', '.join(self.slaves)})")
        self._sequence = order
        # per position in the order: which connections come from slaves stepped before it
        self._from_done = [np.array([c.src in order[:k] for c in self.conns], dtype=bool) for k in range(len(order))]

    def advance(self, t, h):
        y1 = np.array(self.y0)
        ext = self.held(h)
        for k, s in enumerate(self._sequence):
            self.step_slave(s, t, h, self.inputs(k, h, y1, ext))
            self.read_outputs(only=[s], into=y1)
        return Advance(y1)

    def inputs(self, k: int, h: float, y1: np.ndarray, ext: Inputs) -> Inputs:
        """Inputs of the k-th slave in the order: interpolated towards ``y1`` (the values of
        this step so far) from the slaves stepped before it, ``ext`` (extrapolated) otherwise."""
        new = self.held(h, y1)
        m = self._from_done[k]
        return Inputs(np.where(m, new.value, ext.value), np.where(m, new.rate, ext.rate),
                      np.where(m, new.linear, ext.linear))

    def inputs_at_step_end(self, slave, sources):
        if self.order is None:
            raise UserError("GaussSeidel(order=None): the order is known only once the slaves are")
        order = list(self.order)
        return all(order.index(s) < order.index(slave) for s in sources)


@register_scheme("iterative")
@dataclass
class Iterative(Scheme):
    """Strong coupling: each step is repeated from saved FMU states until the exchanged
    end-of-step values converge (|Δy| <= atol + rtol |y| for every connection).

    The held inputs are built from the step-start value and the current end-value guess
    with each connection's approximation (zoh: end value, i.e. implicit Euler; linear: the
    midpoint or ramp, i.e. trapezoidal).  The next guess comes from the ``accelerator``
    (master/cosim/acceleration.py: "iqn" IQN-ILS by default, "aitken", "relaxation") with
    relaxation ``omega``.  A step not converged after ``max_iterations`` is counted in the
    stats (``strict=True``: an error).  Defaults are the scenario schema's.
    """

    max_iterations: int = _COSIM["max_iterations"].default
    rtol: float = _COSIM["iteration_rtol"].default
    atol: float = _COSIM["iteration_atol"].default
    omega: float = 1.0
    accelerator: str = "iqn"
    strict: bool = False

    def prepare(self):
        if isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, int) \
                or self.max_iterations < 1:
            raise UserError(f"Iterative.max_iterations = {self.max_iterations!r}: must be an integer >= 1")
        for name in ("rtol", "atol"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0:
                raise UserError(f"Iterative.{name} = {v!r}: must be a number >= 0")
        self._acc = make_accelerator(self.accelerator, self.omega)

    def advance(self, t, h):
        states = {s: sl.get_state() for s, sl in self.slaves.items()}
        try:
            y = self.end_guess(h)   # initial guess of the end values: the extrapolation's end point
            scale = self.atol + self.rtol * np.abs(self.y0)  # residuals in units of the tolerance
            self._acc.reset()
            for it in range(1, self.max_iterations + 1):
                if it > 1:
                    for s, sl in self.slaves.items():
                        sl.set_state(states[s])
                u = self.held(h, y)
                for s in self.slaves:
                    self.step_slave(s, t, h, u)
                g = self.read_outputs()
                if self.consistent_outputs:
                    g = self.exchange.settle(g)
                r = g - y
                if np.all(np.abs(r) <= self.atol + self.rtol * np.abs(g)):
                    return Advance(g, it)
                y = self._acc.update(y, g, r, r / scale)
            if self.strict:
                raise UserError(f"iterative coupling did not converge at t = {t:.9g} s (h = {h:.3g} s) in "
                                f"{self.max_iterations} iterations; max residual {np.max(np.abs(r)):.3g}")
            return Advance(g, self.max_iterations, converged=False)
        finally:
            for s, sl in self.slaves.items():
                sl.free_state(states[s])

    def inputs_at_step_end(self, slave, sources):
        return True
