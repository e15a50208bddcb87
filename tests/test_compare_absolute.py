"""robomould compare on a run with the thermal model's thickness_mm: an absolute comparison."""
from __future__ import annotations

import json

import numpy as np
import pytest

from robomould.master.analysis.compare import compare_run, load_run, summary_text
from robomould.master.analysis.thickness import write_points_csv
from robomould.scenario.thickness import grid_points, ring_points

L = 0.80


def field(axial, angle_deg):
    th = np.radians(angle_deg)
    return 1.0 + 0.3 * np.cos(th - np.radians(70)) + 0.1 * np.sin(np.pi * np.asarray(axial) / L)


def run_dir(tmp_path, mm_scale=None):
    d = tmp_path / "run"
    d.mkdir()
    for pts, name in ((grid_points(L), "thickness.csv"), (ring_points(), "ring.csv")):
        v = field(pts.axial_m, pts.angle_deg)
        extra = {"thickness_mm": mm_scale * v} if mm_scale else None
        write_points_csv(d / name, pts, v / v.mean(), extra=extra)
    return d


def measured(path, scale):
    pts = grid_points(L)
    mm = scale * field(pts.axial_m, pts.angle_deg)
    path.write_text("axial_m,angle_deg,thickness_mm\n"
                    + "".join(f"{z:.4f},{t:.2f},{x:.6f}\n" for z, t, x in zip(pts.axial_m, pts.angle_deg, mm)))
    return path


def test_thickness_mm_makes_the_comparison_absolute(tmp_path):
    """Same shape, simulated 20 % thicker: relatively identical, absolutely 0.2 x the mean off."""
    d = run_dir(tmp_path, mm_scale=4.8)
    assert load_run(d).grid_mm is not None
    c, out = compare_run(d, measured(tmp_path / "part.csv", 4.0))
    assert c.basis == "absolute"
    assert c.rms_diff < 1e-5  # the relative shapes agree
    assert c.mean_diff_mm == pytest.approx(0.8 * c.measured_mean_mm / 4.0, rel=1e-4)
    assert c.simulated_mean_mm == pytest.approx(1.2 * c.measured_mean_mm, rel=1e-5)
    assert c.rms_diff_mm > 0.7 and "absolute thickness" in summary_text(c)
    assert json.loads((out / "compare.json").read_text())["basis"] == "absolute"
    assert "difference_mm" in (out / "compare_points.csv").read_text().splitlines()[0]


def test_without_thickness_mm_the_comparison_stays_relative(tmp_path):
    d = run_dir(tmp_path)
    c, _ = compare_run(d, measured(tmp_path / "part.csv", 4.0))
    assert c.basis == "relative" and c.rms_diff_mm is None and c.rms_diff < 1e-5
