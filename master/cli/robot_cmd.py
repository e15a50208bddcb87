"""robomould robot: the robot alone over the rock-and-roll motion, results to DIR/results.h5."""
from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

import numpy as np

from robomould.master.cli.options import add_set_argument, parse_sets
from robomould.scenario.errors import UserError

HELP = "run the robot alone over the motion (zero or a given constant wrench); writes DIR/results.h5"
DESCRIPTION = (
    "Integrate the servo-driven FANUC R-2000iA/165F carrying the mould over the rock-and-roll motion of the "
    "scenario and write DIR/results.h5 (time, robot/q, qd, qdd, tau (n,6) [rad, rad/s, rad/s^2, N m], "
    "mould/position (n,3) [m], mould/quaternion (n,4) (w,x,y,z), mould/twist (n,6) [m/s, rad/s], powder/wrench "
    "(n,6) [N, N m], world axes), flushed as it goes.  motion.rocking_angle_deg is the FULL swing of axis 5 "
    "between its outermost positions (home +- half of it); axis 6 turns motion.rotations_per_half_rock turns "
    "per half-rock at the mean speed motion.roll_speed_rpm.  Duration: motion.periods full periods (or "
    "cosim.end_time_s).")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default=None, help="scenario TOML file (default: built-in defaults)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--wrench", nargs=6, type=float, default=[0.0] * 6, metavar=("FX", "FY", "FZ", "TX", "TY", "TZ"),
                   help="constant external wrench on the mould: force [N] and torque about M's origin [N m], "
                        "world axes")
    add_set_argument(p)
    p.add_argument("--output-interval-s", type=float, default=None,
                   help="sampling interval of the results [s] (default: cosim.output_interval_s)")
    p.add_argument("--end-time-s", type=float, default=None,
                   help="end time [s] (default: cosim.end_time_s; 'auto' = motion.periods periods)")


def run(args) -> int:
    from robomould.scenario.h5series import SeriesWriter
    from robomould.scenario.build import make_robot
    from robomould.scenario.schema import Scenario

    sc = Scenario.load(args.scenario, parse_sets(args.set))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sim = make_robot(sc)
    for w in caught:
        print(f"robomould robot: warning: {w.message}", file=sys.stderr)
    dt = args.output_interval_s if args.output_interval_s is not None else sc.cosim.output_interval_s
    end = args.end_time_s if args.end_time_s is not None else sc.end_time_s()
    if not (dt > 0 and math.isfinite(dt)):
        raise UserError(f"--output-interval-s = {dt!r}: must be > 0")
    if not (end > 0 and math.isfinite(end)):
        raise UserError(f"--end-time-s = {end!r}: must be > 0")
    # integer ticks of 1 ns: t_k = k * dt exactly, the last step lands on the end time
    tick = 1e-9
    dt_ticks = max(1, round(dt / tick))
    end_ticks = round(end / tick)
    n_steps = -(-end_ticks // dt_ticks)
    wrench = np.asarray(args.wrench, dtype=float)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "results.h5"
    names = ["robot/q", "robot/qd", "robot/qdd", "robot/tau", "robot/q_ref", "robot/interface_work",
             "mould/position", "mould/quaternion", "mould/twist", "mould/acceleration", "powder/wrench"]
    model = sim.model
    peak_tau = np.zeros(6)
    peak_qd = np.zeros(6)
    max_err = np.zeros(6)
    with SeriesWriter(path, names, sc.to_toml(), attrs={"command": "robomould robot", "robot": model.name}) as wr:
        def record(t):
            o = sim.outputs()
            qr = sim.motion.reference(t)[0]
            np.maximum(peak_tau, np.abs(o["tau"]), out=peak_tau)
            np.maximum(peak_qd, np.abs(o["qd"]), out=peak_qd)
            np.maximum(max_err, np.abs(o["q"] - qr), out=max_err)
            wr.append_row({"time": t, "robot/q": o["q"], "robot/qd": o["qd"], "robot/qdd": o["qdd"],
                           "robot/tau": o["tau"], "robot/q_ref": qr, "robot/interface_work": o["interface_work"],
                           "mould/position": o["mould_position"], "mould/quaternion": o["mould_quaternion"],
                           "mould/twist": o["mould_twist"], "mould/acceleration": o["mould_acceleration"],
                           "powder/wrench": wrench})
        sim.reset(0.0)
        sim.set_wrench(wrench)
        record(0.0)
        for k in range(n_steps):
            t0 = k * dt_ticks * tick
            t1 = min((k + 1) * dt_ticks, end_ticks) * tick
            sim.do_step(t0, t1 - t0, wrench)
            record(t1)
        wr.set_attr("samples", wr.n)
    print(f"robomould robot: {n_steps} steps to t = {end:g} s -> {path}")
    print("  joint   peak |tau| [N m]   limit [N m]   use    peak |qd| [deg/s]  limit   max |q - q_ref| [deg]")
    for i in range(6):
        use = peak_tau[i] / model.tau_max[i]
        flag = "  OVER" if use > 1 else ""
        print(f"  J{i + 1}    {peak_tau[i]:12.1f}    {model.tau_max[i]:10.0f}   {100 * use:5.1f} %   "
              f"{math.degrees(peak_qd[i]):10.2f}     {math.degrees(model.qd_max[i]):6.1f}   "
              f"{math.degrees(max_err[i]):.2e}{flag}")
    for msg in model.payload_warnings:
        print(f"  wrist: {msg}")
    return 0
