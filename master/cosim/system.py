"""The Python API for master scripts: couple any FMUs in a few lines.

    from robomould.master.cosim import System, Jacobi, Adaptive, MemoryObserver

    sys = System()
    sys.add_fmu("m1", "out/Mass1.fmu", parameters={"k1": 39.48})
    sys.add_fmu("m2", "out/Mass2.fmu")
    sys.connect("m1.x1", "m2.x1")
    sys.connect("m1.v1", "m2.v1")
    sys.connect("m2.Fc", "m1.Fc")
    obs = MemoryObserver(["m1.x1", "m2.x2"])
    result = sys.run(Jacobi(extrapolation="linear"), interval=1e-3, end=1.0, observers=[obs])

``algorithm``: a scheme object (:class:`Jacobi`, :class:`GaussSeidel` (``order=[...]``),
:class:`Iterative`, ...) or a name registered in ``master.cosim.schemes.SCHEMES`` ("jacobi",
"gauss_seidel" (order of ``add_*``), "iterative", ...).
``interval``: seconds (fixed), or :class:`Adaptive` (needs ``power_bond``s).
A :class:`System` is a description: every ``run`` instantiates fresh slaves, so one
system can be run with several schemes and intervals (convergence studies).
See docs/master.md.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from robomould.master.cosim.connections import Connection, PowerBond
from robomould.master.cosim.from_scenario import scheme_from_scenario
from robomould.master.cosim.intervals import Adaptive, Fixed, PIController, make_interval
from robomould.master.cosim.observers import Observer, RunInfo
from robomould.master.cosim.schemes import GaussSeidel, Iterative, Jacobi, Scheme, StepStats, make_scheme
from robomould.master.cosim.slave import FMUSlave, PythonSlave, Slave
from robomould.scenario.errors import UserError
from robomould.scenario.ticks import exact_ticks, to_seconds, to_ticks

__all__ = ["System", "RunResult", "Jacobi", "GaussSeidel", "Iterative", "Adaptive", "Fixed", "scheme_from_scenario"]

_MASTER_VARS = {"master.interval": "s", "master.energy_residual": "J", "master.iterations": "1"}


def _collect_timing(slaves) -> dict[str, dict[str, float]]:
    """Each slave's wall-clock counters: its Real variables named ``timing.*`` (seconds since
    instantiation, e.g. the time inside the model's own step), read once at the end of a run."""
    out = {}
    for name, sl in slaves.items():
        names = [v for v, info in sl.variables.items() if v.startswith("timing.") and info.type == "Real"]
        if names:
            out[name] = {v[len("timing."):]: float(x) for v, x in zip(names, sl.get(names))}
    return out


@dataclass
class RunResult:
    stats: StepStats
    end_tick: int
    wall_s: float
    slaves: dict[str, Slave]

    @property
    def steps(self) -> int:
        return self.stats.steps


def _split(ref: str, what: str) -> tuple[str, str]:
    slave, sep, var = ref.partition(".")
    if not sep or not slave or not var:
        raise UserError(f"{what} = {ref!r}: expected 'slave.variable'")
    return slave, var


