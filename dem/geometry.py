"""Wall geometries in the body frame M, and the checks a container mesh must pass.

Frame M (docs/conventions.md): origin at the container's centre, z_M along the roll or
drum axis, x_M a fixed mark.  A *container* mesh is closed (watertight), consistently
wound, and its face normals point INTO the contained volume (towards the powder), so a
particle inside is on the positive side of every nearby face.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from robomould.dem.errors import DemInputError

__all__ = ["liner_mesh", "drum_mesh", "box_mesh", "load_mesh", "check_size", "check_container", "as_container"]


def _inward(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    mesh = mesh.copy()
    mesh.invert()  # trimesh's primitives face outward; a container faces inward
    return mesh


def liner_mesh(radius_m: float = 0.16, length_m: float = 0.80, segments: int = 48) -> trimesh.Trimesh:
    """The hydrogen-tank liner: a cylinder of ``length_m`` along z_M capped by hemispherical domes.

    Centred on M's origin; total length ``length_m + 2 radius_m``.  A surface of revolution
    with ``segments`` divisions around the axis and near-square cells: the cylinder is cut into
    rings about as long as the circumferential spacing 2 pi R / segments, the domes into as
    many latitude bands (a wall-contact map then resolves the axial direction too).
    Normals inward.
    """
    if radius_m <= 0:
        raise DemInputError(f"liner radius_m = {radius_m}: must be > 0")
    if length_m < 0:
        raise DemInputError(f"liner length_m = {length_m}: must be >= 0")
    if segments < 8:
        raise DemInputError(f"liner segments = {segments}: must be >= 8")
    ds = 2.0 * np.pi * radius_m / segments
    n_lat = max(2, int(np.ceil(0.5 * np.pi * radius_m / ds)))
    n_ax = int(np.ceil(length_m / ds)) if length_m > 0 else 0
    half = 0.5 * length_m
    a = np.linspace(-0.5 * np.pi, 0.0, n_lat + 1)
    bottom = np.column_stack([radius_m * np.cos(a), -half + radius_m * np.sin(a)])
    z = np.linspace(-half, half, n_ax + 1)[1:] if n_ax else np.empty(0)
    cylinder = np.column_stack([np.full_like(z, radius_m), z])
    top = np.column_stack([radius_m * np.cos(-a[-2::-1]), half - radius_m * np.sin(a[-2::-1])])
    profile = np.vstack([bottom, cylinder, top])
    profile[0, 0] = profile[-1, 0] = 0.0  # the poles lie on the axis: revolve closes the mesh there
    mesh = trimesh.creation.revolve(profile, sections=segments)
    return _inward(mesh)


def drum_mesh(diameter_m: float = 0.082, width_m: float = 0.020, segments: int = 96) -> trimesh.Trimesh:
    """The GranuDrum cell: a closed cylinder (flat side walls) with its axis along z_M, centred on M.

    Normals inward.  The end plane (the instrument's image plane) is the x_M-y_M plane.
    """
    if diameter_m <= 0 or width_m <= 0:
        raise DemInputError(f"drum diameter_m = {diameter_m}, width_m = {width_m}: both must be > 0")
    mesh = trimesh.creation.cylinder(radius=0.5 * diameter_m, height=width_m, sections=segments)
    return _inward(mesh)


def box_mesh(extents_m) -> trimesh.Trimesh:
    """A closed box centred on M's origin (test container), normals inward."""
    ext = np.asarray(extents_m, dtype=float)
    if ext.shape != (3,) or np.any(ext <= 0):
        raise DemInputError(f"box extents_m = {extents_m!r}: expected 3 positive lengths")
    return _inward(trimesh.creation.box(extents=ext))


def check_finite_vertices(mesh: trimesh.Trimesh, name: str) -> None:
    """Refuse vertices with non-finite coordinates (a damaged file)."""
    bad = ~np.all(np.isfinite(np.asarray(mesh.vertices)), axis=1)
    if np.any(bad):
        raise DemInputError(f"{name}: {int(bad.sum())} vertices have coordinates that are not finite numbers "
                            f"(first: vertex {int(np.argmax(bad))}); the file is damaged")


def check_container(mesh: trimesh.Trimesh, name: str = "mesh") -> None:
    """Refuse a mesh that cannot hold powder: open (holes), inconsistent winding, outward normals."""
    if len(mesh.faces) == 0:
        raise DemInputError(f"{name}: has no faces")
    check_finite_vertices(mesh, name)
    areas = mesh.area_faces
    if np.any(areas <= 1e-14 * max(areas.max(), 1e-30)):
        raise DemInputError(f"{name}: {int(np.sum(areas <= 0))} degenerate (zero-area) triangles")
    # an edge shared by more than two faces: no inside/outside there (two bodies touching along
    # an edge, a fin); the winding and hole tests below would report it as something else
    _, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    n_multi = int(np.sum(counts > 2))
    if n_multi:
        raise DemInputError(f"{name}: not manifold ({n_multi} edges shared by more than two faces); a container "
                            "must be one closed surface")
    if not mesh.is_winding_consistent:
        raise DemInputError(f"{name}: faces are not consistently wound (normals flip between neighbours)")
    if not mesh.is_watertight:
        n_open = len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1))
        raise DemInputError(f"{name}: not watertight ({n_open} boundary edges: the mesh has holes); a container "
                            "must be closed")
    # Signed volume from the divergence theorem: negative when normals point inward.
    signed = float(np.sum(np.einsum("ij,ij->i", mesh.triangles[:, 0], np.cross(mesh.triangles[:, 1],
                                                                              mesh.triangles[:, 2])))) / 6.0
    if signed >= 0:
        raise DemInputError(f"{name}: normals point outward (enclosed signed volume {signed:.4g} m^3 > 0); a "
                            "container's normals must face the powder (inward). Invert the mesh.")


