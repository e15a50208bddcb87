"""The [thermal] scenario section and its builder (scenario/thermal.py): bad input named by key,
the cycle driven by the scenario's heaters, and the run's thermal outputs (master/job/thermal.py)."""
from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from robomould.scenario.schema import Scenario, ScenarioError
from robomould.scenario.thermal import (C_TO_K, ScaledContact, build_shell, contact_fraction, run_cycle,
                                        thermal_preflight)

COARSE = {"mould.mesh_segments": 16}


def liner(over=None):
    from robomould.scenario.build import mould_mesh
    sc = Scenario.load(overrides={**COARSE, **(over or {})})
    m = mould_mesh(sc)
    return sc, m, build_shell(sc, m.vertices, m.faces)


@pytest.mark.parametrize("over, words", [
    ({"thermal.tack_degC": 140.0}, ["thermal.tack_degC = 140.0", "thermal.melt_degC = 130.0"]),
    ({"thermal.schedule_times_s": [0, 600, 300], "thermal.fan_level": [0, 0.5, 1]},
     ["thermal.schedule_times_s", "out of order at point 3"]),
    ({"thermal.initial_degC": -280.0}, ["thermal.initial_degC = -280.0", "(-273.15"]),
    ({"thermal.zone1_setpoint_degC": [250.0, -300.0], "thermal.schedule_times_s": [0, 60]},
     ["thermal.zone1_setpoint_degC", "-300", "(-273.15"]),
    ({"thermal.zone1_setpoint_degC": [250.0, 260.0]}, ["thermal.zone1_setpoint_degC", "2 values for the 1 times"]),
    ({"thermal.oven_h_W_m2K": 25.0}, ["thermal.oven_h_W_m2K", "no effect", "thermal.heating = 'oven'"]),
    ({"thermal.enabled": False, "thermal.tack_degC": 100.0}, ["thermal.tack_degC", "thermal.enabled = false"]),
    ({"thermal.zone_control": "power"}, ["at least one heater zone", "thermal.zone1_power_W"]),
    ({"thermal.zone2_axial_m": [0.0, 0.3]}, ["thermal.zone2_axial_m", "no schedule"]),
    ({"thermal.zone1_axial_m": [0.3, 0.1]}, ["thermal.zone1_axial_m", "z0 < z1"]),
    ({"thermal.map_times_s": [60.0, 30.0]}, ["thermal.map_times_s", "out of order"]),
])
def test_bad_thermal_keys_are_refused_naming_the_key(over, words):
    with pytest.raises(ScenarioError) as e:
        Scenario.load(overrides=over)
    msg = str(e.value)
    assert "\n" not in msg and all(w in msg for w in words), msg


@pytest.mark.parametrize("over, words", [
    ({"thermal.zone1_axial_m": [-0.5, 0.05], "thermal.zone2_setpoint_degC": [240.0],
      "thermal.zone2_axial_m": [0.0, 0.5]}, ["'thermal.zone1' and 'thermal.zone2' overlap"]),
    ({"thermal.zone1_axial_m": [5.0, 6.0]}, ["'thermal.zone1' covers no face", "thermal.zone<k>_axial_m"]),
    ({"thermal.zone_gain_W_K": 2000.0}, ["thermal.zone_gain_W_K = 2000.0", "thermal.time_step_s", "oscillate"]),
    ({"thermal.wall_thickness_m": 0.05, "thermal.wall_material": "steel", "thermal.h_contact_W_m2K": 500.0},
     ["thermal.wall_thickness_m", "Biot"]),
])
def test_zones_against_the_mesh_are_checked_before_any_step(over, words):
    from robomould.scenario.build import preflight
    sc = Scenario.load(overrides={**COARSE, **over})
    with pytest.raises(ScenarioError) as e:
        preflight(sc)
    assert all(w in str(e.value) for w in words), str(e.value)


def lower_half_contact(shell, value=0.5):
    return np.where(shell.centroid[:, 1] < 0, value, 0.0)


def two_zone(p_a, p_b, end=1500.0):
    over = {"thermal.zone_control": "power", "thermal.zone1_axial_m": [-1.0, 0.0], "thermal.zone1_power_W": [p_a],
            "thermal.zone2_axial_m": [0.0, 1.0], "thermal.zone2_power_W": [p_b], "thermal.cycle_end_s": end,
            "powder.mass_kg": 3.0}
    sc, m, sh = liner(over)
    phi = lower_half_contact(sh)
    r = run_cycle(sc, sh, ScaledContact(phi, sc.thermal.pool_contact_exponent))
    th = r.thickness_m()
    # strictly inside each zone (away from the boundary, where conduction mixes them)
    a, b = (sh.centroid[:, 2] < -0.1) & (phi > 0), (sh.centroid[:, 2] > 0.1) & (phi > 0)
    return r, th[a].mean(), th[b].mean()


