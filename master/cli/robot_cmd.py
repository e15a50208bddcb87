"""robomould robot: the robot alone over the rock-and-roll motion, results to DIR/results.h5."""
from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

import numpy as np

from robomould.master.cli.options import add_set_argument, parse_sets
from robomould.scenario.schema import parse_value
from robomould.scenario.ticks import exact_ticks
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
    p.add_argument("--output-interval-s", default=None,
                   help="sampling interval of the results [s], as cosim.output_interval_s (default: its value)")
    p.add_argument("--end-time-s", default=None,
                   help="end time [s] or 'auto' (motion.periods periods), as cosim.end_time_s (default: its value)")


# Largest constant wrench accepted (N, N m): far beyond any load a robot wrist carries (the
# R-2000iA/165F is rated 165 kg, 1.6 kN); a larger one is a unit mistake, and the servo
# integration would overflow on it.
MAX_FORCE_N = 1e6
MAX_TORQUE_NM = 1e6


def run(args) -> int:
    from robomould.scenario.h5series import SeriesWriter
    from robomould.scenario.build import make_robot
    from robomould.scenario.schema import Scenario

    from robomould.master.cli.options import check_out_dir
    from robomould.scenario.schema import ScenarioError
    out = check_out_dir(args.out)
    wrench = np.asarray(args.wrench, dtype=float)
    for i, (name, lim, unit) in enumerate((("FX", MAX_FORCE_N, "N"), ("FY", MAX_FORCE_N, "N"), ("FZ", MAX_FORCE_N, "N"),
                                           ("TX", MAX_TORQUE_NM, "N m"), ("TY", MAX_TORQUE_NM, "N m"),
                                           ("TZ", MAX_TORQUE_NM, "N m"))):
        if not abs(wrench[i]) <= lim:
            raise UserError(f"--wrench {name} = {wrench[i]:g} {unit}: allowed [-{lim:g}, {lim:g}] {unit}, beyond "
                            "any load a robot wrist carries (a unit mistake?)")
    sets = parse_sets(args.set)
    for opt, key in ((args.output_interval_s, "cosim.output_interval_s"), (args.end_time_s, "cosim.end_time_s")):
        if opt is not None:  # the option is the scenario key, checked by its field
            try:
                sets[key] = parse_value(key, opt)
            except ScenarioError as e:
                raise UserError(f"--{key.split('.')[1].replace('_', '-')}: {e}") from None
    sc = Scenario.load(args.scenario, sets)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sim = make_robot(sc)
    for w in caught:
        print(f"robomould robot: warning: {w.message}", file=sys.stderr)
    dt = sc.cosim.output_interval_s
    end = sc.end_time_s()
    # integer ticks of 1 ns: t_k = k * dt exactly, the last step lands on the end time
    tick = 1e-9
    dt_ticks = exact_ticks(dt, "cosim.output_interval_s")
    end_ticks = round(end / tick)  # 'auto' is derived from the motion: the nearest tick
    n_steps = -(-end_ticks // dt_ticks)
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
        t1 = 0.0
        try:
            with np.errstate(over="raise", invalid="raise"):
                for k in range(n_steps):
                    t0 = k * dt_ticks * tick
                    t1 = min((k + 1) * dt_ticks, end_ticks) * tick
                    sim.do_step(t0, t1 - t0, wrench)
                    record(t1)
        except FloatingPointError as e:
            raise UserError(f"the robot simulation diverged near t = {t1:g} s ({e}); check --wrench and the "
                            f"mould's mass and size; {path} holds the samples before it") from None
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
