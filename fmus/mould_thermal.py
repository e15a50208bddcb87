"""MouldThermal: the heated mould wall, its air and powder and the growing polymer layer as an FMU,
so that an external controller closes the heater loop (docs/fmus.md, docs/thermal.md).

The model is robomould.thermal (wall.py) on the scenario's mould, built by
robomould.scenario.thermal exactly as ``robomould run`` builds it; only the heater powers and the
fan level come from the FMU's inputs instead of the scenario's schedules.

Parameters (FMU-own, not scenario keys: the thermal section holds lists a flat FMU parameter set
cannot carry):
  ``scenario.file``  a scenario TOML (``""`` = the defaults): wall, polymer, zones (their axial
                     and angle ranges; a zone is present when the scenario gives it a schedule,
                     whichever kind its thermal.zone_control names), losses and the charge.  thermal.heating must be 'zones'.
  ``contact.file``   results.h5 of a ``robomould run`` with the thermal model: its mesh
                     (wall_contact/vertices, faces) and contact fractions (thermal/contact_fraction),
                     rescaled for pool depletion as in the run; ``""`` = no powder touches the wall
                     (the scenario's mould mesh; a wall-only plant, e.g. to tune a controller).
  ``internal_step``  the largest internal step [s]; 0 = thermal.time_step_s.
Inputs (held over a step): ``zone<k>.power`` [W] for k = 1..MAX_ZONES (4; pythonfmu fixes the
variables at build time), ``fan.level`` [1] in [0, 1] scaling thermal.fan_h_W_m2K.  A non-zero
power into a zone the scenario does not define refuses the step (fmi2Discard).
Outputs: ``zone<k>.temperature`` [K] (area-mean wall temperature of the zone; 0 for an absent
zone), ``air.temperature`` [K] (the PIAT), ``pool.temperature`` [K], ``wall.temperature_mean`` [K],
``pool.mass`` [kg], ``deposited_fraction`` [1].  No direct feedthrough: outputs are the state.
A step of h runs ceil(h / internal step) equal backward-Euler steps.
"""
from __future__ import annotations

import math

import numpy as np

from robomould.fmus.base import RobomouldSlave, StepRefused
from robomould.scenario.schema import MAX_ZONES

__all__ = ["MouldThermal", "MAX_ZONES", "load_contact"]


def load_contact(path: str):
    """(vertices, faces, contact fraction) from a run's results.h5 (see module doc)."""
    import h5py
    with h5py.File(path, "r") as f:
        if "thermal/contact_fraction" not in f:
            raise ValueError(f"contact.file {path!r} has no thermal/contact_fraction (run robomould run with "
                             "thermal.enabled = true)")
        return f["wall_contact/vertices"][()], f["wall_contact/faces"][()], f["thermal/contact_fraction"][()]


