"""The robomould co-simulation written as a master script (what `robomould run` does, by hand).

    python examples/liner_run.py [--end 0.5] [--interval 2e-3] [--out DIR] [--set KEY=VALUE ...]

Builds RobotArm.fmu and PowderDEM.fmu, couples them (mould pose, twist and acceleration to
the powder; the powder wrench back to the robot), declares the power bond so the master
reports the interface energy residual, runs Gauss-Seidel (robot first) with linear
extrapolation, records a few signals in memory and prints the mean wrench on the mould.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from robomould.fmus.params import start_values  # noqa: E402
from robomould.master.cli.run_cmd import parse_sets  # noqa: E402
from robomould.master.cosim import GaussSeidel, MemoryObserver, System  # noqa: E402
from robomould.master.job.run import WRENCH_SIGNALS, connect_robomould, ensure_fmus  # noqa: E402
from robomould.scenario.schema import Scenario  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--end", type=float, default=0.5, help="end time [s]")
    ap.add_argument("--interval", type=float, default=2e-3, help="coupling interval [s]")
    ap.add_argument("--out", default="runs/liner_example", help="output folder")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override")
    args = ap.parse_args(argv)
    out = Path(args.out)
    sc = Scenario.load(None, parse_sets(args.set))

    # 1. the FMUs, and their parameters from the scenario (SI, names without unit suffix)
    fmus = ensure_fmus(out / "fmus")
    powder = start_values(sc, "PowderDEM")
    powder["interpolation"] = "hermite"  # Gauss-Seidel, robot first: the end-of-step pose is known

    # 2. the system
    system = System()
    system.add_fmu("robot", fmus["RobotArm"], parameters=start_values(sc, "RobotArm"))
    system.add_fmu("powder", fmus["PowderDEM"], parameters=powder)
    # mould state -> powder, wrench -> robot, and the power bond (see master.run.connect_robomould
    # for the 19 + 6 signal names: every connection is one System.connect("a.out", "b.in"))
    connect_robomould(system)

    # 3. run and look
    obs = MemoryObserver({"wrench": [f"powder.{s}" for s in WRENCH_SIGNALS], "tau5": ["robot.joint.tau5"],
                          "residual": ["master.energy_residual"]})
    res = system.run(GaussSeidel(["robot", "powder"], extrapolation="linear"), interval=args.interval,
                     end=args.end, observers=[obs])
    w = obs["wrench"][1:]
    print(f"{res.steps} steps in {res.wall_s:.1f} s; mean force on the mould {np.round(w[:, :3].mean(0), 2)} N, "
          f"J5 torque at the end {float(np.ravel(obs['tau5'])[-1]):.1f} N m, interface energy residual "
          f"{np.sum(obs['residual']):.3g} J")
    return 0


if __name__ == "__main__":
    sys.exit(main())
