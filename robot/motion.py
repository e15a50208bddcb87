"""Rock-and-roll reference motion of axes 5 (rock) and 6 (roll); other joints hold the home pose.

Definitions (docs/robot.md):
- The **rocking angle** A is the FULL swing of J5 between its two outermost positions,
  home_5 - A/2 and home_5 + A/2 (not the amplitude).
- A half-rock (J5 from one outermost position to the other) lasts T_h = N / n, N the
  rotations of J6 per half-rock and n the roll speed (rev/s): n is the MEAN J6 speed.
- J5 and (alternating) J6 share one normalised path p(tau) in [0, 1] per half-rock: speed 1
  with half-sine reversals of duration T_b centred on each outermost position, so the
  acceleration is continuous (zero in cruise, pi/T_b at a reversal) and J6 turns exactly N
  turns per half-rock.  Path length per half-rock L = T_h - T_b (1 - 2/pi), so the cruise
  speeds are A/L (J5) and 2 pi N / L (J6, slightly above the mean speed).
- Alternating: J6 turns back on the way back, between home_6 -+ N pi.  Continuous: J6 keeps
  turning at 2 pi N / T_h (needs an unlimited J6, slip rings).
- t = 0 is the start of a half-rock: J5 at home_5 - A/2, J5 and J6 (alternating) at rest, in
  the middle of a reversal.  The reference is periodic (period 2 T_h) for all t.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from robomould.robot.errors import RobotInputError

__all__ = ["RockRoll", "HoldMotion", "motion_ref"]

KIND_HOLD, KIND_ALTERNATE, KIND_CONTINUOUS = 0, 1, 2


@njit(cache=True)
def motion_ref(mp, t, q, qd, qdd):
    """Reference (q, q', q'') at time t for the parameter vector mp (see RockRoll.params)."""
    for i in range(6):
        q[i] = mp[1 + i]
        qd[i] = 0.0
        qdd[i] = 0.0
    kind = int(mp[0])
    if kind == KIND_HOLD:
        return
    A = mp[7]
    N = mp[8]
    Th = mp[9]
    Tb = mp[10]
    L = mp[11]
    k = math.floor(t / Th)
    tau = t - k * Th
    if tau < 0.0:
        tau = 0.0
    if tau > Th:
        tau = Th
    d = 1.0 if (int(k) % 2) == 0 else -1.0
    hb = 0.5 * Tb
    if tau < hb:
        x = math.pi * tau / Tb
        P = Tb / math.pi * (1.0 - math.cos(x))
        V = math.sin(x)
        Ac = math.pi / Tb * math.cos(x)
    elif tau <= Th - hb:
        P = Tb / math.pi + (tau - hb)
        V = 1.0
        Ac = 0.0
    else:
        x = math.pi * (Th - tau) / Tb
        P = L - Tb / math.pi * (1.0 - math.cos(x))
        V = math.sin(x)
        Ac = -math.pi / Tb * math.cos(x)
    p = P / L
    q[4] += d * A * (p - 0.5)
    qd[4] = d * A * V / L
    qdd[4] = d * A * Ac / L
    turn = 2.0 * math.pi * N
    if kind == KIND_ALTERNATE:
        q[5] += d * turn * (p - 0.5)
        qd[5] = d * turn * V / L
        qdd[5] = d * turn * Ac / L
    else:
        w = turn / Th
        q[5] += w * t
        qd[5] = w


def _deg(x):
    return math.degrees(x)


@dataclass(frozen=True)
class HoldMotion:
    """Hold a pose (rad): reference q = pose, q' = q'' = 0."""

    pose: tuple

    def params(self) -> np.ndarray:
        mp = np.zeros(12)
        mp[0] = KIND_HOLD
        mp[1:7] = np.asarray(self.pose, dtype=float)
        return mp

    @property
    def home(self) -> np.ndarray:
        return np.asarray(self.pose, dtype=float)

    def duration(self) -> float:
        return 0.0

    def check(self, model) -> None:
        model.check_pose(self.home, "hold pose")

    def reference(self, t: float):
        q, qd, qdd = np.empty(6), np.empty(6), np.empty(6)
        motion_ref(self.params(), float(t), q, qd, qdd)
        return q, qd, qdd


@dataclass(frozen=True)
class RockRoll:
    """Rock-and-roll (SI): home pose (rad), full rocking angle (rad), J6 rotations per
    half-rock, mean roll speed (rad/s), alternating or continuous roll, periods, blend (s)."""

    home: tuple = (0.0,) * 6
    rocking_angle: float = math.radians(50.0)
    rotations_per_half_rock: float = 2.0
    roll_speed: float = 8.0 * 2 * math.pi / 60
    alternate: bool = True
    periods: float = 1.0
    blend_time: float = 1.0

    @property
    def half_rock_time(self) -> float:
        return 2 * math.pi * self.rotations_per_half_rock / self.roll_speed

    @property
    def path_time(self) -> float:
        return self.half_rock_time - self.blend_time * (1.0 - 2.0 / math.pi)

    def duration(self) -> float:
        return 2.0 * self.half_rock_time * self.periods

    def params(self) -> np.ndarray:
        mp = np.zeros(12)
        mp[0] = KIND_ALTERNATE if self.alternate else KIND_CONTINUOUS
        mp[1:7] = np.asarray(self.home, dtype=float)
        mp[7] = self.rocking_angle
        mp[8] = self.rotations_per_half_rock
        mp[9] = self.half_rock_time
        mp[10] = self.blend_time
        mp[11] = self.path_time
        return mp

    def reference(self, t: float):
        q, qd, qdd = np.empty(6), np.empty(6), np.empty(6)
        motion_ref(self.params(), float(t), q, qd, qdd)
        return q, qd, qdd

    def peak_speeds(self) -> tuple[float, float]:
        """Largest |q'_5|, |q'_6| of the reference (rad/s)."""
        w6 = 2 * math.pi * self.rotations_per_half_rock
        return (self.rocking_angle / self.path_time,
                w6 / self.path_time if self.alternate else w6 / self.half_rock_time)

    def check(self, model) -> None:
        """Refuse a motion the robot cannot do; the message names the joint, limit and value."""
        from robomould.robot.kinematics import frames
        home = np.asarray(self.home, dtype=float)
        if home.shape != (6,):
            raise RobotInputError(f"robot.home_pose_deg: expected 6 joint angles, got {home.shape}")
        model.check_pose(home, "robot.home_pose_deg")
        R, _ = frames(model, home)
        tilt = math.degrees(math.asin(min(1.0, abs(R[6][2, 2]))))
        if tilt > 0.5:
            raise RobotInputError(
                f"robot.home_pose_deg = {[round(_deg(v), 3) for v in home]}: the mould axis (J6) is tilted "
                f"{tilt:.2f} deg from horizontal there; the home pose must have it horizontal (within 0.5 deg)")
        Th = self.half_rock_time
        if not self.blend_time <= Th:
            raise RobotInputError(
                f"motion.blend_time_s = {self.blend_time:g} s: longer than the half-rock time "
                f"{Th:g} s (= rotations_per_half_rock / roll speed); allowed (0, {Th:g}] s")
        half = 0.5 * self.rocking_angle
        for sgn in (-1.0, 1.0):
            v = home[4] + sgn * half
            lim = model.q_hi[4] if sgn > 0 else model.q_lo[4]
            if (sgn > 0 and v > lim + 1e-9) or (sgn < 0 and v < lim - 1e-9):
                raise RobotInputError(
                    f"motion.rocking_angle_deg = {_deg(self.rocking_angle):g} (full swing, home J5 "
                    f"{_deg(home[4]):g} deg +- {_deg(half):g}): J5 would reach {_deg(v):.2f} deg, beyond its "
                    f"position limit {_deg(lim):.1f} deg")
        w5, w6 = self.peak_speeds()
        if w5 > model.qd_max[4] + 1e-12:
            raise RobotInputError(
                f"motion.rocking_angle_deg = {_deg(self.rocking_angle):g} with a half-rock of {Th:g} s: J5 "
                f"speed {_deg(w5):.1f} deg/s exceeds its velocity limit {_deg(model.qd_max[4]):.1f} deg/s")
        if w6 > model.qd_max[5] + 1e-12:
            raise RobotInputError(
                f"motion.roll_speed_rpm = {self.roll_speed * 60 / (2 * math.pi):g}: J6 peak speed "
                f"{_deg(w6):.1f} deg/s exceeds its velocity limit {_deg(model.qd_max[5]):.1f} deg/s")
        if self.alternate:
            span = math.pi * self.rotations_per_half_rock
            for sgn in (-1.0, 1.0):
                v = home[5] + sgn * span
                lim = model.q_hi[5] if sgn > 0 else model.q_lo[5]
                if (sgn > 0 and v > lim + 1e-9) or (sgn < 0 and v < lim - 1e-9):
                    raise RobotInputError(
                        f"motion.rotations_per_half_rock = {self.rotations_per_half_rock:g}: J6 swings "
                        f"{_deg(home[5]):g} +- {_deg(span):g} deg and would reach {_deg(v):.1f} deg, beyond its "
                        f"position limit {_deg(lim):.1f} deg")
        elif not model.j6_unlimited:
            raise RobotInputError(
                "motion.alternate = false (continuous roll) needs an unlimited J6 (slip rings): set "
                "robot.j6_unlimited = true")
