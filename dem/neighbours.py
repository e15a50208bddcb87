"""Neighbour search: particle cell list -> half Verlet list with skin; triangle bins -> wall lists.

Both lists are CSR (row i = particle i, entries sorted by the partner index) and carry the
contact history aligned with their entries (6 values: shear spring 3, rolling torque 3).
A rebuild copies the history of every pair present before and after (merge of sorted rows),
so history survives rebuilds.  Lists are rebuilt only when the displacements since the last
build (in the walls' frames M) could have brought an unlisted pair or particle-triangle pair into
contact: dem.kernels.lists_stale, which states the bound and its proof.
Cost: linear in the number of particles (cells of size 2 r_max + skin).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from robomould.dem.contact import closest_point_triangle

HIST = 6  # history values per contact
# a triangle whose plane is farther than sqrt(PLANE_SKIP) x the cut-off is not closer than it:
# (1 + 1e-8) is far above the round-off of the distances, so the lists are exact
PLANE_SKIP = 1.0 + 1e-8
# list builds keep the first ROW_CAP entries of each row from the counting scan, so most rows
# need one scan, not two; a longer row is scanned again
ROW_CAP = 24


@njit(cache=True, inline="always")
def _pair_scan(i, x, radius, skin, cell, dims, cstart, order, out, k0, cap):
    """Partners j > i of particle i closer than the cut-off: returns their number; the first
    ``cap`` of them go to out[k0:], in no particular order, and out[k0 + cap] is scratch (the
    caller gives it a slot that nothing else uses)."""
    c = cell[i]
    nx = dims[0]
    ny = dims[1]
    cx = c % nx
    cy = (c // nx) % ny
    cz = c // (nx * ny)
    # the three cells along x of one (y, z) are consecutive in the cell numbering, so their
    # particles are one run of ``order``: nine runs instead of 27 cells (short loops of
    # unpredictable length were most of the scan's time), and each candidate appended with no
    # branch on the outcome (written to the next slot, kept by advancing the count)
    xlo = max(cx - 1, 0)
    xhi = min(cx + 1, nx - 1)
    xi0 = x[i, 0]
    xi1 = x[i, 1]
    xi2 = x[i, 2]
    ri = radius[i] + skin
    k = 0
    for z in range(max(cz - 1, 0), min(cz + 2, dims[2])):
        for y in range(max(cy - 1, 0), min(cy + 2, ny)):
            base = (z * ny + y) * nx
            for q in range(cstart[base + xlo], cstart[base + xhi + 1]):
                j = order[q]
                rc = ri + radius[j]
                d0 = xi0 - x[j, 0]
                d1 = xi1 - x[j, 1]
                d2 = xi2 - x[j, 2]
                out[k0 + min(k, cap)] = j
                k += (d0 * d0 + d1 * d1 + d2 * d2 < rc * rc) & (j > i)
    return k


@njit(cache=True)
def _cell_grid(x, radius, skin):
    """Serial part of the pair search: cells of size 2 r_max + skin over the particles' box,
    particle cell index, cell CSR (cstart, order; each cell's particles in increasing index)."""
    n = x.shape[0]
    rmax = radius.max()
    cs = 2.0 * rmax + skin
    lo = np.empty(3)
    hi = np.empty(3)
    for d in range(3):
        lo[d] = x[0, d]
        hi[d] = x[0, d]
    for i in range(1, n):
        for d in range(3):
            lo[d] = min(lo[d], x[i, d])
            hi[d] = max(hi[d], x[i, d])
    dims = np.empty(3, np.int64)
    for d in range(3):
        dims[d] = max(1, int((hi[d] - lo[d]) / cs) + 1)
    # a particle flying far away must not blow up the grid: coarsen until cells <= 8n + 64
    while dims[0] * dims[1] * dims[2] > 8 * n + 64:
        cs *= 1.5
        for d in range(3):
            dims[d] = max(1, int((hi[d] - lo[d]) / cs) + 1)
    ncell = dims[0] * dims[1] * dims[2]
    cell = np.empty(n, np.int64)
    for i in range(n):
        cx = min(int((x[i, 0] - lo[0]) / cs), dims[0] - 1)
        cy = min(int((x[i, 1] - lo[1]) / cs), dims[1] - 1)
        cz = min(int((x[i, 2] - lo[2]) / cs), dims[2] - 1)
        cell[i] = (cz * dims[1] + cy) * dims[0] + cx
    cstart = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        cstart[cell[i] + 1] += 1
    for c in range(ncell):
        cstart[c + 1] += cstart[c]
    fillp = cstart[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        order[fillp[cell[i]]] = i
        fillp[cell[i]] += 1
    return cell, dims, cstart, order


@njit(cache=True)
def _empty_lists(n):
    return np.zeros(n + 1, np.int64), np.zeros(0, np.int64), np.zeros((0, HIST))


@njit(cache=True)
def _prefix(count):
    n = count.shape[0]
    start = np.empty(n + 1, np.int64)
    start[0] = 0
    for i in range(n):
        start[i + 1] = start[i] + count[i]
    return start


# The list builds run exactly two parallel regions (scan; copy + sort + history transfer):
# on a loaded machine every fork-join can wait a whole time slice for a descheduled thread,
# so the serial parts live in plain @njit helpers and no array expression (np.zeros, x.min())
# sits in the parallel functions, where numba would turn each into one more parallel region.
@njit(cache=True, parallel=True)
def build_pair_list(x, radius, skin, old_start, old_j, old_hist):
    """Half list (j > i) of pairs closer than r_i + r_j + skin; history carried over."""
    n = x.shape[0]
    if n == 0:
        return _empty_lists(0)
    cell, dims, cstart, order = _cell_grid(x, radius, skin)
    count = np.empty(n, np.int64)
    tmp = np.empty((n, ROW_CAP + 1), np.int64)
    for i in prange(n):
        count[i] = _pair_scan(i, x, radius, skin, cell, dims, cstart, order, tmp[i], 0, ROW_CAP)
    start = _prefix(count)
    m = start[n]
    nbj = np.empty(m, np.int64)
    hist = np.empty((m, HIST))
    has_old = old_start.shape[0] == n + 1
    for i in prange(n):
        a = start[i]
        if count[i] <= ROW_CAP:
            for q in range(count[i]):
                nbj[a + q] = tmp[i, q]
        else:  # a long row: scan again (its scratch slot must not be the next row's first)
            row = np.empty(count[i] + 1, np.int64)
            _pair_scan(i, x, radius, skin, cell, dims, cstart, order, row, 0, count[i])
            for q in range(count[i]):
                nbj[a + q] = row[q]
        _row_sort_transfer(i, start, nbj, hist, old_start, old_j, old_hist, has_old)
    return start, nbj, hist


@njit(cache=True, inline="always")
def _row_sort_transfer(i, start, nbj, hist, old_start, old_j, old_hist, has_old):
    """Sort row i by partner index; its history: the old row's entry for the same partner, else 0."""
    a = start[i]
    b = start[i + 1]
    for p in range(a + 1, b):  # insertion sort, rows are short
        v = nbj[p]
        q = p - 1
        while q >= a and nbj[q] > v:
            nbj[q + 1] = nbj[q]
            q -= 1
        nbj[q + 1] = v
    for p in range(a, b):
        for h in range(HIST):
            hist[p, h] = 0.0
    if has_old:
        q = old_start[i]
        qe = old_start[i + 1]
        for p in range(a, b):
            while q < qe and old_j[q] < nbj[p]:
                q += 1
            if q < qe and old_j[q] == nbj[p]:
                for h in range(HIST):
                    hist[p, h] = old_hist[q, h]


@njit(cache=True)
def _cells_of_boxes(i0, i1, d, tris):
    """Every (cell, triangle) pair of the cell boxes i0[k]..i1[k] (inclusive, per axis) of
    triangle tris[k] in a grid of d cells per axis, cell = (gz d1 + gy) d0 + gx: (cells, owners)."""
    m = 0
    for k in range(tris.shape[0]):
        m += (i1[k, 0] - i0[k, 0] + 1) * (i1[k, 1] - i0[k, 1] + 1) * (i1[k, 2] - i0[k, 2] + 1)
    cells = np.empty(m, dtype=np.int64)
    owners = np.empty(m, dtype=np.int64)
    q = 0
    for k in range(tris.shape[0]):
        for gx in range(i0[k, 0], i1[k, 0] + 1):
            for gy in range(i0[k, 1], i1[k, 1] + 1):
                for gz in range(i0[k, 2], i1[k, 2] + 1):
                    cells[q] = (gz * d[1] + gy) * d[0] + gx
                    owners[q] = tris[k]
                    q += 1
    return cells, owners


def build_triangle_bins(verts, tri_v, tri_wall, n_walls, margin, tri_n):
    """Static bins per wall in its frame M: each triangle listed in every cell its AABB
    (inflated by ``margin`` = r_max + skin) overlaps.  Returns flat arrays for the kernels;
    g_plane (entries, 4): each entry's triangle plane, unit normal n and offset n . v_a [m] (the
    wall scan's first test reads them in the entries' order instead of gathering the vertices)."""
    origin = np.zeros((max(n_walls, 1), 3))
    csize = np.ones(max(n_walls, 1))
    dims = np.ones((max(n_walls, 1), 3), dtype=np.int64)
    coff = np.zeros(max(n_walls, 1) + 1, dtype=np.int64)
    starts, lists = [], []
    for w in range(n_walls):
        tris = np.nonzero(tri_wall == w)[0]
        tv = verts[tri_v[tris]]                      # (nt, 3, 3)
        tlo = tv.min(axis=1) - margin
        thi = tv.max(axis=1) + margin
        lo = tlo.min(axis=0)
        hi = thi.max(axis=0)
        ext = hi - lo
        cs = max(2.0 * margin, (np.prod(ext) / max(len(tris), 1)) ** (1.0 / 3.0))
        while np.prod(np.floor(ext / cs) + 1) > 4_000_000:
            cs *= 1.5
        d = (np.floor(ext / cs) + 1).astype(np.int64)
        origin[w], csize[w], dims[w] = lo, cs, d
        i0 = np.clip(np.floor((tlo - lo) / cs).astype(np.int64), 0, d - 1)
        i1 = np.clip(np.floor((thi - lo) / cs).astype(np.int64), 0, d - 1)
        cells, owners = _cells_of_boxes(i0, i1, d, tris.astype(np.int64))
        order = np.lexsort((owners, cells))
        ncell = int(np.prod(d))
        st = np.zeros(ncell + 1, dtype=np.int64)
        np.add.at(st, cells + 1, 1)
        st = np.cumsum(st)
        base = sum(len(li) for li in lists)
        starts.append(st[:-1] + base)
        lists.append(owners[order])
        coff[w + 1] = coff[w] + ncell
    cell_start = np.concatenate(starts + [np.array([sum(len(li) for li in lists)])]).astype(np.int64) \
        if starts else np.zeros(1, np.int64)
    cell_tris = np.concatenate(lists).astype(np.int64) if lists else np.zeros(0, np.int64)
    nrm = np.asarray(tri_n, dtype=np.float64).reshape(-1, 3)[cell_tris]
    plane = np.ascontiguousarray(np.column_stack([nrm, np.einsum("ij,ij->i", nrm, verts[tri_v[cell_tris, 0]])]))
    return dict(g_origin=origin, g_cs=csize, g_dims=dims, g_coff=coff, g_start=cell_start, g_tris=cell_tris,
                g_plane=plane.reshape(-1, 4))


@njit(cache=True, inline="always")
def _wall_scan(i, x, radius, skin, poses, verts, tri_v, g_origin, g_cs, g_dims, g_coff, g_start, g_tris, g_plane,
               out, k0, cap):
    """Triangles closer than r_i + skin to particle i: returns their number; the first ``cap``
    go to out[k0:]."""
    k = k0
    rc = radius[i] + skin
    rc2_far = rc * rc * PLANE_SKIP
    for w in range(poses.shape[0]):
        dx = x[i, 0] - poses[w, 0]
        dy = x[i, 1] - poses[w, 1]
        dz = x[i, 2] - poses[w, 2]
        # x_M = R^T (x - p)
        m0 = poses[w, 3] * dx + poses[w, 6] * dy + poses[w, 9] * dz
        m1 = poses[w, 4] * dx + poses[w, 7] * dy + poses[w, 10] * dz
        m2 = poses[w, 5] * dx + poses[w, 8] * dy + poses[w, 11] * dz
        cs = g_cs[w]
        gx = int(math.floor((m0 - g_origin[w, 0]) / cs))
        gy = int(math.floor((m1 - g_origin[w, 1]) / cs))
        gz = int(math.floor((m2 - g_origin[w, 2]) / cs))
        if gx < 0 or gy < 0 or gz < 0 or gx >= g_dims[w, 0] or gy >= g_dims[w, 1] or gz >= g_dims[w, 2]:
            continue
        c = g_coff[w] + (gz * g_dims[w, 1] + gy) * g_dims[w, 0] + gx
        for q in range(g_start[c], g_start[c + 1]):
            # the distance to the triangle is at least the distance to its plane: skip the
            # closest-point search when the plane is farther than rc (margin for round-off)
            pd = m0 * g_plane[q, 0] + m1 * g_plane[q, 1] + m2 * g_plane[q, 2] - g_plane[q, 3]
            if pd * pd > rc2_far:
                continue
            t = g_tris[q]
            a = tri_v[t, 0]
            b = tri_v[t, 1]
            cc = tri_v[t, 2]
            qx, qy, qz, reg = closest_point_triangle(m0, m1, m2, verts[a, 0], verts[a, 1], verts[a, 2],
                                                     verts[b, 0], verts[b, 1], verts[b, 2],
                                                     verts[cc, 0], verts[cc, 1], verts[cc, 2])
            e0 = m0 - qx
            e1 = m1 - qy
            e2 = m2 - qz
            if e0 * e0 + e1 * e1 + e2 * e2 < rc * rc:
                if k - k0 < cap:
                    out[k] = t
                k += 1
    return k - k0


@njit(cache=True, parallel=True)
def build_wall_list(x, radius, skin, poses, verts, tri_v, g_origin, g_cs, g_dims, g_coff, g_start, g_tris, g_plane,
                    old_start, old_t, old_hist):
    """Per particle: triangles closer than r_i + skin (exact point-triangle distance, frame M).

    poses (n_walls, 18): p(3), R row-major (9), v(3), omega(3) at the build time."""
    n = x.shape[0]
    if n == 0:
        return _empty_lists(0)
    count = np.empty(n, np.int64)
    tmp = np.empty((n, ROW_CAP), np.int64)
    for i in prange(n):
        count[i] = _wall_scan(i, x, radius, skin, poses, verts, tri_v, g_origin, g_cs, g_dims, g_coff, g_start,
                              g_tris, g_plane, tmp[i], 0, ROW_CAP)
    start = _prefix(count)
    m = start[n]
    wt = np.empty(m, np.int64)
    hist = np.empty((m, HIST))
    has_old = old_start.shape[0] == n + 1
    for i in prange(n):
        a = start[i]
        if count[i] <= ROW_CAP:
            for q in range(count[i]):
                wt[a + q] = tmp[i, q]
        else:
            _wall_scan(i, x, radius, skin, poses, verts, tri_v, g_origin, g_cs, g_dims, g_coff, g_start, g_tris, g_plane,
                       wt, a, count[i])
        _row_sort_transfer(i, start, wt, hist, old_start, old_t, old_hist, has_old)
    return start, wt, hist


@njit(cache=True)
def chunk_bounds(n_chunks, pstart, wstart):
    """Contiguous particle ranges of about equal work (pair entries + 2 x wall entries + 1): bound
    c is the first particle whose cumulative work reaches c / n_chunks of the total (compiled:
    called at every rebuild)."""
    n = pstart.shape[0] - 1
    work = np.empty(n, np.int64)
    acc = 0
    for i in range(n):
        acc += (pstart[i + 1] - pstart[i]) + 2 * (wstart[i + 1] - wstart[i]) + 1
        work[i] = acc
    total = work[n - 1] if n else 0
    b = np.zeros(n_chunks + 1, np.int64)
    for c in range(1, n_chunks):
        target = total * c / n_chunks
        lo = 0
        hi = n
        while lo < hi:  # the first index with work >= target (np.searchsorted, side "left")
            mid = (lo + hi) // 2
            if work[mid] < target:
                lo = mid + 1
            else:
                hi = mid
        b[c] = lo
    b[n_chunks] = n
    for c in range(1, n_chunks + 1):
        b[c] = max(b[c], b[c - 1])
    return b


@njit(cache=True)
def chunk_spans(bounds, pstart, pj):
    """span[c]: the largest particle index chunk c (rows bounds[c]..bounds[c+1]-1 of the half
    list) touches, its own rows or a partner j > i (rows are sorted: the last entry is the
    largest); bounds[c] - 1 for an empty chunk."""
    nch = bounds.shape[0] - 1
    span = np.empty(nch, np.int64)
    for c in range(nch):
        hi = bounds[c + 1] - 1
        for i in range(bounds[c], bounds[c + 1]):
            if pstart[i + 1] > pstart[i]:
                hi = max(hi, pj[pstart[i + 1] - 1])
        span[c] = hi
    return span