class System:
    """A set of slaves, their parameters, connections and power bonds."""

    def __init__(self):
        self._factories: dict[str, Callable[[], Slave]] = {}
        self._params: dict[str, dict[str, Any]] = {}
        self.connections: list[Connection] = []
        self.bonds: list[PowerBond] = []

    # ---------------------------------------------------------------- building
    def add_fmu(self, name: str, path: str | Path, parameters: Mapping[str, Any] | None = None,
                logging_on: bool = True) -> None:
        """An FMI 2.0 co-simulation FMU (loaded with fmpy at each run)."""
        p = Path(path)
        if not p.is_file():
            raise UserError(f"FMU {str(p)!r} for slave {name!r} does not exist")
        self._add(name, lambda: FMUSlave(p, name, logging_on=logging_on), parameters)

    def add_python(self, name: str, cls: type, parameters: Mapping[str, Any] | None = None) -> None:
        """A pythonfmu slave class run in-process, without FMI (tests, overhead benchmarks)."""
        self._add(name, lambda: PythonSlave(cls, name), parameters)

    def add_slave(self, name: str, factory: Callable[[], Slave], parameters=None) -> None:
        """Any :class:`master.slave.Slave` implementation (a factory: one fresh slave per run)."""
        self._add(name, factory, parameters)

    def _add(self, name: str, factory, parameters) -> None:
        if not name or "." in name or name == "master":
            raise UserError(f"slave name {name!r}: must be non-empty, without '.', not 'master'")
        if name in self._factories:
            raise UserError(f"slave {name!r} added twice")
        self._factories[name] = factory
        self._params[name] = dict(parameters or {})

    def connect(self, src: str, dst: str, approx: str | None = None, rate: str | None = None,
                mean: bool = False) -> None:
        """Output ``src`` ("A.out") feeds input ``dst`` ("B.in"); ``approx`` "zoh"/"linear"
        overrides the scheme's extrapolation for this connection; ``rate`` ("B.in_rate") is
        the destination's rate input, if it has one; ``mean``: ``src`` is the mean over the
        step just taken (e.g. PowderDEM's wrench), which linear extrapolation must place at
        the step's midpoint to stay second order."""
        s, sv = _split(src, "connect source")
        d, dv = _split(dst, "connect destination")
        r = None
        if rate is not None:
            rs, r = _split(rate, "connect rate")
            if rs != d:
                raise UserError(f"connect rate = {rate!r}: must be an input of {d!r}")
        if any(c.dst == d and c.dst_var == dv for c in self.connections):
            raise UserError(f"input {dst} is already connected")
        self.connections.append(Connection(s, sv, d, dv, approx, r, bool(mean)))

    def power_bond(self, flow_out: Sequence[str], effort_in: Sequence[str], effort_out: Sequence[str],
                   flow_in: Sequence[str], work: tuple[str, str] | None = None) -> None:
        """Declare a power bond between slave a (owns ``flow_out``/``effort_in``) and slave b
        (``effort_out``/``flow_in``); ``work``: the two interface-work outputs, if any."""
        def side(refs, what):
            refs = [refs] if isinstance(refs, str) else list(refs)
            pairs = [_split(r, what) for r in refs]
            if len({p[0] for p in pairs}) != 1:
                raise UserError(f"power_bond {what} = {refs!r}: all of one slave")
            return pairs[0][0], tuple(p[1] for p in pairs)
        a, fo = side(flow_out, "flow_out")
        a2, ei = side(effort_in, "effort_in")
        b, eo = side(effort_out, "effort_out")
        b2, fi = side(flow_in, "flow_in")
        if a != a2 or b != b2 or len(fo) != len(ei) or len(eo) != len(fi):
            raise UserError("power_bond: flow_out/effort_in must be one slave's, effort_out/flow_in the other's, "
                            "with equal lengths")
        wa = wb = None
        if work is not None:
            (sa, wa), (sb, wb) = _split(work[0], "work"), _split(work[1], "work")
            if (sa, sb) != (a, b):
                raise UserError(f"power_bond work = {work!r}: expected ('{a}.…', '{b}.…')")
        self.bonds.append(PowerBond(a, fo, ei, b, eo, fi, wa, wb))

    # ---------------------------------------------------------------- running
    def _check(self, slaves: dict[str, Slave]) -> None:
        for c in self.connections:
            for s in (c.src, c.dst):
                if s not in slaves:
                    raise UserError(f"connection {c.src}.{c.src_var} -> {c.dst}.{c.dst_var}: no slave {s!r}")
            if slaves[c.src].var(c.src_var).causality not in ("output", "parameter", "calculatedParameter"):
                raise UserError(f"connection source {c.src}.{c.src_var} is not an output")
            for v in [c.dst_var] + ([c.rate] if c.rate else []):
                if slaves[c.dst].var(v).causality != "input":
                    raise UserError(f"connection destination {c.dst}.{v} is not an input")
        for b in self.bonds:
            for s, names in ((b.a, b.flow_out + b.effort_in), (b.b, b.effort_out + b.flow_in)):
                for n in names:
                    slaves[s].var(n)

    def run(self, algorithm="jacobi", interval: float | Fixed | Adaptive = 1e-3, end: float = 1.0,
            observers: Sequence[Observer] = (), start: float = 0.0, extrapolation: str | None = None,
            progress: Callable[[float, float], None] | None = None,
            checkpoint: Callable[[dict], None] | None = None, checkpoint_interval: float | None = None,
            resume_state: dict | None = None, propagate_initial_values: bool = True) -> RunResult:
        """Run from ``start`` to ``end`` (s); returns stats (steps, iterations, residuals, timings).

        ``checkpoint(state)`` is called every ``checkpoint_interval`` seconds of simulated time, at a
        communication point where every sampling observer has just recorded, with a picklable
        master state (every slave's serialised FMU state, the coupling history, the step
        controller).  Passing such a state as ``resume_state`` continues the run from there to the
        same result (observers are told ``RunInfo.resumed``).

        ``propagate_initial_values``: connected inputs get their sources' initial outputs before
        the destination leaves initialisation mode (see ``_initialise``); False initialises every
        slave on its inputs' start values, as libcosim's fixed-step execution does."""
        alg = make_scheme(algorithm, **({} if extrapolation is None else {"extrapolation": extrapolation}))
        ival = make_interval(interval)
        t0, t_end = to_ticks(start, "start"), to_ticks(end, "end")
        if t_end <= t0:
            raise UserError(f"end = {end!r} s: must be after start = {start!r} s")
        if isinstance(ival, Fixed):
            if not ival.interval > 0:
                raise UserError(f"interval = {ival.interval!r}: must be a positive number of seconds")
            h_fixed = exact_ticks(ival.interval, "interval")
            ctrl = None
        else:
            if not self.bonds:
                raise UserError("an Adaptive interval needs at least one power_bond (the energy residual)")
            ctrl = PIController(ival)
            h_fixed = None
        sample = {}
        for ob in observers:
            if ob.interval is not None:
                k = exact_ticks(ob.interval, "observer interval (cosim.output_interval_s)")
                if h_fixed is not None and k % h_fixed:
                    raise UserError(f"observer interval (cosim.output_interval_s) {ob.interval} s is not a multiple of the coupling "
                                    f"interval {ival.interval} s")
                sample[id(ob)] = k
        wall0 = _time.perf_counter()
        slaves: dict[str, Slave] = {}
        try:
            for name, factory in self._factories.items():
                slaves[name] = factory()
            self._check(slaves)
            self._initialise(slaves, to_seconds(t0), propagate_initial_values)
            coupling = alg.start(slaves, self.connections, self.bonds)
            coupling.initialize()
            init_s = _time.perf_counter() - wall0
            if resume_state is not None:
                t0 = self._restore(resume_state, slaves, coupling, ctrl, t_end)
            coupling.stats.init_s = init_s
            units = {f"{s}.{v}": info.unit for s, sl in slaves.items() for v, info in sl.variables.items()}
            units.update(_MASTER_VARS)
            desc = f"{type(alg).__name__}({alg}) interval={ival}"
            readers = [self._reader(ob, slaves) for ob in observers]
            master_vals = {"master.interval": 0.0, "master.energy_residual": 0.0, "master.iterations": 0.0}
            for ob, rd in zip(observers, readers):
                ob.start(RunInfo(units, t0, desc, resumed=resume_state is not None))
                ob.record(t0, rd(master_vals))
            t = t0
            if checkpoint is not None:
                if not (checkpoint_interval and checkpoint_interval > 0):
                    raise UserError(f"checkpoint_interval = {checkpoint_interval!r}: must be a positive number "
                                    "of seconds with a checkpoint callback")
                k_ck = exact_ticks(checkpoint_interval, "checkpoint interval")
                next_ck = (t // k_ck + 1) * k_ck
            loop0 = _time.perf_counter()
            while t < t_end:
                h = h_fixed if ctrl is None else ctrl.ticks()
                h = min(h, t_end - t)
                if ctrl is not None:  # adaptive steps land on every sampling point
                    for k in sample.values():
                        nxt = (t // k + 1) * k
                        h = min(h, nxt - t)
                res = coupling.step(t, h)
                t += h
                resid = coupling.stats.residuals[-1]
                if ctrl is not None:
                    ctrl.next(max((abs(r) for r in res), default=0.0))
                master_vals = None
                for ob, rd in zip(observers, readers):
                    k = sample.get(id(ob))
                    if k is None or t % k == 0 or t == t_end:
                        if master_vals is None:
                            master_vals = {"master.interval": to_seconds(h), "master.energy_residual": resid,
                                           "master.iterations": float(coupling.stats.iterations[-1])}
                        ob.record(t, rd(master_vals))
                if checkpoint is not None and t >= next_ck and t < t_end and all(t % k == 0 for k in sample.values()):
                    checkpoint(self._snapshot(t, slaves, coupling, ctrl))
                    next_ck = (t // k_ck + 1) * k_ck
                if progress is not None:
                    progress(to_seconds(t), to_seconds(t_end))
            coupling.stats.loop_s = _time.perf_counter() - loop0
            coupling.stats.slave_timing = _collect_timing(slaves)
            coupling.stats.wall_s = _time.perf_counter() - wall0
            return RunResult(coupling.stats, t, coupling.stats.wall_s, slaves)
        finally:
            for ob in observers:
                try:
                    ob.finish()
                except Exception:  # a failing observer must not hide the run's own error
                    pass
            for sl in slaves.values():
                sl.terminate()

    def _initialise(self, slaves: dict[str, Slave], t0: float, propagate: bool = True) -> None:
        """Initialise the slaves so that each starts from its sources' initial outputs.

        All enter initialisation mode with their parameters; then a slave leaves it once every
        slave feeding it has, after its connected inputs were set to those sources' initial
        outputs (so, e.g., a powder bed is settled where the robot really holds the mould).  In a
        dependency cycle the first-added waiting slave goes first, on its inputs' start values."""
        for name, sl in slaves.items():
            sl.enter_init(t0, self._params[name])
            if not propagate:
                sl.exit_init()
        pending = list(slaves) if propagate else []
        done: set[str] = set()
        while pending:
            ready = [n for n in pending
                     if all(c.src in done or c.src == n for c in self.connections if c.dst == n)]
            name = ready[0] if ready else pending[0]
            conns = [c for c in self.connections if c.dst == name and c.src in done]
            by_src: dict[str, list[Connection]] = {}
            for c in conns:
                by_src.setdefault(c.src, []).append(c)
            for src, cs in by_src.items():
                vals = slaves[src].get([c.src_var for c in cs])
                slaves[name].set([c.dst_var for c in cs], vals)
            slaves[name].exit_init()
            done.add(name)
            pending.remove(name)

    @staticmethod
    def _snapshot(t: int, slaves: dict[str, Slave], coupling: Scheme, ctrl) -> dict:
        states = {}
        for name, sl in slaves.items():
            st = sl.get_state()
            try:
                states[name] = sl.serialize_state(st)
            finally:
                sl.free_state(st)
        return {"tick": t, "slaves": states, "coupling": coupling.get_master_state(),
                "controller": None if ctrl is None else (ctrl.h, ctrl.err_prev)}

    @staticmethod
    def _restore(state: dict, slaves: dict[str, Slave], coupling: Scheme, ctrl, t_end: int) -> int:
        if set(state.get("slaves", {})) != set(slaves):
            raise UserError(f"resume state holds slaves {sorted(state.get('slaves', {}))}, the system has "
                            f"{sorted(slaves)}")
        t = int(state["tick"])
        if t >= t_end:
            raise UserError(f"resume state is at {to_seconds(t)} s, not before the end time {to_seconds(t_end)} s")
        for name, sl in slaves.items():
            st = sl.deserialize_state(state["slaves"][name])
            try:
                sl.set_state(st)
            finally:
                sl.free_state(st)
        coupling.set_master_state(state["coupling"])
        if ctrl is not None and state.get("controller") is not None:
            ctrl.h, ctrl.err_prev = state["controller"]
        return t

    @staticmethod
    def _reader(ob: Observer, slaves: dict[str, Slave]):
        """A function returning the observer's values in its name order (one get per slave)."""
        per: dict[str, list[tuple[int, str]]] = {}
        for i, ref in enumerate(ob.names):
            s, v = _split(ref, "observer variable")
            if s != "master":
                if s not in slaves:
                    raise UserError(f"observer variable {ref!r}: no slave {s!r}")
                slaves[s].var(v)
            elif ref not in _MASTER_VARS:
                raise UserError(f"observer variable {ref!r}: master offers {', '.join(_MASTER_VARS)}")
            per.setdefault(s, []).append((i, v))
        n = len(ob.names)

        # Reals in one get per slave; Integer/Boolean observables one by one, as floats
        reals = {s: [(i, v) for i, v in items if s == "master" or slaves[s].var(v).type == "Real"]
                 for s, items in per.items()}
        others = {s: [(i, v) for i, v in items if s != "master" and slaves[s].var(v).type != "Real"]
                  for s, items in per.items()}
        for s, items in others.items():
            for _, v in items:
                if slaves[s].var(v).type == "String":
                    raise UserError(f"observer variable {s}.{v} is a String; observers record numbers")

        master_items = reals.pop("master", [])
        plans = [(slaves[s], tuple(v for _, v in items), np.array([i for i, _ in items], dtype=np.intp))
                 for s, items in reals.items() if items]
        # per slave one get of its Integer observables and one of its Boolean ones
        other_items = []
        for s, items in others.items():
            for kind in ("Integer", "Enumeration", "Boolean"):
                sel = [(i, v) for i, v in items if slaves[s].var(v).type == kind]
                if sel:
                    other_items.append((slaves[s], tuple(v for _, v in sel), [i for i, _ in sel]))

        def read(master_vals):
            out = np.empty(n)
            for i, v in master_items:
                out[i] = master_vals[f"master.{v}"]
            for sl, names, idx in plans:
                out[idx] = sl.get(names)
            for sl, names, idx in other_items:
                for i, x in zip(idx, sl.get_values(names)):
                    out[i] = float(x)
            return out
        return read
