"""The pair history's lazy reset (dem/kernels.py compute_forces, reset_apart) is the eager one.

The force pass writes nothing for a pair candidate apart; a pair found touching whose last
contact (pstamp, wstamp for wall entries) is older than the previous pass starts from zero
history, and every return of the sub-step driver writes the zeros of the entries apart.  Checked:
(1) at the kernel, a touching pair (a wall contact) with an old stamp gives bit for bit the forces
and history of the same contact with zero history, and differently from one with a current stamp
(the stale history would matter); (2) in a
fast-turning drum over advances of several lengths, with list rebuilds inside them, no pair or
wall entry apart at the last force pass holds history, while the touching pairs do, and pairs
separated and touched again within one advance."""
from __future__ import annotations

import math

import numpy as np

from robomould.dem.contact import closest_point_triangle
from robomould.dem.geometry import drum_mesh
from robomould.dem.motion import WallTrajectory
from robomould.dem.params import DemParams
from robomould.dem.simulate import DemSim
from robomould.dem.walls import MeshWall
from tests.dem_helpers import two_body_sim


def _pass(sim, npass, phist, pstamp, whist=None, wstamp=-1):
    """One force pass with the given histories and stamps; (pair history, wall history, forces)."""
    sim._pstamp[:] = pstamp
    sim._wstamp[:] = wstamp
    sim._npass[0] = npass
    ph = phist.copy()
    wh = (sim.state.whist if whist is None else whist).copy()
    sim._forces(sim.state.wall_pose, sim.dt, ph, wh)
    return ph, wh, sim._fbuf.sum(axis=0).copy()


def test_a_touching_pair_with_an_old_stamp_starts_from_zero_history():
    p = DemParams.from_material(radius=1e-3, mu_pp=0.5, gravity=(0.0, 0.0, 0.0))
    # overlapping by 2 % of a radius, sliding past each other and spinning
    sim = two_body_sim(p, [[0.0, 0.0, 0.0], [1.98e-3, 0.0, 0.0]], v=[[0.0, 0.01, 0.0], [0.0, -0.01, 0.005]],
                       omega=[[0.0, 0.0, 3.0], [1.0, 0.0, 0.0]])
    assert len(sim.state.pj) == 1
    stale = np.full((1, 6), 2e-6)
    zero = np.zeros((1, 6))
    h_old, _, f_old = _pass(sim, 5, stale, 3)      # last touched at pass 3, now pass 5: apart at pass 4
    h_zero, _, f_zero = _pass(sim, 5, zero, 4)     # the eager reset's state: zero history, touching since
    h_kept, _, f_kept = _pass(sim, 5, stale, 4)    # touching at pass 4 too: the history carries on
    assert np.any(h_zero != 0.0)
    np.testing.assert_array_equal(h_old, h_zero)
    np.testing.assert_array_equal(f_old, f_zero)
    assert np.any(h_kept != h_zero) and np.any(f_kept != f_zero)


def test_a_wall_contact_with_an_old_stamp_starts_from_zero_history():
    p = DemParams.from_material(radius=1e-3, mu_pw=0.4, gravity=(0.0, 0.0, 0.0))
    # on the floor of a 1 m box (z = -0.5), 2 % into it, away from the floor's diagonal, sliding
    sim = two_body_sim(p, [[0.21, -0.13, -0.5 + 0.98e-3]], v=[[0.02, 0.01, 0.0]], omega=[[0.0, 5.0, 0.0]])
    m = len(sim.state.wtri)
    assert m >= 1 and len(sim.state.pj) == 0
    stale = np.full((m, 6), 2e-6)
    zero = np.zeros((m, 6))
    ph = sim.state.phist
    _, w_old, f_old = _pass(sim, 5, ph, -1, stale, 3)
    _, w_zero, f_zero = _pass(sim, 5, ph, -1, zero, 4)
    _, w_kept, f_kept = _pass(sim, 5, ph, -1, stale, 4)
    assert np.any(w_zero != 0.0)
    np.testing.assert_array_equal(w_old, w_zero)
    np.testing.assert_array_equal(f_old, f_zero)
    assert np.any(w_kept != w_zero) and np.any(f_kept != f_zero)


def _touching(st):
    i = np.repeat(np.arange(st.n), np.diff(st.pstart))
    j = st.pj
    return np.linalg.norm(st.x[i] - st.x[j], axis=1) < st.radius[i] + st.radius[j]


def _wall_within_radius(sim):
    """Per wall-list entry: the particle's centre closer to the triangle than its radius (frame M)."""
    st, wp = sim.state, sim._wp
    out = np.zeros(len(st.wtri), dtype=bool)
    for i in range(st.n):
        for k in range(st.wstart[i], st.wstart[i + 1]):
            t = st.wtri[k]
            pose = st.wall_pose[wp["tri_wall"][t]]
            xm = (st.x[i] - pose[:3]) @ pose[3:12].reshape(3, 3)
            a, b, c = (wp["verts"][v] for v in wp["tri_v"][t])
            q = np.array(closest_point_triangle(*xm, *a, *b, *c)[:3])
            out[k] = np.sum((xm - q) ** 2) < st.radius[i] ** 2
    return out


def test_history_of_entries_apart_is_zero_after_every_advance():
    p = DemParams.from_material(radius=2e-3, mu_pp=0.5, mu_pw=0.4, gravity=(0.0, -9.81, 0.0))
    sim = DemSim(p, [MeshWall(drum_mesh(0.06, 0.024, 24), mu=0.4, name="drum")])
    sim.fill(n=250, seed=3)
    sim.advance(h=0.12)  # fall into a bed
    w = (0.0, 0.0, 2 * math.pi * 2.0)  # 120 rpm: the bed tumbles, contacts open and close
    rebuilds0 = sim.n_rebuilds
    last = None
    retouched = 0
    for n in (1, 7, 40, 3, 150, 1, 60, 200):
        tr = WallTrajectory.constant_acceleration(sim.time, n * sim.dt, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), w)
        rb = sim.n_rebuilds
        sim.advance(n_steps=n, trajectory=tr)
        st = sim.state
        # the last force pass was at these positions (the advance ends with a half kick, no drift)
        touch = _touching(st)
        live = np.any(st.phist != 0.0, axis=1)
        assert not np.any(live & ~touch), f"{int(np.sum(live & ~touch))} pairs apart keep their history"
        assert touch.sum() > 50 and np.all(live[touch])
        wlive = np.any(st.whist != 0.0, axis=1)
        near = _wall_within_radius(sim)
        assert not np.any(wlive & ~near), f"{int(np.sum(wlive & ~near))} wall entries apart keep their history"
        assert wlive.sum() > 5
        if n > 1 and sim.n_rebuilds == rb and last is not None:
            # same list as at the last advance's end: count pairs apart then, touching now, which
            # the pass must have found with stamps from before that advance
            retouched += int(np.sum(touch & ~last))
        last = touch
    assert sim.n_rebuilds > rebuilds0 and retouched > 0
