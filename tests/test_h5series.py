"""The one incremental HDF5 writer (scenario.h5series Table / ResultsFile) under the time series,
the master's observer file and the powder FMU's stream: documented resizable datasets, rows
buffered in blocks, flushed to disk on a wall-time interval or with a block that asks for it,
cut back to a row count on resume / state restore."""
from __future__ import annotations

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from robomould.scenario.h5series import Column, ResultsFile, SeriesWriter

COLS = {"time": Column((), "s", "-", "sample time"), "w": Column((6,), "N, N m", "world", "a wrench"),
        "n": Column((2,), "-", "-", "counts", np.int64)}


def rows_on_disk(path, name="w") -> int:
    """Row count another process reads while the writer holds the file open (no lock taken)."""
    code = f"import h5py; f = h5py.File({str(path)!r}, 'r'); print(f[{name!r}].shape[0])"
    env = dict(os.environ, HDF5_USE_FILE_LOCKING="FALSE")
    return int(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                              check=True).stdout)


def row(k):
    return {"time": 0.1 * k, "w": np.arange(6) + k, "n": np.array([k, 2 * k])}


def test_documented_series_written_in_blocks_and_truncated(tmp_path):
    f = ResultsFile(tmp_path / "a.h5", flush_s=1e9)
    t = f.table("/", COLS, block=4)
    for k in range(6):
        t.append(row(k))
    assert t.rows == 6 and f.h5["w"].shape == (4, 6)    # one block written, two rows buffered
    f.write()
    assert f.h5["w"].shape == (6, 6) and f.h5["n"].dtype == np.int64
    assert np.array_equal(f.h5["w"][5], np.arange(6) + 5)
    a = f.h5["w"].attrs
    assert (a["unit"], a["shape"], a["frame"], a["description"]) == ("N, N m", "(n, 6)", "world", "a wrench")
    assert f.h5["time"].attrs["shape"] == "(n,)"
    t.append(row(6))
    f.truncate({t: 3})                                   # a restored state: rows 0..2, buffer dropped
    assert t.rows == 3 and all(f.h5[n].shape[0] == 3 for n in COLS)
    with pytest.raises(ValueError, match="3 rows, 5 expected"):
        t.truncate(5)
    f.close()
    g = ResultsFile(tmp_path / "a.h5", "r+")             # continued: appends after the existing rows
    t = g.table("/", names=list(COLS))
    t.append(row(9))
    g.close()
    with h5py.File(tmp_path / "a.h5") as h:
        assert h["time"][()].tolist() == pytest.approx([0.0, 0.1, 0.2, 0.9])


def test_flushed_on_the_wall_time_interval_and_with_a_flushing_block(tmp_path):
    path = tmp_path / "b.h5"
    f = ResultsFile(path, flush_s=1e9)
    t = f.table("/", COLS, block=1000)
    u = f.table("maps", {"m": Column((3,), "N s", "M", "a map")}, block=1, flush_on_write=True)
    for k in range(5):
        t.append(row(k))
        f.tick()
    f.h5.flush()
    assert rows_on_disk(path) == 0                       # buffered: neither interval nor block yet
    u.append({"m": np.ones(3)})                          # a map: written, with the buffered rows, flushed
    assert rows_on_disk(path) == 5 and rows_on_disk(path, "maps/m") == 1
    f.flush_s = 0.0
    t.append(row(5))
    f.tick()                                             # interval passed: written and flushed
    assert rows_on_disk(path) == 6
    f.close()


def test_series_writer_is_a_table_of_the_shared_series(tmp_path):
    with SeriesWriter(tmp_path / "s.h5", ["robot/q", "powder/wrench"], flush_every=3, flush_seconds=1e9) as w:
        for k in range(4):
            w.append(0.01 * k, robot__q=np.full(6, k), powder__wrench=np.zeros(6))
        assert w.n == 4 and rows_on_disk(tmp_path / "s.h5", "robot/q") == 3  # a block of 3, flushed
    with h5py.File(tmp_path / "s.h5") as f:
        assert f["robot/q"].shape == (4, 6) and f["robot/q"].attrs["unit"] == "rad"
        assert f["powder/wrench"].attrs["frame"] == "world" and f["time"].attrs["shape"] == "(n,)"
    with pytest.raises(KeyError, match="lacks series robot/q"):
        SeriesWriter(tmp_path / "t.h5", ["robot/q"]).append(0.0)