class MouldThermal(RobomouldSlave):
    """Mould wall, internal air, powder pool and polymer layer: heater-zone powers and fan level in,
    zone and air temperatures out."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.string("scenario.file", causality="parameter", description="scenario TOML ('' = defaults)")
        self.string("contact.file", causality="parameter",
                    description="results.h5 of a robomould run with the thermal model ('' = no powder contact)")
        self.real("internal_step", causality="parameter", unit="s", start=0.0, lo=0.0, hi=600.0,
                  description="largest internal thermal step (0 = the scenario's thermal.time_step_s)")
        for k in range(1, MAX_ZONES + 1):
            self.real(f"zone{k}.power", causality="input", unit="W", lo=0.0, hi=1e6,
                      description=f"heater power of zone {k} (0 where the scenario defines no zone {k})")
        self.real("fan.level", causality="input", unit="1", lo=0.0, hi=1.0,
                  description="fan level, 0 off to 1 full (x thermal.fan_h_W_m2K)")
        for k in range(1, MAX_ZONES + 1):
            self.real(f"zone{k}.temperature", causality="output", unit="K",
                      description=f"area-mean wall temperature of zone {k} (0 for an absent zone)")
        for name, unit, doc in (("air.temperature", "K", "internal air (PIAT)"),
                                ("pool.temperature", "K", "powder pool"),
                                ("wall.temperature_mean", "K", "area-mean wall temperature"),
                                ("pool.mass", "kg", "powder left in the pool"),
                                ("deposited_fraction", "1", "deposited mass / charge")):
            self.real(name, causality="output", unit=unit, description=doc)
        self._plant = None
        self._ts = None  # the ThermalState

    def model_setup(self, t0):
        from robomould.scenario.build import mould_mesh
        from robomould.scenario.schema import Scenario
        from robomould.scenario.thermal import CellHeating, ScaledContact, build_shell
        from robomould.thermal.wall import ThermalState
        from robomould.scenario.schema import ScenarioError
        path = self["scenario.file"]
        try:
            sc = Scenario.load(path) if path else Scenario()
        except ScenarioError as e:
            raise ValueError(f"scenario.file = {path!r}: {e}") from None
        t = sc.thermal
        if not t.enabled or t.heating != "zones":
            raise ValueError(f"scenario {path or '<defaults>'}: MouldThermal models the cell's heater zones; "
                             "it needs thermal.enabled = true and thermal.heating = 'zones'")
        if self["contact.file"]:
            try:
                v, f, phi = load_contact(self["contact.file"])
            except OSError as e:
                raise ValueError(f"contact.file = {self['contact.file']!r}: cannot be read ({e})") from None
        else:
            m = mould_mesh(sc)
            v, f = m.vertices, m.faces
            phi = np.zeros(len(f))
        shell = build_shell(sc, v, f)
        heat = CellHeating(sc, shell)
        fan_h, loss_h = t.fan_h_W_m2K, t.loss_h_W_m2K
        n = shell.n
        # the fans follow the input, not the scenario's schedule
        heat.heating.loss = lambda _t: np.full(n, loss_h + fan_h * self["fan.level"])
        present = [int(z.name.removeprefix("thermal.zone")) for z, _ in heat.zones]
        self._plant = {"sc": sc, "shell": shell, "heat": heat, "contact": ScaledContact(phi, t.pool_contact_exponent),
                      "present": present,
                       "dt_max": float(self["internal_step"] or t.time_step_s)}
        self._ts = ThermalState.uniform(shell, t.initial_degC + 273.15)
        self._outputs()

    def _outputs(self):
        m, s = self._plant, self._ts
        zt = m["heat"].zone_T(s)
        for k in range(1, MAX_ZONES + 1):
            self[f"zone{k}.temperature"] = float(zt[m["present"].index(k)]) if k in m["present"] else 0.0
        sh = m["shell"]
        self["air.temperature"] = s.T_air
        self["pool.temperature"] = s.T_pool
        self["wall.temperature_mean"] = float(s.T @ sh.area / sh.area.sum())
        self["pool.mass"] = s.pool_kg(sh)
        self["deposited_fraction"] = 1.0 - s.pool_kg(sh) / sh.charge_kg if sh.charge_kg > 0 else 0.0

    def model_step(self, t, h):
        from robomould.thermal.wall import step
        m = self._plant
        for k in range(1, MAX_ZONES + 1):
            if k not in m["present"] and self[f"zone{k}.power"] != 0.0:
                raise StepRefused(f"zone{k}.power = {self[f'zone{k}.power']!r} W but the scenario defines no heater "
                                  f"zone {k} (zones: {', '.join(map(str, m['present']))})")
        m["heat"].powers[:] = [self[f"zone{k}.power"] for k in m["present"]]
        n = max(1, math.ceil(h / m["dt_max"] - 1e-9))
        s = self._ts
        for _ in range(n):
            s = step(m["shell"], s, m["heat"].heating, m["contact"], h / n)
        self._ts = s
        self._outputs()

    def model_state(self):
        s = self._ts
        return None if s is None else {"T": s.T.copy(), "T_air": s.T_air, "T_pool": s.T_pool,
                                       "deposit": s.deposit.copy(), "t": s.t}

    def set_model_state(self, st):
        from robomould.thermal.wall import ThermalState
        if st is not None:
            self._ts = ThermalState(np.asarray(st["T"], float), float(st["T_air"]), float(st["T_pool"]),
                                      np.asarray(st["deposit"], float), float(st["t"]))
            self._outputs()
