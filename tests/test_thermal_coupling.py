"""The cycle-long coupling (scenario/thermal.py): the simulated period's contact fractions rescaled
with the pool's mass, phi(f) = phi(1) f^beta, against the fuller treatment, DEM contact maps
measured at several pool masses (robomould.thermal.wall.ContactMap rows, linear in between).

Slow check (a small case, DEM of a 0.16 kg charge of 6 mm spheres in a liner of R 0.08 m, L 0.10 m
turning about its axis at 16 rpm for one revolution, at pool fractions 0.25, 0.5 and 1; 400 W heater,
2026-12-16 on a loaded 2-core machine): the fuller treatment exhausts the pool at 1190 s, the
approximation (beta 0.33) at 1125 s (-5.5 %); on the 240-point grid the thickness differs by 4.2 %
RMS in shape and 13 % in level (the fuller treatment puts more of the charge on the cylinder,
less on the domes); a second seed for the full-charge map moves the result by 0.4 %.
"""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from robomould.scenario.schema import Scenario
from robomould.scenario.thermal import ScaledContact, build_shell, contact_fraction, run_cycle
from robomould.thermal.wall import ContactMap

R, L, SEG = 0.08, 0.10, 24


def small_case(mass=0.16, **over):
    from robomould.scenario.build import mould_mesh
    sc = Scenario.load(overrides={"powder.mass_kg": mass, "thermal.zone_control": "power",
                                  "thermal.zone1_power_W": [400.0], "thermal.time_step_s": 5.0,
                                  "mould.liner_radius_m": R, "mould.liner_length_m": L, "mould.mesh_segments": SEG,
                                  **over})
    m = mould_mesh(sc)
    return sc, m, build_shell(sc, m.vertices, m.faces)


def rms_rel(a, b):
    return math.sqrt(np.mean((a - b) ** 2)) / math.sqrt(np.mean(b ** 2))


def test_the_rescaling_is_the_fuller_treatment_when_the_maps_scale_so():
    """Rows that follow phi(1) f^beta exactly, measured densely: the fuller treatment converges on
    the approximation (linear interpolation between rows: second order in the row spacing)."""
    sc, m, sh = small_case()
    phi = np.where(sh.centroid[:, 1] < 0, 0.7, 0.05)
    beta = sc.thermal.pool_contact_exponent
    approx = run_cycle(sc, sh, ScaledContact(phi, beta))
    errs, ex = [], []
    for k in (8, 16, 32):
        f = np.linspace(0, 1, k + 1)[1:]
        full = run_cycle(sc, sh, ContactMap(f, phi[None, :] * f[:, None] ** beta))
        errs.append(rms_rel(full.thickness_m(), approx.thickness_m()))
        ex.append(abs(full.exhausted_s - approx.exhausted_s))
    assert errs[0] / errs[1] > 3 and errs[1] / errs[2] > 3 and errs[-1] < 1e-4, errs  # ~ second order
    assert ex[-1] <= sc.thermal.time_step_s and ex[0] >= ex[-1], ex  # exhaustion to within a step
    # and a depletion-blind treatment (beta = 0: the contact never shrinks) is measurably off
    blind = run_cycle(sc, sh, ScaledContact(phi, 0.0))
    assert blind.exhausted_s < 0.95 * approx.exhausted_s


def dem_contact(m, mass, seed=1, rpm=16.0, duration=3.75):
    from robomould.dem.motion import WallTrajectory
    from robomould.dem.params import DemParams
    from robomould.dem.simulate import DemSim
    from robomould.dem.walls import MeshWall
    p = DemParams.from_material(radius=0.006).replace(gravity=(0.0, -9.81, 0.0))
    sim = DemSim(p, [MeshWall(m, name="mould")])
    sim.fill_and_settle(mass, seed, min_time=0.2)
    sim.reset_face_maps()
    om = 2 * math.pi * rpm / 60
    sim.advance(duration, WallTrajectory.constant_acceleration(sim.state.t, duration, (0, 0, 0), (1, 0, 0, 0),
                                                               (0, 0, 0), (0, 0, om)))
    return contact_fraction(sim.walls[0].face_contact_time, duration)


@pytest.mark.slow
def test_the_rescaled_period_against_dem_maps_at_several_pool_masses():
    from robomould.scenario.thickness import KernelMap, grid_points
    sc, m, sh = small_case()
    fr = np.array([0.25, 0.5, 1.0])
    rows = np.array([dem_contact(m, 0.16 * f) for f in fr])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        op = KernelMap(m, grid_points(L).wall_positions(R), 0.03)
    mm = lambda r: 1e3 * op.apply(r.thickness_m() * op.area)  # noqa: E731
    full = run_cycle(sc, sh, ContactMap(fr, rows))
    approx = run_cycle(sc, sh, ScaledContact(rows[-1], sc.thermal.pool_contact_exponent))
    F, X = mm(full), mm(approx)
    assert full.exhausted_s and approx.exhausted_s
    assert abs(approx.exhausted_s / full.exhausted_s - 1) < 0.10           # measured -5.5 %
    assert rms_rel(X / X.mean(), F / F.mean()) < 0.08                       # measured 4.2 %
    assert abs(X.mean() / F.mean() - 1) < 0.20                               # measured -13 %
    other = run_cycle(sc, sh, ContactMap(fr, np.vstack([rows[:2], dem_contact(m, 0.16, seed=2)[None]])))
    assert rms_rel(mm(other), F) < 0.02                                      # measured 0.4 %
