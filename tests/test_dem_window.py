"""Window averages over one ``advance``: kinetic energy at the synchronised velocities of each
sub-step's force time, and the contact counts of each force pass (issue #3 outputs)."""
import numpy as np
import pytest

from robomould.dem.params import DemParams
from tests.dem_helpers import two_body_sim
from tests.test_dem_impact import ALUMINA, RIGID, hertz_peak_and_duration


def test_free_fall_window_kinetic_energy_is_the_exact_mean():
    """No contact, constant g: velocity Verlet is exact, v_k = v0 + g k dt, so the window mean
    is the mean of 1/2 m |v0 + g t_k|^2 + 1/2 I |omega|^2 over t_k = dt, 2 dt, ..., n dt."""
    p = DemParams.from_material(radius=0.01, gravity=(0.0, 0.0, -9.81), dt=1e-4)
    v0 = np.array([0.3, -0.2, 0.5])
    w0 = np.array([1.0, 2.0, -3.0])
    sim = two_body_sim(p, [[0.0, 0.0, 0.2]], [v0], omega=[w0])
    m, inertia = sim.state.mass[0], sim.state.inertia[0]
    n = 250
    sim.advance(n_steps=n)
    tk = p.dt * np.arange(1, n + 1)
    vk = v0[None, :] + np.outer(tk, [0.0, 0.0, -9.81])
    ke = 0.5 * m * np.einsum("ij,ij->i", vk, vk) + 0.5 * inertia * w0 @ w0
    assert sim.kinetic_energy_mean == pytest.approx(ke.mean(), rel=1e-12)
    assert sim.kinetic_energy == pytest.approx(ke[-1], rel=1e-12)
    assert sim.n_contacts_mean == (0.0, 0.0)


def _impact_sim(n_per_tc):
    R, v = 0.010, 0.2
    p0 = DemParams.from_material(radius=R, restitution=1.0, mu_pp=0.0, mu_pw=0.0, gravity=(0, 0, 0),
                                 wall_youngs_modulus=RIGID, wall_poisson_ratio=0.0, **ALUMINA)
    estar = ALUMINA["youngs_modulus"] / (1 - ALUMINA["poisson_ratio"] ** 2)
    _, tc = hertz_peak_and_duration(estar, R, p0.particle_mass(), v)
    dt = tc / n_per_tc
    sim = two_body_sim(p0.replace(dt=dt), [[0.0, 0.0, -0.5 + R + 1e-9]], [[0.0, 0.0, -v]])
    return sim, tc, dt


def test_contact_count_window_mean_gives_the_hertz_contact_duration():
    """Sphere on a rigid plane (Chung & Ooi test 2): over a window containing the whole impact,
    mean particle-wall count x window length = contact duration = 2.9432 delta_max / v."""
    sim, tc, dt = _impact_sim(800)
    n = int(1.5 * tc / dt)
    sim.advance(n_steps=n)
    t_contact = sim.n_contacts_mean[1] * n * dt
    assert t_contact == pytest.approx(tc, rel=0.01)
    assert sim.n_contacts_mean[0] == 0.0
    # elastic: kinetic energy is lost to the spring during contact only, and fully recovered
    ke0 = 0.5 * sim.state.mass[0] * 0.2 ** 2
    assert sim.kinetic_energy == pytest.approx(ke0, rel=1e-3)
    assert ke0 * (1 - t_contact / (n * dt)) < sim.kinetic_energy_mean < ke0 * (1 - 1e-3)


def test_window_means_equal_the_mean_of_single_step_values():
    """One advance of n sub-steps against n advances of one step, each of which ends on a
    synchronised velocity: the window mean is the mean of the end values (to round-off)."""
    a, tc, dt = _impact_sim(200)
    b, _, _ = _impact_sim(200)
    n = int(1.5 * tc / dt)
    a.advance(n_steps=n)
    ke, cnt = [], []
    for _ in range(n):
        b.advance(n_steps=1)
        ke.append(b.kinetic_energy)
        cnt.append(b.n_contacts[1])
    assert a.kinetic_energy_mean == pytest.approx(np.mean(ke), rel=1e-10)
    assert abs(a.n_contacts_mean[1] - np.mean(cnt)) <= 1.0 / n
    assert min(ke) < 0.01 * ke[0]  # the window holds the impact: at peak overlap the energy is in the spring
