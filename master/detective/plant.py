"""The nominal model a recording is compared with: a serial chain and its drive-train data.

Two sources: a scenario (the FANUC with its mould: the exported URDF read by robot/chain.py,
the drive train of the robot data file with the scenario's [robot] keys; parameter names are
scenario keys) or any URDF (``--urdf``: link inertials only; parameter names those of the
improved parameter file, docs/detective.md).  ``values`` holds every candidate parameter's
nominal value by name, ``on`` the effects the nominal model already has switched on.

Recording conventions (options): ``joint_convention`` "model" (default) or "fanuc" (FANUC
reports J3 as the forearm's angle from the horizontal, J3_f = -(q2 + q3); torques transform
by virtual work: tau3 = -tau3_f, tau2 = tau2_f - tau3_f); ``torque_side`` "link" (default)
or "motor" (tau_link = tau_motor x gear ratio).
"""
from __future__ import annotations


import warnings
from dataclasses import dataclass, field

import numpy as np

from robomould.robot.chain import Chain, load_urdf
from robomould.scenario.errors import UserError

__all__ = ["Plant", "plant_from_scenario", "plant_from_urdf", "to_model_convention"]


@dataclass
class Plant:
    """chain: the rigid nominal chain (payload of the scenario included); gravity (3,) [m/s^2];
    keyspace "scenario" or "urdf"; values: parameter name -> nominal value (lists per joint);
    on: effects switched on in the nominal model; gear_ratio (n,) or None; balancer (b, r) [m]
    of a J2 spring or None; smoothing v_s [rad/s] of the Coulomb tanh; flange (4, 4) last link
    -> flange frame (where payload_extra_com_m is given); scenario: the Scenario or None."""

    chain: Chain
    gravity: np.ndarray
    keyspace: str
    values: dict
    on: set = field(default_factory=set)
    gear_ratio: np.ndarray | None = None
    balancer: tuple | None = None
    smoothing: float = 0.05
    flange: np.ndarray = field(default_factory=lambda: np.eye(4))
    scenario: object = None
    name: str = "robot"
    #: torque of loads outside the chain (--run: the powder wrench), f(t [s from the recording's first
    #: sample] (k,), q (k, n)) -> (k, n) [N m] added to the rigid torque; None = none
    external: object = None

    @property
    def n(self) -> int:
        return self.chain.n

    def key(self, short: str) -> str:
        """The parameter name of a candidate quantity in this keyspace."""
        return ("robot." + short) if self.keyspace == "scenario" else short

    def rigid_torque(self, q, qd, qdd) -> np.ndarray:
        return self.chain.inverse_dynamics(q, qd, qdd, self.gravity)


def plant_from_scenario(scenario) -> Plant:
    """The scenario's FANUC with its mould (see module doc)."""
    from robomould.robot.urdf import _const, urdf_text
    from robomould.scenario.build import make_model
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = make_model(scenario, warn=False)
    chain = load_urdf(urdf_text(model))
    # the flange frame in the last URDF link's frame (robot/urdf.py: link6 = DH frame 5 rotated by q6)
    Rc, tc = _const(model.dh[5])
    F = np.eye(4)
    F[:3, :3], F[:3, 3] = Rc, tc
    # the URDF holds the mould with payload_extra and the link corrections (robot/urdf.py)
    r = scenario.robot
    values = {
        "robot.coulomb_Nm": list(model.coulomb), "robot.viscous_Nm_s_rad": list(model.viscous),
        "robot.gear_stiffness_Nm_rad": list(model.gear_stiffness),
        "robot.rotor_inertia_kgm2": list(np.asarray(model.motor_inertia) / np.asarray(model.gear_ratio) ** 2),
        "robot.balancer_preload_N": float(model.balancer[2]), "robot.balancer_stiffness_N_m": float(model.balancer[3]),
        "robot.drive_gain": list(model.drive_gain), "robot.sensor_delay_s": float(r.sensor_delay_s),
        "robot.payload_extra_mass_kg": float(r.payload_extra_mass_kg),
        "robot.payload_extra_com_m": list(r.payload_extra_com_m),
        "robot.stribeck_Nm": list(r.stribeck_Nm) or [0.0] * 6,
        "robot.stribeck_velocity_rad_s": list(r.stribeck_velocity_rad_s) or [0.2] * 6,
        "robot.link_mass_delta_kg": list(r.link_mass_delta_kg) or [0.0] * 6,
        "robot.link_first_moment_delta_kg_m": list(r.link_first_moment_delta_kg_m) or [0.0] * 18,
        "robot.link_inertia_delta_kgm2": list(r.link_inertia_delta_kgm2) or [0.0] * 36,
    }
    on = set(r.extra_physics)
    return Plant(chain, np.asarray(model.gravity, float), "scenario", values, on, np.asarray(model.gear_ratio, float),
                 (float(model.balancer[0]), float(model.balancer[1])), float(model.coulomb_smoothing), F, scenario,
                 model.name)


