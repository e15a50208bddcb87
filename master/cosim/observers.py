"""Observers: where the master's results go.

An observer names the variables it wants (``"slave.variable"``; the pseudo-slave
``master`` offers ``master.interval`` [s], ``master.energy_residual`` [J, per step, summed
over the power bonds] and ``master.iterations``) and optionally a sampling ``interval``
(s; None = every communication point).  The master calls ``start(info)`` once, then
``record(tick, values)`` at t0 and at each sampled communication point, then ``finish()``.

- :class:`MemoryObserver` keeps arrays in memory (tests, small scripts).
- :class:`HDF5Writer` appends to an HDF5 file as it goes: SWMR mode (readable while the run
  is going: ``h5py.File(path, "r", swmr=True)``), flushed every ``flush_every`` records and at
  least every ``flush_s`` seconds of wall time, so a killed run leaves a readable file up
  to its last flush.  Every dataset has ``unit``, ``shape`` and ``frame`` attributes; the
  root has the provenance attributes (master/provenance.py).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from robomould.scenario.errors import UserError
from robomould.scenario.ticks import to_seconds

__all__ = ["Observer", "MemoryObserver", "HDF5Writer", "RunInfo"]


@dataclass
class RunInfo:
    """What an observer learns at start: units of every observable name, t0, scheme text."""

    units: dict[str, str]
    t0_tick: int
    description: str = ""
    resumed: bool = False   # True: continuing a checkpointed run from t0_tick (already recorded)


class Observer:
    """Base class. ``variables``: list of names, or {dataset: [names]} to group components."""

    def __init__(self, variables: Sequence[str] | Mapping[str, Sequence[str]], interval: float | None = None):
        if isinstance(variables, Mapping):
            self.groups = {k: list(v) for k, v in variables.items()}
        else:
            self.groups = {n: [n] for n in variables}
        if not self.groups:
            raise UserError("observer: no variables given")
        self.names = [n for g in self.groups.values() for n in g]
        if interval is not None and not interval > 0:
            raise UserError(f"observer interval = {interval!r}: must be a positive number of seconds or None")
        self.interval = interval

    def start(self, info: RunInfo) -> None:
        pass

    def record(self, tick: int, values: np.ndarray) -> None:
        raise NotImplementedError

    def finish(self) -> None:
        pass


class MemoryObserver(Observer):
    """Keeps everything in memory: ``obs.t`` (s), ``obs[name]`` / ``obs[group]`` arrays."""

    def __init__(self, variables, interval: float | None = None):
        super().__init__(variables, interval)
        self._t: list[int] = []
        self._rows: list[np.ndarray] = []

    def record(self, tick: int, values: np.ndarray) -> None:
        self._t.append(tick)
        self._rows.append(np.array(values, dtype=float))

    @property
    def ticks(self) -> np.ndarray:
        return np.array(self._t, dtype=np.int64)

    @property
    def t(self) -> np.ndarray:
        return np.array([to_seconds(k) for k in self._t])

    def __getitem__(self, key: str) -> np.ndarray:
        data = np.array(self._rows)
        if key in self.groups and (len(self.groups[key]) > 1 or key not in self.names):
            cols = [self.names.index(n) for n in self.groups[key]]
            return data[:, cols]
        try:
            return data[:, self.names.index(key)]
        except ValueError:
            raise KeyError(f"observer has no variable {key!r}; it records {', '.join(self.names)}") from None


class HDF5Writer(Observer):
    """Append-as-you-go HDF5 results file (SWMR, flushed; see module docstring), a client of
    scenario.h5series.ResultsFile: one table at ``group`` with ``time`` [s], ``time_ticks``
    [ns] and one dataset per observer group (scalar: (n,), else (n, k) with the variables' names).

    frames: dataset -> frame name for the ``frame`` attribute (default "-", no frame);
    attrs: extra root attributes; scenario_toml: stored with the provenance.
    """

    def __init__(self, path: str | Path, variables, interval: float | None = None, *,
                 frames: Mapping[str, str] | None = None, attrs: Mapping[str, str] | None = None,
                 scenario_toml: str | None = None, flush_every: int = 100, flush_s: float = 2.0,
                 group: str = "/"):
        super().__init__(variables, interval)
        self.path = Path(path)
        self.frames = dict(frames or {})
        self.attrs = dict(attrs or {})
        self.scenario_toml = scenario_toml
        self.flush_every, self.flush_s = flush_every, flush_s
        self.group = group
        self._file = None
        self._cols = {key: [self.names.index(n) for n in names] for key, names in self.groups.items()}

    def start(self, info: RunInfo) -> None:
        from robomould.scenario.h5series import Column, ResultsFile
        from robomould.scenario.provenance import provenance_attrs
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if info.resumed:
            self._reopen(info)
            return
        f = ResultsFile(self.path, "w", flush_s=self.flush_s, swmr=True)
        for k, v in provenance_attrs(self.scenario_toml).items():
            f.h5.attrs[k] = v
        for k, v in self.attrs.items():
            f.h5.attrs[k] = v
        f.h5.attrs["master.description"] = info.description
        cols = {"time": Column((), "s", "-", "communication point time"),
                "time_ticks": Column((), "ns", "-", "time in integer ticks of 1 ns", dtype=np.int64)}
        for key, names in self.groups.items():
            units = {info.units.get(n, "") for n in names}
            unit = units.pop() if len(units) == 1 else "mixed: " + ", ".join(info.units.get(n, "") for n in names)
            tail = () if len(names) == 1 else (len(names),)
            cols[key] = Column(tail, unit, self.frames.get(key, "-"), attrs={"variables": ", ".join(names)})
        self._table = f.table(self.group, cols, block=self.flush_every, flush_on_write=True)
        f.start_swmr()  # from here on readers may open the file while we append
        self._file = f

    def _reopen(self, info: RunInfo) -> None:
        """Continue the file of a checkpointed run: drop the rows after the checkpoint."""
        from robomould.scenario.h5series import ResultsFile
        if not self.path.is_file():
            raise UserError(f"resume: results file {str(self.path)!r} does not exist")
        f = ResultsFile(self.path, "r+", flush_s=self.flush_s, swmr=True)
        ticks = f.h5[self.group]["time_ticks"][()]
        keep = int(np.searchsorted(ticks, info.t0_tick, side="right"))
        if keep == 0 or ticks[keep - 1] != info.t0_tick:
            f.h5.close()
            raise UserError(f"resume: results file {str(self.path)!r} has no record at the checkpoint time "
                            f"{to_seconds(info.t0_tick)} s (it was flushed before the checkpoint was taken?)")
        self._table = f.table(self.group, names=["time", "time_ticks"] + list(self.groups), block=self.flush_every,
                              flush_on_write=True)
        self._table.truncate(keep)
        f.h5.attrs["resumed_at_s"] = to_seconds(info.t0_tick)
        f.h5.flush()
        f.start_swmr()
        self._file = f
        self._skip_tick = info.t0_tick  # already in the file

    def record(self, tick: int, values: np.ndarray) -> None:
        if getattr(self, "_skip_tick", None) == tick:
            return
        v = np.array(values, dtype=float)
        row = {"time": tick / 1e9, "time_ticks": np.int64(tick)}
        for key, cols in self._cols.items():
            row[key] = v[cols[0]] if len(cols) == 1 else v[cols]
        self._table.append(row)
        self._file.tick()

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def finish(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
