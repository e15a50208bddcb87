"""The wall-contact -> relative thickness mapping: the one definition for the project.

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

This module is the operator (points, quadrature, kernel map); the thickness files, profiles
and metrics of a run are master/analysis/thickness.py.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.sparse import coo_matrix
from scipy.spatial import cKDTree

from robomould.scenario.errors import UserError

__all__ = [
    "DEFAULT_KERNEL_RADIUS_M", "QUANTITIES", "Points", "grid_points", "ring_points", "face_density", "KernelMap",
    "kernel_average", "relative_thickness", "thickness_tables", "ThicknessResolutionWarning",
]

DEFAULT_KERNEL_RADIUS_M = 0.03
GRID_ANGLES = 24
GRID_STATIONS = 10
RING_ANGLES = 36
TRUNCATION_SIGMAS = 3.0
# Quadrature sub-triangles are at most sigma / SUBDIVISION_PER_SIGMA across.
SUBDIVISION_PER_SIGMA = 3.0
MAX_QUADRATURE_POINTS = 2e7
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


def _check_kernel_radius(kernel_radius_m) -> None:
    if not (isinstance(kernel_radius_m, (int, float)) and math.isfinite(kernel_radius_m) and kernel_radius_m > 0):
        raise UserError(f"kernel_radius_m = {kernel_radius_m!r}: must be a length > 0 m")


class KernelMap:
    """The linear map from a per-face wall-contact map to its kernel average at fixed positions.

    ``KernelMap(mesh, positions, kernel_radius_m)`` does the quadrature once: with K the
    truncated Gaussian and q the sub-triangle centroids of face f (each 1/n_f^2 of it),

        W[i, f] = sum_{q in f} K(|x_q - p_i|) / n_f^2      (so ∫_f K(|x - p_i|) dA ≈ A_f W[i, f])
        h_i = sum_f W[i, f] value_f / sum_f W[i, f] A_f    (the module docstring's formula)

    ``apply(values)`` is one sparse product per read (the co-simulation reads the ring every step).
    Raises UserError for a bad kernel radius, a mesh out of reach of the positions (not in M,
    not in metres) or too fine a kernel for its faces; warns ThicknessResolutionWarning when the
    faces near the positions are more than twice the kernel radius across."""

    def __init__(self, mesh, positions, kernel_radius_m: float = DEFAULT_KERNEL_RADIUS_M):
        _check_kernel_radius(kernel_radius_m)
        v, f = _mesh_arrays(mesh)
        tri = v[f]
        self.n_faces = len(f)
        self.area = _face_areas(tri)
        pos = np.asarray(positions, dtype=float).reshape(-1, 3)
        sigma = float(kernel_radius_m)
        cut = TRUNCATION_SIGMAS * sigma
        self.kernel_radius_m = sigma
        # Only faces that can reach a point within the cut-off take part (a face lies within its
        # longest edge of its centroid).
        edge = _max_edges(tri)
        d_near, _ = cKDTree(pos).query(tri.mean(axis=1))
        near = np.nonzero(d_near - edge <= cut)[0]
        if near.size == 0:
            raise UserError(f"no mesh face lies within {cut:.3g} m (3 x kernel_radius_m) of any measurement point "
                            f"(points on the cylinder of radius {np.hypot(pos[0, 0], pos[0, 1]):.3g} m): is the "
                            "mesh in frame M, in metres?")
        h_sub = sigma / SUBDIVISION_PER_SIGMA
        n_quad = float(np.sum(np.maximum(1.0, np.ceil(edge[near] / h_sub)) ** 2))
        if n_quad > MAX_QUADRATURE_POINTS:
            raise UserError(f"kernel_radius_m = {sigma:.3g} m is too small for mesh faces up to "
                            f"{edge[near].max():.3g} m across ({n_quad:.3g} quadrature points, limit "
                            f"{MAX_QUADRATURE_POINTS:.0e}): use a larger kernel or a finer mesh (and check the "
                            "mesh is in metres)")
        qp, qf_local, qfrac = _quadrature(tri[near], h_sub)
        qf = near[qf_local]
        # pairs (position, quadrature point) within the cut-off, as explicit (i, j, d) records
        # (no entry is dropped, not even d = 0)
        pairs = cKDTree(pos).sparse_distance_matrix(cKDTree(qp), cut, output_type="ndarray")
        k = np.exp(-0.5 * (pairs["v"] / sigma) ** 2) * qfrac[pairs["j"]]
        self.weights = coo_matrix((k, (pairs["i"], qf[pairs["j"]])), shape=(len(pos), self.n_faces)).tocsr()
        self.den = self.weights @ self.area
        if np.any(self.den <= 0):
            i = int(np.argmax(self.den <= 0))
            raise UserError(f"measurement point {i} at {pos[i].round(4).tolist()} m (frame M) has no mesh face "
                            f"within {cut:.3g} m (3 x kernel_radius_m): is the mesh in frame M, in metres?")
        # Resolution check: faces within reach of the points should not be much larger than the kernel.
        worst = float(edge[near].max())
        if worst > 2.0 * sigma:
            warnings.warn(f"mesh faces near the measurement points are up to {worst:.3g} m across, more than "
                          f"twice the thickness kernel radius {sigma:.3g} m: the wall-contact map cannot resolve "
                          f"detail finer than {worst:.3g} m along those faces (refine the mould mesh)",
                          ThicknessResolutionWarning, stacklevel=2)

    def apply(self, face_values, what: str = "face_values") -> np.ndarray:
        """Kernel average (n_positions,) of the face density value_f / A_f [value per m^2]."""
        x = _check_face_values(face_values, self.n_faces, what)
        return (self.weights @ x) / self.den


def kernel_average(mesh, face_values, positions, kernel_radius_m: float = DEFAULT_KERNEL_RADIUS_M,
                   what: str = "face_values") -> np.ndarray:
    """Kernel-weighted, area-weighted average of the face density rho_f = value_f / A_f at each
    position (n, 3) in M (formula in the module docstring; :class:`KernelMap` once).  Units:
    those of value per m^2."""
    _check_kernel_radius(kernel_radius_m)
    _check_face_values(face_values, len(_mesh_arrays(mesh)[1]), what)  # bad values named before the geometry
    return KernelMap(mesh, positions, kernel_radius_m).apply(face_values, what)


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
