"""The interface energy residual of the power bonds (ECCO's idea), watched step by step.

For each :class:`PowerBond` the residual of a step is δE = ΔW_a + ΔW_b, the work that flowed
into both sides over it (J); exact coupling gives 0.  With both interface-work outputs given
(``work=``, integrated inside the FMUs) ΔW is their change over the step; else it is
estimated from the port values: the input each side held (the mean the scheme gave it) times
the trapezoidal mean of its flow output.  The coupling base calls :meth:`residual` after
every step; the adaptive interval (master/cosim/intervals.py) is driven by it.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from robomould.master.cosim.connections import Exchange, PowerBond
from robomould.master.cosim.slave import Slave

__all__ = ["EnergyMonitor"]


class EnergyMonitor:
    """Per-bond interface works and the per-step residual; its history is master state."""

    def __init__(self, slaves: Mapping[str, Slave], bonds: Sequence[PowerBond], exchange: Exchange):
        self.slaves, self.bonds, self.exchange = slaves, list(bonds), exchange
        self._work_prev: list[tuple[float, float]] = []
        self._ports_prev: list[tuple[np.ndarray, ...] | None] = []

    @staticmethod
    def work_outputs(slaves: Mapping[str, Slave], bonds: Sequence[PowerBond]) -> list[tuple[str, str]]:
        """(slave, output) of the interface works to read along with the connected outputs."""
        out = []
        for b in bonds:
            for s, v in ((b.a, b.work_a), (b.b, b.work_b)):
                if b.work_a and b.work_b and slaves[s].var(v).type == "Real":
                    out.append((s, v))
        return out

    def _ports(self, b: PowerBond):
        sa, sb = self.slaves[b.a], self.slaves[b.b]
        return (sa.get(list(b.flow_out)), sa.get(list(b.effort_in)),
                sb.get(list(b.effort_out)), sb.get(list(b.flow_in)))

    def _work(self, slave: str, var: str) -> float:
        """An interface-work output from the step's read of the slave (no FMI call of its own)."""
        w = self.exchange.last(slave, var)
        return float(self.slaves[slave].get_value(var)) if w is None else w

    def _works(self, b: PowerBond) -> tuple[float, float]:
        return self._work(b.a, b.work_a), self._work(b.b, b.work_b)

    def start(self) -> None:
        """Record the works / port values at the first communication point."""
        self._work_prev = [self._works(b) if (b.work_a and b.work_b) else (0.0, 0.0) for b in self.bonds]
        # the port values are needed only where no side reports its own interface work
        self._ports_prev = [None if (b.work_a and b.work_b) else self._ports(b) for b in self.bonds]

    def _held_or(self, slave: str, names, held: np.ndarray, fallback: np.ndarray) -> np.ndarray:
        idx = [self.exchange.conn_of.get((slave, n)) for n in names]
        return np.array([fallback[k] if i is None else held[i] for k, i in enumerate(idx)])

    def residual(self, h: float, held: np.ndarray) -> list[float]:
        """δE of each bond over the step of ``h`` s just taken (J), and move the history on.
        ``held``: the mean value each connection gave its input over that step."""
        out = []
        for i, b in enumerate(self.bonds):
            if b.work_a and b.work_b:
                wa, wb = self._works(b)
                wa0, wb0 = self._work_prev[i]
                out.append((wa - wa0) + (wb - wb0))
                self._work_prev[i] = (wa, wb)
            else:
                ports = self._ports(b)
                fo0, _, eo0, _ = self._ports_prev[i]
                fo1, ei1, eo1, fi1 = ports
                ei = self._held_or(b.a, b.effort_in, held, ei1)
                fi = self._held_or(b.b, b.flow_in, held, fi1)
                wa = h * float(ei @ (0.5 * (fo0 + fo1)))     # held input x trapezoidal output
                wb = -h * float((0.5 * (eo0 + eo1)) @ fi)
                out.append(wa + wb)
                self._ports_prev[i] = ports
        return out

    # the saved-state keys are those of the checkpoints written so far
    def get_state(self) -> dict:
        return {"_bond_work_prev": self._work_prev, "_bond_ports_prev": self._ports_prev}

    def set_state(self, st: dict) -> None:
        self._work_prev, self._ports_prev = st["_bond_work_prev"], st["_bond_ports_prev"]
