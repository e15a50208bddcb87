"""Slow, independent NumPy reference of one force evaluation (tests only).

Brute-force pairs (no lists), and walls with an independent closest-point routine (plane
projection + segment clamps) and the feature rule stated as geometry: contacts of one particle
whose closest points coincide form one feature; a face point counts; an edge/vertex point
counts once (for the lowest triangle index) if every triangle sharing that edge/vertex has it.
Same contact law as dem.contact (re-derived here in vector form).
"""
from __future__ import annotations

import math

import numpy as np


def _law(delta, vn, vt, en, s_old, reff, meff, y, g, beta, mu, limit, fcoh, dt):
    sq = math.sqrt(reff * delta)
    kn, kt, sn = 4 / 3 * y * sq, 8 * g * sq, 2 * y * sq
    gn = -2 * math.sqrt(5 / 6) * beta * math.sqrt(sn * meff)
    gt = -2 * math.sqrt(5 / 6) * beta * math.sqrt(kt * meff)
    fn = kn * delta - gn * vn
    if limit and fn < 0:
        fn = 0.0
    fn -= fcoh
    s = s_old + vt * dt
    s = s - np.dot(s, en) * en
    ft = -kt * s
    if np.linalg.norm(ft) > mu * abs(fn):
        ft = ft * (mu * abs(fn) / np.linalg.norm(ft)) if np.linalg.norm(s) > 0 else 0 * ft
        s = -ft / kt
    else:
        ft = ft - gt * vt
    return fn, ft, s, kt


def _roll(wr, en, m_old, kt, reff, mu_r, fn, dt):
    wt = wr - np.dot(wr, en) * en
    m = m_old + kt * reff * reff * wt * dt
    mmax = abs(fn) * reff * mu_r
    if np.linalg.norm(m) > mmax:
        m = m * mmax / np.linalg.norm(m)
    return m


def _closest(p, a, b, c):
    n = np.cross(b - a, c - a)
    n = n / np.linalg.norm(n)
    q = p - np.dot(p - a, n) * n
    # barycentric of q
    T = np.array([b - a, c - a]).T
    l = np.linalg.lstsq(T, q - a, rcond=None)[0]
    if l[0] >= 0 and l[1] >= 0 and l[0] + l[1] <= 1:
        return q, ("F",)
    best = None
    for (u, w, iu, iw) in ((a, b, 0, 1), (b, c, 1, 2), (c, a, 2, 0)):
        t = np.clip(np.dot(p - u, w - u) / np.dot(w - u, w - u), 0.0, 1.0)
        x = u + t * (w - u)
        d = np.linalg.norm(p - x)
        key = ("V", iu) if t == 0 else ("V", iw) if t == 1 else ("E", iu, iw)
        if best is None or d < best[0] - 1e-15:
            best = (d, x, key)
    return best[1], best[2]


