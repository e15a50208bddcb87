"""numba kernels: contact forces (pairs + walls) in prange chunks, and the velocity-Verlet step.

Forces go to per-chunk buffers (particles split in N_CHUNKS contiguous ranges of equal work),
so the half neighbour list (each pair once, Newton's third law) needs no atomics, and the sum
over chunks is done in a fixed order: results do not depend on the number of threads.

Velocity Verlet as LIGGGHTS' fix nve/sphere: v += dt/2 a; x += dt v; forces(x, v); v += dt/2 a,
with the second half-kick of one step fused with the first of the next.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# Floating-point licences for the force pass: reassociation, contraction (FMA), reciprocal and
# approximate functions; NaN/inf semantics and signed zeros are kept (no "nnan"/"ninf").  With
# them freshly compiled and cache-loaded code round differently: dem/warmup.py makes every
# simulation load the kernels from the cache (tests/test_dem_reproducible.py).
FAST = {"reassoc", "contract", "arcp", "afn"}

from robomould.dem.contact import closest_point_triangle, epsd2_torque, hertz_history, sjkr_area_pp, sjkr_area_pw
from robomould.dem.neighbours import PLANE_SKIP

N_CHUNKS = 2
# kernel constants (DemParams.kernel_constants)
C_YPP, C_GPP, C_BPP, C_MUPP, C_YPW, C_GPW, C_BPW, C_MUR, C_KCOH, C_LIMIT, C_ROLL, C_KCOHW = range(12)


@njit(cache=True, inline="always")
def _find(tris, a, b, t):
    for q in range(a, b):
        if tris[q] == t:
            return q
    return -1


@njit(cache=True, parallel=True, fastmath=FAST)
def compute_forces(x, v, om, radius, mass, pstart, pj, phist, wstart, wtri, whist, wreg, wd2, wq,
                   poses, verts, tri_v, tri_n, tri_wall, tri_mu, tri_edges, edge_tris, edge_owner,
                   vert_owner, vt_start, vt_idx, const, dt, bounds, span, fbuf, tbuf, wbuf, fimp, fflag, ftouch,
                   ncnt, ptouch, pstamp, wstamp, npass):
    """Contact forces at the current positions/velocities into the chunk buffers.

    Chunk c (particles bounds[c]..bounds[c+1]-1) writes rows bounds[c]..span[c] of its buffers
    only (span[c]: the largest particle index it touches, dem.neighbours.chunk_spans); it
    zeroes only those, the rest must be zero already (the caller zeroes all after a rebuild).
    wreg, wd2, wq: scratch per wall-list entry (closest-point region, squared distance, point).
    fbuf/tbuf (N_CHUNKS, n, 3): force/torque on particles; wbuf (N_CHUNKS, n_walls, 6): wrench
    on each wall about its M origin (world axes); fimp (N_CHUNKS, nf): compressive normal
    force (N) per face; fflag: 1 where a face has a compressive contact; ftouch (N_CHUNKS, nf+1):
    count, then the faces with fflag set (only those are reset at the next call: fimp/fflag
    must be zero elsewhere, as allocated); ncnt: (pp, pw) counts.
    History arrays phist/whist are updated (shear, rolling); entries not in contact reset to 0,
    lazily: pstamp[k] (wstamp[k]) is the number of the last force pass (npass) that found pair
    (wall entry) k in contact; one in contact whose stamp is older than npass - 1 had been apart,
    and starts from zero history; the entries apart keep their old values until
    :func:`reset_apart` writes the zeros (so the history read outside is as if reset at once).
    ptouch (N_CHUNKS, longest pair or wall row): scratch, the touching entries of one row.
    """
    n = x.shape[0]
    nch = bounds.shape[0] - 1
    ypp = const[C_YPP]; gpp = const[C_GPP]; bpp = const[C_BPP]; mupp = const[C_MUPP]
    ypw = const[C_YPW]; gpw = const[C_GPW]; bpw = const[C_BPW]; mur = const[C_MUR]
    kcoh = const[C_KCOH]; limit = const[C_LIMIT] > 0.5; roll = const[C_ROLL] > 0.5
    kcohw = const[C_KCOHW]  # particle-wall sjkr: the wall is another material than the grain
    for c in prange(nch):
        fb = fbuf[c]
        tb = tbuf[c]
        for i in range(bounds[c], span[c] + 1):
            fb[i, 0] = 0.0; fb[i, 1] = 0.0; fb[i, 2] = 0.0
            tb[i, 0] = 0.0; tb[i, 1] = 0.0; tb[i, 2] = 0.0
        for w in range(wbuf.shape[1]):
            for d in range(6):
                wbuf[c, w, d] = 0.0
        for q in range(1, ftouch[c, 0] + 1):  # a few faces carry contacts, not all of them
            t = ftouch[c, q]
            fimp[c, t] = 0.0
            fflag[c, t] = 0
        ntouch = 0
        npp = 0
        npw = 0
        tk = ptouch[c]
        for i in range(bounds[c], bounds[c + 1]):
            ri = radius[i]
            mi = mass[i]
            xi0 = x[i, 0]; xi1 = x[i, 1]; xi2 = x[i, 2]
            # row i's sums in registers, starting from what earlier rows gave it as their partner
            # j (no other row writes row i meanwhile: the list is a half list, j > i): the same
            # additions in the same order as accumulating in the buffer
            fi0 = fb[i, 0]; fi1 = fb[i, 1]; fi2 = fb[i, 2]
            ti0 = tb[i, 0]; ti1 = tb[i, 1]; ti2 = tb[i, 2]
            vi0 = v[i, 0]; vi1 = v[i, 1]; vi2 = v[i, 2]
            oi0 = om[i, 0]; oi1 = om[i, 1]; oi2 = om[i, 2]
            # ---------------- particle-particle (half list): pass 1, the touching candidates
            # (about half of them) into tk with no branch on the outcome, which is not
            # predictable (a mispredicted branch per candidate: ~10 % of the force pass);
            # nothing is written for a candidate apart: its history is reset lazily (pstamp)
            nt = 0
            for k in range(pstart[i], pstart[i + 1]):
                j = pj[k]
                d0 = xi0 - x[j, 0]
                d1 = xi1 - x[j, 1]
                d2 = xi2 - x[j, 2]
                rs = ri + radius[j]
                apart = d0 * d0 + d1 * d1 + d2 * d2 >= rs * rs
                tk[nt] = k
                nt += 1 - apart
            npp += nt
            # pass 2: the contacts
            for q in range(nt):
                k = tk[q]
                j = pj[k]
                d0 = xi0 - x[j, 0]
                d1 = xi1 - x[j, 1]
                d2 = xi2 - x[j, 2]
                rj = radius[j]
                rs = ri + rj
                r2 = d0 * d0 + d1 * d1 + d2 * d2
                r = math.sqrt(r2)
                delta = rs - r
                e0 = d0 / r; e1 = d1 / r; e2 = d2 / r
                vr0 = vi0 - v[j, 0]; vr1 = vi1 - v[j, 1]; vr2 = vi2 - v[j, 2]
                vn = vr0 * e0 + vr1 * e1 + vr2 * e2
                cri = ri - 0.5 * delta
                crj = rj - 0.5 * delta
                w0 = cri * oi0 + crj * om[j, 0]
                w1 = cri * oi1 + crj * om[j, 1]
                w2 = cri * oi2 + crj * om[j, 2]
                vt0 = vr0 - vn * e0 - (w1 * e2 - w2 * e1)
                vt1 = vr1 - vn * e1 - (w2 * e0 - w0 * e2)
                vt2 = vr2 - vn * e2 - (w0 * e1 - w1 * e0)
                mj = mass[j]
                # R* = ri rj / (ri + rj), m* = mi mj / (mi + mj) over one common denominator: one
                # division per contact instead of two
                inv = 1.0 / (rs * (mi + mj))
                reff = ri * rj * (mi + mj) * inv
                meff = mi * mj * rs * inv
                if pstamp[k] < npass - 1:  # apart at some pass since its last contact: reset
                    for h in range(6):
                        phist[k, h] = 0.0
                pstamp[k] = npass
                fcoh = 0.0
                if kcoh > 0.0:
                    fcoh = kcoh * sjkr_area_pp(r, ri, rj)
                fn, ft0, ft1, ft2, kt = hertz_history(delta, vn, vt0, vt1, vt2, e0, e1, e2, phist, k, reff, meff,
                                                      ypp, gpp, bpp, mupp, limit, fcoh, dt)
                f0 = fn * e0 + ft0; f1 = fn * e1 + ft1; f2 = fn * e2 + ft2
                fi0 += f0; fi1 += f1; fi2 += f2
                fb[j, 0] -= f0; fb[j, 1] -= f1; fb[j, 2] -= f2
                c0 = e1 * ft2 - e2 * ft1
                c1 = e2 * ft0 - e0 * ft2
                c2 = e0 * ft1 - e1 * ft0
                ti0 -= cri * c0; ti1 -= cri * c1; ti2 -= cri * c2
                tb[j, 0] -= crj * c0; tb[j, 1] -= crj * c1; tb[j, 2] -= crj * c2
                if roll:
                    m0, m1, m2 = epsd2_torque(oi0 - om[j, 0], oi1 - om[j, 1], oi2 - om[j, 2],
                                              e0, e1, e2, phist, k, kt, reff, mur, fn, dt)
                    ti0 -= m0; ti1 -= m1; ti2 -= m2
                    tb[j, 0] += m0; tb[j, 1] += m1; tb[j, 2] += m2
            # ---------------- particle-wall: pass 1, closest points and regions
            a = wstart[i]
            b = wstart[i + 1]
            nt = 0
            wc = -1
            m0 = 0.0; m1 = 0.0; m2 = 0.0
            for k in range(a, b):
                t = wtri[k]
                w = tri_wall[t]
                if w != wc:  # the particle in wall w's frame, once per wall (a row lists the walls in turn)
                    wc = w
                    dx = xi0 - poses[w, 0]; dy = xi1 - poses[w, 1]; dz = xi2 - poses[w, 2]
                    m0 = poses[w, 3] * dx + poses[w, 6] * dy + poses[w, 9] * dz
                    m1 = poses[w, 4] * dx + poses[w, 7] * dy + poses[w, 10] * dz
                    m2 = poses[w, 5] * dx + poses[w, 8] * dy + poses[w, 11] * dz
                va = tri_v[t, 0]
                # plane farther than the radius: no contact, and no contact of this particle at an
                # edge/vertex of this triangle either (those lie on the plane's side no nearer), so
                # its region is never consulted; skip the closest-point search
                pd = (m0 - verts[va, 0]) * tri_n[t, 0] + (m1 - verts[va, 1]) * tri_n[t, 1] + \
                    (m2 - verts[va, 2]) * tri_n[t, 2]
                pd2 = pd * pd
                if pd2 > ri * ri * PLANE_SKIP:
                    wreg[k] = -1
                    wd2[k] = pd2
                    continue
                vb = tri_v[t, 1]; vc = tri_v[t, 2]
                qx, qy, qz, reg = closest_point_triangle(m0, m1, m2, verts[va, 0], verts[va, 1], verts[va, 2],
                                                         verts[vb, 0], verts[vb, 1], verts[vb, 2],
                                                         verts[vc, 0], verts[vc, 1], verts[vc, 2])
                wreg[k] = reg
                dd = (m0 - qx) ** 2 + (m1 - qy) ** 2 + (m2 - qz) ** 2
                wd2[k] = dd
                wq[k, 0] = qx; wq[k, 1] = qy; wq[k, 2] = qz
                tk[nt] = k  # touching candidates gathered as in the pair pass (a plane skipped is apart)
                nt += 1 - (dd >= ri * ri)
            # pass 2: one contact per closest feature, forces; the history of a candidate apart or
            # not owning its feature is reset lazily (wstamp), as the pairs' is
            for q in range(nt):
                k = tk[q]
                t = wtri[k]
                reg = wreg[k]
                ok = True
                if reg >= 1 and reg <= 3:
                    e = tri_edges[t, reg - 1]
                    if edge_owner[e] != t:
                        ok = False
                    else:
                        t2 = edge_tris[e, 0] if edge_tris[e, 0] != t else edge_tris[e, 1]
                        if t2 >= 0:
                            q = _find(wtri, a, b, t2)
                            if q >= 0:
                                r2 = wreg[q]
                                if r2 < 1 or r2 > 3 or tri_edges[t2, r2 - 1] != e:
                                    ok = False
                elif reg >= 4:
                    vv = tri_v[t, reg - 4]
                    if vert_owner[vv] != t:
                        ok = False
                    else:
                        for s in range(vt_start[vv], vt_start[vv + 1]):
                            t2 = vt_idx[s]
                            if t2 == t:
                                continue
                            q = _find(wtri, a, b, t2)
                            if q >= 0:
                                r2 = wreg[q]
                                if r2 < 4 or tri_v[t2, r2 - 4] != vv:
                                    ok = False
                                    break
                if not ok:
                    continue
                npw += 1
                if wstamp[k] < npass - 1:
                    for h in range(6):
                        whist[k, h] = 0.0
                wstamp[k] = npass
                w = tri_wall[t]
                dx = xi0 - poses[w, 0]; dy = xi1 - poses[w, 1]; dz = xi2 - poses[w, 2]
                m0 = poses[w, 3] * dx + poses[w, 6] * dy + poses[w, 9] * dz
                m1 = poses[w, 4] * dx + poses[w, 7] * dy + poses[w, 10] * dz
                m2 = poses[w, 5] * dx + poses[w, 8] * dy + poses[w, 11] * dz
                qx = wq[k, 0]; qy = wq[k, 1]; qz = wq[k, 2]  # pass 1's closest point
                dist = math.sqrt(wd2[k])
                if dist > 1e-12 * ri:
                    n0 = (m0 - qx) / dist; n1 = (m1 - qy) / dist; n2 = (m2 - qz) / dist
                else:  # centre on the surface: use the face normal
                    n0 = tri_n[t, 0]; n1 = tri_n[t, 1]; n2 = tri_n[t, 2]
                # to world axes: en = R n, contact point rel. to M origin rc = R q
                e0 = poses[w, 3] * n0 + poses[w, 4] * n1 + poses[w, 5] * n2
                e1 = poses[w, 6] * n0 + poses[w, 7] * n1 + poses[w, 8] * n2
                e2 = poses[w, 9] * n0 + poses[w, 10] * n1 + poses[w, 11] * n2
                rc0 = poses[w, 3] * qx + poses[w, 4] * qy + poses[w, 5] * qz
                rc1 = poses[w, 6] * qx + poses[w, 7] * qy + poses[w, 8] * qz
                rc2 = poses[w, 9] * qx + poses[w, 10] * qy + poses[w, 11] * qz
                ow0 = poses[w, 15]; ow1 = poses[w, 16]; ow2 = poses[w, 17]
                vw0 = poses[w, 12] + ow1 * rc2 - ow2 * rc1
                vw1 = poses[w, 13] + ow2 * rc0 - ow0 * rc2
                vw2 = poses[w, 14] + ow0 * rc1 - ow1 * rc0
                delta = ri - dist
                vr0 = vi0 - vw0; vr1 = vi1 - vw1; vr2 = vi2 - vw2
                vn = vr0 * e0 + vr1 * e1 + vr2 * e2
                cri = ri - 0.5 * delta
                w0 = cri * oi0; w1 = cri * oi1; w2 = cri * oi2
                vt0 = vr0 - vn * e0 - (w1 * e2 - w2 * e1)
                vt1 = vr1 - vn * e1 - (w2 * e0 - w0 * e2)
                vt2 = vr2 - vn * e2 - (w0 * e1 - w1 * e0)
                fcoh = 0.0
                if kcohw > 0.0:
                    fcoh = kcohw * sjkr_area_pw(dist, ri)
                fn, ft0, ft1, ft2, kt = hertz_history(delta, vn, vt0, vt1, vt2, e0, e1, e2, whist, k, ri, mi,
                                                      ypw, gpw, bpw, tri_mu[t], limit, fcoh, dt)
                f0 = fn * e0 + ft0; f1 = fn * e1 + ft1; f2 = fn * e2 + ft2
                fi0 += f0; fi1 += f1; fi2 += f2
                c0 = e1 * ft2 - e2 * ft1
                c1 = e2 * ft0 - e0 * ft2
                c2 = e0 * ft1 - e1 * ft0
                ti0 -= cri * c0; ti1 -= cri * c1; ti2 -= cri * c2
                mr0 = 0.0; mr1 = 0.0; mr2 = 0.0
                if roll:
                    mr0, mr1, mr2 = epsd2_torque(oi0 - ow0, oi1 - ow1, oi2 - ow2, e0, e1, e2,
                                                 whist, k, kt, ri, mur, fn, dt)
                    ti0 -= mr0; ti1 -= mr1; ti2 -= mr2
                # the wall receives -F at the contact point, and the rolling couple +M_r
                wbuf[c, w, 0] -= f0; wbuf[c, w, 1] -= f1; wbuf[c, w, 2] -= f2
                wbuf[c, w, 3] += -(rc1 * f2 - rc2 * f1) + mr0
                wbuf[c, w, 4] += -(rc2 * f0 - rc0 * f2) + mr1
                wbuf[c, w, 5] += -(rc0 * f1 - rc1 * f0) + mr2
                if fn > 0.0:
                    fimp[c, t] += fn
                    if fflag[c, t] == 0:
                        fflag[c, t] = 1
                        ntouch += 1
                        ftouch[c, ntouch] = t
            fb[i, 0] = fi0; fb[i, 1] = fi1; fb[i, 2] = fi2
            tb[i, 0] = ti0; tb[i, 1] = ti1; tb[i, 2] = ti2
        ncnt[c, 0] = npp
        ncnt[c, 1] = npw
        ftouch[c, 0] = ntouch


@njit(cache=True)
def reset_apart(hist, stamp, npass):
    """The lazy history resets of :func:`compute_forces` written out: every entry (pair or wall)
    not found in contact by force pass ``npass`` (the last one) gets zero history.  After it, the
    history is what resetting every entry apart at once gives, bit for bit."""
    for k in range(stamp.shape[0]):
        if stamp[k] < npass:
            for h in range(6):
                hist[k, h] = 0.0


KD_BLOCK = 32  # particles per partial sum of kick_drift's kinetic energy (fixed, not per thread; small, so
#                that numba's even split of the blocks over the threads stays even in particles)


@njit(cache=True, parallel=True)
def kick_drift(x, v, om, f, tq, mass, inertia, fbuf, tbuf, gvec, kick, drift, x_ref, poses_now, xref_m,
               disp, from_buf, sync=0.0):
    """from_buf: f = sum of chunk buffers + m g (else the stored f, tq); v += kick a,
    omega += kick alpha; x += drift v.

    x_ref (n, 3) the positions at the last list build [m, world], xref_m (n_walls, n, 3) the same in
    each wall's frame M then (:func:`frame_coords` of x_ref at the build's poses: fixed between
    builds, so not transformed again every step).
    disp (n, 4): the inputs of the rebuild criterion (:func:`lists_stale`): disp[i, :3] particle
    i's displacement since the last list build [m] in wall 0's frame M (axes of M; the world
    frame when there is no wall), disp[i, 3] its largest squared displacement [m^2] over every
    wall's frame M (0 without walls).

    Returns the kinetic energy (translational + rotational) at the velocities v + sync a,
    omega + sync alpha taken before the kick: with sync = dt/2 in velocity Verlet these are the
    synchronised velocities at the time of the forces f (v_{k-1/2} + dt/2 a_k)."""
    n = x.shape[0]
    nch = fbuf.shape[0]
    nw = poses_now.shape[0]
    g0 = gvec[0]
    g1 = gvec[1]
    g2 = gvec[2]
    # written out per component, values in locals: the loop over d with array updates in place
    # compiled about 2.5x slower (same arithmetic, same order, bit-identical results)
    # the kinetic energy summed in fixed blocks of particles, then the blocks in order: a prange
    # reduction would split the sum by the thread count, and the window's kinetic energy (a
    # result) would change with the thread count while the trajectory does not
    nb = (n + KD_BLOCK - 1) // KD_BLOCK
    ke_part = np.zeros(max(nb, 1))
    for b in prange(nb):
        kb = 0.0
        for i in range(b * KD_BLOCK, min(n, (b + 1) * KD_BLOCK)):
            m = mass[i]
            if from_buf:
                f0 = 0.0; f1 = 0.0; f2 = 0.0; t0 = 0.0; t1 = 0.0; t2 = 0.0
                for c in range(nch):
                    f0 += fbuf[c, i, 0]; f1 += fbuf[c, i, 1]; f2 += fbuf[c, i, 2]
                    t0 += tbuf[c, i, 0]; t1 += tbuf[c, i, 1]; t2 += tbuf[c, i, 2]
                f0 = f0 + m * g0; f1 = f1 + m * g1; f2 = f2 + m * g2
                f[i, 0] = f0; f[i, 1] = f1; f[i, 2] = f2
                tq[i, 0] = t0; tq[i, 1] = t1; tq[i, 2] = t2
            else:
                f0 = f[i, 0]; f1 = f[i, 1]; f2 = f[i, 2]
                t0 = tq[i, 0]; t1 = tq[i, 1]; t2 = tq[i, 2]
            ii = inertia[i]
            # accelerations a = F/m, alpha = T/I from two reciprocals per particle (twelve divisions
            # were ~10 % of a sub-step: this kernel has no fastmath licence to do it itself)
            im = 1.0 / m
            iin = 1.0 / ii
            a0 = f0 * im; a1 = f1 * im; a2 = f2 * im
            b0 = t0 * iin; b1 = t1 * iin; b2 = t2 * iin
            s0 = v[i, 0] + sync * a0; s1 = v[i, 1] + sync * a1; s2 = v[i, 2] + sync * a2
            w0 = om[i, 0] + sync * b0; w1 = om[i, 1] + sync * b1; w2 = om[i, 2] + sync * b2
            kb += 0.5 * (m * (s0 * s0 + s1 * s1 + s2 * s2) + ii * (w0 * w0 + w1 * w1 + w2 * w2))
            v0 = v[i, 0] + kick * a0; v1 = v[i, 1] + kick * a1; v2 = v[i, 2] + kick * a2
            v[i, 0] = v0; v[i, 1] = v1; v[i, 2] = v2
            om[i, 0] += kick * b0; om[i, 1] += kick * b1; om[i, 2] += kick * b2
            x0 = x[i, 0] + drift * v0; x1 = x[i, 1] + drift * v1; x2 = x[i, 2] + drift * v2
            x[i, 0] = x0; x[i, 1] = x1; x[i, 2] = x2
            r0 = x_ref[i, 0]; r1 = x_ref[i, 1]; r2 = x_ref[i, 2]
            # displacements in the walls' frames M: a bed riding in a turning mould moves fast in the
            # world and slowly in M (lists_stale says why M serves both lists)
            if nw == 0:
                disp[i, 0] = x0 - r0; disp[i, 1] = x1 - r1; disp[i, 2] = x2 - r2
                disp[i, 3] = 0.0
            else:
                dd = 0.0
                for w in range(nw):
                    a0 = x0 - poses_now[w, 0]; a1 = x1 - poses_now[w, 1]; a2 = x2 - poses_now[w, 2]
                    e0 = (poses_now[w, 3] * a0 + poses_now[w, 6] * a1 + poses_now[w, 9] * a2) - xref_m[w, i, 0]
                    e1 = (poses_now[w, 4] * a0 + poses_now[w, 7] * a1 + poses_now[w, 10] * a2) - xref_m[w, i, 1]
                    e2 = (poses_now[w, 5] * a0 + poses_now[w, 8] * a1 + poses_now[w, 11] * a2) - xref_m[w, i, 2]
                    if w == 0:
                        disp[i, 0] = e0; disp[i, 1] = e1; disp[i, 2] = e2
                    s = e0 * e0 + e1 * e1 + e2 * e2
                    if s > dd:
                        dd = s
                disp[i, 3] = dd
        ke_part[b] = kb
    ke = 0.0
    for b in range(nb):
        ke += ke_part[b]
    return ke


@njit(cache=True)
def frame_coords(x, poses):
    """(n_walls, n, 3): the points x (n, 3) [m, world] in each wall's frame M, R^T (x - p), poses
    (n_walls, 18) as in :func:`kick_drift` (which subtracts these from its own, same expression)."""
    nw = poses.shape[0]
    n = x.shape[0]
    out = np.empty((nw, n, 3))
    for w in range(nw):
        for i in range(n):
            a0 = x[i, 0] - poses[w, 0]; a1 = x[i, 1] - poses[w, 1]; a2 = x[i, 2] - poses[w, 2]
            out[w, i, 0] = poses[w, 3] * a0 + poses[w, 6] * a1 + poses[w, 9] * a2
            out[w, i, 1] = poses[w, 4] * a0 + poses[w, 7] * a1 + poses[w, 10] * a2
            out[w, i, 2] = poses[w, 5] * a0 + poses[w, 8] * a1 + poses[w, 11] * a2
    return out


@njit(cache=True)
def lists_stale(disp, skin2):
    """True when the neighbour lists built at the reference positions may miss a contact now;
    False guarantees that every touching pair and particle-triangle pair is listed.

    disp (n, 4) from :func:`kick_drift`; skin2 = s^2 [m^2] (s the skin).  Proof.  Pairs: the list
    holds every pair closer than r_i + r_j + s at the build, and distances are the same in every
    rigid frame, so in wall 0's frame M an unlisted pair is now at least
    r_i + r_j + s - |D_i - D_j| >= r_i + r_j + s - |D_i - u| - |D_j - u| apart, for any vector u
    (D = disp[:, :3]): it cannot touch while 2 max_i |D_i - u| <= s.  u is the centre of the D's
    bounding box (a bed carried or sliding as one block moves no pair).  Walls: a triangle is
    fixed in its wall's frame, and a distance to it changes no faster than the particle moves
    there, so an unlisted one (>= r_i + s away at the build) cannot touch while the particle
    moved <= s in that frame: max_i disp[i, 3] <= s^2."""
    n = disp.shape[0]
    if n == 0:
        return False
    lo0 = hi0 = disp[0, 0]; lo1 = hi1 = disp[0, 1]; lo2 = hi2 = disp[0, 2]
    wmax = disp[0, 3]
    for i in range(1, n):
        lo0 = min(lo0, disp[i, 0]); hi0 = max(hi0, disp[i, 0])
        lo1 = min(lo1, disp[i, 1]); hi1 = max(hi1, disp[i, 1])
        lo2 = min(lo2, disp[i, 2]); hi2 = max(hi2, disp[i, 2])
        wmax = max(wmax, disp[i, 3])
    if wmax > skin2:
        return True
    # every D_i lies in the box: |D_i - u| <= half its diagonal, often small enough already
    if (hi0 - lo0) ** 2 + (hi1 - lo1) ** 2 + (hi2 - lo2) ** 2 <= skin2:
        return False
    u0 = 0.5 * (lo0 + hi0); u1 = 0.5 * (lo1 + hi1); u2 = 0.5 * (lo2 + hi2)
    m = 0.0
    for i in range(n):
        m = max(m, (disp[i, 0] - u0) ** 2 + (disp[i, 1] - u1) ** 2 + (disp[i, 2] - u2) ** 2)
    return 4.0 * m > skin2


@njit(cache=True, inline="always")
def _sum_wrenches(wbuf, wrench_step):
    """Wall wrenches of the step: the chunks' partial sums added in chunk order."""
    for w in range(wbuf.shape[1]):
        for d in range(6):
            s = 0.0
            for c in range(wbuf.shape[0]):
                s += wbuf[c, w, d]
            wrench_step[w, d] = s


