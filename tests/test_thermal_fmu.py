"""MouldThermal FMU (fmus/mould_thermal.py) and the external PI controller example
(examples/zone_pi_controller.py): the heater loop closed through FMI, in fmpy and in the
thermal cycle of ``robomould run`` (scenario key thermal.controller_fmu)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from robomould.scenario.schema import Scenario

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SET_C = 150.0
PLANT = (f"[mould]\nmesh_segments = 16\n[thermal]\nzone1_setpoint_degC = [{SET_C}]\ntime_step_s = 20.0\n"
         "cycle_end_s = 4000.0\nh_air_W_m2K = 1.0\n")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    from robomould.fmus.build import build_fmu
    sys.path.insert(0, str(EXAMPLES))
    import zone_pi_controller
    d = tmp_path_factory.mktemp("thermal_fmus")
    scen = d / "plant.toml"
    scen.write_text(PLANT)
    return build_fmu("robomould.fmus.mould_thermal:MouldThermal", d), zone_pi_controller.build(d), scen


def test_pi_controller_fmu_holds_the_mould_thermal_fmu_zone_at_its_setpoint(fmus):
    """Plant and controller FMUs in one loop (60 s steps): the integral action removes the offset
    a proportional law leaves (P / kp), and the power settles below saturation."""
    from robomould.master.cosim.slave import FMUSlave
    plant_fmu, pi_fmu, scen = fmus
    plant = FMUSlave(plant_fmu, "plant")
    plant.enter_init(0.0, {"scenario.file": str(scen)})
    plant.exit_init()
    pi = FMUSlave(pi_fmu, "pi")
    pi.enter_init(0.0, {"kp": 100.0, "ti": 600.0})
    pi.exit_init()
    sp = SET_C + 273.15
    T = plant.get(["zone1.temperature"])[0]
    assert T == pytest.approx(293.15)
    h, trace = 60.0, []
    for k in range(80):
        t = k * h
        pi.set(["zone1.setpoint", "zone1.temperature"], [sp, T])
        pi.do_step(t, h)
        P = pi.get(["zone1.power"])[0]
        plant.set(["zone1.power", "fan.level"], [P, 0.0])
        plant.do_step(t, h)
        T = plant.get(["zone1.temperature"])[0]
        trace.append((T, P))
    T_end, P_end = trace[-1]
    assert abs(T_end - sp) < 0.5, T_end - sp
    assert 0 < P_end < 8000.0
    assert max(x for x, _ in trace) < sp + 15.0  # a bounded overshoot
    # the offset a proportional law alone would leave at this power is far larger
    assert P_end / 100.0 > 5.0
    # a power into a zone the scenario does not define is refused (discard), the state kept
    plant.set(["zone2.power"], [100.0])
    with pytest.raises(Exception, match="zone2.power"):
        plant.do_step(80 * h, h)
    plant.terminate()
    pi.terminate()


def test_robomould_run_cycle_uses_an_external_controller_fmu_named_in_the_scenario(fmus, tmp_path):
    from robomould.master.job.thermal import FmuController
    from robomould.scenario.build import mould_mesh
    from robomould.scenario.thermal import C_TO_K, ScaledContact, build_shell, run_cycle
    _, pi_fmu, scen = fmus
    sc = Scenario.load(scen, overrides={"thermal.controller_fmu": str(pi_fmu)})
    m = mould_mesh(sc)
    sh = build_shell(sc, m.vertices, m.faces)
    none = ScaledContact(np.zeros(sh.n))
    ctrl = FmuController(sc.thermal.controller_fmu, sc)
    r = run_cycle(sc, sh, none, control=ctrl)
    ctrl.close()
    assert abs(r.zone_T[-1, 0] - (SET_C + C_TO_K)) < 0.5
    builtin = run_cycle(sc, sh, none)  # the built-in proportional law: its offset P / gain remains
    off = SET_C + C_TO_K - builtin.zone_T[-1, 0]
    assert off == pytest.approx(builtin.zone_power[-1, 0] / sc.thermal.zone_gain_W_K, rel=0.02) and off > 1.0


def test_controller_fmu_needs_setpoint_control():
    from robomould.scenario.schema import ScenarioError
    with pytest.raises(ScenarioError, match="thermal.controller_fmu.*thermal.zone_control"):
        Scenario.load(overrides={"thermal.zone_control": "power", "thermal.zone1_power_W": [1000.0],
                                 "thermal.controller_fmu": "x.fmu"})


def test_mould_thermal_fmu_deposits_from_a_runs_contact_map_and_conserves_the_charge(fmus, tmp_path):
    """contact.file: the run's mesh and contact fractions; with a hot wall powder deposits, and
    pool.mass + deposit = the charge (the deposit read back through the FMU's output)."""
    import h5py

    from robomould.master.cosim.slave import FMUSlave
    from robomould.scenario.build import mould_mesh
    plant_fmu, _, scen = fmus
    sc = Scenario.load(scen)
    m = mould_mesh(sc)
    with h5py.File(tmp_path / "results.h5", "w") as f:
        f["wall_contact/vertices"] = m.vertices
        f["wall_contact/faces"] = m.faces
        f["thermal/contact_fraction"] = np.where(m.triangles_center[:, 1] < 0, 0.5, 0.0)
    plant = FMUSlave(plant_fmu, "plant_contact")
    plant.enter_init(0.0, {"scenario.file": str(scen), "contact.file": str(tmp_path / "results.h5")})
    plant.exit_init()
    for k in range(12):
        plant.set(["zone1.power"], [5000.0])
        plant.do_step(60.0 * k, 60.0)
    pool, frac = plant.get(["pool.mass", "deposited_fraction"])
    assert 0 < frac < 1 and pool + frac * sc.powder.mass_kg == pytest.approx(sc.powder.mass_kg, abs=1e-12)
    plant.terminate()


def test_the_closed_loop_example_runs_through_the_master(tmp_path, capsys, monkeypatch):
    """examples/thermal_pi_loop.py: MouldThermal and ZonePI coupled by the master's System."""
    import runpy
    monkeypatch.setattr(sys, "argv", ["thermal_pi_loop.py", "--end", "3600", "--out", str(tmp_path)])
    try:
        runpy.run_path(str(EXAMPLES / "thermal_pi_loop.py"), run_name="__main__")
    except SystemExit as e:
        assert e.code == 0
    out = capsys.readouterr().out
    err = float(out.split("final error ")[1].split(" K")[0])
    assert abs(err) < 0.5 and "60 steps of 60 s" in out
