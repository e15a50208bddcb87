"""The coarse-graining rule (scenario/thermal.py: face_coverage, coverage_corrected;
thermal.contact_coverage_kappa): the DEM counts a face as touched while any sphere presses on it,
so on faces comparable to a sphere's footprint the contact fraction undercounts the bed by the
Poisson coverage 1 - exp(-kappa A_f / (pi r^2)); divided by it, the contact no longer depends on
the sphere size (bench/thermal_coarse_graining.py, docs/thermal.md)."""
from __future__ import annotations

import math

import h5py
import numpy as np
import pytest

from robomould.scenario.schema import Scenario
from robomould.scenario.thermal import COVERAGE_KAPPA, build_shell, coverage_corrected, face_coverage


def test_face_coverage_is_one_on_large_faces_and_the_footprint_count_on_small_ones():
    r = 0.005
    big, small = 1e3 * math.pi * r * r, 1e-3 * math.pi * r * r
    assert face_coverage(big, r) == pytest.approx(1.0, abs=1e-12)
    assert face_coverage(small, r) == pytest.approx(COVERAGE_KAPPA * 1e-3, rel=1e-3)
    a = np.linspace(1e-6, 1e-3, 50)
    assert np.all(np.diff(face_coverage(a, r)) > 0)
    assert np.all(np.diff([float(face_coverage(a[10], x)) for x in np.linspace(1e-3, 2e-2, 9)]) < 0)


def synthetic_phi(area, under, r, kappa, share=0.4, n_slices=1000, seed=0):
    """A bed that covers the faces ``under`` for ``share`` of the instants (at random), with
    Poisson(kappa A_f / (pi r^2)) sphere contacts on a covered face per instant: the share of
    instants a face has one or more."""
    rng = np.random.default_rng(seed)
    lam = kappa * area / (math.pi * r * r)
    covered = rng.random((n_slices, area.size)) < share
    hits = covered & (rng.poisson(lam[None, :], size=(n_slices, area.size)) > 0)
    return np.where(under, hits.mean(axis=0), 0.0)


def test_the_rule_takes_the_sphere_size_out_of_a_poisson_contact_map():
    from robomould.scenario.build import mould_mesh
    sc = Scenario.load()  # the default liner: faces of ~215 mm^2, 0.7 to 2.7 footprints of 10 to 5 mm spheres
    m = mould_mesh(sc)
    area = build_shell(sc, m.vertices, m.faces).area
    under = m.triangles_center[:, 1] < -0.05          # the bed's footprint, covered 40 % of the time
    raw, ruled = [], []
    for r in (0.010, 0.007, 0.005):
        phi = synthetic_phi(area, under, r, COVERAGE_KAPPA)
        raw.append(float(phi[under] @ area[under] / area[under].sum()))
        ruled.append(float(coverage_corrected(phi, area, r)[under] @ area[under] / area[under].sum()))
    assert raw[2] > 1.3 * raw[0], raw                  # the counted contact grows as the spheres shrink
    assert max(abs(x / 0.4 - 1.0) for x in ruled) < 0.03, ruled  # the rule recovers the bed's cover


def test_the_main_job_applies_the_rule_when_kappa_is_given(tmp_path):
    from robomould.master.job.thermal import thermal_outputs
    from robomould.scenario.build import mould_mesh
    over = {"mould.mesh_segments": 16, "powder.mass_kg": 1.0, "thermal.time_step_s": 20.0, "thermal.cycle_end_s": 40.0,
            "thermal.contact_coverage_kappa": 0.5}
    sc = Scenario.load(overrides=over)
    m = mould_mesh(sc)
    ct = np.where(m.triangles_center[:, 1] < 0, 6.0, 0.0)  # pressed 6 s of a 30 s period
    with h5py.File(tmp_path / "results.h5", "w"):
        pass
    thermal_outputs(sc, tmp_path, (m.vertices, m.faces), ct, 30.0)
    with h5py.File(tmp_path / "results.h5", "r") as f:
        stored = f["thermal/contact_fraction"][()]
    area = build_shell(sc, m.vertices, m.faces).area
    assert np.allclose(stored, coverage_corrected(ct / 30.0, area, sc.powder.particle_radius_m, 0.5), rtol=1e-12)
    assert stored.max() > 0.2  # (the raw 0.2 raised by the rule)


@pytest.mark.slow
def test_dem_contact_maps_at_two_sphere_radii_agree_after_the_rule():
    """The small liner turning about its axis for one revolution with 0.16 kg of 8 mm and of 5 mm
    spheres (82 and 334): the counted contact differs, the ruled one much less."""
    from tests.test_thermal_coupling import small_case
    from robomould.dem.motion import WallTrajectory
    from robomould.dem.params import DemParams
    from robomould.dem.simulate import DemSim
    from robomould.dem.walls import MeshWall
    from robomould.scenario.thermal import contact_fraction
    sc, m, sh = small_case()
    means = {}
    for r in (0.008, 0.005):
        p = DemParams.from_material(radius=r).replace(gravity=(0.0, -9.81, 0.0))
        sim = DemSim(p, [MeshWall(m, name="mould")])
        sim.fill_and_settle(0.16, 1, min_time=0.2)
        sim.reset_face_maps()
        om, T = 2 * math.pi * 16 / 60, 3.75
        sim.advance(T, WallTrajectory.constant_acceleration(sim.state.t, T, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0),
                                                            (0, 0, om)))
        phi = contact_fraction(sim.walls[0].face_contact_time, T)
        means[r] = (float(phi @ sh.area), float(coverage_corrected(phi, sh.area, r) @ sh.area))
    raw_ratio = means[0.005][0] / means[0.008][0]
    rule_ratio = means[0.005][1] / means[0.008][1]
    assert raw_ratio > 1.25 and abs(rule_ratio - 1) < 0.5 * (raw_ratio - 1), means
