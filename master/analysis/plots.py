"""Pictures of wall thickness: unwrapped heatmaps (the paper's Figure 7) and circumference
profiles (its Figure 8), as reusable pieces.

Conventions of every picture: the unwrapped wall has ``axial_m`` (dome to dome) horizontal and
``angle_deg`` (about z_M from x_M) vertical, as the paper's Figure 7; profiles have
``angle_deg`` horizontal.  Functions taking ``ax`` draw into a given matplotlib Axes; the
``*_figure`` functions make and save a whole figure and return its path.  The non-interactive
Agg backend is used, so this works on machines without a display.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from robomould.scenario.thickness import Points  # noqa: E402

__all__ = ["as_grid", "heatmap", "profiles", "heatmap_grid_figure", "profiles_figure", "save"]


def as_grid(points: Points, values) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(axial (na,), angle (nt,), V (na, nt)) if the points are a full product grid, else None.
    Angles are taken mod 360 and sorted."""
    v = np.asarray(values, dtype=float)
    ax = np.round(points.axial_m, 9)
    an = np.round(np.mod(points.angle_deg, 360.0), 6) % 360.0
    ua, ia = np.unique(ax, return_inverse=True)
    ut, it = np.unique(an, return_inverse=True)
    if ua.size * ut.size != v.size:
        return None
    grid = np.full((ua.size, ut.size), np.nan)
    grid[ia, it] = v
    if np.isnan(grid).any():
        return None
    return ua, ut, grid


def _edges(c: np.ndarray, periodic: float | None = None) -> np.ndarray:
    if c.size == 1:
        h = periodic / 2 if periodic else 0.05
        return np.array([c[0] - h, c[0] + h])
    mid = 0.5 * (c[1:] + c[:-1])
    if periodic:
        lo = 0.5 * (c[0] + c[-1] - periodic)
        return np.concatenate([[lo], mid, [lo + periodic]])
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


def heatmap(ax, points: Points, values, vmin=None, vmax=None, cmap: str = "viridis", title: str = "",
            label: str = "relative thickness", colorbar: bool = True):
    """Unwrapped wall map: cells for a product grid, coloured dots for scattered points."""
    g = as_grid(points, values)
    if g is not None:
        za, th, v = g
        m = ax.pcolormesh(_edges(za), _edges(th, 360.0), v.T, vmin=vmin, vmax=vmax, cmap=cmap, shading="flat")
    else:
        m = ax.scatter(points.axial_m, np.mod(points.angle_deg, 360.0), c=np.asarray(values, dtype=float),
                       vmin=vmin, vmax=vmax, cmap=cmap, s=30, edgecolors="none")
        ax.set_ylim(0, 360)
    ax.set_xlabel("axial_m (z_M)")
    ax.set_ylabel("angle_deg (about z_M from x_M)")
    ax.set_yticks(np.arange(0, 361, 90))
    if title:
        ax.set_title(title, fontsize=9)
    if colorbar:
        ax.figure.colorbar(m, ax=ax, label=label)
    return m


def profiles(ax, curves: Sequence[tuple], ylabel: str = "relative thickness", title: str = ""):
    """Overlaid circumference profiles.  Each curve: (angle_deg, values, label) or
    (angle_deg, values, label, spread) with spread drawn as a +-band.  Closed at 360 deg."""
    for c in curves:
        ang, val, lab = np.asarray(c[0], float), np.asarray(c[1], float), c[2]
        order = np.argsort(np.mod(ang, 360.0))
        a = np.mod(ang, 360.0)[order]
        y = val[order]
        a_c, y_c = np.append(a, a[0] + 360.0), np.append(y, y[0])
        (line,) = ax.plot(a_c, y_c, marker=".", label=lab)
        if len(c) > 3 and c[3] is not None:
            s = np.asarray(c[3], float)[order]
            s_c = np.append(s, s[0])
            ax.fill_between(a_c, y_c - s_c, y_c + s_c, color=line.get_color(), alpha=0.2, linewidth=0)
    ax.axhline(1.0, color="0.6", linewidth=0.8)
    ax.set_xlim(0, 360)
    ax.set_xticks(np.arange(0, 361, 45))
    ax.set_xlabel("angle_deg (about z_M from x_M)")
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=9)
    if curves:
        ax.legend(fontsize=8)


def save(fig, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return p


def heatmap_grid_figure(panels: Sequence[tuple[str, Points, np.ndarray]], path: str | Path,
                        ncols: int | None = None, suptitle: str = "", label: str = "relative thickness") -> Path:
    """Grid of unwrapped heatmaps on one shared colour scale (the paper's Figure 7).
    panels: (title, points, values); ``label`` names the colour scale (quantity and unit)."""
    n = max(1, len(panels))
    ncols = ncols or min(n, 2 if n <= 4 else math.ceil(math.sqrt(n)))
    nrows = math.ceil(n / ncols)
    allv = np.concatenate([np.asarray(v, float) for _, _, v in panels]) if panels else np.array([1.0])
    vmin, vmax = float(np.nanmin(allv)), float(np.nanmax(allv))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.8 * ncols, 3.4 * nrows), squeeze=False,
                             constrained_layout=True)
    mappable = None
    for k, ax in enumerate(axes.ravel()):
        if k >= len(panels):
            ax.set_axis_off()
            continue
        title, pts, vals = panels[k]
        mappable = heatmap(ax, pts, vals, vmin, vmax, title=title, colorbar=False)
    if mappable is not None:
        fig.colorbar(mappable, ax=axes.ravel().tolist(), label=label)
    if suptitle:
        fig.suptitle(suptitle)
    return save(fig, path)


def profiles_figure(curves: Sequence[tuple], path: str | Path, title: str = "",
                    ylabel: str = "relative thickness") -> Path:
    """Overlaid mid-section circumference profiles (the paper's Figure 8)."""
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    profiles(ax, curves, ylabel=ylabel, title=title)
    return save(fig, path)
