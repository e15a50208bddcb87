"""The neighbour lists' rebuild criterion (dem.kernels.lists_stale) and the list builds.

The criterion: pairs hold while 2 max_i |D_i - u| <= s (D the displacements since the build in
wall 0's frame M, u the centre of their bounding box, s the skin), a wall's list while every
particle moved <= s in that wall's frame.  Checked against brute force: displacement fields just
inside the bound (one particle driven at its nearest unlisted partner or triangle; many particles
at once) miss no touching contact, and the same fields just beyond it do touch an unlisted pair,
so the bound is tight and the check can see a miss.  The builds themselves are compared with a
brute-force search in a polydisperse cloud whose rows outgrow the builders' first buffer."""
from __future__ import annotations

import math

import numpy as np
import pytest

from robomould.dem.contact import closest_point_triangle
from robomould.dem.geometry import box_mesh
from robomould.dem.kernels import frame_coords, kick_drift, lists_stale
from robomould.dem.motion import pose_array, quat_exp
from robomould.dem.neighbours import HIST, ROW_CAP, build_pair_list, build_wall_list
from robomould.dem.params import DemParams
from robomould.dem.simulate import DemSim
from robomould.dem.state import DemState
from robomould.dem.walls import MeshWall

SKIN = 5e-4
BOX = 0.03


def _cloud(seed, n=300, r=(0.7e-3, 1.3e-3)):
    """Spheres without overlap in a cube container (wall at the identity pose: M = world)."""
    rng = np.random.default_rng(seed)
    radii = rng.uniform(*r, n)
    x = np.empty((0, 3))
    while len(x) < n:
        ri = radii[len(x)]
        c = rng.uniform(-0.5 * BOX + ri, 0.5 * BOX - ri, 3)
        if np.all(np.linalg.norm(x - c, axis=1) >= ri + radii[:len(x)]):
            x = np.vstack([x, c])
    rmid, spread = 0.5 * (radii.max() + radii.min()), (radii.max() - radii.min()) / (radii.max() + radii.min())
    p = DemParams.from_material(radius=rmid, radius_spread=spread * (1 + 1e-6), mu_pp=0.5, mu_pw=0.3,
                                gravity=(0.0, 0.0, 0.0), skin=SKIN)
    st = DemState.from_particles(x, radii, p.density)
    return DemSim(p, [MeshWall(box_mesh([BOX] * 3), mu=0.3, name="box")], st)


def _tri_dist(sim, y):
    """(n, nf) distances of the points y (frame M) to every triangle."""
    wp = sim._wp
    d = np.empty((len(y), len(wp["tri_v"])))
    for t, (a, b, c) in enumerate(wp["tri_v"]):
        va, vb, vc = wp["verts"][a], wp["verts"][b], wp["verts"][c]
        for i, q in enumerate(y):
            cq = closest_point_triangle(q[0], q[1], q[2], *va, *vb, *vc)[:3]
            d[i, t] = math.dist(q, cq)
    return d


def _missed(sim, y):
    """Touching pairs and particle-triangle pairs at positions y that the lists do not hold."""
    st = sim.state
    r = st.radius
    dist = np.linalg.norm(y[:, None] - y[None], axis=-1)
    listed = {(i, int(st.pj[k])) for i in range(st.n) for k in range(st.pstart[i], st.pstart[i + 1])}
    pairs = [(i, j) for i, j in zip(*np.nonzero(np.triu(dist < r[:, None] + r[None], 1))) if (i, j) not in listed]
    wl = {(i, int(st.wtri[k])) for i in range(st.n) for k in range(st.wstart[i], st.wstart[i + 1])}
    tris = [(i, t) for i, t in zip(*np.nonzero(_tri_dist(sim, y) < r[:, None])) if (i, t) not in wl]
    return pairs, tris


def _disp(D):
    """kick_drift's criterion input for one wall at the identity pose (M = world)."""
    return np.column_stack([D, np.einsum("ij,ij->i", D, D)])


