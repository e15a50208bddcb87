"""The work the particles do on a moving wall over one ``advance``: DemSim.wall_work =
dt sum_k (F_k . v_k + T_k . omega_k) by the trapezoid over the force times k = 0..N, F_k, T_k the
wall wrench of sub-step k and v_k, omega_k the wall's twist at that sub-step's force time (the
powder FMU's interface work is its negative)."""
import numpy as np
import pytest

from robomould.dem.motion import WallTrajectory
from robomould.dem.params import DemParams
from robomould.dem.simulate import DemSim
from robomould.dem.walls import MeshWall
from robomould.dem.geometry import box_mesh
from tests.dem_helpers import two_body_sim

R = 0.01
FLOOR = -0.5  # the 1 m box's floor (z), its centre at the wall frame's origin
ID = (1.0, 0.0, 0.0, 0.0)


def _params():
    return DemParams.from_material(radius=R, youngs_modulus=5e7, restitution=0.5, mu_pp=0.5, mu_pw=0.4,
                                   gravity=(0.0, 0.0, -9.81))


def _falling_sphere():
    """A spinning sphere 2 mm above the floor, falling at 0.3 m/s: it hits the floor in the window."""
    return two_body_sim(_params(), [[0.02, -0.01, FLOOR + R + 2e-3]], [[0.1, 0.0, -0.3]], omega=[[0.0, 5.0, 0.0]])


def test_wall_work_is_the_sub_step_sum_of_wrench_times_twist():
    """The box accelerates (constant acceleration, so the twist varies over the window) while the
    sphere strikes its floor.  Reference: a slow Python loop advancing one sub-step at a time,
    the trapezoid of each sub-step's wrench (wrench_end of a one-sub-step advance) times the twist
    the trajectory gives at its force time.  The one-step kicks of the loop round differently from the
    fused kicks of one advance, hence round-off tolerance.  The step-mean product h F_mean . v_mean
    (the former interface work) misses the correlation of force and twist: far outside it."""
    n = 3000
    sim = _falling_sphere()
    dt = sim.dt
    v0, w0, a, alpha = np.array([0.05, 0.0, 0.1]), np.array([0.0, 0.0, 0.4]), np.array([1.0, 0.0, 6.0]), \
        np.array([0.0, 2.0, 3.0])
    traj = WallTrajectory.constant_acceleration(0.0, n * dt, (0, 0, 0), ID, v0, w0, a, alpha)
    ref = DemSim(sim.params, [MeshWall(box_mesh([1.0, 1.0, 1.0]), name="box")], sim.get_state())

    f0 = ref.state.wall_wrench.sum(axis=0)  # the force pass before the window, at the state's twist
    p0 = f0[:3] @ ref.state.wall_pose[0, 12:15] + f0[3:] @ ref.state.wall_pose[0, 15:18]
    sim.advance(n_steps=n, trajectory=traj)
    power = [p0]
    wrenches = []
    for k in range(n):
        ref.time = k * dt
        ref.advance(n_steps=1, trajectory=traj)
        _, _, v, om = traj.sample(np.array([(k + 1) * dt]))
        w = ref.wrench_end  # the force of sub-step k + 1, at its force time
        wrenches.append(ref.wrench_mean)
        power.append(w[:3] @ v[0] + w[3:] @ om[0])
    power = np.array(power)
    terms = 0.5 * dt * (power[:-1] + power[1:])  # the trapezoid, by hand
    want = terms.sum()
    scale = np.abs(terms).sum()
    assert sim.n_contacts_mean[1] > 0.05 and scale > 0  # the sphere did touch the moving floor
    assert abs(sim.wall_work - want) <= 1e-9 * scale
    _, _, v, om = traj.sample(dt * np.arange(1, n + 1))
    fm = np.mean(wrenches, axis=0)
    old = n * dt * (fm[:3] @ v.mean(axis=0) + fm[3:] @ om.mean(axis=0))
    assert abs(old - want) > 1e3 * 1e-9 * scale


def test_constant_twist_work_is_the_mean_wrench_times_the_twist():
    """Constant twist (the box turning about a fixed axis through its centre at constant omega and
    translating at constant v): the sum factors, W = h (F_mean . v + T_mean . omega), exactly but
    for round-off."""
    sim = _falling_sphere()
    n = 2000
    v, w = np.array([0.02, -0.01, 0.03]), np.array([0.0, 0.3, 0.2])
    sim.advance(n_steps=n, trajectory=WallTrajectory.constant_acceleration(sim.time, n * sim.dt, (0, 0, 0), ID,
                                                                            v, w))
    wm = sim.wrench_mean
    want = n * sim.dt * (wm[:3] @ v + wm[3:] @ w)
    assert sim.n_contacts_mean[1] > 0.05
    assert sim.wall_work == pytest.approx(want, rel=1e-10)
    assert sim.wall_work != 0.0


def test_walls_at_rest_do_no_work_and_the_window_outputs_round_trip():
    """Walls at rest: no work whatever the contact; window_outputs / set_window_outputs restore the
    outputs of the step that led to a state."""
    sim = _falling_sphere()
    sim.advance(n_steps=3000)
    assert sim.n_contacts_mean[1] > 0.05 and sim.wall_work == 0.0
    sim.advance(n_steps=100, trajectory=WallTrajectory.constant_acceleration(sim.time, 100 * sim.dt, (0, 0, 0), ID,
                                                                              (0, 0, 0.1), (0, 0, 0)))
    saved, work = sim.window_outputs(), sim.wall_work
    sim.advance(n_steps=10)
    assert sim.wall_work == 0.0
    sim.set_window_outputs(saved)
    assert sim.wall_work == work != 0.0
