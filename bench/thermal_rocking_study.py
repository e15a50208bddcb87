"""The paper's rocking-angle study read through the thermal model (issue 15): a finished
``robomould sweep --vary motion.rocking_angle_deg=...`` folder, each run with its heating cycle.

    python bench/thermal_rocking_study.py SWEEP_DIR [--figures DIR]

Every run folder of SWEEP_DIR/runs/ with a thickness.csv counts (the angle from its scenario.toml).
Per angle (runs of equal angle averaged when seeded): the cycle time to pool exhaustion, the wall
thickness in mm on the 240-point grid (mean, min, max, cv) and on the mid-section ring, and how
the thermal model's shape (thickness_mm over its mean) differs from the contact-impulse proxy
(relative_thickness): RMS over the grid and the ring, and each one's cv.  --figures writes
rocking_thermal_rings.png (ring profiles: mm over its mean beside the proxy, one panel per angle)
and rocking_thermal_heatmaps.png (unwrapped mm maps on one colour scale).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def read_run(d: Path) -> dict:
    import h5py

    from robomould.master.analysis.thickness import read_points_csv
    gp, mm = read_points_csv(d / "thickness.csv", "thickness_mm", positive="zero")
    _, rel = read_points_csv(d / "thickness.csv", "relative_thickness", positive="zero")
    rp, rmm = read_points_csv(d / "ring.csv", "thickness_mm", positive="zero")
    _, rrel = read_points_csv(d / "ring.csv", "relative_thickness", positive="zero")
    with h5py.File(d / "results.h5", "r") as f:
        t = f["thermal"]
        ex, dep = float(t.attrs["exhausted_s"]), float(t["deposited_fraction"][-1])
        cyc = float(t.attrs["cycle_s"])
    return {"grid": gp, "mm": mm, "rel": rel, "ring": rp, "ring_mm": rmm, "ring_rel": rrel,
            "exhausted_min": ex / 60.0 if ex >= 0 else math.nan, "deposited": dep, "cycle_min": cyc / 60.0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", type=Path)
    ap.add_argument("--figures", type=Path, default=None)
    a = ap.parse_args(argv)
    from robomould.scenario.schema import Scenario
    by_angle: dict[float, list[dict]] = {}
    for d in sorted((a.sweep / "runs").iterdir()):
        if not (d / "thickness.csv").is_file():
            continue  # an unfinished run
        sc = Scenario.from_toml_text((d / "scenario.toml").read_text(), str(d))
        by_angle.setdefault(float(sc.motion.rocking_angle_deg), []).append(read_run(d))
    rows, cols = [], None
    for ang in sorted(by_angle):
        rs = by_angle[ang]
        m = lambda k: np.mean([r[k] for r in rs], axis=0)  # noqa: E731
        mm, rel, rmm, rrel = m("mm"), m("rel"), m("ring_mm"), m("ring_rel")
        row = {"angle_deg": ang, "runs": len(rs), "exhausted_min": float(m("exhausted_min")),
               "mm_mean": float(mm.mean()), "mm_min": float(mm.min()), "mm_max": float(mm.max()),
               "cv_mm": float(mm.std() / mm.mean()), "cv_proxy": float(rel.std() / rel.mean()),
               "shape_rms": float(np.sqrt(np.mean((mm / mm.mean() - rel / rel.mean()) ** 2))),
               "ring_mm_mean": float(rmm.mean()), "ring_cv_mm": float(rmm.std() / rmm.mean()),
               "ring_cv_proxy": float(rrel.std() / rrel.mean()),
               "ring_shape_rms": float(np.sqrt(np.mean((rmm / rmm.mean() - rrel / rrel.mean()) ** 2))),
               "thick_deg_mm": float(rs[0]["ring"].angle_deg[int(np.argmax(rmm))]),
               "thick_deg_proxy": float(rs[0]["ring"].angle_deg[int(np.argmax(rrel))])}
        rows.append((row, rs[0], mm, rel, rmm, rrel))
        cols = list(row)
    print("  ".join(f"{c:>14s}" for c in cols))
    for row, *_ in rows:
        print("  ".join(f"{row[c]:14.4g}" for c in cols))
    if a.figures:
        figures(a.figures, rows)
    return 0


def figures(out: Path, rows) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robomould.master.analysis import plots
    from robomould.master.analysis.thickness import circumference_profile
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(rows), figsize=(4.2 * len(rows), 3.6), squeeze=False, constrained_layout=True)
    for ax, (row, r0, _, _, rmm, rrel) in zip(axes[0], rows):
        curves = []
        for vals, lab in ((rmm / rmm.mean(), "thermal model: mm / mean"), (rrel / rrel.mean(), "impulse proxy")):
            ang, prof = circumference_profile(r0["ring"], vals)
            curves.append((ang, prof, lab))
        plots.profiles(ax, curves, title=f"rocking angle {row['angle_deg']:g} deg "
                                         f"(mean {row['ring_mm_mean']:.2f} mm)")
    plots.save(fig, out / "rocking_thermal_rings.png")
    panels = [(f"{row['angle_deg']:g} deg: cycle {row['exhausted_min']:.0f} min", r0["grid"], mm)
              for row, r0, mm, *_ in rows]
    plots.heatmap_grid_figure(panels, out / "rocking_thermal_heatmaps.png",
                              suptitle="wall thickness [mm] by rocking angle (unwrapped)", label="thickness [mm]")


if __name__ == "__main__":
    raise SystemExit(main())