def _nearest_unlisted(sim):
    """The unlisted pair with the smallest gap above the cut-off, and the unlisted particle-triangle
    pair likewise: (i, j, unit vector i -> j, gap - s) and (i, unit vector to the triangle, gap - s)."""
    st = sim.state
    x, r = st.x, st.radius
    listed = {(i, int(st.pj[k])) for i in range(st.n) for k in range(st.pstart[i], st.pstart[i + 1])}
    dist = np.linalg.norm(x[:, None] - x[None], axis=-1)
    best = None
    for i, j in zip(*np.nonzero(np.triu(dist < r[:, None] + r[None] + 3 * SKIN, 1))):
        if (i, j) not in listed:
            g = dist[i, j] - r[i] - r[j]
            if best is None or g < best[0]:
                best = (g, i, j)
    g, i, j = best
    pair = (i, j, (x[j] - x[i]) / dist[i, j], g - SKIN)
    wl = {(a, int(st.wtri[k])) for a in range(st.n) for k in range(st.wstart[a], st.wstart[a + 1])}
    td = _tri_dist(sim, x)
    best = None
    for a, t in zip(*np.nonzero(td < r[:, None] + 3 * SKIN)):
        if (a, t) not in wl and (best is None or td[a, t] - r[a] < best[0]):
            best = (td[a, t] - r[a], a, t)
    g, a, t = best
    wp = sim._wp
    va, vb, vc = (wp["verts"][k] for k in wp["tri_v"][t])
    q = np.array(closest_point_triangle(*x[a], *va, *vb, *vc)[:3])
    return pair, (a, (q - x[a]) / np.linalg.norm(q - x[a]), g - SKIN)


@pytest.mark.parametrize("seed", [1, 2])
def test_particles_driven_at_their_nearest_unlisted_partner_or_triangle_are_caught_at_the_bound(seed):
    """Pairs: the two particles of the unlisted pair nearest the cut-off move towards each other by
    half a skin each (no particle moves more than s, so only the pair bound can see it).  Walls: the
    whole bed slides towards the unlisted triangle nearest particle a's cut-off (no pair moves, so
    only the wall bound can see it).  Just inside the bounds nothing is missed; just beyond, the
    contact is made and the criterion says stale."""
    sim = _cloud(seed)
    st = sim.state
    (i, j, e, gp), (a, et, gw) = _nearest_unlisted(sim)
    assert 0 <= gp < SKIN and 0 <= gw < SKIN  # the cloud has unlisted neighbours within a skin of the cut-off

    def pair_field(f):
        D = np.zeros((st.n, 3))
        D[i], D[j] = 0.5 * f * e, -0.5 * f * e
        return D

    def wall_field(f):
        return np.tile(f * et, (st.n, 1))

    for field, gap in ((pair_field, gp), (wall_field, gw)):
        D = field(0.999 * SKIN)
        assert not lists_stale(_disp(D), SKIN ** 2)
        assert _missed(sim, st.x + D) == ([], [])
        D = field(1.001 * (SKIN + gap))
        missed = _missed(sim, st.x + D)
        assert missed[0] if field is pair_field else missed[1]
        assert lists_stale(_disp(D), SKIN ** 2)


def test_many_particles_moving_at_the_bound_miss_nothing_and_a_block_sliding_past_half_a_skin_does_not_rebuild():
    sim = _cloud(3)
    st = sim.state
    rng = np.random.default_rng(7)
    slack_used = 0
    for trial in range(6):
        D = rng.normal(size=(st.n, 3)) * rng.uniform(0.0, 1.0, (st.n, 1)) ** 0.2
        lo, hi = D.min(axis=0), D.max(axis=0)
        u = 0.5 * (lo + hi)
        D = u + (D - u) * (0.4995 * SKIN / np.linalg.norm(D - u, axis=1).max())  # max |D - u| = 0.999 s/2
        D += rng.normal(size=3) * 0.1 * SKIN - u  # a common shift (the bed sliding as a block)
        assert not lists_stale(_disp(D), SKIN ** 2)
        slack_used += bool(np.linalg.norm(D, axis=1).max() > 0.5 * SKIN)  # the old criterion would rebuild
        assert _missed(sim, st.x + D) == ([], [])
        # beyond the bound: caught
        assert lists_stale(_disp(2.2 * D), SKIN ** 2)
    assert slack_used >= 3
    # a block sliding 0.8 s in M: every pair kept its distance, every particle moved < s from its walls
    D = np.tile([0.8 * SKIN, 0.0, 0.0], (st.n, 1))
    assert not lists_stale(_disp(D), SKIN ** 2)
    assert _missed(sim, st.x + D) == ([], [])
    assert lists_stale(_disp(1.3 * D), SKIN ** 2)  # past a skin: the walls' lists are at risk


