"""Compare a run's predicted wall thickness with a measured part.

Measured file: CSV with columns ``axial_m,angle_deg,thickness_mm`` (any set of points on the
cylindrical part; 240 ultrasonic points typical).  The part's angle reference is its mark:
a measured point at angle a lies at angle_M = offset + a (or offset - a with ``mirror``,
for a scan taken the other way round) about z_M.  The simulation is sampled at the measured
points from the run's ``thickness.csv`` grid (bilinear, periodic in angle; beyond the
outermost axial stations the end station's value is held) and, for points on the
mid-section (axial_m = 0), from ``ring.csv`` (finer in angle; put on the grid's scale).
Both are normalised by their means over the measured points.

Absolute comparison: when the run's ``thickness.csv`` carries ``thickness_mm`` (the thermal model's
layer, robomould run with thermal.enabled), the simulated millimetres are sampled the same way and
compared with the measured ones directly (``basis`` "absolute": RMS, largest and mean difference
in mm, both means); the relative metrics stay beside them.  Without it ``basis`` is "relative".

Metrics: RMS difference and Pearson correlation of the relative thicknesses; the thick and
thin zones of each circumference profile (mean over the points at each angle; see
``master.thickness.profile_zones``), and ``swapped`` = the thick sides (first circular
harmonic) of simulation and measurement are more than 90 deg apart.

A separate diagnostic scans every offset (1 deg steps, refined by a parabola) and both
mirror senses for the highest correlation (circular cross-correlation).  It is reported
beside the given offset and never replaces it: a free offset would hide exactly a swap of
thick and thin sides.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from robomould.scenario.errors import UserError
from robomould.scenario.schema import Scenario, ScenarioError
from robomould.master.analysis.thickness import circumference_profile, profile_zones, read_points_csv
from robomould.scenario.thickness import Points

__all__ = ["SimulatedRun", "load_run", "load_measured", "to_mould_angle", "Comparison", "compare",
           "best_alignment", "compare_run", "write_comparison"]


@dataclass(frozen=True, eq=False)
class SimulatedRun:
    """A run's thickness tables and the liner geometry they refer to."""

    grid: Points
    grid_values: np.ndarray
    ring: Points | None
    ring_values: np.ndarray | None
    radius_m: float
    length_m: float
    source: str
    grid_mm: np.ndarray | None = None  # absolute thickness [mm] (thermal model), same points
    ring_mm: np.ndarray | None = None

    @cached_property
    def _table(self):
        from robomould.master.analysis.plots import as_grid
        return as_grid(self.grid, self.grid_values)

    @cached_property
    def _table_mm(self):
        from robomould.master.analysis.plots import as_grid
        return as_grid(self.grid, self.grid_mm)

    def sample(self, axial_m, angle_m_deg, mm: bool = False) -> np.ndarray:
        """Predicted thickness at points given in M (angle_M in degrees): grid-scale relative, or
        (``mm``) absolute millimetres."""
        za, th, v = self._table_mm if mm else self._table
        za_q = np.clip(np.asarray(axial_m, float), za[0], za[-1])  # end stations held (documented)
        th_q = np.mod(np.asarray(angle_m_deg, float), 360.0)
        out = _bilinear_periodic(za, th, v, za_q, th_q)
        ring_vals = self.ring_mm if mm else self.ring_values
        if self.ring is not None and ring_vals is not None:
            on_ring = np.abs(np.asarray(axial_m, float)) < 1e-9
            if np.any(on_ring):
                ra, rv = circumference_profile(self.ring, ring_vals)
                # a relative ring is normalised by its own mean: rescale to the grid at axial 0
                scale = 1.0 if mm else np.mean(_bilinear_periodic(za, th, v, np.zeros(ra.size), ra))
                out = np.where(on_ring, scale * _periodic_interp(ra, rv, th_q), out)
        return out