def reference_forces(params, state, walls, poses, pair_hist, wall_hist, dt):
    """Forces, torques (n,3), updated histories {(i,j): (6,)}, {(i,tri): (6,)}, wall wrench (6,).

    pair_hist/wall_hist: dicts of the histories before the call (missing = zeros)."""
    from robomould.dem.walls import pack_walls
    c = params.kernel_constants()
    ypp, gpp, bpp, mupp, ypw, gpw, bpw, mur, kcoh, limit, roll, kcohw = c
    x, v, om, r, m = state.x, state.v, state.omega, state.radius, state.mass
    n = len(x)
    F = np.zeros((n, 3))
    Tq = np.zeros((n, 3))
    new_p, new_w = {}, {}
    for i in range(n):
        for j in range(i + 1, n):
            d = x[i] - x[j]
            dist = np.linalg.norm(d)
            if dist >= r[i] + r[j]:
                continue
            delta = r[i] + r[j] - dist
            en = d / dist
            vr = v[i] - v[j]
            vn = np.dot(vr, en)
            ci, cj = r[i] - delta / 2, r[j] - delta / 2
            vt = vr - vn * en - np.cross(ci * om[i] + cj * om[j], en)
            reff, meff = r[i] * r[j] / (r[i] + r[j]), m[i] * m[j] / (m[i] + m[j])
            fcoh = kcoh * (-math.pi / 4 * ((dist - r[i] - r[j]) * (dist + r[i] - r[j]) * (dist - r[i] + r[j]) *
                                          (dist + r[i] + r[j])) / dist ** 2) if kcoh > 0 else 0.0
            h = pair_hist.get((i, j), np.zeros(6))
            fn, ft, s, kt = _law(delta, vn, vt, en, h[:3], reff, meff, ypp, gpp, bpp, mupp, limit > 0.5, fcoh, dt)
            mr = _roll(om[i] - om[j], en, h[3:], kt, reff, mur, fn, dt) if roll > 0.5 else np.zeros(3)
            new_p[(i, j)] = np.concatenate([s, mr if roll > 0.5 else h[3:]])
            f = fn * en + ft
            F[i] += f
            F[j] -= f
            Tq[i] += -ci * np.cross(en, ft) - mr
            Tq[j] += -cj * np.cross(en, ft) + mr
    wp = pack_walls(walls, params.mu_pw)
    verts, tri_v, tri_wall = wp["verts"], wp["tri_v"], wp["tri_wall"]
    wrench = np.zeros(6)
    for i in range(n):
        found = []
        for t in range(len(tri_v)):
            w = tri_wall[t]
            p, R, vw, ww = poses[w, :3], poses[w, 3:12].reshape(3, 3), poses[w, 12:15], poses[w, 15:18]
            xm = R.T @ (x[i] - p)
            q, key = _closest(xm, *verts[tri_v[t]])
            if np.linalg.norm(xm - q) < r[i]:
                gkey = key if key[0] == "F" else (key[0],) + tuple(sorted(tri_v[t][list(key[1:])]))
                found.append((t, q, gkey, xm))
        groups = {}
        for t, q, gkey, xm in found:
            k = ("F", t) if gkey[0] == "F" else gkey
            groups.setdefault(k, []).append((t, q, xm))
        for k, members in groups.items():
            if k[0] != "F":
                feat = set(k[1:])
                sharing = [t for t in range(len(tri_v)) if feat <= set(tri_v[t])]
                if sorted(t for t, _, _ in members) != sorted(sharing):
                    continue
            t, q, xm = min(members, key=lambda mm: mm[0])
            w = tri_wall[t]
            p, R, vw, ww = poses[w, :3], poses[w, 3:12].reshape(3, 3), poses[w, 12:15], poses[w, 15:18]
            dist = np.linalg.norm(xm - q)
            en = R @ ((xm - q) / dist)
            rc = R @ q
            delta = r[i] - dist
            vr = v[i] - (vw + np.cross(ww, rc))
            vn = np.dot(vr, en)
            ci = r[i] - delta / 2
            vt = vr - vn * en - np.cross(ci * om[i], en)
            fcoh = kcohw * (r[i] ** 2 - dist ** 2) * math.pi if kcohw > 0 else 0.0
            h = wall_hist.get((i, t), np.zeros(6))
            fn, ft, s, kt = _law(delta, vn, vt, en, h[:3], r[i], m[i], ypw, gpw, bpw, wp["tri_mu"][t], limit > 0.5,
                                 fcoh, dt)
            mr = _roll(om[i] - ww, en, h[3:], kt, r[i], mur, fn, dt) if roll > 0.5 else np.zeros(3)
            new_w[(i, t)] = np.concatenate([s, mr if roll > 0.5 else h[3:]])
            f = fn * en + ft
            F[i] += f
            Tq[i] += -ci * np.cross(en, ft) - mr
            wrench[:3] -= f
            wrench[3:] += np.cross(rc, -f) + mr
    return F, Tq, new_p, new_w, wrench