def plant_from_urdf(path, gravity=(0.0, 0.0, -9.81)) -> Plant:
    """Any serial revolute robot of a URDF: rigid links only, every drive-train effect off."""
    chain = load_urdf(path)
    n = chain.n
    values = {"coulomb_Nm": [0.0] * n, "viscous_Nm_s_rad": [0.0] * n, "rotor_inertia_link_kgm2": [0.0] * n,
              "gear_stiffness_Nm_rad": [1e12] * n, "drive_gain": [1.0] * n, "sensor_delay_s": 0.0,
              "payload_mass_kg": 0.0, "payload_com_m": [0.0, 0.0, 0.0], "stribeck_Nm": [0.0] * n,
              "stribeck_velocity_rad_s": [0.2] * n, "link_mass_delta_kg": [0.0] * n,
              "link_first_moment_delta_kg_m": [0.0] * (3 * n), "link_inertia_delta_kgm2": [0.0] * (6 * n)}
    return Plant(chain, np.asarray(gravity, float), "urdf", values, set(), None, None, 0.05, np.eye(4), None,
                 str(path))


def with_point_mass(chain: Chain, m: float, c) -> Chain:
    """The chain with a point mass m [kg] (may be negative: a correction) at c (last link's frame)
    merged into its last link (parallel-axis theorem)."""
    c = np.asarray(c, float)
    mass, com, inertia = np.array(chain.mass), np.array(chain.com), np.array(chain.inertia)
    m0, c0 = mass[-1], com[-1]
    mt = m0 + m
    if abs(mt) < 1e-12:
        raise UserError(f"a payload correction of {m:g} kg cancels the last link's mass {m0:g} kg")
    cn = (m0 * c0 + m * c) / mt
    d0, d = c0 - cn, c - cn
    inertia[-1] = (inertia[-1] + m0 * (d0 @ d0 * np.eye(3) - np.outer(d0, d0))
                   + m * (d @ d * np.eye(3) - np.outer(d, d)))
    mass[-1], com[-1] = mt, cn
    return Chain(chain.joints, chain.links, chain.origin, chain.axis, mass, com, inertia, chain.base, chain.source)


def to_model_convention(q, tau, plant: Plant, joint_convention: str = "model", torque_side: str = "link"):
    """Recorded (q, tau) -> the model's joint coordinates and link-side torques (module doc)."""
    q, tau = np.array(q, float), np.array(tau, float)
    if joint_convention == "fanuc":
        if plant.keyspace != "scenario" or plant.n != 6:
            raise UserError("--joint-convention fanuc: only for the FANUC model of a scenario (6 joints)")
        q3 = -q[:, 2] - q[:, 1]
        t2 = tau[:, 1] - tau[:, 2]
        q[:, 2], tau[:, 2], tau[:, 1] = q3, -tau[:, 2], t2
    elif joint_convention != "model":
        raise UserError(f"--joint-convention {joint_convention!r}: allowed model, fanuc")
    if torque_side == "motor":
        if plant.gear_ratio is None:
            raise UserError("--torque-side motor: needs gear ratios (the scenario's robot data file); a URDF has none")
        tau = tau * plant.gear_ratio[None, :]
    elif torque_side != "link":
        raise UserError(f"--torque-side {torque_side!r}: allowed link, motor")
    return q, tau


