"""The interface energy residual of the real pair (RobotArm + PowderDEM, Jacobi, zero-order hold)
on the tiny bed of tests/test_cosim_robomould.py over 0.2 s, at coupling intervals 8, 4, 2, 1 ms.

Expected.  Over step n the robot is driven by the held step-mean wrench of the previous step,
F_{n-1} (wrench and twist as 6-vectors, F.v = F.v + T.omega), and the powder reports the work
of its own sub-step wrenches on the wall, -sum_k F_k.v(t_k) dt (DemSim.wall_work).  The
residual of a step is dE_n = h F_{n-1}.v_n - h F_n.v_n + O(h^3) (v_n the step's mean twist);
summed by parts, sum_n dE_n = h (int F.a dt - [F.v]_0^T) + O(h^2): first order in h.

The DEM must report as step-mean wrench the impulse the wall really received in the step.
Velocity Verlet delivers the impulse of the force at sub-step time t_k half before and half after
t_k, so that impulse is the trapezoid F_0/2 + F_1 + ... + F_N/2 over the force times; the mean of
F_1..F_N (what DemSim reported before) drives the robot half a DEM sub-step late, which added a
floor -(dt/2) int F.a dt to the residual whatever the coupling interval (measured -3.06e-5 J at a
0.25 ms DEM step and -1.54e-5 J at 0.125 ms, as predicted from the run's own wrench and mould
acceleration).  With the trapezoid the residual itself is first order and the floor is gone
(measured: 1.087e-4, 5.352e-5, 2.654e-5, 1.325e-5 J at 8/4/2/1 ms, orders 1.02-1.01, the
Richardson floor 3e-7 J, 1 % of the old one, and the same at both DEM steps).
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("fmpy")

from robomould.master.cosim.observers import MemoryObserver  # noqa: E402
from robomould.master.job.run import WRENCH_SIGNALS, XYZ, build_system, ensure_fmus  # noqa: E402
from robomould.scenario.schema import Scenario  # noqa: E402
from tests.test_cosim_robomould import POWDER_TINY  # noqa: E402

INTERVALS = (0.008, 0.004, 0.002, 0.001)
END = 0.2
ACC = [f"robot.mould.acceleration.{c}" for c in XYZ] + [f"robot.mould.angular_acceleration.{c}" for c in XYZ]
WRENCH = [f"powder.{s}" for s in WRENCH_SIGNALS]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return ensure_fmus(tmp_path_factory.mktemp("fmus"))


def residual_study(fmus, tmp_path, dt):
    """Accumulated residual at each interval, and int F.a dt of the finest run (trapezoid over its
    communication points)."""
    out = []
    for h in INTERVALS:
        sc = Scenario.load(overrides=dict(POWDER_TINY, **{"cosim.end_time_s": END, "cosim.coupling_interval_s": h,
                                                            "powder.time_step_s": dt}))
        system, scheme, interval = build_system(sc, fmus, tmp_path / f"powder_{h}.h5")
        obs = MemoryObserver(WRENCH + ACC + ["robot.interface_work", "powder.interface_work"])
        result = system.run(scheme, interval, END, observers=[obs])
        r = float(np.sum(result.stats.residuals))
        # the residuals telescope to the two interface works at the end
        assert r == pytest.approx(obs["robot.interface_work"][-1] + obs["powder.interface_work"][-1],
                                  rel=1e-9, abs=1e-15)
        f = np.column_stack([obs[n] for n in WRENCH])
        a = np.column_stack([obs[n] for n in ACC])
        out.append((r, np.trapezoid(np.einsum("ij,ij->i", f, a), obs.t)))
    return np.array([r for r, _ in out]), out[-1][1]


@pytest.mark.parametrize("dt", [2.5e-4, 1.25e-4])
def test_energy_residual_is_first_order_in_the_interval_down_to_zero(fmus, tmp_path, dt):
    r, f_dot_a = residual_study(fmus, tmp_path, dt)
    d = r[:-1] - r[1:]
    orders = np.log2(d[:-1] / d[1:])
    floor = r[-1] - d[-1] / (2.0 ** orders[-1] - 1.0)   # Richardson: r(h) = r_0 + C h^p
    predicted = -0.5 * dt * f_dot_a
    print(f"dt {dt:g} s: residuals {np.array2string(r, precision=4)} J, differences orders "
          f"{np.round(orders, 3)}, floor {floor:.4g} J, -(dt/2) int F.a dt = {predicted:.4g} J")
    own = np.log2(r[:-1] / r[1:])
    assert np.all(r > 0) and np.all(np.abs(own - 1.0) < 0.15), own   # Jacobi zoh: first order, to zero
    assert np.all(np.abs(orders - 1.0) < 0.15)
    assert abs(floor) < 0.05 * abs(predicted)  # no half-sub-step lag: the floor is gone
