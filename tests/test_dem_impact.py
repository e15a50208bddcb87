"""Chung & Ooi (2011) single-contact benchmarks: Hertz elastic impact, restitution, oblique impact.

Parameters (Chung & Ooi, Granular Matter 13:643, tests 1-4): alumina E = 3.8e11 Pa, nu = 0.23,
rho = 4000 kg/m^3; cast iron E = 1.0e11 Pa, nu = 0.25, rho = 7000 kg/m^3; R = 0.010 m (tests
1-3), R = 0.0025 m, mu = 0.092, v = 3.9 m/s (test 4, Kharaz et al.'s alumina spheres).
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from robomould.dem.params import DemParams, beta_from_restitution, effective_moduli
from tests.dem_helpers import two_body_sim

ALUMINA = dict(youngs_modulus=3.8e11, poisson_ratio=0.23, density=4000.0)
CAST_IRON = dict(youngs_modulus=1.0e11, poisson_ratio=0.25, density=7000.0)
RIGID = 1e30  # Pa: the rigid plane of tests 2-4


def hertz_peak_and_duration(estar, rstar, mstar, v):
    """Hertz: delta_max = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5), t_c = 2.9432 delta_max / v."""
    dmax = (15.0 * mstar * v * v / (16.0 * estar * math.sqrt(rstar))) ** 0.4
    return dmax, 2.94328 * dmax / v


def _impact(params, wall: bool, v_rel, n_steps, dt):
    R = params.radius
    if wall:  # sphere just above the box floor at z = -0.5
        x = [[0.0, 0.0, -0.5 + R + 1e-9]]
        v = [[0.0, 0.0, -v_rel]]
    else:
        x = [[-R - 1e-9, 0.0, 0.0], [R + 1e-9, 0.0, 0.0]]
        v = [[0.5 * v_rel, 0, 0], [-0.5 * v_rel, 0, 0]]
    sim = two_body_sim(params, x, v)
    dmax = 0.0
    steps_in_contact = 0
    for _ in range(n_steps):
        sim.advance(n_steps=1)
        s = sim.state
        if wall:
            d = R - (s.x[0, 2] + 0.5)
            c = sim.n_contacts[1]
        else:
            d = 2 * R - np.linalg.norm(s.x[1] - s.x[0])
            c = sim.n_contacts[0]
        dmax = max(dmax, d)
        steps_in_contact += c > 0
    return sim, dmax, steps_in_contact * dt


@pytest.mark.parametrize("mat", [ALUMINA, CAST_IRON], ids=["alumina", "cast_iron"])
@pytest.mark.parametrize("wall", [False, True], ids=["sphere_sphere", "sphere_wall"])
def test_elastic_normal_impact_matches_hertz(mat, wall):
    R = 0.010
    v = 10.0 if not wall else 0.2
    E, nu = mat["youngs_modulus"], mat["poisson_ratio"]
    p0 = DemParams.from_material(radius=R, restitution=1.0, mu_pp=0.0, mu_pw=0.0, gravity=(0, 0, 0),
                                 wall_youngs_modulus=RIGID, wall_poisson_ratio=0.0, **mat)
    m = p0.particle_mass()
    if wall:
        estar, rstar, mstar = E / (1 - nu ** 2), R, m
    else:
        estar, rstar, mstar = E / (2 * (1 - nu ** 2)), R / 2, m / 2
    dmax_th, tc_th = hertz_peak_and_duration(estar, rstar, mstar, v)
    dt = tc_th / 800
    params = p0.replace(dt=dt)
    sim, dmax, tc = _impact(params, wall, v, int(1.1 * tc_th / dt), dt)
    assert abs(dmax / dmax_th - 1) < 0.01
    assert abs(tc / tc_th - 1) < 0.01
    # elastic: speed recovered
    vz = sim.state.v[0, 2] if wall else sim.state.v[1, 0] - sim.state.v[0, 0]
    assert abs(abs(vz) / v - 1) < 1e-3


def exact_restitution(e, estar, gstar_unused, rstar, mstar, v0, limit_force=False):
    """The same damping model as one DOF: m* d'' = -(kn d + gn d'), LIGGGHTS kn, gn; e = -d'_end/v0."""
    beta = beta_from_restitution(e)

    def rhs(t, y):
        d, dd = y
        dpos = max(d, 0.0)
        sq = math.sqrt(rstar * dpos)
        kn = 4.0 / 3.0 * estar * sq
        gn = -2.0 * math.sqrt(5.0 / 6.0) * beta * math.sqrt(2.0 * estar * sq * mstar)
        f = kn * dpos + gn * dd
        if limit_force:
            f = max(f, 0.0)
        return [dd, -f / mstar]

    def sep(t, y):
        return y[0]
    sep.terminal = True
    sep.direction = -1
    _, tc = hertz_peak_and_duration(estar, rstar, mstar, v0)
    sol = solve_ivp(rhs, (0, 20 * tc), [1e-300, v0], events=sep, rtol=1e-11, atol=1e-16, method="DOP853",
                    first_step=tc * 1e-6)
    return -sol.y_events[0][0][1] / v0


@pytest.mark.parametrize("e", [0.1, 0.3, 0.5, 0.7, 0.9])
def test_restitution_matches_exact_one_dof_solution(e):
    R, v = 0.010, 0.2
    mat = ALUMINA
    E, nu = mat["youngs_modulus"], mat["poisson_ratio"]
    p0 = DemParams.from_material(radius=R, restitution=e, mu_pp=0.0, mu_pw=0.0, gravity=(0, 0, 0),
                                 wall_youngs_modulus=RIGID, wall_poisson_ratio=0.0, **mat)
    m = p0.particle_mass()
    estar = E / (1 - nu ** 2)
    e_exact = exact_restitution(e, estar, None, R, m, v)
    _, tc = hertz_peak_and_duration(estar, R, m, v)
    dt = tc / 1000
    sim = two_body_sim(p0.replace(dt=dt), [[0.0, 0.0, -0.5 + R + 1e-9]], [[0.0, 0.0, -v]])
    sim.advance(n_steps=int(2.0 * tc / dt))
    assert sim.n_contacts[1] == 0
    e_sim = sim.state.v[0, 2] / v
    assert abs(e_sim - e_exact) < 2e-3 * e_exact + 1e-4
    # the LIGGGHTS formula is close to, not exactly, the requested e for Hertz: document how close
    assert abs(e_exact - e) < 0.1


@pytest.mark.parametrize("angle_deg", [5.0, 15.0, 30.0, 45.0, 60.0, 80.0])
def test_oblique_impact(angle_deg):
    """Chung & Ooi test 4: v = 3.9 m/s at incidence angle theta from the normal, mu = 0.092.

    Gross sliding (tan theta > 7/2 mu (1+e)): v_t' = v_t - mu (1+e) v_n, omega' R = 5/2 mu (1+e) v_n.
    Every angle: angular momentum about the contact point, I omega_y + m R v_x, is conserved.
    """
    R, v, mu = 0.0025, 3.9, 0.092
    p0 = DemParams.from_material(radius=R, restitution=0.98, mu_pp=mu, mu_pw=mu, gravity=(0, 0, 0),
                                 wall_youngs_modulus=RIGID, wall_poisson_ratio=0.0, **ALUMINA)
    m = p0.particle_mass()
    estar = ALUMINA["youngs_modulus"] / (1 - ALUMINA["poisson_ratio"] ** 2)
    th = math.radians(angle_deg)
    vn, vt = v * math.cos(th), v * math.sin(th)
    _, tc = hertz_peak_and_duration(estar, R, m, vn)
    dt = tc / 400
    sim = two_body_sim(p0.replace(dt=dt), [[0, 0, -0.5 + R + 1e-9]], [[vt, 0, -vn]], box=1.0)
    sim.advance(n_steps=int(1.5 * tc / dt))
    s = sim.state
    assert sim.n_contacts[1] == 0
    en = s.v[0, 2] / vn
    I = 0.4 * m * R * R
    L0 = m * R * vt
    L1 = I * s.omega[0, 1] + m * R * s.v[0, 0]
    assert abs(L1 - L0) < 2e-3 * L0
    if math.tan(th) > 3.5 * mu * (1 + en) * 1.05:
        assert s.v[0, 0] == pytest.approx(vt - mu * (1 + en) * vn, rel=5e-3)
        assert s.omega[0, 1] * R == pytest.approx(2.5 * mu * (1 + en) * vn, rel=5e-3)
    else:  # sticking phase: the friction impulse stays below mu x the normal impulse
        assert s.v[0, 0] >= vt - mu * (1 + en) * vn - 1e-9 * v
        assert 0.0 <= s.omega[0, 1] * R <= 2.5 * mu * (1 + en) * vn * 1.001
