"""Every command uses the machine's cores by default: threads per run = cores / concurrent runs.

powder.threads = "auto" (the default) resolves to the cores this process may use, capped at numba's
ceiling; a study's local workers get cores / workers; an explicit value is kept; a bad one is an
error naming the key or option.
"""
from __future__ import annotations

import numba
import pytest

from robomould.fmus.params import fmu_params, scenario_from_values, start_values
from robomould.master.cli.main import main
from robomould.master.studies.runner import Runner, threads_per_task
from robomould.scenario.build import dem_threads, usable_cores
from robomould.scenario.errors import UserError
from robomould.scenario.schema import Scenario, ScenarioError


def test_auto_is_the_default_and_takes_every_usable_core():
    sc = Scenario.load()
    assert sc.powder.threads == "auto"
    assert dem_threads(sc) == min(usable_cores(), numba.config.NUMBA_NUM_THREADS)


def test_an_explicit_thread_count_is_kept_and_capped_at_numbas_ceiling():
    assert dem_threads(Scenario.load(None, {"powder.threads": 1})) == 1
    big = Scenario.load(None, {"powder.threads": 1024})
    assert dem_threads(big) == numba.config.NUMBA_NUM_THREADS


@pytest.mark.parametrize("value, words", [(0, "powder.threads = 0"), (2.5, "expected an integer"),
                                          ("many", "expected an integer")])
def test_bad_thread_counts_name_the_key(value, words):
    with pytest.raises(ScenarioError, match=words):
        Scenario.load(None, {"powder.threads": value})


def test_the_powder_fmu_carries_auto_as_zero_and_back():
    p = next(p for p in fmu_params("PowderDEM") if p.key == "powder.threads")
    assert p.kind == "Integer" and p.start == 0
    for value in ("auto", 3):
        vals = start_values(Scenario.load(None, {"powder.threads": value}), "PowderDEM")
        assert vals[p.name] == (0 if value == "auto" else 3)
        assert scenario_from_values(vals, "PowderDEM").powder.threads == value


def test_local_workers_share_the_cores():
    cores = usable_cores()
    assert threads_per_task(None) == 1                      # one worker per core
    assert threads_per_task(1) == cores                     # one run takes every core
    assert threads_per_task(2) == max(1, cores // 2)
    assert threads_per_task(4 * cores) == 1                 # more workers than cores: never 0
    assert threads_per_task(1, local=False) == 1            # remote workers: their machines are unknown here


def test_runner_takes_auto_from_a_scenario_and_refuses_zero():
    with pytest.raises(UserError, match="--threads = 0"):
        Runner(threads=0)
    # "auto" (a scenario's value) is accepted as the default, not refused as a non-integer
    with pytest.raises(UserError, match="--workers = 0"):
        Runner(threads="auto", n_workers=0)


@pytest.mark.parametrize("argv, words", [(["run", "--threads", "0"], "--threads = 0"),
                                         (["run", "--threads", "2", "--set", "powder.threads=1"], "give one"),
                                         (["drum", "--rpm", "10", "20", "--threads", "0"], "--threads = 0"),
                                         (["sweep", "--vary", "motion.rocking_angle_deg=40,50", "--threads", "-1"],
                                          "--threads = -1")])
def test_cli_thread_options_are_checked(argv, words, capsys, tmp_path):
    rc = main(argv + ["--out", str(tmp_path / "o")])
    assert rc == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1  # one line, no traceback
    assert not (tmp_path / "o").exists()  # nothing written


def test_the_powder_fmu_refuses_a_negative_thread_count_by_name():
    from robomould.fmus.powder_dem import PowderDEM
    from robomould.master.cosim.slave import FMUError, PythonSlave
    s = PythonSlave(PowderDEM, "powder")
    values = dict(start_values(Scenario(), "PowderDEM"), **{"powder.threads": -1})
    with pytest.raises(FMUError) as e:
        s.setup(0.0, values)
    assert "powder.threads = -1" in str(e.value) and "'auto' or [1, 1024]" in str(e.value)


@pytest.mark.parametrize("threads, tuned", [("auto", True), (1, False)])
def test_the_powder_sim_is_tuned_only_when_threads_are_auto(threads, tuned):
    """make_powder_sim (the powder FMU's bed) measures the thread count for "auto" and leaves a
    given count to the FMU; the tuner's ceiling is dem_threads."""
    import numpy as np

    from robomould.fmus.powder_dem import make_powder_sim
    sc = Scenario.load(None, {"powder.threads": threads, "powder.particle_radius_m": 0.03, "powder.mass_kg": 1.0,
                              "cosim.settle_time_s": 0.05, "mould.liner_length_m": 0.2, "mould.mesh_segments": 12})
    sim = make_powder_sim(sc, (np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])))
    assert (sim.thread_tuner is not None) == tuned
    if tuned:
        assert sim.thread_tuner.max_threads == dem_threads(sc)
    assert sum(sim.work_by_threads.values()) > 0  # the settling was stepped and booked


def test_auto_keeps_to_a_study_tasks_thread_budget(monkeypatch):
    """A study's task with 1 thread on a worker whose numba ceiling is the machine's (a given
    cluster): "auto" must not tune up to 2 threads (the sweep's runs reported 2); outside a task,
    and after it, the budget is gone."""
    import threading

    from robomould.master.studies.runner import call_in_worker
    from robomould.scenario.build import dem_threads, task_threads
    from robomould.scenario.schema import Scenario
    sc = Scenario()
    assert sc.powder.threads == "auto"
    got = call_in_worker(lambda: (dem_threads(sc), dem_threads(Scenario().with_values({"powder.threads": 2}))),
                         threads=1)
    assert got["ok"] and got["value"][0] == 1                      # auto within the task's budget
    assert got["value"][1] == min(2, numba.config.NUMBA_NUM_THREADS)  # an explicit count is the user's
    full = min(usable_cores(), numba.config.NUMBA_NUM_THREADS)
    assert dem_threads(sc) == full                                 # the budget ended with the task
    seen = {}                                                      # and is the task's thread's alone

    def other():
        seen["other"] = dem_threads(sc)
    with task_threads(1):
        t = threading.Thread(target=other)
        t.start()
        t.join()
        seen["here"] = dem_threads(sc)
    assert seen == {"other": full, "here": 1}
