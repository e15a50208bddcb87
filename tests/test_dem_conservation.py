"""Conservation laws: elastic frictionless gas energy (error ~ dt^2), internal forces and
torques sum to zero, and bit-identical continuation from a saved state."""
import math

import numpy as np
import pytest

from robomould.dem.geometry import box_mesh
from robomould.dem.params import DemParams
from robomould.dem.simulate import DemSim
from robomould.dem.state import DemState
from robomould.dem.walls import MeshWall

L = 0.12


def _gas(dt_factor, seed=3, n=27):
    p0 = DemParams.from_material(restitution=1.0, restitution_wall=1.0, mu_pp=0.0, mu_pw=0.0, gravity=(0, 0, 0))
    p = p0.replace(dt=p0.time_step() * dt_factor)
    rng = np.random.default_rng(seed)
    g = (np.arange(3) - 1) * 0.035
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)[:n]
    v = rng.normal(0.0, 1.0, size=(n, 3))
    sim = DemSim(p, [MeshWall(box_mesh([L, L, L]), name="box")], DemState.from_particles(x, p.radius, p.density, v=v))
    return sim, p


def _energy(sim, p):
    s = sim.state
    ke = s.kinetic_energy()
    ypp, _ = p.pp_moduli()
    ypw, _ = p.pw_moduli()
    pe = 0.0
    r = p.radius
    for i in range(s.n):
        for j in range(i + 1, s.n):
            d = 2 * r - np.linalg.norm(s.x[i] - s.x[j])
            if d > 0:
                pe += 8.0 / 15.0 * ypp * math.sqrt(r / 2) * d ** 2.5
        for dd in range(3):
            d = r - (0.5 * L - abs(s.x[i, dd]))
            if d > 0:
                pe += 8.0 / 15.0 * ypw * math.sqrt(r) * d ** 2.5
    return ke + pe


def _max_energy_error(dt_factor, T=0.15):
    sim, p = _gas(dt_factor)
    e0 = _energy(sim, p)
    block = int(round(10 / dt_factor))
    err = 0.0
    n_blocks = int(T / (p.dt * block))
    for _ in range(n_blocks):
        sim.advance(n_steps=block)
        err = max(err, abs(_energy(sim, p) - e0) / e0)
    return err


def test_elastic_gas_energy_error_shrinks_as_dt_squared():
    e1 = _max_energy_error(0.5)
    e2 = _max_energy_error(0.25)
    assert e1 < 0.01
    assert 3.0 < e1 / e2 < 5.5, (e1, e2)


def test_internal_forces_and_torques_sum_to_zero():
    p = DemParams.from_material(gravity=(0, 0, 0), rolling_model="epsd2", rolling_friction=0.1,
                                cohesion_model="sjkr", cohesion_energy_density=1e4)
    rng = np.random.default_rng(7)
    n = 300
    x = rng.uniform(-0.06, 0.06, size=(n, 3))
    st = DemState.from_particles(x, p.radius, p.density, v=rng.normal(0, 0.5, (n, 3)), omega=rng.normal(0, 20, (n, 3)))
    sim = DemSim(p, [], st)
    sim.advance(n_steps=3)  # histories loaded (spring, rolling)
    sim.state.forces_valid = False
    sim.set_state(sim.state)
    s = sim.state
    assert sim.n_contacts[0] > 100
    fscale = np.abs(s.force).sum()
    assert np.all(np.abs(s.force.sum(axis=0)) < 1e-13 * fscale)
    ang = s.torque.sum(axis=0) + np.cross(s.x, s.force).sum(axis=0)
    assert np.all(np.abs(ang) < 1e-13 * fscale * 0.1)


def test_state_round_trip_is_bit_identical():
    sim, p = _gas(1.0)
    sim.advance(n_steps=200)
    saved = sim.get_state()
    sim.advance(n_steps=300)
    a = sim.get_state()
    sim.set_state(saved)
    sim.advance(n_steps=300)
    b = sim.get_state()
    for name in ("x", "v", "omega", "phist", "whist", "face_impulse"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