def _periodic_interp(ang: np.ndarray, val: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.interp(q, np.append(ang, ang[0] + 360.0), np.append(val, val[0]), period=360.0)


def _bilinear_periodic(za, th, v, zq, tq) -> np.ndarray:
    """Bilinear on stations za (sorted) x angles th (sorted, periodic 360)."""
    cols = np.stack([_periodic_interp(th, v[i], tq) for i in range(za.size)])  # (na, nq)
    if za.size == 1:
        return cols[0]
    i = np.clip(np.searchsorted(za, zq) - 1, 0, za.size - 2)
    w = (zq - za[i]) / (za[i + 1] - za[i])
    n = np.arange(zq.size)
    return (1 - w) * cols[i, n] + w * cols[i + 1, n]


def _scenario_of(run_dir: Path) -> tuple[Scenario, str]:
    toml_path = run_dir / "scenario.toml"
    if toml_path.is_file():
        return Scenario.load(toml_path), str(toml_path)
    h5 = run_dir / "results.h5"
    if h5.is_file():
        import h5py
        try:
            with h5py.File(h5, "r") as f:
                text = f.attrs.get("scenario")
        except OSError as e:
            raise UserError(f"{h5}: cannot be read as HDF5 ({e})") from None
        if text:
            if isinstance(text, bytes):
                text = text.decode()
            return Scenario.from_toml_text(str(text), f"{h5} (attribute scenario)"), str(h5)
    return Scenario(), "defaults (no scenario.toml or results.h5 in the run folder)"


def load_run(run_dir: str | Path) -> SimulatedRun:
    """Read RUN_DIR/thickness.csv (a product grid), RUN_DIR/ring.csv (optional) and the run's
    scenario (scenario.toml, else results.h5's ``scenario`` attribute, else the defaults)."""
    from robomould.master.analysis.plots import as_grid
    d = Path(run_dir)
    if not d.is_dir():
        raise UserError(f"run folder {str(d)[:200]!r} " + ("is a file, not a folder; give the folder the run wrote"
                                                          if d.exists() else "does not exist"))
    if not (d / "thickness.csv").is_file():
        raise UserError(f"run folder {str(d)!r} has no thickness.csv (is the run finished?)")
    try:
        sc, src = _scenario_of(d)
    except ScenarioError as e:
        raise UserError(f"run folder {str(d)!r}: its scenario is invalid: {e}") from None
    half = 0.5 * sc.mould.liner_length_m
    # simulated relative thickness is 0 where the powder never touched the wall
    grid, gv = read_points_csv(d / "thickness.csv", "relative_thickness", positive="zero", axial_range=(-half, half))
    if as_grid(grid, gv) is None:
        raise UserError(f"{d / 'thickness.csv'}: the points are not a full axial x angle product grid")
    ring = rv = gmm = rmm = None
    if _has_column(d / "thickness.csv", "thickness_mm"):
        _, gmm = read_points_csv(d / "thickness.csv", "thickness_mm", positive="zero", axial_range=(-half, half))
    if (d / "ring.csv").is_file():
        ring, rv = read_points_csv(d / "ring.csv", "relative_thickness", positive="zero",
                                   axial_range=(-half, half))
        if gmm is not None and _has_column(d / "ring.csv", "thickness_mm"):
            _, rmm = read_points_csv(d / "ring.csv", "thickness_mm", positive="zero", axial_range=(-half, half))
    return SimulatedRun(grid, gv, ring, rv, sc.mould.liner_radius_m, sc.mould.liner_length_m, src, gmm, rmm)


def _has_column(path: Path, column: str) -> bool:
    with open(path, newline="") as fh:
        header = fh.readline()
    return column in [c.strip() for c in header.split(",")]


def load_measured(path: str | Path, length_m: float) -> tuple[Points, np.ndarray]:
    """Measured ``axial_m,angle_deg,thickness_mm``; every point must lie on the cylindrical part."""
    half = 0.5 * length_m
    return read_points_csv(path, "thickness_mm", positive=True, axial_range=(-half, half))


def to_mould_angle(angle_deg, offset_deg: float = 0.0, mirror: bool = False) -> np.ndarray:
    """Angle about z_M of a point measured at ``angle_deg`` from the part's mark."""
    a = np.asarray(angle_deg, dtype=float)
    return np.mod(offset_deg + (-a if mirror else a), 360.0)


def _flat(rel: np.ndarray) -> bool:
    """No spread: every relative thickness equal to round-off (or not finite at all)."""
    return not (np.all(np.isfinite(rel)) and float(np.ptp(rel)) > 1e-9)


def _f(x, spec: str) -> str:
    """``x`` formatted by ``spec``, or 'undefined' for None (no spread)."""
    return "undefined" if x is None else format(x, spec)


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    a = a - a.mean()
    b = b - b.mean()
    den = np.sqrt(np.dot(a, a) * np.dot(b, b))
    return float(np.dot(a, b) / den) if den > 0 else float("nan")


def _circ_dist(a: float, b: float) -> float:
    return float(abs((a - b + 180.0) % 360.0 - 180.0))


@dataclass(frozen=True)
class Comparison:
    """Metrics of one comparison; None = undefined (the measured or simulated thickness has no spread:
    no correlation, no thick or thin zone)."""

    angle_offset_deg: float
    mirror: bool
    n_points: int
    rms_diff: float
    max_abs_diff: float
    correlation: float | None
    measured_thick_side_deg: float | None
    simulated_thick_side_deg: float | None
    measured_thickest_deg: float | None
    measured_thinnest_deg: float | None
    simulated_thickest_deg: float | None
    simulated_thinnest_deg: float | None
    measured_contrast: float
    simulated_contrast: float
    side_offset_deg: float | None
    swapped: bool | None
    best_offset_deg: float | None
    best_mirror: bool | None
    best_correlation: float | None
    best_correlation_other_mirror: float | None
    basis: str = "relative"                 # "absolute" when the run has thickness_mm
    rms_diff_mm: float | None = None        # absolute metrics (simulated - measured, mm)
    max_abs_diff_mm: float | None = None
    mean_diff_mm: float | None = None
    measured_mean_mm: float | None = None
    simulated_mean_mm: float | None = None

    def as_dict(self) -> dict:
        return asdict(self)


def best_alignment(sim: SimulatedRun, meas_pts: Points, meas_rel: np.ndarray) -> dict:
    """Circular cross-correlation over offsets (1 deg, parabola-refined) and both mirror senses."""
    offsets = np.arange(360.0)
    best = {}
    for mirror in (False, True):
        c = np.array([_corr(meas_rel, sim.sample(meas_pts.axial_m, to_mould_angle(meas_pts.angle_deg, o, mirror)))
                      for o in offsets])
        c = np.nan_to_num(c, nan=-np.inf)
        k = int(np.argmax(c))
        cm, c0, cp = c[k - 1], c[k], c[(k + 1) % 360]
        den = cm - 2 * c0 + cp
        shift = 0.5 * (cm - cp) / den if np.isfinite(den) and den < 0 else 0.0
        best[mirror] = (float(np.mod(offsets[k] + shift, 360.0)), float(c0))
    m = best[True][1] > best[False][1]
    return {"best_offset_deg": best[m][0], "best_mirror": bool(m), "best_correlation": best[m][1],
            "best_correlation_other_mirror": best[not m][1]}


def compare(sim: SimulatedRun, meas_pts: Points, meas_mm: np.ndarray, angle_offset_deg: float = 0.0,
            mirror: bool = False) -> tuple[Comparison, dict[str, np.ndarray]]:
    """Metrics and the per-point table (measured/simulated relative thickness at the points)."""
    if not np.isfinite(angle_offset_deg):
        raise UserError(f"angle offset = {angle_offset_deg!r} deg: must be finite")
    ang_m = to_mould_angle(meas_pts.angle_deg, angle_offset_deg, mirror)
    meas_rel = np.asarray(meas_mm, float) / np.mean(meas_mm)
    s = sim.sample(meas_pts.axial_m, ang_m)
    sim_rel = s / np.mean(s)
    diff = sim_rel - meas_rel
    pts_m = Points(meas_pts.axial_m, ang_m, "measured (frame M)")
    pa, mp = circumference_profile(pts_m, meas_rel)
    _, sp = circumference_profile(pts_m, sim_rel)
    if pa.size < 3:
        raise UserError(f"measured points cover only {pa.size} distinct angle(s); thick/thin zones need >= 3")
    # a thickness with no spread (a constant scan, a run whose wall is uniform) has no correlation
    # and no thick or thin zone: those are reported undefined (None), the absolute RMS stays
    flat_m, flat_s = _flat(meas_rel), _flat(sim_rel)
    zm = None if flat_m else profile_zones(pa, mp)
    zs = None if flat_s else profile_zones(pa, sp)
    side = None if (zm is None or zs is None) else _circ_dist(zm.side_deg, zs.side_deg)
    diag = (dict.fromkeys(("best_offset_deg", "best_mirror", "best_correlation", "best_correlation_other_mirror"))
            if flat_m or flat_s else best_alignment(sim, meas_pts, meas_rel))
    z = lambda zone, name: None if zone is None else getattr(zone, name)  # noqa: E731
    absolute = {}
    if sim.grid_mm is not None:
        s_mm = sim.sample(meas_pts.axial_m, ang_m, mm=True)
        d_mm = s_mm - np.asarray(meas_mm, float)
        absolute = dict(basis="absolute", rms_diff_mm=float(np.sqrt(np.mean(d_mm ** 2))),
                        max_abs_diff_mm=float(np.max(np.abs(d_mm))), mean_diff_mm=float(np.mean(d_mm)),
                        measured_mean_mm=float(np.mean(meas_mm)), simulated_mean_mm=float(np.mean(s_mm)))
    cmp_ = Comparison(
        angle_offset_deg=float(angle_offset_deg), mirror=bool(mirror), n_points=len(meas_pts),
        rms_diff=float(np.sqrt(np.mean(diff ** 2))), max_abs_diff=float(np.max(np.abs(diff))),
        correlation=None if flat_m or flat_s else _corr(meas_rel, sim_rel),
        measured_thick_side_deg=z(zm, "side_deg"), simulated_thick_side_deg=z(zs, "side_deg"),
        measured_thickest_deg=z(zm, "thickest_deg"), measured_thinnest_deg=z(zm, "thinnest_deg"),
        simulated_thickest_deg=z(zs, "thickest_deg"), simulated_thinnest_deg=z(zs, "thinnest_deg"),
        measured_contrast=0.0 if zm is None else zm.contrast, simulated_contrast=0.0 if zs is None else zs.contrast,
        side_offset_deg=side, swapped=None if side is None else bool(side > 90.0), **diag, **absolute)
    table = {"axial_m": meas_pts.axial_m, "angle_deg": meas_pts.angle_deg, "angle_m_deg": ang_m,
             "measured_rel": meas_rel, "simulated_rel": sim_rel, "difference": diff,
             "profile_angle_m_deg": pa, "profile_measured": mp, "profile_simulated": sp}
    if sim.grid_mm is not None:
        table.update(measured_mm=np.asarray(meas_mm, float), simulated_mm=s_mm, difference_mm=d_mm)
    return cmp_, table


def write_comparison(out_dir: str | Path, cmp_: Comparison, table: dict, title: str = "") -> list[Path]:
    """compare.json, compare_points.csv and the figures (heatmaps side by side with the difference
    map; circumference profiles)."""
    import matplotlib.pyplot as plt

    from robomould.master.analysis import plots
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    js = out / "compare.json"
    js.write_text(json.dumps(cmp_.as_dict(), indent=2) + "\n")
    files.append(js)
    csvp = out / "compare_points.csv"
    cols = ("axial_m", "angle_deg", "angle_m_deg", "measured_rel", "simulated_rel", "difference")
    if "simulated_mm" in table:
        cols += ("measured_mm", "simulated_mm", "difference_mm")
    rows = np.column_stack([table[c] for c in cols])
    np.savetxt(csvp, rows, delimiter=",", header=",".join(cols), comments="", fmt="%.9g")
    files.append(csvp)

    pts_m = Points(table["axial_m"], table["angle_m_deg"], "M")
    mm = "simulated_mm" in table  # absolute: the maps in millimetres
    meas, simv, dif = ((table["measured_mm"], table["simulated_mm"], table["difference_mm"]) if mm else
                       (table["measured_rel"], table["simulated_rel"], table["difference"]))
    label = "thickness [mm]" if mm else "relative thickness"
    lo, hi = min(meas.min(), simv.min()), max(meas.max(), simv.max())
    fig, axs = plt.subplots(1, 3, figsize=(15, 3.8), constrained_layout=True)
    plots.heatmap(axs[0], pts_m, meas, lo, hi, title="measured (angles in M)", label=label)
    plots.heatmap(axs[1], pts_m, simv, lo, hi, title="simulated", label=label)
    d = float(np.max(np.abs(dif))) or 1.0
    plots.heatmap(axs[2], pts_m, dif, -d, d, cmap="RdBu_r", title="simulated - measured",
                  label="difference [mm]" if mm else "difference")
    fig.suptitle(title or f"offset {cmp_.angle_offset_deg:g} deg, mirror {cmp_.mirror}: RMS diff "
                 f"{cmp_.rms_diff:.3f}, correlation {_f(cmp_.correlation, '.2f')}")
    files.append(plots.save(fig, out / "compare_heatmaps.png"))
    files.append(plots.profiles_figure(
        [(table["profile_angle_m_deg"], table["profile_measured"], "measured"),
         (table["profile_angle_m_deg"], table["profile_simulated"], "simulated")],
        out / "compare_profiles.png",
        title=f"circumference (mean over axial); thick side measured {_f(cmp_.measured_thick_side_deg, '.0f')} deg, "
              f"simulated {_f(cmp_.simulated_thick_side_deg, '.0f')} deg" + (" — SWAPPED" if cmp_.swapped else "")))
    return files


def compare_run(run_dir: str | Path, measured_csv: str | Path, out_dir: str | Path | None = None,
                angle_offset_deg: float = 0.0, mirror: bool = False) -> tuple[Comparison, Path]:
    """Whole comparison of one run with one measured file; writes into ``out_dir``
    (default RUN_DIR/compare_<measured file stem>)."""
    sim = load_run(run_dir)
    pts, mm = load_measured(measured_csv, sim.length_m)
    cmp_, table = compare(sim, pts, mm, angle_offset_deg, mirror)
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / f"compare_{Path(measured_csv).stem}"
    write_comparison(out, cmp_, table)
    return cmp_, out


def summary_text(c: Comparison) -> str:
    flat = [w for w, v in (("measured", c.measured_thick_side_deg), ("simulated", c.simulated_thick_side_deg))
            if v is None]
    why = f" ({' and '.join(flat)} thickness has no spread)" if flat else ""
    verdict = ("zones undefined" + why if c.swapped is None else
               "SWAPPED thick/thin sides" if c.swapped else "zones match")
    lines = [
        f"points compared: {c.n_points}; given angle offset {c.angle_offset_deg:g} deg, mirror {c.mirror}",
        *([f"absolute thickness: RMS difference {c.rms_diff_mm:.3f} mm (max {c.max_abs_diff_mm:.3f}, mean "
           f"{c.mean_diff_mm:+.3f}); means simulated {c.simulated_mean_mm:.3f} mm, measured {c.measured_mean_mm:.3f} mm"]
          if c.basis == "absolute" else ["basis: relative (the run has no thickness_mm)"]),
        f"RMS difference of relative thickness: {c.rms_diff:.4f} (max {c.max_abs_diff:.4f}); "
        f"correlation {_f(c.correlation, '.3f')}{why if c.correlation is None else ''}",
        f"thick side: measured {_f(c.measured_thick_side_deg, '.1f')} deg, simulated "
        f"{_f(c.simulated_thick_side_deg, '.1f')} deg ({_f(c.side_offset_deg, '.1f')} deg apart) -> {verdict}",
        f"thickest/thinnest: measured {_f(c.measured_thickest_deg, '.0f')}/{_f(c.measured_thinnest_deg, '.0f')} deg, "
        f"simulated {_f(c.simulated_thickest_deg, '.0f')}/{_f(c.simulated_thinnest_deg, '.0f')} deg",
        f"diagnostic (not applied): best offset {_f(c.best_offset_deg, '.1f')} deg, mirror {c.best_mirror}, "
        f"correlation {_f(c.best_correlation, '.3f')} (other sense {_f(c.best_correlation_other_mirror, '.3f')})",
    ]
    return "\n".join(lines)

