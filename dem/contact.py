"""The contact law, written once as small scalar @njit functions (LIGGGHTS 3.x semantics).

``hertz_history``: LIGGGHTS ``model hertz tangential history`` (+ optional ``cohesion sjkr``
and ``rolling_friction epsd2``) for one contact.  Conventions: en is the unit normal pointing
from the other body (particle j or the wall) to particle i; vn = (v_i - v_j).en (< 0 when
approaching); vt the relative tangential velocity of the contact point (surfaces, spin
included); the returned Fn (> 0 repulsive) and Ft act on particle i.

    Fn = kn d - gamma_n vn            [limit_force: Fn = max(Fn, 0)]   - k_coh A_contact
    s  <- s + vt dt, then s <- s - (s.en) en     (history spring, rotated into the tangent plane)
    Ft = -kt s - gamma_t vt           if kt|s| <= mu |Fn|
    Ft = -mu |Fn| s/|s|, s = -Ft/kt   otherwise (Coulomb slip, no damping)
    epsd2: M_r <- M_r + kr wr_t dt, kr = kt R*^2, |M_r| <= mu_r R* |Fn|; torque -M_r on i.
"""
from __future__ import annotations

import math

from numba import njit

SQRT_5_6 = math.sqrt(5.0 / 6.0)


@njit(cache=True, inline="always")
def hertz_history(delta, vn, vt0, vt1, vt2, en0, en1, en2, hist, h, reff, meff, yeff, geff, beta, mu,
                  limit_force, f_coh, dt):
    """One Hertz-Mindlin contact; updates the shear history hist[h, 0:3] in place.

    delta > 0 overlap, f_coh >= 0 the sjkr cohesion force (k A).  Returns (Fn, Ft0, Ft1, Ft2, kt).
    """
    sq = math.sqrt(reff * delta)
    kn = 4.0 / 3.0 * yeff * sq
    kt = 8.0 * geff * sq
    # gamma_n = -2 sqrt(5/6) beta sqrt(S_n m*), S_n = 2 Y* sq; gamma_t the same with k_t = 8 G* sq:
    # both share sqrt(sq m*), and sqrt(2 Y*), sqrt(8 G*) are the same for every contact of a
    # material pair (hoisted out of the contact loops once inlined): one square root per contact
    # instead of two
    sqm = math.sqrt(sq * meff)
    gn = -2.0 * SQRT_5_6 * beta * math.sqrt(2.0 * yeff) * sqm
    gt = -2.0 * SQRT_5_6 * beta * math.sqrt(8.0 * geff) * sqm
    fn = kn * delta - gn * vn
    if limit_force and fn < 0.0:
        fn = 0.0
    fn -= f_coh
    # history spring: integrate the tangential velocity, then drop its normal part
    s0 = hist[h, 0] + vt0 * dt
    s1 = hist[h, 1] + vt1 * dt
    s2 = hist[h, 2] + vt2 * dt
    rs = s0 * en0 + s1 * en1 + s2 * en2
    s0 -= rs * en0
    s1 -= rs * en1
    s2 -= rs * en2
    ft0 = -kt * s0
    ft1 = -kt * s1
    ft2 = -kt * s2
    shr2 = s0 * s0 + s1 * s1 + s2 * s2
    fmax = mu * abs(fn)
    # Coulomb test kt |s| > mu |Fn| on the squares (both sides >= 0): the root only when slipping
    if kt * kt * shr2 > fmax * fmax:
        shr = math.sqrt(shr2)
        if shr != 0.0:
            ratio = fmax / (kt * shr)
            ft0 *= ratio
            ft1 *= ratio
            ft2 *= ratio
            s0 = -ft0 / kt
            s1 = -ft1 / kt
            s2 = -ft2 / kt
        else:
            ft0 = 0.0
            ft1 = 0.0
            ft2 = 0.0
    else:
        ft0 -= gt * vt0
        ft1 -= gt * vt1
        ft2 -= gt * vt2
    hist[h, 0] = s0
    hist[h, 1] = s1
    hist[h, 2] = s2
    return fn, ft0, ft1, ft2, kt


@njit(cache=True, inline="always")
def epsd2_torque(wr0, wr1, wr2, en0, en1, en2, hist, h, kt, reff, mu_r, fn, dt):
    """LIGGGHTS rolling_friction epsd2: elastic-plastic rolling spring, no viscous term.

    wr = omega_i - omega_j (wall: omega_i - omega_wall).  Updates hist[h, 3:6]; returns the
    rolling torque M_r; particle i receives -M_r, j (or the wall) +M_r.
    """
    d = wr0 * en0 + wr1 * en1 + wr2 * en2
    kr = kt * reff * reff
    m0 = hist[h, 3] + (wr0 - d * en0) * kr * dt
    m1 = hist[h, 4] + (wr1 - d * en1) * kr * dt
    m2 = hist[h, 5] + (wr2 - d * en2) * kr * dt
    mag = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
    mmax = abs(fn) * reff * mu_r
    if mag > mmax:
        f = mmax / mag
        m0 *= f
        m1 *= f
        m2 *= f
    hist[h, 3] = m0
    hist[h, 4] = m1
    hist[h, 5] = m2
    return m0, m1, m2


@njit(cache=True, inline="always")
def sjkr_area_pp(r, ri, rj):
    """Contact-circle area of two overlapping spheres at centre distance r (LIGGGHTS sjkr)."""
    return -math.pi / 4.0 * ((r - ri - rj) * (r + ri - rj) * (r - ri + rj) * (r + ri + rj)) / (r * r)


@njit(cache=True, inline="always")
def sjkr_area_pw(r, ri):
    """Contact area of a sphere at distance r from a plane (LIGGGHTS sjkr, wall)."""
    return (ri * ri - r * r) * math.pi


@njit(cache=True, inline="always")
def closest_point_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point of triangle ABC to P (Ericson, Real-Time Collision Detection 5.1.5).

    Returns (qx, qy, qz, region): region 0 face interior, 1 edge AB, 2 edge BC, 3 edge CA,
    4 vertex A, 5 vertex B, 6 vertex C.
    """
    abx = bx - ax; aby = by - ay; abz = bz - az
    acx = cx - ax; acy = cy - ay; acz = cz - az
    apx = px - ax; apy = py - ay; apz = pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az, 4
    bpx = px - bx; bpy = py - by; bpz = pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz, 5
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz, 1
    cpx = px - cx; cpy = py - cy; cpz = pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz, 6
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz, 3
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz), 2
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w, 0
