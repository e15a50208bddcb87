"""The compiled pieces that replaced NumPy on the per-communication-step path (issue 16) compute
what the NumPy computed, bit for bit, and DemSim.advance honours a fixed thread count.

Each kernel is checked against the NumPy expression it replaced on random inputs of many sizes:
the co-simulation's results must not move by one ulp for being produced faster (the main job's
results.h5 and powder.h5 were compared array by array before and after the change).
"""
from __future__ import annotations

import numba
import numpy as np
import pytest

from robomould.dem.motion import WallTrajectory
from robomould.dem.simulate import _close_window, _kinetic_energy, _pairwise_sum, _step_outputs
from robomould.dem.state import DemState


def test_kinetic_energy_kernel_is_the_states_numpy_value_to_the_bit():
    """sim.kinetic_energy (the powder FMU's kinetic_energy output every step) equals
    DemState.kinetic_energy's NumPy exactly, across the sizes where NumPy's pairwise summation
    changes shape (below 8 terms, blocks of 128, halving above)."""
    rng = np.random.default_rng(11)
    for n in (0, 1, 7, 8, 9, 15, 127, 128, 129, 256, 257, 1000, 1303, 4099):
        for _ in range(4):
            st = DemState.from_particles(rng.normal(size=(n, 3)), rng.uniform(1e-3, 1e-2, n), 950.0)
            st.v = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-4, 1)
            st.omega = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-2, 3)
            assert _kinetic_energy(st.mass, st.v, st.inertia, st.omega, np.empty(n)) == st.kinetic_energy(), n
            a = rng.normal(size=n) * 10.0 ** rng.uniform(-3, 3, size=n)
            assert _pairwise_sum(a, n) == np.sum(a), n


def test_step_poses_are_the_pose_rows_at_the_sub_step_times_to_the_bit():
    """WallTrajectory.step_poses(t0, dt, n) (one compiled call per advance) equals
    pose_rows(t0 + dt * arange(1, n + 1)) for both trajectory kinds."""
    rng = np.random.default_rng(12)
    for _ in range(60):
        t0 = rng.uniform(0.0, 30.0)
        h = float(rng.choice([1e-3, 2e-3, 4e-3]))
        n = int(rng.integers(1, 30))
        q0, q1 = (q / np.linalg.norm(q) for q in rng.normal(size=(2, 4)))
        v = rng.normal(size=(8, 3))
        for tr in (WallTrajectory.constant_acceleration(t0, h, v[0], q0, v[1], v[2], v[3], v[4]),
                   WallTrajectory.hermite(t0, h, v[0], q0, v[1], v[2], v[3], q1, v[5], v[6])):
            start = t0 + float(rng.choice([0.0, 1e-9]))  # the sim's clock need not be the trajectory's t0
            dt = h / n
            assert np.array_equal(tr.step_poses(start, dt, n), tr.pose_rows(start + dt * np.arange(1, n + 1)))


def test_unchecked_trajectories_are_the_checked_ones():
    """checked=False (the powder FMU, whose inputs the FMI layer has checked) builds the same
    trajectory, quaternions normalised the same way."""
    rng = np.random.default_rng(13)
    for _ in range(30):
        q0, q1 = (q / np.linalg.norm(q) * (1 + 1e-10) for q in rng.normal(size=(2, 4)))
        v = rng.normal(size=(8, 3))
        s = 0.5 + rng.uniform(0.0, 2e-3, 5)
        for build in (lambda **k: WallTrajectory.constant_acceleration(0.5, 2e-3, v[0], q0, v[1], v[2], v[3], v[4], **k),
                      lambda **k: WallTrajectory.hermite(0.5, 2e-3, v[0], q0, v[1], v[2], v[3], q1, v[5], v[6], **k)):
            assert np.array_equal(build(checked=False).rows(s), build().rows(s))


