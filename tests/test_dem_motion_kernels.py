"""The wall-trajectory kernels (dem/motion.py, numba) against their NumPy reference, and the
trajectories' defining properties: both Hermite ends matched, constant acceleration exact."""
from __future__ import annotations

import numpy as np
import pytest

from robomould.dem.motion import WallTrajectory, pose_array, quat_exp, quat_mul


def _random_cases(rng, n):
    for _ in range(n):
        scale = 10.0 ** rng.uniform(-9, 0)  # from the series branches (|theta| < 1e-6) to large turns
        p0, v0, a = rng.normal(0, 1, 3), rng.normal(0, 1, 3), rng.normal(0, 5, 3)
        q0 = quat_exp(rng.normal(0, 1, 3))
        w0, al = scale * rng.normal(0, 3, 3), scale * rng.normal(0, 30, 3)
        h = rng.uniform(1e-4, 0.05)
        t0 = rng.uniform(0, 100)
        times = t0 + np.sort(rng.uniform(0, h, 17))
        yield WallTrajectory.constant_acceleration(t0, h, p0, q0, v0, w0, a, al), times
        p1, v1, w1 = p0 + h * v0 + rng.normal(0, 1e-3, 3), v0 + rng.normal(0, 0.1, 3), w0 + scale * rng.normal(0, 1, 3)
        q1 = quat_mul(quat_exp(h * w0 + scale * rng.normal(0, 0.1, 3)), q0)
        yield WallTrajectory.hermite(t0, h, p0, q0, v0, w0, p1, q1, v1, w1), times


def test_kernels_equal_the_numpy_reference():
    rng = np.random.default_rng(11)
    for traj, times in _random_cases(rng, 40):
        fast, ref = traj.sample(times), traj.sample_reference(times)
        for a, b in zip(fast, ref):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(traj.pose_rows(times), pose_array(*ref), rtol=1e-12, atol=1e-13)


def test_hermite_matches_both_ends_and_constant_acceleration_is_exact():
    rng = np.random.default_rng(5)
    p0, v0, p1, v1 = (rng.normal(0, 1, 3) for _ in range(4))
    w0, w1 = rng.normal(0, 2, 3), rng.normal(0, 2, 3)
    q0, q1 = quat_exp(rng.normal(0, 1, 3)), quat_exp(rng.normal(0, 1, 3))
    h = 0.004
    tr = WallTrajectory.hermite(2.0, h, p0, q0, v0, w0, p1, q1, v1, w1)
    p, q, v, w = tr.sample([2.0, 2.0 + h])
    for got, want in ((p, (p0, p1)), (v, (v0, v1)), (w, (w0, w1))):
        np.testing.assert_allclose(got, np.array(want), atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(q * np.array([q0, q1]), axis=1)), 1.0, atol=1e-12)
    a = rng.normal(0, 3, 3)
    ca = WallTrajectory.constant_acceleration(0.0, 1.0, p0, q0, v0, np.zeros(3), a, np.zeros(3))
    p, q, v, w = ca.sample([0.7])
    np.testing.assert_allclose(p[0], p0 + 0.7 * v0 + 0.5 * a * 0.49, atol=1e-14)
    np.testing.assert_allclose(v[0], v0 + 0.7 * a, atol=1e-14)
    np.testing.assert_allclose(q[0], q0, atol=1e-15)


def test_hermite_end_slopes_equal_the_numpy_reference():
    rng = np.random.default_rng(3)
    for traj, _ in _random_cases(rng, 30):
        if traj.kind != "hermite":
            continue
        th, dth = traj.hermite_ends_reference()
        np.testing.assert_allclose(traj._d["th1"], th, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(traj._d["dth1"], dth, rtol=1e-10, atol=1e-13)


def test_rotation_angle_is_the_angle_of_the_relative_rotation():
    from robomould.dem.motion import quat_log, rotation_angle
    rng = np.random.default_rng(8)
    for _ in range(20):
        qa, qb = quat_exp(rng.normal(0, 1.5, 3)), quat_exp(rng.normal(0, 1.5, 3))
        want = np.linalg.norm(quat_log(quat_mul(qa, qb * np.array([1, -1, -1, -1]))))
        assert rotation_angle(qa, qb) == pytest.approx(want, rel=1e-12, abs=1e-15)
        assert rotation_angle(qa, qa) < 1e-7  # (the series branch: ~sqrt(eps))
