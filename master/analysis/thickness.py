"""Relative wall thickness from a per-face wall-contact map: the one definition for the project.

Physics (the paper's assumption, section 2): the mould wall is hot enough that powder
sticks where it touches, so the local layer thickness grows with the powder's contact
with the wall.  The predictor is the wall-contact map *per unit area*: compressive normal
impulse per m^2, ∫F_n dt / A  [N s/m^2] (default), or contact time per m^2 [s/m^2].

Measurement points (docs/conventions.md): ``axial_m`` along z_M from M's origin,
``angle_deg`` about z_M from x_M, right-handed.  The product grid is 24 angles x 10 axial
stations over the cylindrical part (stations at the centres of 10 equal slices of the
cylinder, angles 0, 15, ..., 345 deg; rows ordered station by station), the mid-section
ring 36 angles (0, 10, ..., 350 deg) at ``axial_m`` = 0.  A point lies on the ideal
cylinder of the liner's radius.

Mapping onto a point p: the face density rho_f = value_f / A_f is taken uniform over the
face and convolved with a Gaussian kernel of the chordal (straight-line) distance,
K(d) = exp(-d^2 / (2 sigma^2)) truncated at 3 sigma, sigma = ``kernel_radius_m``
(default 0.03 m)::

    h(p) = sum_f rho_f  ∫_f K(|x - p|) dA  /  sum_f ∫_f K(|x - p|) dA

The face integrals of K use an equal-area subdivision of each face into n^2 triangles
no larger than sigma/3 across, so a long face contributes over its whole extent and the
result converges to the continuous convolution whatever the triangulation.  Relative
thickness is h divided by its mean over the same point set.  On the liner, chordal and
geodesic distances differ by < 0.6 % within 3 sigma = 0.09 m of a point (R = 0.16 m).
"""
from __future__ import annotations

import csv
import math
import warnings
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from numba import njit, prange
from scipy.spatial import cKDTree

from robomould.scenario.errors import UserError
from robomould.master.analysis.tables import number

__all__ = [
    "DEFAULT_KERNEL_RADIUS_M", "QUANTITIES", "Points", "grid_points", "ring_points", "face_density",
    "kernel_average", "relative_thickness", "thickness_tables", "write_points_csv", "read_points_csv",
    "Zones", "profile_zones", "circumference_profile", "thickness_metrics", "ThicknessResolutionWarning",
]

DEFAULT_KERNEL_RADIUS_M = 0.03
GRID_ANGLES = 24
GRID_STATIONS = 10
RING_ANGLES = 36
TRUNCATION_SIGMAS = 3.0
# Quadrature sub-triangles are at most sigma / SUBDIVISION_PER_SIGMA across.
SUBDIVISION_PER_SIGMA = 3.0
MAX_QUADRATURE_POINTS = 2e7
CHUNK = 32  # quadrature points per bounding sphere in the kernel sum
QUANTITIES = {"impulse": "compressive normal impulse per m^2 [N s/m^2]",
              "contact_time": "contact time per m^2 [s/m^2]"}


class ThicknessResolutionWarning(UserWarning):
    """The mesh is coarser than the kernel near the points: the map cannot resolve finer detail."""


@dataclass(frozen=True, eq=False)
class Points:
    """A set of measurement points on the cylindrical wall (frame M)."""

    axial_m: np.ndarray
    angle_deg: np.ndarray
    name: str = "points"

    def __post_init__(self):
        a = np.asarray(self.axial_m, dtype=float).reshape(-1)
        t = np.asarray(self.angle_deg, dtype=float).reshape(-1)
        if a.shape != t.shape:
            raise UserError(f"{self.name}: {a.size} axial_m values but {t.size} angle_deg values")
        object.__setattr__(self, "axial_m", a)
        object.__setattr__(self, "angle_deg", t)

    def __len__(self) -> int:
        return self.axial_m.size

    def wall_positions(self, radius_m: float) -> np.ndarray:
        """(n, 3) positions in M on the cylinder of ``radius_m``: (R cos θ, R sin θ, axial)."""
        th = np.radians(self.angle_deg)
        return np.column_stack([radius_m * np.cos(th), radius_m * np.sin(th), self.axial_m])


