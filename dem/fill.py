"""Filling: non-overlapping placement of a powder mass in a container, and settling under gravity.

Placement: a cubic lattice of pitch 2.04 r_max + 2 sqrt(3) j in the container's frame M,
jittered by a seeded uniform offset |j| <= 0.05 r_max per axis (so no two spheres overlap
and none touches the wall: clearance >= 1.02 r_max + sqrt(3) j from every triangle), keeping
the sites inside the mesh (generalised winding number) and taking the lowest ones along
gravity.  Particle count: n, or mass / particle mass (radii drawn uniformly in
[r(1-s), r(1+s)] with the seeded generator when radius_spread s > 0), or a solid fill fraction
of the container volume.  Too many particles for the container -> DemInputError.

Settling: walls at rest, run until the kinetic energy is below ke_per_weight x sum(m g d)
(default 1e-6: mean speed ~ sqrt(2e-6 g d), 0.6 mm/s for d = 20 mm).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from robomould.dem.contact import closest_point_triangle
from robomould.dem.errors import DemInputError
from robomould.dem.state import DemState


@njit(cache=True, parallel=True)
def _winding_and_distance(pts, verts, tri_v):
    """Generalised winding number (Jacobson 2013; -1 inside for inward normals) and the
    unsigned distance of each point to the mesh."""
    n = pts.shape[0]
    wind = np.zeros(n)
    dist = np.empty(n)
    for i in prange(n):
        px = pts[i, 0]; py = pts[i, 1]; pz = pts[i, 2]
        s = 0.0
        dmin = 1e300
        for t in range(tri_v.shape[0]):
            a = tri_v[t, 0]; b = tri_v[t, 1]; c = tri_v[t, 2]
            ax = verts[a, 0] - px; ay = verts[a, 1] - py; az = verts[a, 2] - pz
            bx = verts[b, 0] - px; by = verts[b, 1] - py; bz = verts[b, 2] - pz
            cx = verts[c, 0] - px; cy = verts[c, 1] - py; cz = verts[c, 2] - pz
            la = math.sqrt(ax * ax + ay * ay + az * az)
            lb = math.sqrt(bx * bx + by * by + bz * bz)
            lc = math.sqrt(cx * cx + cy * cy + cz * cz)
            det = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
            den = la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (bx * cx + by * cy + bz * cz) * la \
                + (cx * ax + cy * ay + cz * az) * lb
            s += 2.0 * math.atan2(det, den)
            qx, qy, qz, reg = closest_point_triangle(px, py, pz, verts[a, 0], verts[a, 1], verts[a, 2],
                                                     verts[b, 0], verts[b, 1], verts[b, 2],
                                                     verts[c, 0], verts[c, 1], verts[c, 2])
            d2 = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
            if d2 < dmin:
                dmin = d2
        wind[i] = s / (4.0 * math.pi)
        dist[i] = math.sqrt(dmin)
    return wind, dist


def _rotation(pose_row):
    return pose_row[3:12].reshape(3, 3), pose_row[:3]


def place_particles(sim, mass=None, n=None, fill_fraction=None, wall=0, seed=None) -> DemState:
    p = sim.params
    if not sim.walls:
        raise DemInputError("fill: needs a container wall")
    if wall < 0 or wall >= len(sim.walls):
        raise DemInputError(f"fill wall = {wall}: allowed 0..{len(sim.walls) - 1}")
    given = [a is not None for a in (mass, n, fill_fraction)]
    if sum(given) != 1:
        raise DemInputError("fill: give exactly one of mass (kg), n (particles) or fill_fraction")
    seed = sim.state.seed if seed is None else int(seed)
    rng = np.random.default_rng(seed)
    w = sim.walls[wall]
    vol = abs(float(w.mesh.volume))
    if n is not None:
        if int(n) < 1:
            raise DemInputError(f"fill n = {n!r}: must be >= 1")
        count = int(n)
        radii = _radii(rng, p, count)
    elif mass is not None:
        if not (mass > 0) or not math.isfinite(mass):
            raise DemInputError(f"fill mass = {mass!r} kg: must be > 0")
        if p.radius_spread == 0:
            count = max(1, int(round(mass / p.particle_mass())))
            radii = np.full(count, p.radius)
        else:
            est = int(mass / p.particle_mass() * 1.5) + 10
            r = _radii(rng, p, est)
            cm = np.cumsum(p.density * 4 / 3 * np.pi * r ** 3)
            count = int(np.argmin(np.abs(cm - mass))) + 1
            radii = r[:count]
    else:
        if not (0 < fill_fraction < 1):
            raise DemInputError(f"fill fill_fraction = {fill_fraction!r}: allowed (0, 1)")
        count = max(1, int(round(fill_fraction * vol / (4 / 3 * np.pi * p.radius ** 3))))
        radii = _radii(rng, p, count)
    rmax = p.r_max
    j = 0.05 * rmax
    pitch = 2.04 * rmax + 2.0 * math.sqrt(3.0) * j
    lo = w.vertices.min(axis=0)
    hi = w.vertices.max(axis=0)
    axes = [np.arange(lo[d] + 0.5 * pitch, hi[d], pitch) for d in range(3)]
    sites = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if len(sites):
        wind, dist = _winding_and_distance(np.ascontiguousarray(sites), w.vertices, w.faces)
        keep = (np.abs(wind) > 0.5) & (dist >= 1.02 * rmax + math.sqrt(3.0) * j)
        sites = sites[keep]
    if len(sites) < count:
        raise DemInputError(f"fill: {count} particles of radius up to {rmax:.4g} m cannot fit in wall "
                            f"{w.name!r}: the lattice holds {len(sites)} (container volume {vol:.4g} m^3); "
                            "reduce the powder mass or the particle radius")
    R, pw = _rotation(sim.state.wall_pose[wall])
    g = np.asarray(p.gravity, dtype=float)
    gm = R.T @ g if np.linalg.norm(g) > 0 else np.array([0.0, 0.0, -1.0])
    depth = sites @ gm  # larger = lower
    order = np.argsort(-depth, kind="stable")
    sites = sites[order[:count]] + rng.uniform(-j, j, size=(count, 3))
    x = sites @ R.T + pw
    st = DemState.from_particles(x, radii, p.density, wall_pose=sim.state.wall_pose.copy(),
                                 n_faces=sim.n_faces, seed=seed)
    st.t = sim.state.t
    st.step = sim.state.step
    st.rng_state = rng.bit_generator.state
    return st


def _radii(rng, p, count):
    if p.radius_spread == 0:
        return np.full(count, p.radius)
    return rng.uniform(p.r_min, p.r_max, size=count)


def settle(sim, max_time=5.0, check_interval=0.05, ke_per_weight=None, min_time=0.0) -> float:
    thr_rel = sim.params.ke_settled if ke_per_weight is None else float(ke_per_weight)
    st = sim.state
    if st.n == 0:
        return 0.0
    gmag = float(np.linalg.norm(sim.params.gravity))
    thr = thr_rel * float(np.sum(st.mass * gmag * 2.0 * st.radius))
    t = 0.0
    while True:
        sim.advance(check_interval, None)
        t += check_interval
        if t >= min_time and sim.kinetic_energy < thr:
            return t
        if t >= max_time:
            raise DemInputError(f"settle: kinetic energy {sim.kinetic_energy:.4g} J still above the threshold "
                                f"{thr:.4g} J after max_time = {max_time} s")
