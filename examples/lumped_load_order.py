"""The coupling interval's order on a deterministic robomould case, as a master script.

    python examples/lumped_load_order.py [--end 0.512] [--out DIR]

RobotArm carries the LumpedLoad FMU (a 5 kg point mass on a 2 Hz spring-damper anchored in
the mould) instead of the powder, coupled with the powder's own connections
(master.run.connect_robomould).  Jacobi with zero-order hold and with linear extrapolation at
4, 2, 1 and 0.5 ms against a 1/16 ms reference: prints the max error of the J5 torque and of
the load's position and the fitted order (about 1 and 2; tests/test_cosim_robomould.py).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from robomould.fmus.build import build_fmu  # noqa: E402
from robomould.fmus.params import start_values  # noqa: E402
from robomould.master.cosim import Jacobi, MemoryObserver, System  # noqa: E402
from robomould.master.job.run import connect_robomould  # noqa: E402
from robomould.scenario.schema import Scenario  # noqa: E402

INTERVALS = [0.004, 0.002, 0.001, 0.0005]
H_REF = 6.25e-5   # also the robot's internal step: the same robot discretisation in every run


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--end", type=float, default=0.512, help="end time [s], a multiple of 4 ms")
    ap.add_argument("--out", default="runs/lumped_load_example", help="folder for the FMUs")
    args = ap.parse_args(argv)
    out = Path(args.out)
    robot = out / "RobotArm.fmu" if (out / "RobotArm.fmu").is_file() else build_fmu("robomould.fmus.robot_arm:RobotArm", out)
    load = out / "LumpedLoad.fmu" if (out / "LumpedLoad.fmu").is_file() else build_fmu(
        "robomould.fmus.lumped_load:LumpedLoad", out)

    system = System()
    sc = Scenario.load(overrides={"robot.internal_step_s": H_REF})
    system.add_fmu("robot", robot, parameters=start_values(sc, "RobotArm"), logging_on=False)
    system.add_fmu("load", load, parameters={"load.initial_offset.x": 0.03})   # released off its sag
    connect_robomould(system, powder="load")

    def run(extrapolation, h):
        obs = MemoryObserver(["robot.joint.tau5"] + [f"load.load.position.{c}" for c in "xyz"],
                             interval=INTERVALS[0])
        system.run(Jacobi(extrapolation=extrapolation), interval=h, end=args.end, observers=[obs])
        return np.column_stack([obs[n] for n in obs.names])

    ref = run("linear", H_REF)
    for ex in ("zoh", "linear"):
        err = np.array([[np.max(np.abs(y[:, 0] - ref[:, 0])), np.max(np.linalg.norm(y[:, 1:] - ref[:, 1:], axis=1))]
                        for y in (run(ex, h) for h in INTERVALS)])
        order = [np.polyfit(np.log(INTERVALS[1:]), np.log(err[1:, j]), 1)[0] for j in range(2)]
        for h, (e5, ex_) in zip(INTERVALS, err):
            print(f"{ex:6s} h = {h * 1e3:4g} ms: J5 torque error {e5:.3g} N m, load position error {ex_:.3g} m")
        print(f"{ex:6s} fitted order (2 ... 0.5 ms): J5 torque {order[0]:.2f}, load position {order[1]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
