"""Particle-wall cohesion is its own parameter (a wall is another material than the grain): a sphere
pressed into a box floor feels Hertz minus k_w pi (r^2 - d^2) (LIGGGHTS sjkr, wall), with k_w the
wall's energy density and nothing of the particle-particle one; two spheres feel only theirs."""
import math

import numpy as np
import pytest

from robomould.dem.geometry import box_mesh
from robomould.dem.params import DemParams
from robomould.dem.simulate import DemSim
from robomould.dem.state import DemState
from robomould.dem.walls import MeshWall


def _floor_force(k_pp, k_w, delta=2e-5):
    p = DemParams.from_material(radius=1e-3, youngs_modulus=1e6, gravity=(0, 0, 0), cohesion_model="sjkr",
                                cohesion_energy_density=k_pp, wall_cohesion_energy_density=k_w)
    box = MeshWall(box_mesh([0.02, 0.02, 0.02]), mu=0.3, name="box")
    x = np.array([[0.0, 0.0, -0.01 + p.radius - delta]])       # into the floor z = -0.01 by delta
    sim = DemSim(p, [box], DemState.from_particles(x, p.radius, p.density))
    sim.state.forces_valid = False
    sim.set_state(sim.state)
    return p, sim.state.force[0, 2]


@pytest.mark.parametrize("k_pp, k_w", [(0.0, 0.0), (5e4, 0.0), (0.0, 5e4), (2e4, 7e4)])
def test_wall_cohesion_acts_at_the_wall_only(k_pp, k_w):
    delta = 2e-5
    p, fz = _floor_force(k_pp, k_w, delta)
    y = p.pw_moduli()[0]
    hertz = 4.0 / 3.0 * y * math.sqrt(p.radius) * delta ** 1.5
    d = p.radius - delta
    assert fz == pytest.approx(hertz - k_w * math.pi * (p.radius ** 2 - d ** 2), rel=1e-9)


def test_particle_pair_cohesion_ignores_the_wall_value():
    r = 1e-3
    x = np.array([[0.0, 0.0, 0.0], [2 * r - 2e-5, 0.0, 0.0]])
    f = []
    for k_w in (0.0, 9e4):
        p = DemParams.from_material(radius=r, youngs_modulus=1e6, gravity=(0, 0, 0), cohesion_model="sjkr",
                                    cohesion_energy_density=3e4, wall_cohesion_energy_density=k_w)
        sim = DemSim(p, [], DemState.from_particles(x, r, p.density))
        sim.state.forces_valid = False
        sim.set_state(sim.state)
        f.append(sim.state.force[1, 0])
    assert f[0] == f[1] and f[0] != 0.0
