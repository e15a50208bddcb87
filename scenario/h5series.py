"""Incremental HDF5 time series of a run (robot-only or co-simulation: one set of names).

``SeriesWriter(path, names, scenario_toml)`` creates resizable, chunked datasets for the
named series (see SERIES: shape per sample, unit, frame, meaning) and writes provenance
attributes; ``append(time, **values)`` adds one sample; samples are written and the file
flushed every ``flush_every`` samples or ``flush_seconds`` of wall time (and on close), so an interrupted run keeps what it computed.  ``read_series``
loads a file back as a dict of arrays.
"""
from __future__ import annotations

import os
import time as _time
from pathlib import Path
from typing import Mapping

import h5py
import numpy as np

from robomould.scenario.provenance import provenance_attrs

__all__ = ["SERIES", "SeriesWriter", "read_series"]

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


class SeriesWriter:
    """Append-only HDF5 writer of named time series (see module doc)."""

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
        self._f = h5py.File(self.path, "w")
        for k, v in provenance_attrs(scenario_toml).items():
            self._f.attrs[k] = v
        for k, v in (attrs or {}).items():
            self._f.attrs[k] = v
        self._ds = {}
        for n in names:
            tail, unit, frame, doc = spec[n]
            ds = self._f.create_dataset(n, shape=(0,) + tail, maxshape=(None,) + tail, dtype="f8",
                                        chunks=(256,) + tail)
            ds.attrs["unit"] = unit
            ds.attrs["shape"] = _shape_text(tail)
            ds.attrs["frame"] = frame
            ds.attrs["description"] = doc
            self._ds[n] = ds
        self.n = 0          # samples accepted
        self._written = 0   # samples on disk
        self._buf: dict[str, list] = {n: [] for n in self._ds}
        self.flush_every = max(1, int(flush_every))
        self.flush_seconds = float(flush_seconds)
        self._last_flush = _time.monotonic()

    def append(self, time: float, **values) -> None:
        """Add one sample; every series given at construction must be present (names with '/'
        are passed with '__' in place of '/', or via append_row)."""
        row = {k.replace("__", "/"): v for k, v in values.items()}
        row["time"] = time
        self.append_row(row)

    def append_row(self, row: Mapping[str, object]) -> None:
        missing = [n for n in self._ds if n not in row]
        if missing:
            raise KeyError(f"sample lacks series {', '.join(missing)}")
        for n in self._ds:
            self._buf[n].append(np.asarray(row[n], dtype=float))
        self.n += 1
        if (self.n - self._written >= self.flush_every
                or _time.monotonic() - self._last_flush > self.flush_seconds):
            self.flush()

    def set_attr(self, key: str, value) -> None:
        self._f.attrs[key] = value

    def flush(self) -> None:
        """Write the buffered samples and flush the file to disk."""
        k = self.n - self._written
        if k:
            for n, ds in self._ds.items():
                ds.resize(self.n, axis=0)
                ds[self._written:self.n] = np.stack(self._buf[n])
                self._buf[n].clear()
            self._written = self.n
        self._f.flush()
        self._last_flush = _time.monotonic()

    def close(self) -> None:
        if self._f.id.valid:
            self.flush()
            self._f.close()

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


def open_for_append(path: str | Path) -> h5py.File:
    """Open a results file to continue it (``r+``), also after its writer was killed.

    A file written in SWMR mode keeps its "open for write" consistency flag when the writer dies
    without closing it (SIGKILL, power loss); HDF5 then refuses every ordinary open.  What the
    writer flushed is intact and readable in SWMR-read mode: it is copied, datasets and attributes,
    into a fresh file that replaces the old one, which is then opened for appending."""
    path = Path(path)
    try:
        return h5py.File(path, "r+", libver="latest")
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
    return h5py.File(path, "r+", libver="latest")
