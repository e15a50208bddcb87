"""Incremental HDF5 results: the one writer of the project's results files, and its time series.

The building blocks (every results file is written with them):

- :func:`write_const` a documented fixed dataset (mesh, radii);
- :class:`Table` a set of resizable datasets in one group that grow together, one row per
  sample, rows buffered and written in blocks; ``truncate(n)`` drops everything after row n
  (a resumed run, a restored FMU state);
- :class:`ResultsFile` the file: its tables, flushed to disk at least every ``flush_s`` seconds
  of wall time, when a table that asks for it writes a block, and on close, so an interrupted
  run keeps what it computed; optionally in SWMR mode (readable while it is written).

Every stored array documents itself: attributes ``unit``, ``shape`` (e.g. "(n, 6)", n the row
count), ``frame`` and, where given, ``description``.

``SeriesWriter(path, names, scenario_toml)`` is the robot-only/co-simulation time series (see
SERIES: shape per sample, unit, frame, meaning) with provenance attributes; ``append(time,
**values)`` adds one sample.  ``read_series`` loads a file back as a dict of arrays.
"""
from __future__ import annotations

import os
import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import h5py
import numpy as np

from robomould.scenario.provenance import provenance_attrs

__all__ = ["SERIES", "Column", "Table", "ResultsFile", "write_const", "SeriesWriter", "read_series"]

# name -> (per-sample shape, unit, frame, description)
SERIES: dict[str, tuple[tuple[int, ...], str, str, str]] = {
    "time": ((), "s", "-", "Simulated time of each sample."),
    "robot/q": ((6,), "rad", "joint", "Joint angles J1..J6 (our DH-based joint coordinates)."),
    "robot/qd": ((6,), "rad/s", "joint", "Joint velocities."),
    "robot/qdd": ((6,), "rad/s^2", "joint", "Joint accelerations."),
    "robot/tau": ((6,), "N m", "joint", "Drive torques (motor side with joint_elasticity), positive in the sense "
                  "of q."),
    "robot/q_ref": ((6,), "rad", "joint", "Reference joint angles of the motion generator."),
    "robot/interface_work": ((), "J", "-", "Work done on the robot by the powder wrench, int (F.v + T.w) dt."),
    "mould/position": ((3,), "m", "world", "Position of M's origin."),
    "mould/quaternion": ((4,), "-", "world", "Orientation of M, (w, x, y, z) scalar first, v_W = R(q) v_M."),
    "mould/twist": ((6,), "m/s, rad/s", "world", "(v of M's origin, angular velocity), world axes."),
    "mould/acceleration": ((6,), "m/s^2, rad/s^2", "world", "(a of M's origin, angular acceleration)."),
    "powder/wrench": ((6,), "N, N m", "world", "(F, T about M's origin) the powder exerts on the mould."),
}


def _shape_text(tail: tuple[int, ...]) -> str:
    return "(n,)" if not tail else "(n, " + ", ".join(str(t) for t in tail) + ")"


def _document(ds, unit: str, shape: str, frame: str, description: str | None, attrs: Mapping | None) -> None:
    ds.attrs["unit"] = unit
    ds.attrs["shape"] = shape
    ds.attrs["frame"] = frame
    if description is not None:
        ds.attrs["description"] = description
    for k, v in (attrs or {}).items():
        ds.attrs[k] = v


def write_const(group, name: str, data, unit: str, shape: str, frame: str, description: str):
    """A fixed dataset ``group/name`` with its unit, shape text, frame and description."""
    ds = group.create_dataset(name, data=data)
    _document(ds, unit, shape, frame, description, None)
    return ds


@dataclass(frozen=True)
class Column:
    """One series of a :class:`Table`: per-row shape ``tail``, unit, frame, description (None: no
    description attribute), dtype and extra attributes."""

    tail: tuple[int, ...]
    unit: str
    frame: str = "-"
    description: str | None = None
    dtype: object = np.float64
    attrs: Mapping | None = None


