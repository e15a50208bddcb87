"""Relative wall thickness from a per-face contact map (scenario/thickness.py; files, zones, metrics in
master/analysis/thickness.py).

A smooth known density field rho(x) on the liner wall is deposited per face as its face
integral (what a DEM wall-contact map holds: N s per face).  The kernel map must give back
the field's Gaussian-smoothed values, whatever the triangulation.  For the harmonics used
here the Gaussian smoothing of width sigma along the wall multiplies a cos(m theta) term by
exp(-m^2 sigma^2 / (2 R^2)) and sin(k z) by exp(-k^2 sigma^2 / 2) (chordal ≈ geodesic
distance for sigma << R; that approximation costs < 5e-4 here).
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh

from robomould.dem.geometry import liner_mesh
from robomould.scenario.errors import UserError
from robomould.master.analysis.thickness import profile_zones, read_points_csv, thickness_metrics, write_points_csv
from robomould.scenario.thickness import (Points, ThicknessResolutionWarning, _sub_centroids, grid_points,
                                          relative_thickness, ring_points, thickness_tables)

R, L, SIGMA = 0.16, 0.80, 0.03
PHI = 0.7  # rad, direction of the thick side of the test field


def density(x):
    """Smooth test density on the wall (polynomial in x, y: smooth on the domes too)."""
    return (1.0 + 0.3 * (x[..., 0] * np.cos(PHI) + x[..., 1] * np.sin(PHI)) / R
            + 0.1 * (x[..., 0] ** 2 - x[..., 1] ** 2) / R ** 2 + 0.15 * np.sin(np.pi * x[..., 2] / L))


def smoothed(points: Points, sigma=SIGMA):
    th, z = np.radians(points.angle_deg), points.axial_m
    return (1.0 + 0.3 * np.exp(-sigma ** 2 / (2 * R ** 2)) * np.cos(th - PHI)
            + 0.1 * np.exp(-4 * sigma ** 2 / (2 * R ** 2)) * np.cos(2 * th)
            + 0.15 * np.exp(-(np.pi / L) ** 2 * sigma ** 2 / 2) * np.sin(np.pi * z / L))


def deposit(mesh, field=density):
    """Face integral of the field (6^2-point equal-area rule, independent of the code under test's
    subdivision level)."""
    tri = mesh.triangles
    uv = _sub_centroids(6)
    p = tri[:, 0][:, None] + uv[None, :, 0:1] * (tri[:, 1] - tri[:, 0])[:, None] \
        + uv[None, :, 1:2] * (tri[:, 2] - tri[:, 0])[:, None]
    return mesh.area_faces * field(p).mean(axis=1)


def refined_liner(segments, max_edge):
    """liner_mesh subdivided to ``max_edge`` with the new vertices put back on the exact liner
    (cylinder + hemispherical domes), so the cylinder gets axial rings."""
    m = liner_mesh(R, L, segments)
    v, f = trimesh.remesh.subdivide_to_size(m.vertices, m.faces, max_edge=max_edge)
    z = v[:, 2]
    cyl = np.abs(z) <= L / 2 + 1e-12
    v[cyl, :2] *= (R / np.hypot(v[cyl, 0], v[cyl, 1]))[:, None]
    for s in (1.0, -1.0):
        d = s * z > L / 2 + 1e-12
        c = np.array([0.0, 0.0, s * L / 2])
        w = v[d] - c
        v[d] = c + R * w / np.linalg.norm(w, axis=1)[:, None]
    return trimesh.Trimesh(v, f, process=False)


@pytest.fixture(scope="module")
def meshes():
    return refined_liner(24, 0.03), refined_liner(48, 0.02)


def test_point_sets_follow_the_convention():
    g, r = grid_points(L), ring_points()
    assert len(g) == 240 and len(r) == 36
    stations = np.unique(g.axial_m)
    assert np.allclose(stations, -0.36 + 0.08 * np.arange(10))
    assert np.allclose(np.unique(g.angle_deg), 15.0 * np.arange(24))
    assert np.all(r.axial_m == 0) and np.allclose(r.angle_deg, 10.0 * np.arange(36))
    # right-handed about z_M from x_M: 90 deg is +y_M
    assert np.allclose(Points([0.1], [90.0]).wall_positions(R), [[0.0, R, 0.1]], atol=1e-15)


def test_reproduces_smoothed_known_field(meshes):
    """Error vs the analytically smoothed field < 2e-3 (the smoothing itself is 1.2e-2, so a
    wrong kernel, angle sign or area weighting shows)."""
    for mesh in meshes:
        for pts in (grid_points(L), ring_points()):
            got = relative_thickness(mesh, deposit(mesh), pts, R, SIGMA)
            want = smoothed(pts) / smoothed(pts).mean()
            assert np.max(np.abs(got - want)) < 2e-3, pts.name
            assert np.mean(got) == pytest.approx(1.0, abs=1e-12)


def test_independent_of_triangulation(meshes):
    """Two refinements (4x the faces) and a mesh refined on one side only (face areas differing
    by 60x, which tests the area weighting): changes below 1e-3."""
    coarse, fine = meshes
    sel = np.nonzero(coarse.triangles_center[:, 0] > 0)[0]
    v, f = trimesh.remesh.subdivide(coarse.vertices, coarse.faces, face_index=sel)
    lopsided = trimesh.Trimesh(v, f, process=False)
    pts = grid_points(L)
    ref = relative_thickness(coarse, deposit(coarse), pts, R, SIGMA)
    for other in (fine, lopsided):
        assert np.max(np.abs(relative_thickness(other, deposit(other), pts, R, SIGMA) - ref)) < 1e-3


def test_builtin_liner_mesh_maps_angular_and_axial_fields_without_warning():
    """The built-in liner's near-square faces resolve both directions: an angular field on the
    ring and an axial field along a line of the grid are mapped independently of the number
    of segments, and no coarse-resolution warning is raised."""
    def angular(x):
        return 1.0 + 0.3 * (x[..., 0] * np.cos(PHI) + x[..., 1] * np.sin(PHI)) / R

    def axial(x):
        return 1.0 + 0.3 * np.cos(np.pi * x[..., 2] / L)

    ring = ring_points()
    line = Points(np.linspace(-0.3, 0.3, 7), np.zeros(7))
    res, res_ax = [], []
    for seg in (24, 48):
        m = liner_mesh(R, L, seg)
        with warnings.catch_warnings():
            warnings.simplefilter("error", ThicknessResolutionWarning)
            res.append(relative_thickness(m, deposit(m, angular), ring, R, SIGMA))
            res_ax.append(relative_thickness(m, deposit(m, axial), line, R, SIGMA))
    want = 1.0 + 0.3 * np.exp(-SIGMA ** 2 / (2 * R ** 2)) * np.cos(np.radians(ring.angle_deg) - PHI)
    for r in res:
        # facet chords sit inside the circle: the 24-gon's flat faces cost ~1 % of the amplitude
        assert np.max(np.abs(r - want)) < 6e-3
    assert np.max(np.abs(res[0] - res[1])) < 6e-3
    raw = 1.0 + 0.3 * np.exp(-(np.pi * SIGMA / L) ** 2 / 2) * np.cos(np.pi * line.axial_m / L)
    for r in res_ax:
        assert np.max(np.abs(r - raw / raw.mean())) < 6e-3
    assert np.max(np.abs(res_ax[0] - res_ax[1])) < 6e-3


def test_tables_metrics_and_csv_round_trip(tmp_path, meshes):
    mesh = meshes[0]
    imp = deposit(mesh)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a refined mesh must not warn
        tabs = thickness_tables(mesh, face_impulse=imp, face_contact_time=2 * imp, quantity="contact_time")
    (gp, gv), (rp, rv) = tabs["grid"], tabs["ring"]
    m = thickness_metrics(gv, rp, rv)
    assert m["thick_side_deg"] == pytest.approx(np.degrees(PHI), abs=1.0)
    want = smoothed(rp)  # thickest/thinnest ring points of the exact field
    assert m["thickest_angle_deg"] == rp.angle_deg[np.argmax(want)]
    assert m["thinnest_angle_deg"] == rp.angle_deg[np.argmin(want)]
    assert 0.0 < m["min_max_ratio"] < 1.0 and m["cv"] == pytest.approx(np.std(gv) / np.mean(gv))
    path = write_points_csv(tmp_path / "thickness.csv", gp, gv)
    p2, v2 = read_points_csv(path, "relative_thickness")
    assert np.allclose(p2.axial_m, gp.axial_m) and np.allclose(v2, gv, rtol=1e-8)


def test_simulated_tables_may_read_zero_where_no_powder_came(tmp_path):
    """A wall zone the powder never touched has relative thickness 0: read as valid for a
    simulated table (positive="zero"), refused for a measurement (> 0), negative refused always."""
    f = tmp_path / "t.csv"
    f.write_text("axial_m,angle_deg,relative_thickness\n0,0,0\n0,90,2\n")
    _, v = read_points_csv(f, "relative_thickness", positive="zero")
    assert list(v) == [0.0, 2.0]
    with pytest.raises(UserError, match=r"line 2, column relative_thickness: '0' must be > 0"):
        read_points_csv(f, "relative_thickness")
    f.write_text("axial_m,angle_deg,relative_thickness\n0,0,-0.5\n")
    with pytest.raises(UserError, match=r"'-0.5' must be >= 0"):
        read_points_csv(f, "relative_thickness", positive="zero")


def test_profile_zones_first_harmonic():
    th = np.arange(0, 360, 10.0)
    z = profile_zones(th, 1 + 0.2 * np.cos(np.radians(th - 123.0)))
    assert z.side_deg == pytest.approx(123.0, abs=1e-9) and z.contrast == pytest.approx(0.2)
    assert z.thickest_deg == 120.0 and z.thinnest_deg == 300.0


def test_bad_inputs_are_named():
    m = liner_mesh(R, L, 24)
    pts = ring_points()
    with pytest.raises(UserError, match=rf"shape \({len(m.faces)},\)"):
        relative_thickness(m, np.ones(10), pts, R)
    bad = np.ones(len(m.faces))
    bad[7] = -1.0
    with pytest.raises(UserError, match="face 7 has value -1.0"):
        relative_thickness(m, bad, pts, R)
    with pytest.raises(UserError, match="no wall contact"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ThicknessResolutionWarning)
            relative_thickness(m, np.zeros(len(m.faces)), pts, R)
    with pytest.raises(UserError, match="kernel_radius_m = -0.1"):
        relative_thickness(m, np.ones(len(m.faces)), pts, R, kernel_radius_m=-0.1)
    with pytest.raises(UserError, match="in metres"):  # a mesh in millimetres
        relative_thickness((m.vertices * 1000, m.faces), np.ones(len(m.faces)), pts, R)
    with pytest.raises(UserError, match="quantity = 'mass'"):
        thickness_tables(m, np.ones(len(m.faces)), quantity="mass")
