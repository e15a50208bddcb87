"""Joint servo drives and the switchable extra physics of the drive train.

Servo (digital, torque held over each internal step, sampled at its start):
- ``pd_feedforward``: tau = tau_ff + Kp (q_r - q_m) + Kd (q'_r - q'_m), with the model
  feed-forward tau_ff = RNEA(q_r, q'_r, q''_r) of the NOMINAL rigid model (payload included,
  no powder wrench, no extra physics).  Per joint Kp = J w^2, Kd = 2 zeta J w, w = 2 pi f_bw,
  J = M_ii(home) (+ motor inertia with joint_elasticity): each joint alone is a 2nd-order
  loop of natural frequency f_bw and damping zeta.
- ``cascade``: position P loop feeding a velocity PI loop (the industrial structure):
  v_c = q'_r + Kx (q_r - q_m); tau = tau_ff + Kv (v_c - q'_m) + Ki int(v_c - q'_m) dt with
  Kx = w / (2 zeta), Kv = 2 zeta w J (same closed loop as PD without the integral) and
  Ki = Kv w / 10 (integral corner a decade below the bandwidth).
- ``none``: no torque (passive arm, for energy checks).

Extra physics, off by default, switched on by name (robot.extra_physics):
- ``joint_friction``: tau_f = tau_c tanh(q'/v_s) + b q' against the motion (link side, or
  motor side with elasticity); tanh regularisation v_s from the data file.
- ``joint_elasticity``: motor inertia Jm = rotor x ratio^2 joined to the link by a gear
  spring-damper K (theta_m - q) + D (theta_m' - q').  The servo measures the MOTOR side;
  the recorded tau is the motor-side drive torque.
- ``gravity_balancer``: J2 spring torque -F(l) b r sin(q2) / l, F = F0 + k (l - |b - r|).
- ``sensor_delay``: the servo sees the measurement of robot.sensor_delay_s ago (linear
  interpolation in a history buffer); it is what the controller records as q (``q_sensor``).
- ``drive_gain``: the recorded torque is drive_gain x the torque the drive applies (a torque
  constant or current-sensor scale error; the servo itself is not affected).
- ``rotor_inertia``: the reflected rotor inertia Jm = rotor x ratio^2 on a rigid joint: the
  drive torque also accelerates it, (M(q) + diag Jm) q'' = tau - c - g (exclusive with
  joint_elasticity, which has the rotor on its own side of the gear spring).
The feed-forward never includes extra physics: the feedback rejects them, as on a robot
whose controller model omits them (what the mismatch studies look for).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from robomould.robot.errors import RobotInputError

__all__ = ["Drive", "EXTRA_PHYSICS", "DRIVE_KINDS", "friction_torque", "balancer_torque"]

DRIVE_KINDS = {"none": 0, "pd_feedforward": 1, "cascade": 2}
EXTRA_PHYSICS = ("joint_elasticity", "joint_friction", "gravity_balancer", "sensor_delay", "drive_gain",
                 "rotor_inertia")


@njit(cache=True)
def friction_torque(fc, fv, vs, v, out):
    for i in range(6):
        out[i] = fc[i] * math.tanh(v[i] / vs) + fv[i] * v[i]


@njit(cache=True)
def balancer_torque(bal, q2):
    b = bal[0]
    r = bal[1]
    l = math.sqrt(b * b + r * r - 2.0 * b * r * math.cos(q2))
    force = bal[2] + bal[3] * (l - abs(b - r))
    return -force * b * r * math.sin(q2) / l


@dataclass(frozen=True)
class Drive:
    """Servo structure and tuning shared by the six joints."""

    kind: str = "pd_feedforward"
    bandwidth_hz: float = 8.0
    damping_ratio: float = 1.0

    def __post_init__(self):
        if self.kind not in DRIVE_KINDS:
            raise RobotInputError(f"robot.drive = {self.kind!r}: unknown, allowed {', '.join(DRIVE_KINDS)}")
        if not (0.1 <= self.bandwidth_hz <= 200.0):
            raise RobotInputError(f"robot.drive_bandwidth_hz = {self.bandwidth_hz!r}: allowed [0.1, 200]")
        if not (0.05 <= self.damping_ratio <= 10.0):
            raise RobotInputError(f"robot.drive_damping_ratio = {self.damping_ratio!r}: allowed [0.05, 10]")

    @property
    def code(self) -> int:
        return DRIVE_KINDS[self.kind]

    def gains(self, model, q_lin, elastic: bool = False) -> np.ndarray:
        """(4, 6): rows Kp [N m/rad], Kd or Kv [N m s/rad], Kx [1/s], Ki [N m/rad] per joint."""
        from robomould.robot.dynamics import mass_matrix
        J = np.diag(mass_matrix(model, q_lin)).copy()
        if elastic:
            J = J + model.motor_inertia
        w = 2 * math.pi * self.bandwidth_hz
        z = self.damping_ratio
        g = np.zeros((4, 6))
        if self.kind == "pd_feedforward":
            g[0] = J * w * w
            g[1] = 2 * z * J * w
        elif self.kind == "cascade":
            g[1] = 2 * z * w * J
            g[2] = w / (2 * z)
            g[3] = g[1] * w / 10.0
        return g