def _chunk_rows(tail: tuple[int, ...]) -> int:
    # about 1 MiB per chunk, at most 1024 rows
    return max(1, min(1024, 2 ** 20 // max(1, 8 * int(np.prod(tail)))))


class Table:
    """Resizable datasets ``group/<name>`` growing together by rows (see module doc).

    ``Table.create(group, {name: Column})`` makes them (empty); ``Table.open(group, names)``
    continues existing ones.  ``append(row)`` buffers one row (a mapping name -> value of the
    column's shape); every ``block`` buffered rows are written.  ``rows`` counts the rows
    appended, written or not; ``write()`` writes the buffer (no file flush)."""

    def __init__(self, group, names, block: int = 256, flush_on_write: bool = False):
        self.group = group
        self.names = list(names)
        self._ds = {n: group[n] for n in self.names}
        # (an interrupted block write may leave the series of different lengths: the common rows count)
        self.written = min((self._ds[n].shape[0] for n in self.names), default=0)
        self.block = max(1, int(block))
        self.flush_on_write = flush_on_write  # a written block asks the file for a flush
        self._buf: list[Mapping] = []
        self.file: ResultsFile | None = None

    @classmethod
    def create(cls, group, columns: Mapping[str, Column], block: int = 256, flush_on_write: bool = False):
        for name, c in columns.items():
            tail = tuple(c.tail)
            ds = group.create_dataset(name, shape=(0,) + tail, maxshape=(None,) + tail, dtype=c.dtype,
                                      chunks=(_chunk_rows(tail),) + tail)
            _document(ds, c.unit, _shape_text(tail), c.frame, c.description, c.attrs)
        return cls(group, columns, block, flush_on_write)

    @classmethod
    def open(cls, group, names, block: int = 256, flush_on_write: bool = False):
        return cls(group, names, block, flush_on_write)

    @property
    def rows(self) -> int:
        return self.written + len(self._buf)

    def append(self, row: Mapping) -> None:
        missing = [n for n in self.names if n not in row]
        if missing:
            raise KeyError(f"{self.group.name}: row lacks series {', '.join(missing)}")
        self._buf.append({n: np.array(row[n], copy=True) for n in self.names})
        if len(self._buf) >= self.block:
            if self.flush_on_write and self.file is not None:
                self.file.flush()
            else:
                self.write()

    def write(self) -> None:
        """Write the buffered rows to the datasets (one resize per dataset and block)."""
        if not self._buf:
            return
        n0, n1 = self.written, self.rows
        for n, ds in self._ds.items():
            ds.resize(n1, axis=0)
            ds[n0:n1] = np.stack([r[n] for r in self._buf])
        self._buf = []
        self.written = n1

    def truncate(self, rows: int) -> None:
        """Keep rows 0..rows-1: the buffer is dropped, the datasets cut (ValueError where they are
        shorter: the file does not belong to that point)."""
        self._buf = []
        for n, ds in self._ds.items():
            if ds.shape[0] < rows:
                raise ValueError(f"{ds.name} has {ds.shape[0]} rows, {rows} expected")
            ds.resize(rows, axis=0)
        self.written = int(rows)


class ResultsFile:
    """An HDF5 results file written incrementally (see module doc).

    ``mode`` "w" (new) or "r+" (continue); ``swmr``: latest file format, and after
    :meth:`start_swmr` readers may open it while it grows.  ``tick()`` after appending flushes
    once ``flush_s`` seconds of wall time have passed since the last flush."""

    def __init__(self, path: str | Path, mode: str = "w", flush_s: float = 1.0, swmr: bool = False):
        self.path = Path(path)
        kw = {"libver": "latest"} if swmr else {}
        self.h5 = open_for_append(self.path, **kw) if mode == "r+" else h5py.File(self.path, mode, **kw)
        self.flush_s = float(flush_s)
        self.tables: list[Table] = []
        self._last_flush = _time.monotonic()

    def table(self, group: str, columns: Mapping[str, Column] | None = None, names=None, block: int = 256,
              flush_on_write: bool = False) -> Table:
        """The table of ``group``: created with ``columns``, or the existing ``names`` continued."""
        g = self.h5.require_group(group)
        t = (Table.create(g, columns, block, flush_on_write) if columns is not None
             else Table.open(g, names, block, flush_on_write))
        t.file = self
        self.tables.append(t)
        return t

    def start_swmr(self) -> None:
        self.h5.swmr_mode = True

    def write(self) -> None:
        """Write every table's buffer (no flush to disk)."""
        for t in self.tables:
            t.write()

    def flush(self) -> None:
        """Write every table's buffer and flush the file to disk."""
        self.write()
        self.h5.flush()
        self._last_flush = _time.monotonic()

    def tick(self) -> None:
        if _time.monotonic() - self._last_flush > self.flush_s:
            self.flush()

    def truncate(self, rows: Mapping[Table, int] | None = None) -> None:
        for t, n in (rows or {}).items():
            t.truncate(n)
        self.h5.flush()

    @property
    def is_open(self) -> bool:
        return bool(self.h5.id.valid)

    def close(self) -> None:
        if self.is_open:
            self.flush()
            self.h5.close()


class SeriesWriter:
    """Append-only HDF5 writer of named time series (see module doc): samples are written and the
    file flushed every ``flush_every`` samples or ``flush_seconds`` of wall time, and on close."""

    def __init__(self, path: str | Path, names, scenario_toml: str | None = None,
                 attrs: Mapping[str, str] | None = None, flush_every: int = 200, flush_seconds: float = 5.0,
                 extra: Mapping | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        spec = dict(SERIES)
        if extra:
            spec.update(extra)
        names = ["time"] + [n for n in names if n != "time"]
        for n in names:
            if n not in spec:
                raise KeyError(f"unknown series {n!r}; known: {', '.join(spec)}")
        self._file = ResultsFile(self.path, "w", flush_s=flush_seconds)
        for k, v in provenance_attrs(scenario_toml).items():
            self._file.h5.attrs[k] = v
        for k, v in (attrs or {}).items():
            self._file.h5.attrs[k] = v
        cols = {n: Column(spec[n][0], spec[n][1], spec[n][2], spec[n][3]) for n in names}
        self._table = self._file.table("/", cols, block=flush_every, flush_on_write=True)

    @property
    def n(self) -> int:
        """Samples accepted."""
        return self._table.rows

    def append(self, time: float, **values) -> None:
        """Add one sample; every series given at construction must be present (names with '/'
        are passed with '__' in place of '/', or via append_row)."""
        row = {k.replace("__", "/"): v for k, v in values.items()}
        row["time"] = time
        self.append_row(row)

    def append_row(self, row: Mapping[str, object]) -> None:
        self._table.append({n: np.asarray(row[n], dtype=float) for n in self._table.names if n in row})
        self._file.tick()

    def set_attr(self, key: str, value) -> None:
        self._file.h5.attrs[key] = value

    def flush(self) -> None:
        """Write the buffered samples and flush the file to disk."""
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_series(path: str | Path) -> dict[str, np.ndarray]:
    """All datasets of a results file as arrays (keys as stored, e.g. 'robot/q'), plus '_attrs'."""
    out: dict = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]
        f.visititems(visit)
        out["_attrs"] = dict(f.attrs)
    return out


def open_for_append(path: str | Path, **kw) -> h5py.File:
    """Open a results file to continue it (``r+``), also after its writer was killed.

    A file written in SWMR mode keeps its "open for write" consistency flag when the writer dies
    without closing it (SIGKILL, power loss); HDF5 then refuses every ordinary open.  What the
    writer flushed is intact and readable in SWMR-read mode: it is copied, datasets and attributes,
    into a fresh file that replaces the old one, which is then opened for appending."""
    path = Path(path)
    try:
        return h5py.File(path, "r+", **kw)
    except OSError as e:
        if "already open for write" not in str(e):
            raise
    tmp = path.with_name(path.name + ".recover")
    with h5py.File(path, "r", swmr=True) as src, h5py.File(tmp, "w", libver="latest") as dst:
        for k, v in src.attrs.items():
            dst.attrs[k] = v
        for name in src:
            src.copy(src[name], dst, name=name)
    os.replace(tmp, path)
    return h5py.File(path, "r+", **kw)
