"""dem/threads.py: the thread count of powder.threads = "auto" is measured, never guessed.

The tuner is driven by a fake clock and fake timings (the rates the machine would show); the last
test steps a real bed with a tuner that switches counts and checks the run is bit-identical to
one on a fixed count (the kernels sum in a fixed chunk order).
"""
from __future__ import annotations

import numba
import numpy as np
import pytest

from robomould.dem.threads import ThreadTuner


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def drive(tuner, clock, seconds_per_work, calls, work=1000.0):
    """Make ``calls`` calls, each taking work * seconds_per_work[threads]; returns the counts used."""
    used = []
    for _ in range(calls):
        n = tuner.threads()
        dt = work * seconds_per_work[n]
        clock.t += dt
        tuner.record(work, dt)
        used.append(n)
    return used


def test_candidates_halve_from_the_ceiling_down_to_one():
    assert ThreadTuner(1).candidates == [1]
    assert ThreadTuner(2).candidates == [2, 1]
    assert ThreadTuner(8).candidates == [8, 4, 2, 1]
    assert ThreadTuner(6).candidates == [6, 3, 1]
    with pytest.raises(ValueError, match="max_threads = 0"):
        ThreadTuner(0)


def test_on_an_idle_machine_it_runs_the_faster_two_threads():
    clock = Clock()
    tuner = ThreadTuner(2, probe_calls=4, first_hold_s=5.0, clock=clock)
    used = drive(tuner, clock, {2: 1e-6, 1: 2e-6}, 400)
    assert tuner.choices[0][1] == 2
    assert used.count(2) > 0.9 * len(used)   # probing one thread costs a few calls per hold


def test_on_a_busy_machine_it_falls_back_to_one_thread_and_drops_the_slow_count_early():
    clock = Clock()
    tuner = ThreadTuner(2, probe_calls=6, clock=clock)
    used = drive(tuner, clock, {2: 45e-6, 1: 1e-6}, 300)   # the 45x oversubscription slowdown
    assert all(c == 1 for _, c in tuner.choices)
    # every probe (one thread first) gives two threads one uncounted call plus two counted ones, never six
    assert used.count(2) <= 3 * (len(tuner.choices) + 1)
    assert used[-1] == 1


def test_it_follows_the_machine_when_the_load_changes_and_the_hold_grows_while_the_choice_holds():
    clock = Clock()
    tuner = ThreadTuner(2, probe_calls=4, first_hold_s=1.0, max_hold_s=8.0, clock=clock)
    drive(tuner, clock, {2: 1e-6, 1: 2e-6}, 30000)          # idle (30 s): 2 wins again and again
    assert {c for _, c in tuner.choices} == {2}
    gaps = np.diff([t for t, _ in tuner.choices])
    assert gaps[-1] > 4 * gaps[0]                             # the hold doubled up to its cap
    assert gaps.max() < 8.0 * 1.2
    drive(tuner, clock, {2: 45e-6, 1: 1e-6}, 3000)            # another program takes the other core
    assert tuner.choices[-1][1] == 1
    assert tuner.current == 1


def test_a_tuner_switching_threads_gives_the_same_run_as_one_thread():
    from robomould.dem.geometry import drum_mesh
    from robomould.dem.motion import WallTrajectory
    from robomould.dem.params import DemParams
    from robomould.dem.simulate import DemSim
    from robomould.dem.walls import MeshWall
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba sees one core")

    def run(tuner):
        p = DemParams.from_material(radius=0.004).replace(gravity=(0.0, -9.81, 0.0))
        sim = DemSim(p, [MeshWall(drum_mesh(0.1, 0.03, 24), name="drum")])
        sim.fill(mass=0.04, seed=3)
        sim.thread_tuner = tuner
        numba.set_num_threads(1)
        sim.windows = []  # every advance's outputs: the window means and sums are results too
        for k in range(40):
            h = 2e-3
            sim.advance(h, WallTrajectory.constant_acceleration(sim.time, h, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0),
                                                                (0, 0, 3.0)))
            sim.windows.append(np.concatenate([[sim.kinetic_energy_mean, sim.kinetic_energy], sim.n_contacts_mean,
                                               sim.wall_wrench_mean.ravel(), sim.wall_work_window]))
        return sim

    clock = Clock()

    class Flip(ThreadTuner):  # switches every call: the worst case for determinism
        def threads(self):
            clock.t += 1.0
            return 1 + int(clock.t) % 2

    fixed = run(None)
    flipping = run(Flip(2, clock=clock))
    assert set(flipping.work_by_threads) == {1, 2}
    assert 1.0 < flipping.mean_threads() < 2.0
    for a, b in ((fixed.state.x, flipping.state.x), (fixed.state.v, flipping.state.v),
                 (fixed.state.omega, flipping.state.omega), (fixed.state.face_impulse, flipping.state.face_impulse)):
        assert np.array_equal(a, b)
    assert np.array_equal(np.array(fixed.windows), np.array(flipping.windows))
    assert fixed.n_rebuilds == flipping.n_rebuilds
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