def grid_points(length_m: float = 0.80, n_angles: int = GRID_ANGLES, n_stations: int = GRID_STATIONS) -> Points:
    """The product grid: ``n_stations`` axial stations (centres of equal slices of the cylinder of
    ``length_m``, centred on M) x ``n_angles`` equally spaced angles from 0; station-major order."""
    if not length_m > 0:
        raise UserError(f"grid length_m = {length_m}: the cylindrical part must have a length > 0")
    if n_angles < 1 or n_stations < 1:
        raise UserError(f"grid n_angles = {n_angles}, n_stations = {n_stations}: both must be >= 1")
    z = -0.5 * length_m + (np.arange(n_stations) + 0.5) * length_m / n_stations
    th = np.arange(n_angles) * 360.0 / n_angles
    zz, tt = np.meshgrid(z, th, indexing="ij")
    return Points(zz.ravel(), tt.ravel(), "grid")


def ring_points(n_angles: int = RING_ANGLES) -> Points:
    """The mid-section ring: ``n_angles`` equally spaced angles from 0 at ``axial_m`` = 0."""
    if n_angles < 1:
        raise UserError(f"ring n_angles = {n_angles}: must be >= 1")
    return Points(np.zeros(n_angles), np.arange(n_angles) * 360.0 / n_angles, "ring")


# --- the mapping --------------------------------------------------------------------------