def test_scenario_zones_hotter_thicker_cooler_thinner_unheated_nothing():
    r, a, b = two_zone(3000.0, 3000.0)
    assert a > 0 and abs(a - b) < 0.02 * a  # symmetric zones, symmetric layer
    _, a2, b2 = two_zone(4000.0, 3000.0)
    assert a2 > 1.05 * a and b2 < 1.05 * b  # zone 1 hotter: its half thicker
    _, a3, b3 = two_zone(2000.0, 3000.0)
    assert a3 < 0.95 * a
    r0, a0, b0 = two_zone(0.0, 0.0)
    assert a0 == 0 and b0 == 0 and r0.deposited_fraction[-1] == 0.0
    assert r0.T_air.max() == pytest.approx(293.15, abs=1e-9)  # nothing heats it: stays at the ambient


def test_pool_plus_deposit_equals_the_charge_at_every_output_time_short_and_auto_cycles():
    for end in (240.0, "auto"):
        sc, m, sh = liner({"thermal.cycle_end_s": end, "powder.mass_kg": 2.0, "thermal.time_step_s": 20.0})
        r = run_cycle(sc, sh, ScaledContact(lower_half_contact(sh, 0.8), sc.thermal.pool_contact_exponent))
        dep = r.deposit_map @ sh.area
        pool_at_maps = np.interp(r.map_time, r.time, r.pool_kg)
        assert np.all(np.abs(pool_at_maps + dep - 2.0) < 1e-12)
        assert np.all(np.abs(r.pool_kg + r.deposited_fraction * 2.0 - 2.0) < 1e-12)
        assert r.final.pool_kg(sh) + float(r.final.deposit @ sh.area) == pytest.approx(2.0, abs=1e-12)
        if end == "auto":
            assert r.exhausted_s is not None and r.cycle_s == r.exhausted_s and r.final.pool_kg(sh) < 1e-12
            assert r.map_time[-1] == r.cycle_s and len(r.map_time) == 6
        else:
            assert r.exhausted_s is None and 0 < r.deposited_fraction[-1] < 1 and r.cycle_s == 240.0


def test_setpoint_control_holds_the_zone_near_its_setpoint():
    """Proportional control: at steady state the zone's losses P = gain (T_set - T) leave an offset
    P / gain; the run must sit at it."""
    sc, m, sh = liner({"thermal.zone1_setpoint_degC": [150.0], "thermal.cycle_end_s": 6000.0,
                       "thermal.tack_degC": 129.0, "thermal.melt_degC": 130.0, "thermal.h_air_W_m2K": 1.0,
                       "thermal.time_step_s": 20.0})
    none = ScaledContact(np.zeros(sh.n))
    r = run_cycle(sc, sh, none)
    T, P = r.zone_T[-1, 0], r.zone_power[-1, 0]
    assert 0 < P < sc.thermal.zone_max_power_W  # not saturated
    assert T == pytest.approx(150.0 + C_TO_K - P / sc.thermal.zone_gain_W_K, abs=0.05)
    assert abs(T - C_TO_K - 150.0) < 10.0


def test_contact_fraction_is_the_pressed_share_of_the_period():
    phi = contact_fraction([0.0, 1.5, 3.0, 4.0], 3.0)
    assert phi.tolist() == [0.0, 0.5, 1.0, 1.0]
    s = ScaledContact(np.array([0.4]), 0.5)
    assert s.at(0.25)[0] == pytest.approx(0.2) and s.at(0.0)[0] == 0.0 and s.at(1.0)[0] == 0.4


