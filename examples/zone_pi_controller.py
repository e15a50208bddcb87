"""ZonePI: a small PI controller FMU for the mould's heater zones (the external controller example).

The interface every zone controller for robomould follows (docs/fmus.md): inputs
``zone<k>.setpoint`` [K] and ``zone<k>.temperature`` [K], outputs ``zone<k>.power`` [W], for
k = 1..4 (MouldThermal's zone count); a zone with set-point 0 is off (power 0).  The law, per
communication step h, with the inputs held at the step start (e = set-point - temperature):

    I <- I + e h            (not while the output is saturated in the direction of e: anti-windup)
    P  = clip(kp (e + I / ti), 0, power_max)

so a held set-point is reached without offset (the integral takes the steady losses).  The
discrete loop is stable only while kp h / C < 2 (C the zone's heat capacity, rho c e A: 11 kJ/K for
the default 3 mm steel liner, so kp = 100 W/K allows steps up to ~4 min; 400 W/K at 60 s steps
oscillated in a limit cycle).

Build it and close the loop (MouldThermal FMU or ``robomould run``):

    python examples/zone_pi_controller.py OUT_DIR     # writes OUT_DIR/ZonePI.fmu
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from robomould.fmus.base import RobomouldSlave

ZONES = 4


class ZonePI(RobomouldSlave):
    """PI controller of up to four heater zones: set-points and zone temperatures in, powers out."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.real("kp", causality="parameter", unit="W/K", start=100.0, lo=0.0, hi=1e7,
                  description="proportional gain")
        self.real("ti", causality="parameter", unit="s", start=600.0, lo=1e-3, hi=1e9, description="integral time")
        self.real("power_max", causality="parameter", unit="W", start=8000.0, lo=0.0, hi=1e7,
                  description="largest power of a zone")
        for k in range(1, ZONES + 1):
            self.real(f"zone{k}.setpoint", causality="input", unit="K", lo=0.0, hi=2000.0,
                      description=f"set-point of zone {k} (0 = zone off)")
            self.real(f"zone{k}.temperature", causality="input", unit="K", lo=0.0, hi=2000.0,
                      description=f"measured wall temperature of zone {k}")
            self.real(f"zone{k}.power", causality="output", unit="W", description=f"heater power of zone {k}")
        self.integral = np.zeros(ZONES)

    def model_setup(self, t0):
        self.integral = np.zeros(ZONES)

    def model_step(self, t, h):
        kp, ti, pmax = self["kp"], self["ti"], self["power_max"]
        for k in range(ZONES):
            sp = self[f"zone{k + 1}.setpoint"]
            if sp == 0.0:
                self.integral[k] = 0.0
                self[f"zone{k + 1}.power"] = 0.0
                continue
            e = sp - self[f"zone{k + 1}.temperature"]
            trial = kp * (e + (self.integral[k] + e * h) / ti)
            if 0.0 < trial < pmax or (trial >= pmax and e < 0) or (trial <= 0 and e > 0):
                self.integral[k] += e * h
            self[f"zone{k + 1}.power"] = float(np.clip(kp * (e + self.integral[k] / ti), 0.0, pmax))

    def model_state(self):
        return self.integral.copy()

    def set_model_state(self, s):
        self.integral = np.asarray(s, float).copy()


def build(out_dir) -> Path:
    """Build ZonePI.fmu into ``out_dir`` (this file's folder must be importable: it is put on sys.path)."""
    from robomould.fmus.build import build_fmu
    here = str(Path(__file__).resolve().parent)
    if here not in sys.path:
        sys.path.insert(0, here)
    return build_fmu("zone_pi_controller:ZonePI", out_dir)


if __name__ == "__main__":
    print(build(sys.argv[1] if len(sys.argv) > 1 else "."))