def _mesh_arrays(mesh) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(mesh, tuple):
        v, f = mesh
    else:
        v, f = mesh.vertices, mesh.faces
    v = np.asarray(v, dtype=float)
    f = np.asarray(f, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise UserError(f"mesh: expected vertices (n, 3) and faces (m, 3), got {v.shape} and {f.shape}")
    if f.min() < 0 or f.max() >= len(v):
        raise UserError(f"mesh: face indices must lie in [0, {len(v) - 1}], found {f.min()}..{f.max()}")
    return v, f


def _face_areas(tri: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def _check_face_values(values, n_faces: int, what: str) -> np.ndarray:
    x = np.asarray(values, dtype=float)
    if x.shape != (n_faces,):
        raise UserError(f"{what}: expected one value per mesh face, shape ({n_faces},), got {x.shape}")
    bad = ~np.isfinite(x) | (x < 0)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise UserError(f"{what}: face {i} has value {float(x[i])!r}; a wall-contact map must be finite and >= 0")
    return x


def face_density(mesh, face_values) -> np.ndarray:
    """Per-face value divided by the face's area (e.g. N s -> N s/m^2)."""
    v, f = _mesh_arrays(mesh)
    x = _check_face_values(face_values, len(f), "face_values")
    return x / _face_areas(v[f])


@lru_cache(maxsize=64)
def _sub_centroids(n: int) -> np.ndarray:
    """Barycentric (u, v) of the centroids of the n^2 equal sub-triangles of a triangle."""
    up = [((3 * i + 1) / (3 * n), (3 * j + 1) / (3 * n)) for i in range(n) for j in range(n - i)]
    down = [((3 * i + 2) / (3 * n), (3 * j + 2) / (3 * n)) for i in range(n - 1) for j in range(n - 1 - i)]
    return np.array(up + down, dtype=float).reshape(-1, 2)


def _max_edges(tri: np.ndarray) -> np.ndarray:
    return np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)


def _quadrature(tri: np.ndarray, h_max: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-triangle centroids (q, 3), their face index (q,) and 1/n_f^2 (q,)."""
    edges = _max_edges(tri)
    n_f = np.maximum(1, np.ceil(edges / h_max)).astype(np.int64)
    pts, idx, frac = [], [], []
    for n in np.unique(n_f):
        sel = np.nonzero(n_f == n)[0]
        uv = _sub_centroids(int(n))
        a = tri[sel, 0][:, None, :]
        e1 = (tri[sel, 1] - tri[sel, 0])[:, None, :]
        e2 = (tri[sel, 2] - tri[sel, 0])[:, None, :]
        pts.append((a + uv[None, :, 0:1] * e1 + uv[None, :, 1:2] * e2).reshape(-1, 3))
        idx.append(np.repeat(sel, len(uv)))
        frac.append(np.full(len(sel) * len(uv), 1.0 / (n * n)))
    return np.concatenate(pts), np.concatenate(idx), np.concatenate(frac)


@njit(cache=True)
def _gauss(d2: float, inv2s2: float) -> float:
    """Gaussian kernel of the squared distance: exp(-d^2 / (2 sigma^2))."""
    return math.exp(-d2 * inv2s2)


@njit(parallel=True, cache=True)
def _accumulate(pos, qp, q_value, q_area, centre, radius, sigma, cut):
    """Kernel sums over the quadrature points within ``cut`` of each position:
    num_i = sum_q K(|x_q - p_i|) q_value_q,  den_i = sum_q K(|x_q - p_i|) q_area_q.
    The points come in chunks of CHUNK (bounding sphere centre/radius): a chunk out of reach
    of a position is skipped whole."""
    n = pos.shape[0]
    nq = qp.shape[0]
    num = np.zeros(n)
    den = np.zeros(n)
    cut2 = cut * cut
    inv2s2 = 0.5 / (sigma * sigma)
    for i in prange(n):
        px, py, pz = pos[i, 0], pos[i, 1], pos[i, 2]
        a = 0.0
        b = 0.0
        for c in range(centre.shape[0]):
            ex = centre[c, 0] - px
            ey = centre[c, 1] - py
            ez = centre[c, 2] - pz
            reach = cut + radius[c]
            if ex * ex + ey * ey + ez * ez > reach * reach:
                continue
            for q in range(c * CHUNK, min((c + 1) * CHUNK, nq)):
                dx = qp[q, 0] - px
                dy = qp[q, 1] - py
                dz = qp[q, 2] - pz
                d2 = dx * dx + dy * dy + dz * dz
                if d2 <= cut2:
                    k = _gauss(d2, inv2s2)
                    a += k * q_value[q]
                    b += k * q_area[q]
        num[i] = a
        den[i] = b
    return num, den


def _chunks(qp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounding spheres (centre, radius) of consecutive chunks of CHUNK quadrature points."""
    nq = len(qp)
    pad = (-nq) % CHUNK
    blocks = np.concatenate([qp, np.repeat(qp[-1:], pad, axis=0)]).reshape(-1, CHUNK, 3)
    centre = 0.5 * (blocks.min(axis=1) + blocks.max(axis=1))
    radius = np.linalg.norm(blocks - centre[:, None, :], axis=2).max(axis=1)
    return np.ascontiguousarray(centre), radius


def kernel_average(mesh, face_values, positions, kernel_radius_m: float = DEFAULT_KERNEL_RADIUS_M,
                   what: str = "face_values") -> np.ndarray:
    """Kernel-weighted, area-weighted average of the face density rho_f = value_f / A_f at each
    position (n, 3) in M (formula in the module docstring).  Units: those of value per m^2."""
    if not (isinstance(kernel_radius_m, (int, float)) and math.isfinite(kernel_radius_m) and kernel_radius_m > 0):
        raise UserError(f"kernel_radius_m = {kernel_radius_m!r}: must be a length > 0 m")
    v, f = _mesh_arrays(mesh)
    x = _check_face_values(face_values, len(f), what)
    tri = v[f]
    area = _face_areas(tri)
    pos = np.asarray(positions, dtype=float).reshape(-1, 3)
    sigma = float(kernel_radius_m)
    cut = TRUNCATION_SIGMAS * sigma

    # Only faces that can reach a point within the cut-off take part (a face lies within its
    # longest edge of its centroid).
    edge = _max_edges(tri)
    d_near, _ = cKDTree(pos).query(tri.mean(axis=1))
    near = np.nonzero(d_near - edge <= cut)[0]
    if near.size == 0:
        raise UserError(f"no mesh face lies within {cut:.3g} m (3 x kernel_radius_m) of any measurement point "
                        f"(points on the cylinder of radius {np.hypot(pos[0, 0], pos[0, 1]):.3g} m): is the mesh "
                        "in frame M, in metres?")
    h_sub = sigma / SUBDIVISION_PER_SIGMA
    n_quad = float(np.sum(np.maximum(1.0, np.ceil(edge[near] / h_sub)) ** 2))
    if n_quad > MAX_QUADRATURE_POINTS:
        raise UserError(f"kernel_radius_m = {sigma:.3g} m is too small for mesh faces up to {edge[near].max():.3g} m "
                        f"across ({n_quad:.3g} quadrature points, limit {MAX_QUADRATURE_POINTS:.0e}): use a larger "
                        "kernel or a finer mesh (and check the mesh is in metres)")
    qp, qf_local, qfrac = _quadrature(tri[near], h_sub)
    qf = near[qf_local]
    # Spatial order (voxels of the kernel's size), so the kernel's chunks are compact.
    vox = np.floor(qp / cut).astype(np.int64)
    order = np.lexsort((vox[:, 2], vox[:, 1], vox[:, 0]))
    qp, qf, qfrac = np.ascontiguousarray(qp[order]), qf[order], qfrac[order]
    # Each sub-triangle carries area A_f/n^2 and value value_f/n^2 (rho_f uniform over the face).
    q_area = area[qf] * qfrac
    q_value = x[qf] * qfrac
    centre, radius = _chunks(qp)
    num, den = _accumulate(pos, qp, q_value, q_area, centre, radius, sigma, cut)
    if np.any(den <= 0):
        i = int(np.argmax(den <= 0))
        raise UserError(f"measurement point {i} at {pos[i].round(4).tolist()} m (frame M) has no mesh face "
                        f"within {cut:.3g} m (3 x kernel_radius_m): is the mesh in frame M, in metres?")

    # Resolution check: faces within reach of the points should not be much larger than the kernel.
    worst = float(edge[near].max())
    if worst > 2.0 * sigma:
        warnings.warn(f"mesh faces near the measurement points are up to {worst:.3g} m across, more than twice "
                      f"the thickness kernel radius {sigma:.3g} m: the wall-contact map cannot resolve detail "
                      f"finer than {worst:.3g} m along those faces (refine the mould mesh)",
                      ThicknessResolutionWarning, stacklevel=2)
    return num / den


def relative_thickness(mesh, face_values, points: Points, radius_m: float = 0.16,
                       kernel_radius_m: float = DEFAULT_KERNEL_RADIUS_M, what: str = "face_values") -> np.ndarray:
    """Relative wall thickness at ``points``: the kernel average of the per-area contact map,
    divided by its mean over the same points (dimensionless, mean 1)."""
    h = kernel_average(mesh, face_values, points.wall_positions(radius_m), kernel_radius_m, what)
    m = float(np.mean(h))
    if not m > 0:
        raise UserError(f"{what}: no wall contact recorded near the {points.name} points (mean 0): "
                        "relative thickness is undefined")
    return h / m


def thickness_tables(mesh, face_impulse=None, face_contact_time=None, quantity: str = "impulse",
                     radius_m: float = 0.16, length_m: float = 0.80,
                     kernel_radius_m: float = DEFAULT_KERNEL_RADIUS_M) -> dict[str, tuple[Points, np.ndarray]]:
    """Relative thickness on the 240-point grid and the 36-point ring: {"grid": (points, values),
    "ring": (points, values)}, each normalised over its own point set.

    face_impulse: compressive normal impulse per face [N s]; face_contact_time: contact time per
    face [s]; ``quantity`` ("impulse" | "contact_time") picks the predictor."""
    if quantity not in QUANTITIES:
        raise UserError(f"thickness quantity = {quantity!r}: allowed one of {', '.join(map(repr, QUANTITIES))}")
    values = face_impulse if quantity == "impulse" else face_contact_time
    if values is None:
        raise UserError(f"thickness quantity = {quantity!r} but no per-face {quantity} map was given")
    grid, ring = grid_points(length_m), ring_points()
    # one kernel pass over both point sets (the face quadrature is the costly part)
    both = Points(np.concatenate([grid.axial_m, ring.axial_m]), np.concatenate([grid.angle_deg, ring.angle_deg]))
    h = kernel_average(mesh, values, both.wall_positions(radius_m), kernel_radius_m, f"face_{quantity}")
    out = {}
    for pts, hv in ((grid, h[:len(grid)]), (ring, h[len(grid):])):
        m = float(np.mean(hv))
        if not m > 0:
            raise UserError(f"face_{quantity}: no wall contact recorded near the {pts.name} points (mean 0): "
                            "relative thickness is undefined")
        out[pts.name] = (pts, hv / m)
    return out


# --- files ----------------------------------------------------------------------------------

def write_points_csv(path: str | Path, points: Points, values, column: str = "relative_thickness") -> Path:
    """Write ``axial_m,angle_deg,<column>`` (the project's thickness file format)."""
    p = Path(path)
    vals = np.asarray(values, dtype=float).reshape(-1)
    if vals.size != len(points):
        raise UserError(f"{p}: {vals.size} values for {len(points)} points")
    tmp = p.with_name(p.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["axial_m", "angle_deg", column])
        for a, t, x in zip(points.axial_m, points.angle_deg, vals):
            w.writerow([f"{a:.6f}", f"{t:.6f}", f"{x:.9g}"])
    tmp.replace(p)  # never leave a half-written file under the final name
    return p


def read_points_csv(path: str | Path, column: str, positive: bool | str = True,
                    axial_range: tuple[float, float] | None = None,
                    angle_range: tuple[float, float] = (-360.0, 360.0)) -> tuple[Points, np.ndarray]:
    """Read ``axial_m,angle_deg,<column>`` strictly.  A missing column, a non-numeric or
    non-finite cell, a value <= 0 (``positive`` True) or < 0 (``positive="zero"``: a simulated
    relative thickness is 0 where the powder never touched the wall), an axial position outside ``axial_range``
    (the cylindrical part), an angle outside ``angle_range`` or a repeated point (angles
    mod 360) is a :class:`UserError` naming the file's line, the column and the value."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"thickness file {str(p)!r} does not exist")
    need = ("axial_m", "angle_deg", column)
    try:
        with open(p, newline="") as fh:
            reader = csv.reader(fh)
            rows = [(reader.line_num, r) for r in reader if any(c.strip() for c in r)]
    except (UnicodeDecodeError, csv.Error) as e:
        raise UserError(f"{p}: not a readable CSV text file ({e})") from None
    if not rows:
        raise UserError(f"{p}: empty file; expected a header {','.join(need)}")
    hline, header = rows[0][0], [c.strip() for c in rows[0][1]]
    missing = [c for c in need if c not in header]
    if missing:
        raise UserError(f"{p}: line {hline} (header) {','.join(header)!r} lacks column(s) {', '.join(missing)}; "
                        f"expected {','.join(need)}")
    col = {c: header.index(c) for c in need}
    data = np.empty((len(rows) - 1, 3))
    lines = np.array([ln for ln, _ in rows[1:]], dtype=int)
    for k, (ln, row) in enumerate(rows[1:]):
        if len(row) != len(header):
            raise UserError(f"{p}: line {ln} has {len(row)} cells, the header has {len(header)}")
        for j, c in enumerate(need):
            cell = row[col[c]].strip()
            x = number(cell, f"{p}: line {ln}, column {c}: ")
            if j == 0 and axial_range is not None and not (axial_range[0] - 1e-9 <= x <= axial_range[1] + 1e-9):
                raise UserError(f"{p}: line {ln}, column axial_m: {cell} m lies outside the mould's cylindrical "
                                f"part, allowed [{axial_range[0]:g}, {axial_range[1]:g}] m")
            if j == 1 and not (angle_range[0] <= x <= angle_range[1]):
                raise UserError(f"{p}: line {ln}, column angle_deg: {cell} deg, allowed "
                                f"[{angle_range[0]:g}, {angle_range[1]:g}] deg")
            if j == 2 and positive == "zero" and x < 0:
                raise UserError(f"{p}: line {ln}, column {c}: {cell!r} must be >= 0")
            elif j == 2 and positive is True and x <= 0:
                raise UserError(f"{p}: line {ln}, column {c}: {cell!r} must be > 0")
            data[k, j] = x
    if len(data) == 0:
        raise UserError(f"{p}: no data rows after the header")
    key = np.column_stack([np.round(data[:, 0], 6), np.round(np.mod(data[:, 1], 360.0), 4) % 360.0])
    _, first, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
    if np.any(counts > 1):
        k = int(first[np.argmax(counts > 1)])
        dup = np.nonzero((key == key[k]).all(axis=1))[0]
        raise UserError(f"{p}: lines {', '.join(str(lines[i]) for i in dup)} repeat the point axial_m = "
                        f"{data[k, 0]:g}, angle_deg = {data[k, 1]:g} (angles count mod 360)")
    return Points(data[:, 0], data[:, 1], p.name), data[:, 2]


# --- profiles and metrics -------------------------------------------------------------------

@dataclass(frozen=True)
class Zones:
    """Where a circumference profile is thick and thin.

    thickest_deg / thinnest_deg: angles of the largest / smallest profile value;
    side_deg: direction of the thick side = phase of the profile's first circular harmonic
    (robust to noise; the thin side is opposite); contrast: that harmonic's amplitude
    relative to the profile's mean (0 = uniform)."""

    thickest_deg: float
    thinnest_deg: float
    side_deg: float
    contrast: float


def circumference_profile(points: Points, values) -> tuple[np.ndarray, np.ndarray]:
    """Mean of ``values`` over the points at each distinct angle (mod 360): (angles, means)."""
    vals = np.asarray(values, dtype=float)
    ang = np.round(np.mod(points.angle_deg, 360.0), 6) % 360.0
    uniq, inv = np.unique(ang, return_inverse=True)
    means = np.bincount(inv, weights=vals) / np.bincount(inv)
    return uniq, means


def profile_zones(angle_deg, values) -> Zones:
    """Thick/thin zones of a circumference profile (see :class:`Zones`).  The first harmonic is
    a least-squares fit, so unevenly spaced angles are handled."""
    deg = np.mod(np.asarray(angle_deg, dtype=float), 360.0)
    th = np.radians(deg)
    y = np.asarray(values, dtype=float)
    if th.size < 3:
        raise UserError(f"a circumference profile needs >= 3 distinct angles, got {th.size}")
    a = np.column_stack([np.ones_like(th), np.cos(th), np.sin(th)])
    c0, c1, s1 = np.linalg.lstsq(a, y, rcond=None)[0]
    return Zones(thickest_deg=float(deg[np.argmax(y)]), thinnest_deg=float(deg[np.argmin(y)]),
                 side_deg=float(np.mod(np.degrees(np.arctan2(s1, c1)), 360.0)),
                 contrast=float(np.hypot(c1, s1) / c0) if c0 > 0 else float("nan"))


def thickness_metrics(grid_values, ring: Points, ring_values) -> dict[str, float]:
    """Uniformity metrics of a run: coefficient of variation (population std / mean) and min/max
    ratio of relative thickness over the grid, and the thick/thin zones of the mid-section ring."""
    g = np.asarray(grid_values, dtype=float)
    r = np.asarray(ring_values, dtype=float)
    z = profile_zones(ring.angle_deg, r)
    return {
        "cv": float(np.std(g) / np.mean(g)),
        "min_max_ratio": float(np.min(g) / np.max(g)),
        "ring_cv": float(np.std(r) / np.mean(r)),
        "thickest_angle_deg": z.thickest_deg,
        "thinnest_angle_deg": z.thinnest_deg,
        "thick_side_deg": z.side_deg,
        "side_contrast": z.contrast,
    }
