"""The directly coupled run (a contact source stepped with the thermal model, fed the pool) against
the cheap approximation of the main job (one period's mean contact, rescaled by f^beta), on a
shortened cycle.

CI: a bed of known geometry stands in for the DEM -- the small liner turning about its axis under a
bed segment at the bottom whose half-angle follows the pool as theta = theta_1 f^(1/3) (the
geometric law behind beta = 0.33).  Its period mean is then exactly the approximation's input, so
the two treatments differ only by what the approximation averages away (the bed's passage over a
face within a turn): they agree when a turn is short against the wall's time constant and part as
the turn grows; cut the pool feedback and the directly coupled cycle is plainly off.

Slow: the DEM itself through the cycle (robomould.scenario.thermal.DemContact, particles taken
out as they deposit; bench/thermal_direct_coupling.py, figures in docs/thermal.md).
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from robomould.scenario.thermal import ScaledContact, build_shell, run_cycle

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench.thermal_direct_coupling import L, compare, scenario  # noqa: E402

THETA1 = 0.9  # rad: half-angle of the full charge's bed


class RotatingBed:
    """Live contact of a bed segment at the bottom (world -y) of the liner turning at ``rpm`` about
    z_M: a cylinder face is wetted while its centroid's angle in the world lies within theta of
    the bottom; theta = THETA1 (pool fraction)^(1/3), read from the state the cycle passes
    (``feedback``) or held at THETA1.  A step's phi_f is its wetted share of the step, exact."""

    def __init__(self, shell, rpm, feedback=True):
        c = shell.centroid
        self.angle = np.arctan2(c[:, 1], c[:, 0]) + 0.5 * math.pi  # from the bottom at t = 0
        self.cyl = np.abs(c[:, 2]) < 0.5 * L
        self.om = 2 * math.pi * rpm / 60
        self.shell, self.feedback = shell, feedback
        self.phi = np.zeros(shell.n)

    def share(self, t0, t1, theta):
        """Share of (t0, t1) with the face's angle from the bottom within [-theta, theta] (mod 2 pi)."""
        a0, a1 = self.angle + self.om * t0, self.angle + self.om * t1
        k = np.arange(math.floor((a0.min() - theta) / (2 * math.pi)), math.ceil((a1.max() + theta) / (2 * math.pi)) + 1)
        lo, hi = 2 * math.pi * k[None, :] - theta, 2 * math.pi * k[None, :] + theta
        wet = np.clip(np.minimum(a1[:, None], hi) - np.maximum(a0[:, None], lo), 0.0, None).sum(axis=1)
        return np.where(self.cyl, wet / (a1 - a0), 0.0)

    def at(self, fraction):
        return self.phi if fraction > 0 else np.zeros_like(self.phi)

    def advance(self, t0, t1, state):
        f = max(state.pool_kg(self.shell), 0.0) / self.shell.charge_kg if self.feedback else 1.0
        self.phi = self.share(t0, t1, THETA1 * f ** (1 / 3))


def cycles(rpm, feedback=True):
    from robomould.scenario.build import mould_mesh
    sc = scenario(**{"mould.mesh_segments": 12, "thermal.time_step_s": 2.0})
    m = mould_mesh(sc)
    sh = build_shell(sc, m.vertices, m.faces)
    bed = RotatingBed(sh, rpm, feedback)
    phi1 = bed.share(0.0, 60.0 / rpm, THETA1)  # the period mean with the full charge: theta / pi
    approx = run_cycle(sc, sh, ScaledContact(phi1, 1 / 3))
    direct = run_cycle(sc, sh, bed)
    return sh, approx, direct


def diff(sh, a, d):
    cyl = np.abs(sh.centroid[:, 2]) < 0.5 * L
    x, y = a.thickness_m()[cyl], d.thickness_m()[cyl]
    return abs(a.exhausted_s / d.exhausted_s - 1), float(np.sqrt(np.mean((x / x.mean() - y / y.mean()) ** 2)))


def test_direct_coupling_agrees_with_the_approximation_when_a_turn_is_short_and_parts_as_it_grows():
    sh, a, d = cycles(rpm=100.0)           # a turn of 0.6 s (a thermal step is 2 s): the wall sees the mean
    assert a.exhausted_s and d.exhausted_s
    fast = diff(sh, a, d)
    assert fast[0] < 0.01 and fast[1] < 0.01, fast
    # pool + deposit = charge in the directly coupled run too
    assert abs(d.pool_kg[-1] + float(d.final.deposit @ sh.area) - sh.charge_kg) < 1e-12 * sh.charge_kg
    sh, a, d = cycles(rpm=3.0)             # a turn of 20 s, longer than the wall's time constant
    slow = diff(sh, a, d)
    assert slow[1] > fast[1], (fast, slow)


def test_without_the_pool_fed_back_the_directly_coupled_cycle_is_off():
    sh, a, d = cycles(rpm=100.0, feedback=False)
    assert d.exhausted_s < 0.95 * a.exhausted_s, (d.exhausted_s, a.exhausted_s)


@pytest.mark.slow
def test_the_dem_run_through_the_cycle_against_the_approximation():
    """The DEM stepped with the cycle against the rescaled full-charge map (measured 2026-12-16,
    docs/validation/thermal_studies.md section 2, two seeds within 0.5 %): mass taken out of the
    DEM equals the deposit to half a sphere; the first half of the charge deposits at the same time
    (t50 within 2 % measured), the maps' shapes agree (5 % RMS measured); late in the cycle the
    rescaling f^(1/3) over-estimates the contact of a nearly empty DEM bed, so the approximation
    reaches 90 % deposited earlier (30 % measured) -- the bias the record states."""
    r = compare(seed=1)
    assert abs(r["removed_minus_deposit_kg"]) <= 0.5 * r["particle_kg"] + 1e-12
    assert abs(r["t50_approx_s"] / r["t50_direct_s"] - 1) < 0.05, r
    assert r["shape_rms"] < 0.10, r
    assert r["t90_approx_s"] < r["t90_direct_s"], r
