"""master/studies/runner.py: what every task gets in its worker (threads, a clean sys.path, errors
as results), and submission while collecting, on a real LocalCluster."""
from __future__ import annotations

import os
import sys

import pytest

from robomould.master.studies.runner import Runner, call_in_worker
from robomould.scenario.errors import UserError


def _sys_path() -> list:
    return list(sys.path)


def _fail(x):
    raise ValueError(f"bad input {x}")


def _square(x):
    return x * x


def test_call_in_worker_drops_fmu_resources_sets_threads_and_reports_errors(tmp_path, monkeypatch):
    res_dir = tmp_path / "resources"  # what pythonfmu's host wrapper puts first on sys.path
    res_dir.mkdir()
    (res_dir / "slavemodule.txt").write_text("robot_arm")
    monkeypatch.setattr(sys, "path", [str(res_dir)] + sys.path)
    r = call_in_worker(_sys_path)
    assert r["ok"] and str(res_dir) not in r["value"] and r["numba_threads"] == 1 and r["pid"] == os.getpid()
    r = call_in_worker(_fail, (3,))
    assert not r["ok"] and r["error"] == "ValueError: bad input 3" and "_fail" in r["traceback"]
    assert call_in_worker("math:hypot", (3.0, 4.0))["value"] == 5.0  # "module:function", imported there


def test_runner_collects_as_completed_and_takes_resubmissions():
    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c, \
            Client(c) as client:
        with Runner(client=client) as runner:
            _collect(runner)
        assert client.status == "running"  # a given client is left open
        assert client.submit(_square, 3).result() == 9


def _collect(runner):
    assert runner.n_workers == 2
    for x in range(4):
        runner.submit(x, _square, x)
    runner.submit("bad", _fail, 7)
    got, errors = {}, []
    for tag, res in runner.completed():
        if tag == 1 and 1 not in got:  # a submission while collecting joins the same stream
            runner.submit(10, _square, 10)
        if res["ok"]:
            got[tag] = res["value"]
            assert res["pid"] != os.getpid()
        else:
            errors.append((tag, res["error"]))
    assert got == {0: 0, 1: 1, 2: 4, 3: 9, 10: 100}
    assert errors == [("bad", "ValueError: bad input 7")]


@pytest.mark.parametrize("kw, words", [({"threads": 0}, "--threads = 0"), ({"n_workers": 0}, "--workers = 0"),
                                        ({"scheduler": "localhost:8786"}, "expected an address like tcp://")])
def test_runner_bad_arguments(kw, words):
    with pytest.raises(UserError, match=words):
        Runner(**kw)


WORKER_SCRIPT = """
import numpy as np
from numba import njit, prange
from robomould.master.studies.runner import call_in_worker

@njit(parallel=True)
def total(x):
    s = 0.0
    for i in prange(x.size):
        s += x[i]
    return s

def compile_another():
    # a kernel compiled after the thread count was set: numba re-reads its environment here
    return njit(lambda x: x + 1)(1)

total(np.ones(8))  # the worker's thread pool has started (with the machine's default size)
r = call_in_worker(compile_another, threads=1)
assert r["ok"], r["error"]
print(r["value"], r["numba_threads"])
"""


def test_a_worker_started_without_numba_num_threads_keeps_compiling(tmp_path):
    """An external 'dask worker' started without NUMBA_NUM_THREADS: setting the task's threads must
    not write NUMBA_NUM_THREADS into the environment (numba refuses a changed value on its next
    compile once its pool runs)."""
    import subprocess
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_NUM_THREADS"}
    p = subprocess.run([sys.executable, "-c", WORKER_SCRIPT], env=env, capture_output=True, text=True, timeout=300,
                       cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.split() == ["2", "1"]
