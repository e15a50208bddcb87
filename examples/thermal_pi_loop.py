"""The heater loop closed through FMI: the MouldThermal FMU and the ZonePI controller FMU coupled
by robomould's master (Jacobi, one communication step per controller sample).

    python examples/thermal_pi_loop.py [--end 4800] [--interval 60] [--setpoint 150] [--out DIR]

Wiring (docs/fmus.md): plant zone1.temperature -> controller zone1.temperature, controller
zone1.power -> plant zone1.power; the set-point is the controller input's start value.  The plant
is the scenario's wall without powder (contact.file ''): a controller-tuning case.  Prints the zone
temperature against the set-point as the loop settles.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from robomould.fmus.build import build_fmu
from robomould.master.cosim import Jacobi, MemoryObserver, System

sys.path.insert(0, str(Path(__file__).resolve().parent))
import zone_pi_controller  # noqa: E402

PLANT = "[mould]\nmesh_segments = 16\n[thermal]\ntime_step_s = 20.0\nh_air_W_m2K = 1.0\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--end", type=float, default=4800.0, help="end time [s]")
    ap.add_argument("--interval", type=float, default=60.0, help="controller sample = communication step [s]")
    ap.add_argument("--setpoint", type=float, default=150.0, help="zone 1 set-point [degC]")
    ap.add_argument("--out", default="runs/thermal_pi_loop", help="output folder")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenario = out / "plant.toml"
    scenario.write_text(PLANT)
    plant = build_fmu("robomould.fmus.mould_thermal:MouldThermal", out / "fmus")
    pi = zone_pi_controller.build(out / "fmus")

    system = System()
    system.add_fmu("plant", plant, parameters={"scenario.file": str(scenario)})
    system.add_fmu("pi", pi, parameters={"kp": 100.0, "ti": 600.0, "zone1.setpoint": args.setpoint + 273.15})
    system.connect("plant.zone1.temperature", "pi.zone1.temperature")
    system.connect("pi.zone1.power", "plant.zone1.power")
    mem = MemoryObserver(["plant.zone1.temperature", "pi.zone1.power", "plant.air.temperature"])
    res = system.run(Jacobi(), interval=args.interval, end=args.end, observers=[mem])
    T = mem["plant.zone1.temperature"] - 273.15
    P = mem["pi.zone1.power"]
    for i in np.linspace(0, len(T) - 1, 6).astype(int):
        print(f"t = {mem.t[i]:7.0f} s: zone 1 {T[i]:7.2f} degC (set-point {args.setpoint:g}), power {P[i]:7.0f} W")
    print(f"final error {T[-1] - args.setpoint:+.3f} K after {res.steps} steps of {args.interval:g} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