def test_close_window_is_the_numpy_it_replaced_to_the_bit():
    """_close_window (the end of an advance) gives the end pose and wrench, the trapezoid mean
    wrench, the trapezoid work and the contact counts exactly as the NumPy it replaced."""
    rng = np.random.default_rng(14)
    for _ in range(300):
        nw, n, dt = int(rng.integers(1, 4)), int(rng.integers(1, 40)), 10.0 ** rng.uniform(-6, -3)
        f0, fn, wsum = (rng.normal(size=(nw, 6)) * 10.0 ** rng.uniform(-3, 3) for _ in range(3))
        tw0, pose = rng.normal(size=(nw, 6)), rng.normal(size=(nw, 18))
        ncnt = rng.integers(0, 500, size=(8, 2))
        wwork = rng.normal(size=nw)
        ref_work = wwork + 0.5 * dt * (np.einsum("wd,wd->w", f0, tw0) - np.einsum("wd,wd->w", fn, pose[:, 12:18]))
        ref_mean = (wsum + 0.5 * (f0 - fn)) / n
        wall_pose, wall_wrench, mean = np.empty((nw, 18)), np.empty((nw, 6)), np.empty((nw, 6))
        counts = _close_window(n, 0.5 * dt, f0, tw0, fn, wsum, wwork, pose, ncnt, wall_pose, wall_wrench, mean)
        assert np.array_equal(wwork, ref_work) and np.array_equal(mean, ref_mean)
        assert np.array_equal(wall_pose, pose) and np.array_equal(wall_wrench, fn)
        assert counts == tuple(ncnt.sum(axis=0).tolist())


def test_step_outputs_are_the_three_properties_to_the_bit():
    """DemSim.step_outputs (the powder FMU's one call per step) gives wrench_mean, wrench_end
    (NumPy's sum over the walls, the sign of a zero included) and kinetic_energy exactly."""
    rng = np.random.default_rng(15)
    for i in range(300):
        nw, n = int(rng.integers(0, 4)), int(rng.integers(0, 300))
        mean, end = rng.normal(size=(nw, 6)), rng.normal(size=(nw, 6))
        if nw:
            mean[0, 0], end[0, 1] = -0.0, -0.0  # a sum over walls starts from +0
        st = DemState.from_particles(rng.normal(size=(n, 3)), rng.uniform(1e-3, 1e-2, n), 950.0)
        st.v, st.omega = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
        wm, we, ke = _step_outputs(mean, end, st.mass, st.v, st.inertia, st.omega, np.empty(n))
        for got, ref in ((wm, mean.sum(axis=0) if nw else np.zeros(6)), (we, end.sum(axis=0) if nw else np.zeros(6))):
            assert np.array_equal(got, ref) and np.array_equal(np.signbit(got), np.signbit(ref))
        assert ke == st.kinetic_energy()


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs two numba threads to tell counts apart")
def test_advance_runs_on_the_sims_fixed_thread_count():
    """sim.threads (the powder FMU's fixed powder.threads) is set by every advance in the thread
    that runs it, whatever the caller's count was: the FMU no longer queries numba itself."""
    from robomould.dem.geometry import drum_mesh
    from robomould.dem.params import DemParams
    from robomould.dem.simulate import DemSim
    from robomould.dem.walls import MeshWall
    p = DemParams.from_material(radius=0.004).replace(gravity=(0.0, -9.81, 0.0))
    sim = DemSim(p, [MeshWall(drum_mesh(0.1, 0.03, 24), name="drum")])
    sim.fill(mass=0.02, seed=3)
    try:
        for fixed, caller in ((1, 2), (2, 1)):
            sim.threads = fixed
            numba.set_num_threads(caller)
            before = dict(sim.work_by_threads)
            sim.advance(2e-3)
            assert numba.get_num_threads() == fixed
            assert sim.work_by_threads.get(fixed, 0.0) > before.get(fixed, 0.0)
            assert sim.work_by_threads.get(caller, 0.0) == before.get(caller, 0.0)
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
