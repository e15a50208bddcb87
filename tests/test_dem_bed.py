"""A settled bed at rest: wall force = weight, wall impulse = weight x T, contact only below the bed;
filling places the requested mass without overlaps."""
import numpy as np
import pytest

from robomould.dem.geometry import box_mesh
from robomould.dem.params import DemParams
from robomould.dem.simulate import DemSim
from robomould.dem.walls import MeshWall


@pytest.fixture(scope="module")
def bed():
    p = DemParams.from_material()
    mesh = box_mesh([0.16, 0.16, 0.3]).subdivide().subdivide()  # side walls split in height
    wall = MeshWall(mesh, mu=0.0, name="box")  # frictionless: the wall force is all normal impulse
    sim = DemSim(p, [wall])
    sim.fill(n=120, seed=5)
    # at least 2 s first: a bed in frictionless walls sloshes slowly, its kinetic energy rising and
    # falling about the settle threshold, so the first check below it can catch a particle still
    # creeping into a side-wall contact; which one depends on round-off (main's code with the skin
    # changed by 1-2 %, i.e. only its list rebuilds moved, failed "contacts persist all of T" in 3
    # of 6 such runs at max_time=4.0; with the 2 s, 0 of 6)
    sim.settle(max_time=6.0, min_time=2.0)
    sim.reset_face_maps()
    T = 0.1
    sim.advance(T)
    return sim, wall, T


def test_fill_has_no_overlaps_and_right_mass():
    p = DemParams.from_material()
    sim = DemSim(p, [MeshWall(box_mesh([0.16, 0.16, 0.3]), name="box")])
    sim.fill(mass=0.5, seed=2)
    s = sim.state
    assert abs(s.mass.sum() - 0.5) <= 0.5 * p.particle_mass()
    d = np.linalg.norm(s.x[:, None] - s.x[None], axis=-1) + np.eye(s.n)
    assert d.min() >= 2 * p.radius
    assert np.all(np.abs(s.x[:, :2]) <= 0.08 - p.radius) and np.all(s.x[:, 2] >= -0.15 + p.radius)
    sim2 = DemSim(p, [MeshWall(box_mesh([0.16, 0.16, 0.3]), name="box")])
    sim2.fill(mass=0.5, seed=2)
    assert np.array_equal(sim2.state.x, s.x)  # seeded


def test_wall_force_equals_weight(bed):
    sim, wall, T = bed
    W = sim.state.mass.sum() * 9.81
    F = sim.wrench_mean[:3]
    assert np.linalg.norm(F - np.array([0, 0, -W])) < 0.005 * W
    assert np.linalg.norm(sim.wrench_end[:3] - np.array([0, 0, -W])) < 0.005 * W


def test_wall_impulse_equals_weight_times_time_and_only_below_bed(bed):
    sim, wall, T = bed
    W = sim.state.mass.sum() * 9.81
    J = (wall.face_impulse[:, None] * -wall.normals).sum(axis=0)
    assert np.linalg.norm(J - np.array([0, 0, -W * T])) < 0.005 * W * T
    top = (sim.state.x[:, 2] + sim.state.radius).max()
    zmin = wall.vertices[wall.faces][:, :, 2].min(axis=1)
    tc = wall.face_contact_time
    assert np.all(tc[zmin > top] == 0) and np.all(wall.face_impulse[zmin > top] == 0)
    assert np.any(zmin > top)
    floor = wall.normals[:, 2] > 0.99
    assert np.mean(tc[floor] > 0) > 0.8       # the bed covers the floor
    touched = tc > 0
    assert np.allclose(tc[touched], T, atol=sim.last_dt)  # a bed at rest: contacts persist all of T
