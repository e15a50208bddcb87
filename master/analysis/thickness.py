"""Thickness files, profiles and metrics of a run.

The wall-contact -> relative thickness mapping itself (measurement points, kernel average,
thickness tables) is robomould.scenario.thickness, the one definition, shared with the
powder FMU's ring outputs.  Here: the project's thickness CSV format (``axial_m,angle_deg,
<column>``, read strictly), the circumference profile of a point set, its thick/thin zones
and the uniformity metrics of a run.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robomould.scenario.errors import UserError
from robomould.scenario.thickness import Points
from robomould.master.analysis.tables import csv_rows, number

__all__ = ["write_points_csv", "read_points_csv", "Zones", "profile_zones", "circumference_profile",
           "thickness_metrics"]

# --- files ----------------------------------------------------------------------------------

def write_points_csv(path: str | Path, points: Points, values, column: str = "relative_thickness",
                     extra: dict | None = None) -> Path:
    """Write ``axial_m,angle_deg,<column>[,<extra columns>]`` (the project's thickness file format;
    ``extra``: more columns by name, e.g. ``thickness_mm``, one value per point)."""
    p = Path(path)
    cols = {column: values, **(extra or {})}
    vals = [np.asarray(v, dtype=float).reshape(-1) for v in cols.values()]
    for v in vals:
        if v.size != len(points):
            raise UserError(f"{p}: {v.size} values for {len(points)} points")
    tmp = p.with_name(p.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["axial_m", "angle_deg", *cols])
        for k, (a, t) in enumerate(zip(points.axial_m, points.angle_deg)):
            w.writerow([f"{a:.6f}", f"{t:.6f}"] + [f"{v[k]:.9g}" for v in vals])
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
    need = ("axial_m", "angle_deg", column)
    rows = csv_rows(p, "thickness file")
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
