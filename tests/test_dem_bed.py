"""A settled bed at rest: wall force = weight, wall impulse = weight x T, contact only below the bed;
filling places the requested mass without overlaps."""
import math

import numpy as np
import pytest

from robomould.dem.errors import DemInputError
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


def _fill_reference(sim, count, seed):
    """The lattice fill written out slowly: every site of the bounding box tested against the mesh,
    the survivors sorted from the bottom (stable), the lowest ``count`` jittered as dem.fill does.
    Returns (positions, sites inside with clearance, sites of the bounding box)."""

    from robomould.dem.fill import _winding_and_distance
    p = sim.params
    w = sim.walls[0]
    rmax = p.r_max
    j = 0.05 * rmax
    pitch = 2.04 * rmax + 2.0 * math.sqrt(3.0) * j
    lo, hi = w.vertices.min(axis=0), w.vertices.max(axis=0)
    axes = [np.arange(lo[d] + 0.5 * pitch, hi[d], pitch) for d in range(3)]
    sites = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    total = len(sites)
    wind, dist = _winding_and_distance(np.ascontiguousarray(sites), w.vertices, w.faces)
    sites = sites[(np.abs(wind) > 0.5) & (dist >= 1.02 * rmax + math.sqrt(3.0) * j)]
    R = sim.state.wall_pose[0, 3:12].reshape(3, 3)
    gm = R.T @ np.asarray(p.gravity, dtype=float)
    depth = sites[:, 0] * gm[0] + sites[:, 1] * gm[1] + sites[:, 2] * gm[2]
    rng = np.random.default_rng(seed)
    chosen = sites[np.argsort(-depth, kind="stable")[:count]] + rng.uniform(-j, j, size=(count, 3))
    return chosen @ R.T + sim.state.wall_pose[0, :3], len(sites), total


@pytest.mark.parametrize("fraction, first_block", [(0.002, None), (0.5, None), (1.0, None), (0.002, 8), (0.5, 64),
                                                    (1.0, 64)])
def test_fill_tests_sites_from_the_bottom_up_and_places_what_testing_all_of_them_places(fraction, first_block,
                                                                                         monkeypatch):
    """dem.fill tests the lattice sites in blocks from the lowest up and stops when enough lie
    inside: the same particles, in the same order, as the brute force over every site (a tilted
    cylinder, so gravity is oblique in M and whole layers of the lowest sites lie outside it);
    with the default first block and with small first blocks (``first_block`` sites, doubling), so
    that the beds take several; the whole capacity tests every site; one more particle than the
    lattice holds is refused with the capacity."""
    import robomould.dem.fill as fill
    from robomould.dem.geometry import drum_mesh
    p = DemParams.from_material(radius=0.004)

    def can():
        sim = DemSim(p, [MeshWall(drum_mesh(0.2, 0.1, 48), name="can")])
        sim.place_walls(np.array([0.1, -0.2, 0.3]), np.array([math.cos(0.2), math.sin(0.2), 0.0, 0.0]))
        return sim
    sim = can()
    _, capacity, total = _fill_reference(sim, 1, seed=3)
    count = max(1, int(fraction * capacity))
    want = _fill_reference(sim, count, seed=3)[0]
    calls = []
    tested = fill._winding_and_distance

    def counted(pts, verts, tri_v):
        calls.append(len(pts))
        return tested(pts, verts, tri_v)
    monkeypatch.setattr(fill, "_winding_and_distance", counted)
    if first_block is not None:
        monkeypatch.setattr(fill, "BLOCK_PER_PARTICLE", 0)
        monkeypatch.setattr(fill, "BLOCK_MIN_SITES", first_block)
    sim.fill(n=count, seed=3)
    assert np.array_equal(sim.state.x, want)
    assert calls == [calls[0] * 2 ** k for k in range(len(calls) - 1)] + calls[-1:]  # blocks doubling
    if first_block is not None:
        assert len(calls) >= 3
    assert (sum(calls) == total) == (fraction == 1.0)  # all the sites only for the full lattice
    with pytest.raises(DemInputError, match=f"the lattice holds {capacity} "):
        can().fill(n=capacity + 1, seed=3)
