"""Two-mass oscillator split into two FMUs, coupled by robomould's master.

    python examples/two_mass_oscillator.py [--end 1.0] [--interval 1e-3] [--out DIR]

Builds Mass1.fmu and Mass2.fmu (fmus/oscillator.py), couples them force-displacement
(Mass1 -> x1, v1 -> Mass2 -> Fc -> Mass1), runs Jacobi with zero-order hold and with
linear extrapolation, writes results.h5 and prints the error against the exact solution.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from robomould.fmus.build import build_fmu  # noqa: E402
from robomould.fmus.oscillator import exact_solution  # noqa: E402
from robomould.master.cosim import HDF5Writer, Jacobi, MemoryObserver, System  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--end", type=float, default=1.0, help="end time [s]")
    ap.add_argument("--interval", type=float, default=1e-3, help="coupling interval [s]")
    ap.add_argument("--out", default="runs/two_mass_oscillator", help="output folder")
    args = ap.parse_args(argv)
    out = Path(args.out)

    # 1. the FMUs (built once; any FMI 2.0 CS FMU would do)
    m1 = build_fmu("robomould.fmus.oscillator:Mass1", out / "fmus")
    m2 = build_fmu("robomould.fmus.oscillator:Mass2", out / "fmus")

    # 2. the system: slaves, parameters, connections, the power bond (for interface energy)
    system = System()
    system.add_fmu("mass1", m1, parameters={"x1_0": 1.0})
    system.add_fmu("mass2", m2)
    system.connect("mass1.x1", "mass2.x1")
    system.connect("mass1.v1", "mass2.v1")
    system.connect("mass2.Fc", "mass1.Fc")
    system.power_bond(flow_out="mass1.v1", effort_in="mass1.Fc", effort_out="mass2.Fc", flow_in="mass2.v1",
                      work=("mass1.W1", "mass2.W2"))

    # 3. run it with two input approximations; record in memory and to HDF5
    for extrapolation in ("zoh", "linear"):
        mem = MemoryObserver(["mass1.x1", "mass2.x2"])
        h5 = HDF5Writer(out / f"results_{extrapolation}.h5",
                        {"x": ["mass1.x1", "mass2.x2"], "energy_residual": ["master.energy_residual"]})
        res = system.run(Jacobi(extrapolation=extrapolation), interval=args.interval, end=args.end,
                         observers=[mem, h5])
        exact = exact_solution(mem.t)
        err = np.max(np.abs(mem["mass1.x1"] - exact[:, 0]))
        print(f"Jacobi {extrapolation:6s}: {res.steps} steps of {args.interval:g} s, max |x1 - exact| = {err:.3e} m, "
              f"interface energy residual {sum(res.stats.residuals):+.3e} J, wall {res.wall_s:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
