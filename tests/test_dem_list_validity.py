"""The neighbour lists stay complete between rebuilds: every touching pair and every touching
particle-triangle pair is in the lists, at every sub-step, while the walls turn fast.

The rebuild criterion is the largest displacement since the build in each wall's frame M (pair
distances are the same in every rigid frame, a wall's triangles are fixed in its frame), not in the
world: a bed riding in a turning mould moves fast in the world and slowly in M.  Checked against a
brute-force search (all pairs; all particle-triangle distances in M) in a drum turning at 120 rpm
about a tilted axis (also translating) and in two walls moving apart, for several hundred sub-steps."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from robomould.dem.contact import closest_point_triangle
from robomould.dem.geometry import box_mesh, drum_mesh
from robomould.dem.motion import WallTrajectory, quat_exp
from robomould.dem.params import DemParams
from robomould.dem.simulate import DemSim
from robomould.dem.walls import MeshWall


@njit(cache=False)
def _touching_triangles(xm, radius, verts, tri_v):
    out = []
    for i in range(xm.shape[0]):
        for t in range(tri_v.shape[0]):
            a, b, c = tri_v[t, 0], tri_v[t, 1], tri_v[t, 2]
            qx, qy, qz, _ = closest_point_triangle(xm[i, 0], xm[i, 1], xm[i, 2], verts[a, 0], verts[a, 1],
                                                   verts[a, 2], verts[b, 0], verts[b, 1], verts[b, 2], verts[c, 0],
                                                   verts[c, 1], verts[c, 2])
            if (xm[i, 0] - qx) ** 2 + (xm[i, 1] - qy) ** 2 + (xm[i, 2] - qz) ** 2 < radius[i] ** 2:
                out.append((i, t))
    return out


def _check_complete(sim):
    st = sim.state
    x, r = st.x, st.radius
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
    ii, jj = np.nonzero(np.triu(d < r[:, None] + r[None, :], 1))
    listed = {(i, int(st.pj[k])) for i in range(st.n) for k in range(st.pstart[i], st.pstart[i + 1])}
    missing = [(int(i), int(j)) for i, j in zip(ii, jj) if (i, j) not in listed]
    assert not missing, f"touching pairs not in the list: {missing[:5]}"
    wp = sim._wp
    wl = {(i, int(st.wtri[k])) for i in range(st.n) for k in range(st.wstart[i], st.wstart[i + 1])}
    for w in range(len(sim.walls)):
        pose = st.wall_pose[w]
        R, p = pose[3:12].reshape(3, 3), pose[:3]
        xm = (x - p) @ R  # R^T (x - p), row vectors
        sel = np.nonzero(wp["tri_wall"] == w)[0]
        for i, t in _touching_triangles(xm, r, wp["verts"], wp["tri_v"][sel]):
            assert (i, int(sel[t])) in wl, f"particle {i} touches triangle {int(sel[t])} of wall {w}, not listed"
    return len(ii), len(wl)


def test_lists_complete_in_a_fast_turning_translating_drum():
    p = DemParams.from_material(radius=2e-3, mu_pp=0.5, mu_pw=0.4, gravity=(0.0, -9.81, 0.0))
    sim = DemSim(p, [MeshWall(drum_mesh(0.06, 0.024, 24), mu=0.4, name="drum")])
    sim.fill(n=250, seed=3)
    axis = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
    w = 2 * math.pi * 2.0 * axis  # 120 rpm
    q = np.array([1.0, 0, 0, 0])
    pos, vel = np.zeros(3), np.array([0.05, 0.0, 0.02])
    touching = 0
    rebuilds0 = sim.n_rebuilds
    for k in range(300):
        h = sim.dt
        tr = WallTrajectory.constant_acceleration(sim.time, h, pos, q, vel, w)
        sim.advance(n_steps=1, trajectory=tr)
        pos, q = pos + vel * h, (lambda r: r / np.linalg.norm(r))(
            np.array(tr.sample([sim.time])[1][0]))
        if k % 10 == 0:
            a, b = _check_complete(sim)
            touching += a + b
    assert touching > 0 and sim.n_rebuilds > rebuilds0  # contacts were tested, lists were rebuilt


def test_lists_complete_with_two_walls_moving_apart():
    p = DemParams.from_material(radius=2e-3, mu_pp=0.5, mu_pw=0.4, gravity=(0.0, -9.81, 0.0))
    box = MeshWall(box_mesh([0.05, 0.05, 0.05]), mu=0.4, name="box")
    plate = MeshWall(box_mesh([0.02, 0.004, 0.02]), mu=0.4, name="plate", check=False)
    sim = DemSim(p, [box, plate])
    sim.fill(n=200, seed=5)
    for k in range(200):
        trs = [WallTrajectory.constant_acceleration(sim.time, sim.dt, (0, 0, 0), quat_exp([0, 0.01 * k, 0]),
                                                    (0, 0, 0), (0, 1.0, 0)),
               WallTrajectory.constant_acceleration(sim.time, sim.dt, (0, -0.02 + 2e-5 * k, 0), (1, 0, 0, 0),
                                                    (0, 0.2, 0), (0.0, 0.0, 0.0))]
        sim.advance(n_steps=1, trajectory=trs)
        if k % 10 == 0:
            _check_complete(sim)