def test_thermal_outputs_write_documented_datasets_timing_line_and_mm(tmp_path):
    from robomould.master.job.thermal import DATASETS, mm_columns, thermal_outputs, thermal_pictures
    from robomould.scenario.thickness import thickness_tables
    sc, m, sh = liner({"powder.mass_kg": 1.0, "thermal.time_step_s": 20.0})
    uniform_ct = np.full(sh.n, 0.6) * 30.0  # every face pressed 60 % of a 30 s period
    with h5py.File(tmp_path / "results.h5", "w"):
        pass
    (tmp_path / "timing.json").write_text(json.dumps({"wall_s": 100.0}))
    cyc = thermal_outputs(sc, tmp_path, (m.vertices, m.faces), uniform_ct, 30.0)
    with h5py.File(tmp_path / "results.h5", "r") as f:
        g = f["thermal"]
        for name, (unit, shape, frame, _) in DATASETS.items():
            assert g[name].attrs["unit"] == unit and g[name].attrs["shape"] == shape and g[name].attrs["frame"] == frame
        assert g["wall_temperature_map"].shape == (6, sh.n) and g["zone_temperature"].attrs["zones"] == "thermal.zone1"
        assert g.attrs["exhausted_s"] == cyc.exhausted_s > 0
    t = json.loads((tmp_path / "timing.json").read_text())
    assert t["thermal"]["thermal_s"] == cyc.wall_s and t["thermal"]["fraction_of_main_job"] == cyc.wall_s / 100.0
    # the whole charge on the wall: the area-mean layer is charge / (rho A) (mass balance, in mm)
    mean_face_mm = 1e3 * float(cyc.thickness_m() @ sh.area) / sh.area.sum()
    assert mean_face_mm == pytest.approx(1e3 * 1.0 / (sc.powder.density_kg_m3 * sh.area.sum()), rel=1e-9)
    tables = thickness_tables((m.vertices, m.faces), face_impulse=uniform_ct, radius_m=0.16, length_m=0.8)
    mm = mm_columns(cyc, (m.vertices, m.faces), tables, 0.16)
    g_mm = mm["grid"]["thickness_mm"]
    assert g_mm.shape == (240,) and np.all(g_mm > 0)
    # uniform contact, one zone: the cylinder's layer is near the mean (the domes differ a little)
    assert np.ptp(g_mm) < 0.25 * g_mm.mean()
    # and the grid shows the cylinder faces' own layer (the kernel averages mm, it does not scale them)
    cyl = np.abs(sh.centroid[:, 2]) < 0.3
    face_mm = 1e3 * float(cyc.thickness_m()[cyl] @ sh.area[cyl]) / sh.area[cyl].sum()
    assert g_mm.mean() == pytest.approx(face_mm, rel=0.05)
    thermal_pictures(sc, tmp_path, cyc, (m.vertices, m.faces), tables["grid"][0], g_mm)
    for png in ("thickness_mm_heatmap.png", "wall_temperature_maps.png", "layer_buildup.png",
                "temperature_traces.png"):
        assert (tmp_path / png).stat().st_size > 1000


def test_disabled_thermal_model_writes_nothing(tmp_path):
    from robomould.master.job.thermal import thermal_outputs
    sc = Scenario.load(overrides={"thermal.enabled": False})
    assert thermal_outputs(sc, tmp_path, None, None, 1.0) is None
    assert not any(tmp_path.iterdir())
    thermal_preflight(sc)  # nothing to check


@pytest.mark.parametrize("fan", [0.0, 1.0])
def test_oven_and_fans_reach_the_steady_state_of_their_coefficients(fan):
    """No powder contact, oven air T_o through h_o, loss and fans h_l + fan h_f to the ambient T_a:
    the steady wall is (h_o T_o + (h_l + fan h_f) T_a) / (h_o + h_l + fan h_f) (air in equilibrium)."""
    over = {"thermal.heating": "oven", "thermal.oven_air_degC": [300.0], "thermal.oven_h_W_m2K": 20.0,
            "thermal.fan_level": [fan], "thermal.cycle_end_s": 20000.0, "thermal.time_step_s": 200.0}
    sc, m, sh = liner(over)
    r = run_cycle(sc, sh, ScaledContact(np.zeros(sh.n)))
    h_o, h_l = 20.0, sc.thermal.loss_h_W_m2K + fan * sc.thermal.fan_h_W_m2K
    T_ss = (h_o * (300.0 + C_TO_K) + h_l * (20.0 + C_TO_K)) / (h_o + h_l)
    assert r.final.T == pytest.approx(np.full(sh.n, T_ss), abs=0.05)
    assert r.T_air[-1] == pytest.approx(T_ss, abs=0.05) and r.zone_T.shape == (len(r.time), 0)


def test_run_scenario_refuses_bad_zones_before_any_fmu_is_built(tmp_path):
    from robomould.master.job.run import run_scenario
    sc = Scenario.load(overrides={**COARSE, "thermal.zone1_axial_m": [5.0, 6.0]})
    with pytest.raises(ScenarioError, match="covers no face"):
        run_scenario(sc, tmp_path / "run", progress=False, fmu_dir=tmp_path / "fmus")
    assert not (tmp_path / "run").exists() and not (tmp_path / "fmus").exists()
