"""The interface energy residual of the real pair (RobotArm + PowderDEM, Jacobi, zero-order hold)
on the tiny bed of tests/test_cosim_robomould.py over 0.2 s, at coupling intervals 8, 4, 2, 1 ms.

Expected.  Over step n the robot is driven by the held step-mean wrench of the previous step,
F_{n-1} (wrench and twist as 6-vectors, F.v = F.v + T.omega), and the powder reports the work
of its own sub-step wrenches on the wall, -sum_k F_k.v(t_k) dt (DemSim.wall_work).  The
residual of a step is dE_n = h F_{n-1}.v_n - h F_n.v_n + O(h^3) (v_n the step's mean twist);
summed by parts, sum_n dE_n = h (int F.a dt - [F.v]_0^T) + O(h^2): first order in h.

Observed (DEM step 0.25 ms): the differences r(h) - r(h/2) of the accumulated residual shrink
at order 1.03, 1.02, but the residual itself does not go to 0: it tends to a floor r_0 =
-3.06e-5 J at 0.25 ms and -1.54e-5 J at 0.125 ms, proportional to the DEM step.  Why: velocity
Verlet delivers the impulse of the force at sub-step time t_k half before and half after t_k,
so the impulse delivered within a step [t, t+h] is the trapezoid F_0/2 + F_1 + ... + F_N/2,
while the step mean the powder reports (and the robot is driven by) is the mean of F_1..F_N:
the robot's force history lags by dt/2 more than the coupling's, which adds
-(dt/2) int F.a dt whatever the coupling interval (here -3.05e-5 J and -1.52e-5 J, predicted
from the run's own wrench and mould acceleration).  The test checks the order and that floor.
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("fmpy")

from robomould.master.cosim.observers import MemoryObserver  # noqa: E402
from robomould.master.job.run import WRENCH_SIGNALS, XYZ, algorithm_for, build_system, ensure_fmus  # noqa: E402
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
        system = build_system(sc, fmus, tmp_path / f"powder_{h}.h5")
        obs = MemoryObserver(WRENCH + ACC + ["robot.interface_work", "powder.interface_work"])
        result = system.run(algorithm_for(sc), h, END, observers=[obs])
        r = float(np.sum(result.stats.residuals))
        # the residuals telescope to the two interface works at the end
        assert r == pytest.approx(obs["robot.interface_work"][-1] + obs["powder.interface_work"][-1],
                                  rel=1e-9, abs=1e-15)
        f = np.column_stack([obs[n] for n in WRENCH])
        a = np.column_stack([obs[n] for n in ACC])
        out.append((r, np.trapezoid(np.einsum("ij,ij->i", f, a), obs.t)))
    return np.array([r for r, _ in out]), out[-1][1]


@pytest.mark.parametrize("dt", [2.5e-4, 1.25e-4])
def test_energy_residual_is_first_order_in_the_interval_above_the_dem_step_floor(fmus, tmp_path, dt):
    r, f_dot_a = residual_study(fmus, tmp_path, dt)
    d = r[:-1] - r[1:]
    orders = np.log2(d[:-1] / d[1:])
    floor = r[-1] - d[-1] / (2.0 ** orders[-1] - 1.0)   # Richardson: r(h) = r_0 + C h^p
    predicted = -0.5 * dt * f_dot_a
    print(f"dt {dt:g} s: residuals {np.array2string(r, precision=4)} J, differences orders "
          f"{np.round(orders, 3)}, floor {floor:.4g} J, -(dt/2) int F.a dt = {predicted:.4g} J")
    assert np.all(d > 0) and np.all(np.abs(orders - 1.0) < 0.15)   # Jacobi zoh: first order
    assert floor == pytest.approx(predicted, rel=0.05)              # the floor is the half-sub-step lag