@njit(cache=True)
def reduce_walls(wbuf, fimp, fflag, dt, face_impulse, face_time, wrench_step):
    nch = wbuf.shape[0]
    _sum_wrenches(wbuf, wrench_step)
    for t in range(fimp.shape[1]):
        s = 0.0
        fl = 0
        for c in range(nch):
            s += fimp[c, t]
            fl |= fflag[c, t]
        face_impulse[t] += s * dt
        if fl:
            face_time[t] += dt


@njit(cache=True)
def reduce_walls_touched(wbuf, fimp, fflag, ftouch, dt, face_impulse, face_time, wrench_step):
    """reduce_walls over the faces in the chunks' touched lists only (the others hold zeros and
    would add 0.0): the same sums in the same chunk order, so bit-identical."""
    nch = wbuf.shape[0]
    _sum_wrenches(wbuf, wrench_step)
    for c in range(nch):
        for q in range(1, ftouch[c, 0] + 1):
            t = ftouch[c, q]
            first = True
            for c2 in range(c):  # counted already with an earlier chunk
                if fflag[c2, t]:
                    first = False
                    break
            if not first:
                continue
            s = 0.0
            for c2 in range(nch):
                s += fimp[c2, t]
            face_impulse[t] += s * dt
            face_time[t] += dt