def as_container(mesh: trimesh.Trimesh, name: str = "mesh") -> trimesh.Trimesh:
    check_container(mesh, name)
    return mesh


# Units a mesh file is commonly written in by mistake, with their factor to metres.
_LENGTH_UNITS = (("millimetres", 1e-3), ("centimetres", 1e-2), ("inches", 0.0254))


def check_size(mesh: trimesh.Trimesh, name: str, max_extent_m: float, min_extent_m: float = 1e-3) -> None:
    """Refuse a container whose size is off by orders of magnitude (a file in other units):
    its largest bounding-box extent must lie in [min_extent_m, max_extent_m]; the message names
    the unit whose conversion would bring it inside."""
    ext = float(np.max(mesh.extents)) if len(mesh.vertices) else 0.0
    if not np.isfinite(ext):
        raise DemInputError(f"{name}: vertex coordinates are not finite")
    if min_extent_m <= ext <= max_extent_m:
        return
    hint = ""
    fits = [(abs(np.log10(ext * f)), unit, f) for unit, f in _LENGTH_UNITS
            if ext > 0 and min_extent_m <= ext * f <= max_extent_m]
    if fits:  # the unit giving a size nearest 1 m, a typical container
        _, unit, f = min(fits)
        hint = f"; the file is likely in {unit} (x {f:g} gives {ext * f:.3g} m): convert it to metres"
    raise DemInputError(f"{name}: largest extent {ext:.4g} m lies outside the plausible [{min_extent_m:g}, "
                        f"{max_extent_m:g}] m (coordinates must be in metres){hint}")


def load_mesh(path: str | Path, scale: float = 1.0, max_extent_m: float | None = None) -> trimesh.Trimesh:
    """Load an STL/OBJ/PLY container mesh given in frame M (metres after ``scale``) and check it
    (closed, inward, and, with ``max_extent_m``, of plausible size: :func:`check_size`)."""
    p = Path(path)
    if p.is_dir():
        raise DemInputError(f"mesh file {str(p)[:200]!r} is a folder; give the .stl, .obj or .ply file")
    if p.exists() and not p.is_file():
        raise DemInputError(f"mesh file {str(p)[:200]!r} is not a regular file (a device or a pipe?); give the "
                            ".stl, .obj or .ply file")
    if not p.is_file():
        raise DemInputError(f"mesh file {str(p)[:200]!r} does not exist")
    if p.suffix.lower() not in (".stl", ".obj", ".ply"):
        raise DemInputError(f"mesh file {str(p)!r}: format {p.suffix!r} not supported, use .stl, .obj or .ply")
    try:
        if p.stat().st_size == 0:
            raise DemInputError(f"mesh file {str(p)!r} is empty")
        with np.errstate(all="ignore"):
            mesh = trimesh.load(p, force="mesh", process=False)
            # trimesh's processing drops non-finite vertices (and their faces): check them first,
            # or a damaged file reads as a mesh with holes
            if isinstance(mesh, trimesh.Trimesh) and len(mesh.vertices):
                check_finite_vertices(mesh, f"mesh file {str(p)!r}")
                mesh.process()
    except DemInputError:
        raise
    except Exception as e:  # noqa: BLE001 - trimesh raises many types for corrupt files
        # trimesh falls back to guessing a text encoding (and may then complain of a missing
        # charset module): the cause is the file's content, not the installation
        raise DemInputError(f"mesh file {str(p)!r} could not be read as {p.suffix[1:].upper()} "
                            f"({type(e).__name__}); the file is damaged or not a mesh of that format") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise DemInputError(f"mesh file {str(p)!r} holds no triangles; the file is damaged or not a "
                            f"{p.suffix[1:].upper()} mesh")
    if scale != 1.0:
        mesh.apply_scale(scale)
    if max_extent_m is not None:
        check_size(mesh, f"mesh file {str(p)!r}", max_extent_m)
    check_container(mesh, f"mesh file {str(p)!r}")
    return mesh
