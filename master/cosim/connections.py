"""Connections between slaves and the one get / one set per slave that moves their values.

A :class:`Connection` feeds one slave's output to another's input; a :class:`PowerBond`
declares a power port pair for the energy residual (master/cosim/energy.py).  An
:class:`Exchange` indexes the connections once per run: the connection values are one vector
``y`` (one entry per connection), filled by one ``get`` per source slave and given out by one
``set`` per destination slave.  Schemes never index slaves' variables themselves.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from robomould.master.cosim.slave import Slave

__all__ = ["Connection", "PowerBond", "Exchange", "APPROXIMATIONS"]

#: per-connection input approximations (see master/cosim/schemes.py)
APPROXIMATIONS = ("zoh", "linear")


@dataclass(frozen=True)
class Connection:
    """``src.src_var`` (output) -> ``dst.dst_var`` (input); ``approx`` None = the scheme's default;
    ``rate``: the destination's rate input (slope of the ramp), optional; ``mean``: the output
    is the mean over the step just taken (an impulse / h, as PowderDEM's wrench), not a value
    at the communication point (see ``Scheme.held``)."""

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


class Exchange:
    """Reads and writes the connection vector for a fixed set of slaves and connections.

    ``extra_reads``: (slave, output) pairs read along with the connected outputs in the same
    get (the bonds' interface works), available afterwards through :meth:`last`.
    """

    def __init__(self, slaves: Mapping[str, Slave], connections: Sequence[Connection],
                 extra_reads: Sequence[tuple[str, str]] = ()):
        self.slaves = slaves
        self.conns = list(connections)
        # per source slave: the output names read in one get per step, and where each
        # connection's value sits in that read
        names_of: dict[str, list[str]] = {}
        src_pos: list[tuple[str, int]] = []
        for c in self.conns:
            names = names_of.setdefault(c.src, [])
            if c.src_var not in names:
                names.append(c.src_var)
            src_pos.append((c.src, names.index(c.src_var)))
        self._extra_at: dict[tuple[str, str], int] = {}
        for s, v in extra_reads:
            names = names_of.setdefault(s, [])
            if v not in names:
                names.append(v)
            self._extra_at[(s, v)] = names.index(v)
        # vectorised scatter of each slave's read into the connection vector
        self._scatter = {s: (np.array([i for i, (src, _) in enumerate(src_pos) if src == s], dtype=np.intp),
                             np.array([j for src, j in src_pos if src == s], dtype=np.intp))
                         for s in names_of}
        self._src_read = {s: tuple(names) for s, names in names_of.items()}
        self._last_read: dict[str, np.ndarray] = {}
        # per destination slave: its inputs (values, then rate inputs) in one set per step
        dst: dict[str, list[int]] = {}
        for i, c in enumerate(self.conns):
            dst.setdefault(c.dst, []).append(i)
        self._dst_plan = {}
        for s, idx in dst.items():
            with_rate = [i for i in idx if self.conns[i].rate is not None]
            names = tuple([self.conns[i].dst_var for i in idx] + [self.conns[i].rate for i in with_rate])
            self._dst_plan[s] = (names, np.array(idx, dtype=np.intp), np.array(with_rate, dtype=np.intp))
        #: slaves with inputs whose outputs depend directly on them (re-read after setting inputs)
        self.feedthrough = [s for s, sl in slaves.items() if sl.feedthrough and s in dst]
        self.conn_of = {(c.dst, c.dst_var): i for i, c in enumerate(self.conns)}

    def inputs_of(self, slave: str) -> np.ndarray:
        """Indices of the connections feeding ``slave`` (empty: none)."""
        plan = self._dst_plan.get(slave)
        return plan[1] if plan is not None else np.zeros(0, dtype=np.intp)

    def read(self, y: np.ndarray, only: Sequence[str] | None = None) -> np.ndarray:
        """Fill ``y`` with the connection values of the source slaves (``only``: these slaves)
        from one get each; returns ``y``."""
        for s, names in self._src_read.items():
            if only is None or s in only:
                vals = self.slaves[s].get(names)
                self._last_read[s] = vals
                dst, src = self._scatter[s]
                y[dst] = vals[src]
        return y

    def last(self, slave: str, var: str) -> float | None:
        """An ``extra_reads`` output from the slave's latest read (None: not read yet)."""
        j = self._extra_at.get((slave, var))
        vals = self._last_read.get(slave)
        return None if j is None or vals is None else float(vals[j])

    def write(self, slave: str, value: np.ndarray, rate: np.ndarray | None = None) -> None:
        """Set ``slave``'s connected inputs from the connection vectors (rate inputs: ``rate``, 0 if None)."""
        plan = self._dst_plan.get(slave)
        if plan is None:
            return
        names, idx, with_rate = plan
        vals = value[idx]
        if len(with_rate):
            vals = np.concatenate([vals, np.zeros(len(with_rate)) if rate is None else rate[with_rate]])
        self.slaves[slave].set(names, vals)

    def settle(self, y: np.ndarray) -> np.ndarray:
        """Consistency pass at a communication point: feedthrough slaves get the connection
        values ``y`` as inputs and are re-read (repeated for chains of feedthrough)."""
        ft = self.feedthrough
        if not ft:
            return y
        for _ in range(len(ft)):
            for s in ft:
                self.write(s, y, None)
            y_new = self.read(np.array(y), only=ft)
            if np.array_equal(y_new, y):
                break
            y = y_new
        return y