def test_kick_drift_measures_displacements_in_the_walls_frame():
    """A bed carried rigidly by the wall (turned 90 degrees and moved 0.1 m in the world) has moved
    by round-off in M: the criterion does not trigger; 0.8 s along M's x: it does not either."""
    sim = _cloud(4, n=60)
    st = sim.state
    q = quat_exp(0.5 * math.pi * np.array([0.6, 0.0, 0.8]))
    pose = pose_array(np.array([0.1, -0.05, 0.02]), q, np.zeros(3), np.zeros(3))
    R = pose[3:12].reshape(3, 3)
    for shift_m in (np.zeros(3), np.array([0.8 * SKIN, 0.0, 0.0])):
        x = (st.x_ref + shift_m) @ R.T + pose[:3]  # x = p + R (x_M + shift), x_M = x_ref at the build
        disp = np.zeros((st.n, 4))
        kick_drift(x, st.v.copy(), st.omega.copy(), st.force.copy(), st.torque.copy(), st.mass, st.inertia,
                   sim._fbuf, sim._tbuf, np.zeros(3), 0.0, 0.0, st.x_ref, pose[None],
                   frame_coords(st.x_ref, st.wall_pose_ref), disp, False, 0.0)
        assert np.abs(disp[:, :3] - shift_m).max() < 1e-15
        assert np.linalg.norm(x - st.x_ref, axis=1).min() > 0.05  # far in the world
        assert not lists_stale(disp, SKIN ** 2)


def test_list_builds_equal_a_brute_force_search_with_rows_longer_than_the_first_buffer():
    """Big spheres among small ones (rows of the half list longer than ROW_CAP): each row holds
    exactly the partners j > i (triangles) within the cut-off, sorted, with the history of the
    entries present before and zero for new ones."""
    rng = np.random.default_rng(11)
    sim = _cloud(5, n=1200, r=(0.25e-3, 0.4e-3))
    st = sim.state
    x, r = st.x, st.radius.copy()
    r[:6] = 5e-3  # big spheres overlapping their neighbours (irrelevant to the lists), first: j > i for most partners
    old = build_pair_list(x, r, SKIN, np.zeros(1, np.int64), np.zeros(0, np.int64), np.zeros((0, HIST)))
    old[2][:] = rng.normal(size=old[2].shape)
    x2 = x + rng.normal(size=x.shape) * 2e-4
    start, pj, hist = build_pair_list(x2, r, SKIN, *old)
    dist = np.linalg.norm(x2[:, None] - x2[None], axis=-1)
    oldmap = {(i, int(old[1][k])): old[2][k] for i in range(st.n) for k in range(old[0][i], old[0][i + 1])}
    longest = 0
    for i in range(st.n):
        row = pj[start[i]:start[i + 1]]
        want = [j for j in range(i + 1, st.n) if dist[i, j] < r[i] + r[j] + SKIN]
        assert list(row) == want
        longest = max(longest, len(row))
        for k, j in zip(range(start[i], start[i + 1]), row):
            assert np.array_equal(hist[k], oldmap.get((i, int(j)), np.zeros(HIST)))
    assert longest > ROW_CAP
    b, wp = sim._bins, sim._wp
    r = st.radius  # (the triangle bins are made for the sim's radii)
    ws, wt, _ = build_wall_list(x2, r, SKIN, st.wall_pose, wp["verts"], wp["tri_v"], b["g_origin"], b["g_cs"],
                                b["g_dims"], b["g_coff"], b["g_start"], b["g_tris"], b["g_plane"], np.zeros(1, np.int64),
                                np.zeros(0, np.int64), np.zeros((0, HIST)))
    td = _tri_dist(sim, x2)
    for i in range(st.n):
        assert list(wt[ws[i]:ws[i + 1]]) == list(np.nonzero(td[i] < r[i] + SKIN)[0])
    assert ws[-1] > 20
