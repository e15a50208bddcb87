"""The thermal engine against analytic solutions and conservation (thermal/wall.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from robomould.thermal.errors import ThermalInputError
from robomould.thermal.wall import (HDPE, MATERIALS, ContactMap, Heating, Ledger, Polymer, Shell, ThermalState,
                                    biot_number, run, step)


def flat_shell(n=4, e=0.003, material="steel", charge=0.0, **kw) -> Shell:
    """n square faces of 1 dm^2 in a row, sharing edges (conduction between neighbours)."""
    mat = MATERIALS[material]
    edges = np.array([[i, i + 1] for i in range(n - 1)], int).reshape(-1, 2)
    G = np.full(len(edges), mat.k * e * 0.1 / 0.1)
    cen = np.column_stack([0.1 * np.arange(n), np.zeros(n), np.zeros(n)])
    return Shell(np.full(n, 0.01), cen, np.full(n, e), mat, edges, G, charge_kg=charge, **kw)


NO_CONTACT = ContactMap(np.array([1.0]), np.zeros((1, 4)))


@pytest.mark.parametrize("h", [20.0, 0.0])
def test_a_lumped_shell_under_constant_flux_follows_the_exponential_of_its_time_constant(h):
    """rho c e dT/dt = q - h (T - T_amb): T = T_amb + q/h + (T0 - T_amb - q/h) exp(-t/tau), tau = rho c e / h;
    without losses T = T0 + q t / (rho c e), which backward Euler reproduces exactly.  The internal air
    is a near-adiabatic node (tiny h_air) so the wall alone carries the heat."""
    sh = flat_shell(h_air=1e-12, air_capacity=1e12)
    q, T0, Ta = 5000.0, 293.15, 293.15
    C = float(sh.capacity[0])
    heat = Heating(4, flux=lambda t: np.full(4, q), loss=lambda t: np.full(4, h), ambient_K=Ta)
    t_end = 600.0

    def exact(t):
        if h == 0:
            return T0 + q * t / C
        tau = C / h
        return Ta + q / h + (T0 - Ta - q / h) * math.exp(-t / tau)

    errs = []
    for dt in (20.0, 10.0, 5.0):
        s, _ = run(sh, ThermalState.uniform(sh, T0), heat, NO_CONTACT, t_end, dt)
        errs.append(abs(s.T[0] - exact(t_end)))
        assert np.ptp(s.T) < 1e-9
    if h == 0:
        assert max(errs) < 1e-9 * exact(t_end)
    else:
        assert exact(t_end) - T0 > 10.0  # it really heated
        orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
        assert all(0.9 < o < 1.1 for o in orders), orders  # backward Euler: first order
        assert errs[-1] < 0.01 * (exact(t_end) - T0)


def test_at_steady_state_the_heater_power_leaves_through_the_losses_and_the_ledger_closes():
    sh = flat_shell(n=4)
    q = np.array([4000.0, 0.0, 0.0, 2000.0])  # uneven heating: conduction carries it along the shell
    heat = Heating(4, flux=lambda t: q, loss=lambda t: np.full(4, 15.0), ambient_K=300.0)
    led = Ledger()
    s0 = ThermalState.uniform(sh, 300.0)
    s, _ = run(sh, s0, heat, NO_CONTACT, 4.0e5, 200.0, ledger=led)
    power_in = float(q @ sh.area)
    power_out = float(15.0 * sh.area @ (s.T - 300.0))
    assert power_out == pytest.approx(power_in, rel=1e-8)
    assert s.T[0] > s.T[1] and s.T[3] > s.T[2]  # hot where heated
    assert led.heat_in - led.heat_out == pytest.approx(led.stored(sh, s) - led.stored(sh, s0), rel=1e-9)


def hot_wall_case(dt=1.0, t_end=60.0, T_wall=473.15, T_pool=300.0, **kw):
    """A wall so massive that it stays at T_wall while powder (phi = 1) deposits on it."""
    mat = MATERIALS["steel"]
    sh = Shell(np.array([0.01]), np.zeros((1, 3)), np.array([1e3]), mat, np.zeros((0, 2), int), np.zeros(0),
               charge_kg=1e3, **kw)
    s = ThermalState(np.array([T_wall]), T_pool, T_pool, np.zeros(1))
    return sh, s


def test_the_layer_grows_as_its_series_resistance_predicts():
    """Wall at T_w, pool at T_p: d delta/dt = (T_w - T_p) / ((delta / k + 1 / h) rho H) with H = c (T_m - T_p) + L,
    so delta^2 / (2 k) + delta / h = (T_w - T_p) t / (rho H): growth slows as the layer insulates."""
    sh, s0 = hot_wall_case(h_contact=200.0, air_capacity=1e9)
    p = HDPE
    full = ContactMap(np.array([1.0]), np.ones((1, 1)))
    T_w, T_p, t_end = float(s0.T[0]), s0.T_pool, 25.0
    H = p.c * (p.melt_K - T_p) + p.latent
    a, b, c = 1 / (2 * p.k), 1 / 200.0, -(T_w - T_p) * t_end / (p.rho_solid * H)
    exact = (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)
    errs = []
    for dt in (1.0, 0.5):
        s, _ = run(sh, s0, Heating(1), full, t_end, dt)
        errs.append(abs(s.thickness_m(sh)[0] - exact))
    delta = s.thickness_m(sh)[0]  # the layer's surface stayed tacky, so the law held all along
    assert T_w - (T_w - T_p) * (delta / p.k) / (delta / p.k + 1 / 200.0) > p.tack_K
    linear = (T_w - T_p) * t_end * 200.0 / (p.rho_solid * H)  # what an uninsulated layer would reach
    assert exact < 0.8 * linear  # the insulation matters in this case
    assert errs[-1] < 0.01 * exact and errs[0] / errs[1] > 1.7  # converges (first order) to the series law


def liner_shell(charge=2.0, **kw):
    from robomould.dem.geometry import liner_mesh
    m = liner_mesh(0.16, 0.8, 24)
    return Shell.from_mesh(m.vertices, m.faces, 0.003, MATERIALS["aluminium"], charge_kg=charge, **kw)


def test_uniform_wall_and_uniform_contact_give_a_uniform_layer_and_mass_is_conserved_at_every_step():
    sh = liner_shell()
    contact = ContactMap(np.array([1.0]), np.full((1, sh.n), 0.3))
    heat = Heating(sh.n, flux=lambda t: np.full(sh.n, 6000.0))
    s = ThermalState.uniform(sh, 420.0)  # already above tack: deposits from the start
    for _ in range(40):
        s = step(sh, s, heat, contact, 5.0)
        assert s.pool_kg(sh) + float(s.deposit @ sh.area) == pytest.approx(sh.charge_kg, abs=1e-12)
    th = s.thickness_m(sh)
    assert th.min() > 0 and np.ptp(th) < 1e-9 * th.mean()


@pytest.mark.parametrize("t_end", [120.0, 3000.0])  # the pool lasts / runs out
def test_pool_plus_deposit_equals_the_charge_to_round_off(t_end):
    sh = liner_shell(charge=0.5)
    phi = np.where(sh.centroid[:, 1] < 0, 0.6, 0.0)  # powder lies in the lower half
    contact = ContactMap(np.array([0.5, 1.0]), np.vstack([0.5 * phi, phi]))
    heat = Heating(sh.n, flux=lambda t: np.full(sh.n, 8000.0), loss=lambda t: np.full(sh.n, 5.0))
    led = Ledger()
    s0 = ThermalState.uniform(sh, 300.0)
    s, rec = run(sh, s0, heat, contact, t_end, 10.0, ledger=led)
    dep = float(s.deposit @ sh.area)
    assert s.pool_kg(sh) >= 0 and abs(s.pool_kg(sh) + dep - sh.charge_kg) < 1e-12
    assert np.all(rec["pool_kg"] >= 0) and np.all(np.diff(rec["pool_kg"]) <= 1e-15)
    if t_end > 1000:
        assert s.pool_kg(sh) < 1e-12  # exhausted, and exactly so
    else:
        assert 0 < dep < sh.charge_kg * 0.9 or dep == 0
    assert led.heat_in - led.heat_out == pytest.approx(led.stored(sh, s) - led.stored(sh, s0), rel=1e-9)


def zone_case(flux_a, flux_b, t_end=900.0):
    sh = liner_shell(charge=3.0)
    a = sh.centroid[:, 2] < 0  # two heater zones: the halves of the liner along its axis
    phi = np.where(sh.centroid[:, 1] < 0, 0.5, 0.0)
    contact = ContactMap(np.array([1.0]), phi[None, :])
    heat = Heating(sh.n, flux=lambda t: np.where(a, flux_a, flux_b), loss=lambda t: np.full(sh.n, 10.0))
    s, _ = run(sh, ThermalState.uniform(sh, 300.0), heat, contact, t_end, 10.0)
    th = s.thickness_m(sh)
    return th[a & (phi > 0)].mean(), th[~a & (phi > 0)].mean()


def test_a_hotter_zone_grows_a_thicker_wall_a_cooler_one_thinner_and_no_heat_no_wall():
    same_a, same_b = zone_case(9000.0, 9000.0)
    assert same_a == pytest.approx(same_b, rel=0.02) and same_a > 0
    hot_a, cold_b = zone_case(12000.0, 6000.0)
    assert hot_a > 1.2 * same_a and cold_b < 0.8 * same_b
    assert zone_case(0.0, 0.0) == (0.0, 0.0)


def test_biot_number_of_the_default_walls_is_small():
    sh = liner_shell()
    assert biot_number(sh, 100.0) < 0.01
    assert biot_number(flat_shell(e=0.003), 100.0) < 0.01


@pytest.mark.parametrize("make, match", [
    (lambda: Polymer(403.15, 383.15, 950, 2300, 2e5, 0.4), "tack temperature 403.15 K is above the melting"),
    (lambda: Polymer(-5.0, 383.15, 950, 2300, 2e5, 0.4), "above absolute zero"),
    (lambda: ThermalState.uniform(flat_shell(), -10.0), "above absolute zero"),
    (lambda: Heating(4, ambient_K=0.0), "above absolute zero"),
    (lambda: ContactMap(np.array([1.0, 0.5]), np.zeros((2, 4))), "must increase"),
    (lambda: ContactMap(np.array([1.0]), np.full((1, 4), 1.5)), r"in \[0, 1\]"),
    (lambda: flat_shell(e=0.0), "wall thickness > 0"),
])
def test_bad_thermal_input_is_refused_by_name(make, match):
    with pytest.raises(ThermalInputError, match=match):
        make()


def test_heater_zones_spread_their_power_and_refuse_overlaps_empty_zones_and_bad_schedules():
    from robomould.thermal.zones import Schedule, Zone, zone_flux
    sh = liner_shell()
    left = Zone("left", Schedule(np.array([0.0, 600.0]), np.array([0.0, 3000.0])), axial_m=(-1.0, 0.0))
    right = Zone("right", Schedule.constant(1500.0), axial_m=(0.0 + 1e-9, 1.0))
    flux = zone_flux([left, right], sh.centroid, sh.area)
    assert float(flux(300.0) @ sh.area) == pytest.approx(1500.0 + 1500.0, rel=1e-12)  # power is conserved
    top = Zone("top", Schedule.constant(100.0), angle_deg=(300.0, 60.0))  # wraps through 0 deg
    sel = top.covers(sh.centroid)
    ang = np.degrees(np.arctan2(sh.centroid[:, 1], sh.centroid[:, 0]))
    assert sel.any() and np.all(np.abs(ang[sel]) <= 60.0) and not np.any(sel[np.abs(ang) > 61.0])
    with pytest.raises(ThermalInputError, match="zones 'left' and 'all' overlap"):
        zone_flux([left, Zone("all", Schedule.constant(1.0), axial_m=(-2.0, 2.0))], sh.centroid, sh.area)
    with pytest.raises(ThermalInputError, match="zone 'far' covers no face"):
        zone_flux([Zone("far", Schedule.constant(1.0), axial_m=(5.0, 6.0))], sh.centroid, sh.area)
    with pytest.raises(ThermalInputError, match="times out of order at point 3"):
        Schedule(np.array([0.0, 60.0, 30.0]), np.array([1.0, 2.0, 3.0]), "zone left power")


def test_the_block_eliminated_solve_is_the_direct_solve_of_the_whole_system():
    """thermal.wall._solve eliminates the air and pool nodes around one factorisation of the faces'
    matrix; the direct sparse solve of the assembled (n + 2) system (the slow reference, written
    from the module docstring) gives the same temperatures, with and without a pool, on a curved
    mesh with partial contact and an uneven heater."""
    from scipy.sparse import coo_matrix, diags
    from scipy.sparse.linalg import spsolve

    from robomould.thermal.wall import _solve
    sh = liner_shell(charge=0.5)
    rng = np.random.default_rng(4)
    phi = rng.uniform(0.0, 0.8, sh.n) * (sh.centroid[:, 1] < 0)
    q = rng.uniform(2000.0, 9000.0, sh.n)
    heat = Heating(sh.n, flux=lambda t: q, loss=lambda t: np.full(sh.n, 5.0))
    dt = 7.0
    for deposit in (np.zeros(sh.n), np.full(sh.n, 0.5 / sh.area.sum())):  # a pool, then none (all deposited)
        s = ThermalState(rng.uniform(380.0, 460.0, sh.n), 350.0, 330.0, deposit.copy())
        T, T_air, T_pool, Uc, dep, _, _ = _solve(sh, s, heat, phi, dt)
        p, n, A, C = sh.polymer, sh.n, sh.area, sh.capacity
        delta = s.deposit / p.rho_solid
        Ua = 1.0 / (delta / p.k + 1.0 / sh.h_air)
        pool_c = max(s.pool_kg(sh), 0.0) * p.c
        cp = A * phi * Uc if pool_c > 0 else np.zeros(n)
        ca = A * (1 - phi) * Ua
        cpp = np.where(dep, 0.0, cp)
        i, j, G = sh.edges[:, 0], sh.edges[:, 1], sh.conductance
        hl, To = np.full(n, 5.0), float(heat.oven(s.t + dt))
        diag = A * C / dt + A * (heat.h_out + hl) + ca + cp + np.bincount(i, G, n) + np.bincount(j, G, n)
        rows = [i, j, np.arange(n), np.full(n, n), np.arange(n), np.full(n, n + 1)]
        cols = [j, i, np.full(n, n), np.arange(n), np.full(n, n + 1), np.arange(n)]
        vals = [-G, -G, -ca, -ca, -cp, -cpp]
        d = np.concatenate([diag, [sh.air_capacity / dt + ca.sum(), pool_c / dt + cpp.sum() if pool_c > 0 else 1.0]])
        M = (coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n + 2, n + 2))
             + diags(d)).tocsc()
        b = np.concatenate([A * C / dt * s.T + A * q + A * heat.h_out * To + A * hl * heat.ambient_K,
                            [sh.air_capacity / dt * s.T_air, pool_c / dt * s.T_pool if pool_c > 0 else s.T_pool]])
        ref = spsolve(M, b)
        assert np.max(np.abs(ref[:n] - T)) < 1e-9 * np.max(np.abs(ref[:n]))
        assert T_air == pytest.approx(ref[n], rel=1e-12) and T_pool == pytest.approx(ref[n + 1], rel=1e-12)
        assert (T_pool == s.T_pool) == (pool_c == 0)  # no pool: its node keeps its temperature


def test_the_step_the_pool_runs_out_in_leaves_it_empty_whatever_the_shorter_parts_rate():
    """A pool that runs out inside a step is empty (ThermalState.pool_empty) at the end of that very
    step, for step sizes around the exhaustion moment -- not left with a remainder that later steps,
    under a contact that shrinks with the pool, deposit slowly (the cycle's end then hung on it)."""
    sh = liner_shell(charge=0.05)
    phi = np.where(sh.centroid[:, 1] < 0, 0.6, 0.0)
    contact = ContactMap(np.array([0.01, 1.0]), np.vstack([0.01 * phi, phi]))  # contact shrinks with the pool
    heat = Heating(sh.n, flux=lambda t: np.full(sh.n, 8000.0))
    for dt in (3.0, 7.0, 13.0):
        s = ThermalState.uniform(sh, 440.0)
        nearly = 0  # steps that end with a little powder left (below 0.1 % of the charge)
        while not s.pool_empty(sh):
            s = step(sh, s, heat, contact, dt)
            assert s.t < 3000.0, "the pool never ran out"
            if not s.pool_empty(sh) and s.pool_kg(sh) < 1e-3 * sh.charge_kg:
                nearly += 1
        assert nearly <= 1, f"dt = {dt} s: {nearly} steps ended with a remainder before the pool was empty"
        assert abs(s.pool_kg(sh) + float(s.deposit @ sh.area) - sh.charge_kg) < 1e-15
