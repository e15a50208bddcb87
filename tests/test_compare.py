"""robomould compare: measured vs simulated wall thickness (master/compare.py).

A synthetic run folder holds thickness.csv / ring.csv of a known, asymmetric field (three
circumferential harmonics with unrelated phases, so no mirror axis exists).  A "measured
part" is made from the same field seen from a mark turned by a known angle (and scanned the
other way round), with 3 % multiplicative noise.
"""
from __future__ import annotations

import numpy as np
import pytest

from robomould.master.cli.main import main
from robomould.master.analysis.compare import compare, compare_run, load_measured, load_run, to_mould_angle
from robomould.scenario.errors import UserError
from robomould.master.analysis.thickness import write_points_csv
from robomould.scenario.thickness import grid_points, ring_points

L = 0.80


def field(axial, angle_deg):
    th = np.radians(angle_deg)
    return (1.0 + 0.25 * np.cos(th - np.radians(30)) + 0.12 * np.cos(2 * th - np.radians(200))
            + 0.06 * np.cos(3 * th - np.radians(50)) + 0.1 * np.sin(np.pi * np.asarray(axial) / L))


@pytest.fixture()
def run_dir(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    for pts, name in ((grid_points(L), "thickness.csv"), (ring_points(), "ring.csv")):
        v = field(pts.axial_m, pts.angle_deg)
        write_points_csv(d / name, pts, v / v.mean())
    return d


def make_measured(path, offset, mirror, noise=0.03, seed=3, points=None):
    pts = points or grid_points(L)
    a = pts.angle_deg  # angles from the part's mark, in the scan's sense
    rng = np.random.default_rng(seed)
    mm = 4.0 * field(pts.axial_m, to_mould_angle(a, offset, mirror)) * (1 + noise * rng.standard_normal(len(pts)))
    lines = ["axial_m,angle_deg,thickness_mm"] + [f"{z:.4f},{t:.2f},{x:.4f}" for z, t, x in zip(pts.axial_m, a, mm)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("true_offset, true_mirror", [(47.0, True), (260.0, False)])
def test_diagnostic_recovers_turn_and_mirror(run_dir, tmp_path, true_offset, true_mirror):
    meas = make_measured(tmp_path / "m.csv", true_offset, true_mirror)
    sim = load_run(run_dir)
    pts, mm = load_measured(meas, sim.length_m)
    # the diagnostic does not depend on the offset given
    for given in (0.0, true_offset):
        c, _ = compare(sim, pts, mm, given, mirror=False)
        assert abs((c.best_offset_deg - true_offset + 180) % 360 - 180) < 5.0
        assert c.best_mirror is true_mirror
        # a first harmonic alone is mirror-symmetric: only the higher ones tell the sense apart
        assert c.best_correlation > 0.95 and c.best_correlation > c.best_correlation_other_mirror + 0.03
        assert c.angle_offset_deg == given  # reported beside, never replacing


def test_right_offset_matches_zones_wrong_offset_swaps(run_dir, tmp_path):
    meas = make_measured(tmp_path / "m.csv", 47.0, True)
    sim = load_run(run_dir)
    pts, mm = load_measured(meas, sim.length_m)
    right, table = compare(sim, pts, mm, 47.0, mirror=True)
    assert not right.swapped and right.side_offset_deg < 5.0
    assert right.simulated_thick_side_deg == pytest.approx(right.measured_thick_side_deg, abs=5.0)
    # the field's thick side, about 30 deg in M (the 2nd/3rd harmonics move the fitted phase a little)
    assert abs((right.simulated_thick_side_deg - 30 + 180) % 360 - 180) < 10
    assert right.correlation > 0.9
    assert right.rms_diff < 0.05  # ~ the 3 % noise
    # measured relative thickness has mean 1 over the points; so has the simulated one
    assert table["measured_rel"].mean() == pytest.approx(1.0) and table["simulated_rel"].mean() == pytest.approx(1.0)
    wrong, _ = compare(sim, pts, mm, 47.0 + 180.0, mirror=True)
    assert wrong.swapped and wrong.side_offset_deg > 170.0
    assert wrong.correlation < 0 and wrong.rms_diff > 3 * right.rms_diff
    # the diagnostic is the same whichever offset is given
    assert wrong.best_offset_deg == pytest.approx(right.best_offset_deg)


def test_ring_measurement_uses_the_ring(run_dir, tmp_path):
    """A mid-section scan (axial 0, 36 points as the paper's Figure 4) is matched to ring.csv."""
    meas = make_measured(tmp_path / "ring_meas.csv", 50.0, True, noise=0.0, points=ring_points())
    c, out = compare_run(run_dir, meas, tmp_path / "out", 50.0, True)
    # ring.csv holds the field at exactly these points (to the files' rounding); interpolating the
    # 15-deg grid between the stations at +-0.04 m instead would be off by > 1e-3
    assert c.rms_diff < 1e-4 and c.correlation > 0.9999
    assert (out / "compare.json").is_file() and (out / "compare_profiles.png").stat().st_size > 1000


def test_cli_writes_files(run_dir, tmp_path, capsys):
    meas = make_measured(tmp_path / "m.csv", 47.0, True)
    out = tmp_path / "cmp"
    assert main(["compare", str(run_dir), str(meas), "--out", str(out), "--angle-offset", "47", "--mirror"]) == 0
    text = capsys.readouterr().out
    assert "zones match" in text and "diagnostic (not applied)" in text
    for f in ("compare.json", "compare_points.csv", "compare_heatmaps.png", "compare_profiles.png"):
        assert (out / f).is_file()
    assert main(["compare", str(run_dir), str(meas), "--out", str(out), "--angle-offset", "227", "--mirror"]) == 0
    assert "SWAPPED" in capsys.readouterr().out


@pytest.mark.parametrize("text, message", [
    ("axial_m,angle,thickness_mm\n0,0,1\n", r"lacks column\(s\) angle_deg"),
    ("axial_m,angle_deg,thickness_mm\n0,0,1\n0.1,15,abc\n", r"line 3, column thickness_mm: 'abc' is not a number"),
    ("axial_m,angle_deg,thickness_mm\n0,0,1\n0.55,15,2\n", r"line 3, column axial_m: 0.55 m lies outside .*\[-0.4, 0.4\]"),
    ("axial_m,angle_deg,thickness_mm\n0,0,1\n0.1,15,-2\n", r"line 3, column thickness_mm: '-2' must be > 0"),
    ("axial_m,angle_deg,thickness_mm\n0,0,1\n0.1,15,nan\n", r"line 3, column thickness_mm: 'nan' is not finite"),
    ("axial_m,angle_deg,thickness_mm\n0,0,1\n0,360,2\n", r"lines 2, 3 repeat the point"),
    ("axial_m,angle_deg,thickness_mm\n0,0,1\n0,400,2\n", r"line 3, column angle_deg: 400 deg, allowed \[-360, 360\]"),
    ("axial_m,angle_deg,thickness_mm\n0,0\n", r"line 2 has 2 cells"),
    ("", "empty file"),
])
def test_malformed_measurements_are_named(run_dir, tmp_path, capsys, text, message):
    bad = tmp_path / "bad.csv"
    bad.write_text(text)
    with pytest.raises(UserError, match=message):
        compare_run(run_dir, bad)
    assert main(["compare", str(run_dir), str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("robomould compare: error:") and err.count("\n") == 1


def test_missing_run_outputs(tmp_path):
    with pytest.raises(UserError, match="has no thickness.csv"):
        load_run(tmp_path)
    with pytest.raises(UserError, match="does not exist"):
        load_run(tmp_path / "nope")


def test_geometry_comes_from_the_run(run_dir, tmp_path):
    """A run of a shorter liner (scenario in results.h5, as `robomould run` writes it) refuses a
    measured point beyond its cylinder."""
    import h5py

    from robomould.scenario.schema import Scenario
    sc = Scenario().with_values({"mould.liner_length_m": 0.6})
    with h5py.File(run_dir / "results.h5", "w") as f:
        f.attrs["scenario"] = sc.to_toml()
    # the run's own tables must lie on that liner: rewrite them for L = 0.6
    for pts, name in ((grid_points(0.6), "thickness.csv"), (ring_points(), "ring.csv")):
        v = field(pts.axial_m, pts.angle_deg)
        write_points_csv(run_dir / name, pts, v / v.mean())
    assert load_run(run_dir).length_m == 0.6
    bad = tmp_path / "m.csv"
    bad.write_text("axial_m,angle_deg,thickness_mm\n0,0,1\n0.1,90,1\n0.35,180,1\n")
    with pytest.raises(UserError, match=r"line 4, column axial_m: 0.35 m lies outside .*\[-0.3, 0.3\]"):
        compare_run(run_dir, bad)