@njit(cache=True, fastmath=FAST)
def run_steps(k0, check_first, first_kick, poses, x, v, om, f, tq, radius, mass, inertia, pstart, pj, phist, wstart, wtri,
              whist, wreg, wd2, wq, verts, tri_v, tri_n, tri_wall, tri_mu, tri_edges, edge_tris, edge_owner,
              vert_owner, vt_start, vt_idx, const, dt, bounds, span, fbuf, tbuf, wbuf, fimp, fflag, ftouch, ncnt,
              ptouch, pstamp, wstamp, npass, gvec, x_ref, xref_m, disp, skin2, face_impulse, face_time, wrench_step,
              wsum, wins, wwork):
    """Sub-steps k0, k0+1, ... of one advance (poses (n_sub, n_walls, 18) at every sub-step time),
    each: forces at poses[k], wall reduction, wsum += wrench, kick/drift to the next sub-step
    (the last one only half-kicks).  All in compiled code: no Python per step.

    wins (3,) accumulates the window sums of the kinetic energy at the synchronised velocities
    of each sub-step's force time, and of the particle-particle and particle-wall contact counts.
    wwork (n_walls,) accumulates each wall's work sum_k (F_k . v_k + T_k . omega_k) dt: the
    wrench of sub-step k (on the wall, about its M origin) times the wall twist of the same
    pose (columns 12:18 of poses[k]), i.e. the rectangle rule at the force times.

    Stops before step k when the lists need a rebuild (:func:`lists_stale` of the displacements
    ``disp`` from the preceding kick_drift, skin2 the skin squared) and returns k; returns n_sub
    when done.  ``check_first`` False skips that check at k0 (the lists were just rebuilt).
    ``first_kick``: begin with the advance's first half kick and drift (with the stored forces,
    displacements against poses[0]) -- compiled here, not a call from Python per advance.
    pstamp, wstamp, npass (1,): compute_forces' lazy history resets, their pass counter carried
    from one call to the next; every return writes the resets out (:func:`reset_apart`)."""
    n_sub = poses.shape[0]
    n = x.shape[0]
    ipass = npass[0]  # force passes since the pair list's build (compute_forces' lazy history resets)
    # kick_drift's from_buf as runtime booleans: a constant True or False at a call site is typed as a
    # literal, and numba compiled the parallel kick_drift once per literal besides the plain bool of
    # the Python callers (three specialisations of the same machine code on every cold install)
    summed = n_sub >= 0  # (always True)
    if first_kick:
        kick_drift(x, v, om, f, tq, mass, inertia, fbuf, tbuf, gvec, 0.5 * dt, dt, x_ref, poses[0], xref_m, disp,
                   not summed, 0.0)
    for k in range(k0, n_sub):
        pk = poses[k]
        if n > 0 and (check_first or k > k0):
            if lists_stale(disp, skin2):
                npass[0] = ipass
                reset_apart(phist, pstamp, ipass - 1)
                reset_apart(whist, wstamp, ipass - 1)
                return k
        compute_forces(x, v, om, radius, mass, pstart, pj, phist, wstart, wtri, whist, wreg, wd2, wq, pk, verts,
                       tri_v, tri_n, tri_wall, tri_mu, tri_edges, edge_tris, edge_owner, vert_owner, vt_start,
                       vt_idx, const, dt, bounds, span, fbuf, tbuf, wbuf, fimp, fflag, ftouch, ncnt, ptouch, pstamp,
                       wstamp, ipass)
        ipass += 1
        reduce_walls_touched(wbuf, fimp, fflag, ftouch, dt, face_impulse, face_time, wrench_step)
        for w in range(wsum.shape[0]):
            for d in range(6):
                wsum[w, d] += wrench_step[w, d]
        for w in range(pk.shape[0]):  # (wrench_step has a row even with no walls: loop over the poses)
            pw = 0.0
            for d in range(6):
                pw += wrench_step[w, d] * pk[w, 12 + d]
            wwork[w] += pw * dt
        npp = 0
        npw = 0
        for c in range(ncnt.shape[0]):
            npp += ncnt[c, 0]
            npw += ncnt[c, 1]
        if k == n_sub - 1:
            ke = kick_drift(x, v, om, f, tq, mass, inertia, fbuf, tbuf, gvec, 0.5 * dt, 0.0, x_ref, pk, xref_m,
                            disp, summed, 0.5 * dt)
        else:
            ke = kick_drift(x, v, om, f, tq, mass, inertia, fbuf, tbuf, gvec, dt, dt, x_ref, poses[k + 1],
                            xref_m, disp, summed, 0.5 * dt)
        wins[0] += ke
        wins[1] += npp
        wins[2] += npw
    npass[0] = ipass
    reset_apart(phist, pstamp, ipass - 1)
    reset_apart(whist, wstamp, ipass - 1)
    return n_sub
