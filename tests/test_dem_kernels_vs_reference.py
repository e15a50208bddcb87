"""numba kernels vs the slow NumPy reference (dem.reference) on a small random packing in a
moving box with a convex cube obstacle inside (faces, concave and convex edges, vertices)."""
import numpy as np
import trimesh

from robomould.dem.geometry import box_mesh
from robomould.dem.motion import pose_array, quat_exp
from robomould.dem.params import DemParams
from robomould.dem.reference import reference_forces
from robomould.dem.simulate import DemSim
from robomould.dem.state import DemState
from robomould.dem.walls import MeshWall


def test_kernels_match_reference():
    rng = np.random.default_rng(11)
    p = DemParams.from_material(mu_pp=0.5, mu_pw=0.4, rolling_model="epsd2", rolling_friction=0.05,
                                cohesion_model="sjkr", cohesion_energy_density=2e3, radius_spread=0.2)
    box = MeshWall(box_mesh([0.14, 0.14, 0.14]), mu=0.35, name="box")
    cube = MeshWall(trimesh.creation.box(extents=[0.05, 0.05, 0.05]), mu=0.2, name="cube", check=False)
    n = 150
    x = rng.uniform(-0.07, 0.07, size=(n, 3))
    r = rng.uniform(p.r_min, p.r_max, n)
    st = DemState.from_particles(x, r, p.density, v=rng.normal(0, 0.3, (n, 3)), omega=rng.normal(0, 10, (n, 3)))
    sim = DemSim(p, [box, cube], st)
    # both walls moving and turned
    poses = np.stack([pose_array(rng.normal(0, 0.003, 3), quat_exp(rng.normal(0, 0.05, 3)), rng.normal(0, 0.2, 3),
                                 rng.normal(0, 2, 3)) for _ in range(2)])
    s = sim.get_state()
    s.wall_pose = poses
    s.lists_valid = False
    s.forces_valid = True
    sim.set_state(s)
    # random, partly sliding histories on every entry
    sim.state.phist[:] = rng.normal(0, 2e-4, sim.state.phist.shape)
    sim.state.whist[:] = rng.normal(0, 2e-4, sim.state.whist.shape)
    s0 = sim.get_state()
    ph = {(i, int(s0.pj[k])): s0.phist[k].copy() for i in range(n) for k in range(s0.pstart[i], s0.pstart[i + 1])}
    wh = {(i, int(s0.wtri[k])): s0.whist[k].copy() for i in range(n) for k in range(s0.wstart[i], s0.wstart[i + 1])}
    dt = p.time_step()
    sim._forces(poses, dt)
    from robomould.dem.kernels import frame_coords, kick_drift, reduce_walls
    st = sim.state
    kick_drift(st.x, st.v, st.omega, st.force, st.torque, st.mass, st.inertia, sim._fbuf, sim._tbuf,
               np.zeros(3), 0.0, 0.0, st.x_ref, poses, frame_coords(st.x_ref, poses), sim._disp, True, 0.0)
    w = np.zeros((2, 6))
    reduce_walls(sim._wbuf, sim._fimp, sim._fflag, dt, np.zeros(sim.n_faces), np.zeros(sim.n_faces), w)
    F, T, nph, nwh, wrench = reference_forces(p, s0, [box, cube], poses, ph, wh, dt)
    assert len(nph) > 50 and len(nwh) > 20
    scale = np.abs(F).max()
    assert np.allclose(st.force, F, atol=1e-9 * scale, rtol=1e-9)
    assert np.allclose(st.torque, T, atol=1e-9 * scale * p.radius, rtol=1e-9)
    assert np.allclose(w.sum(axis=0), wrench, atol=1e-9 * scale, rtol=1e-9)
    for (i, j), h in nph.items():
        k = st.pstart[i] + np.searchsorted(st.pj[st.pstart[i]:st.pstart[i + 1]], j)
        assert np.allclose(st.phist[k], h, rtol=1e-9, atol=1e-15)
    for (i, t), h in nwh.items():
        k = st.wstart[i] + np.searchsorted(st.wtri[st.wstart[i]:st.wstart[i + 1]], t)
        assert np.allclose(st.whist[k], h, rtol=1e-9, atol=1e-15)


def test_kick_drift_has_one_specialisation_for_every_caller():
    """run_steps and DemSim call the parallel kick_drift with the same argument types: a constant
    True/False at a call site is typed as a literal and compiled apart (three compiles of one kernel
    on every cold install, ~10 s of the first run's wait), so the flags are passed as runtime bools.
    What was compiled is read from numba's cache index of kick_drift, which DemSim's warm-up filled
    for the current sources (a kernel loaded from the cache does not show its callees' signatures
    in their dispatchers)."""
    from robomould.dem.kernels import kick_drift
    sim = DemSim(DemParams.from_material(), [MeshWall(box_mesh([0.1, 0.1, 0.1]), name="box")])
    sim.fill(n=20, seed=1)
    sim.advance(n_steps=5)
    sim._initial_forces()
    index = kick_drift._cache._cache_file._load_index()  # {(signature, target, ...): file}
    tails = {tuple(str(t) for t in key[0][-2:]) for key in index}
    assert tails == {("bool", "float64")}, tails
