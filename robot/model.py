"""RobotModel: frozen parameter object of the arm with its payload, loaded from robot/data/.

All arrays are SI and read-only.  ``mass``, ``com``, ``inertia`` are the six moving bodies
as the dynamics kernels see them: body 6 is the flange link merged with the mould payload
(parallel-axis theorem).  The bare link data are kept for the URDF export.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from robomould.robot.errors import RobotInputError
from robomould.robot.payload import Payload, check_wrist_allowances

__all__ = ["RobotModel", "load_model", "DATA_FILE", "with_payload", "with_drivetrain"]

DATA_FILE = Path(__file__).with_name("data") / "fanuc_r2000ia_165f.toml"
JOINTS = ("J1", "J2", "J3", "J4", "J5", "J6")


def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class RobotModel:
    """Kinematic, inertial and drive-train data (SI).  Build with :func:`load_model`.

    dh (6,4): columns d, a, alpha, theta_offset (standard DH).
    q_lo, q_hi (6,): joint box limits in our coordinates (J3 box: the part of FANUC's
    horizontal-referenced J3 range valid for every J2); j3_fanuc_lo/hi: the limit on
    J3_fanuc = -(q2 + q3).  qd_max (6,) rad/s, tau_max (6,) N m (estimates).
    mass (6,), com (6,3) in DH frame i, inertia (6,3,3) about the COM in frame-i axes: the
    moving bodies, body 6 including the payload.  link_*: the same without payload.
    Drive train (link side): motor_inertia (rotor x ratio^2), gear_stiffness, gear_damping
    (N m s/rad, from the damping ratio with the reduced inertia at q = 0), coulomb,
    viscous, coulomb_smoothing, balancer (b, r, F0, k), drive_gain (recorded / true torque).
    extra_mass [kg] at extra_com (flange frame = DH frame 6, m): a point mass merged into body 6
    (see :func:`with_drivetrain`; may be negative as a correction of the mould's mass).
    """

    name: str
    dh: np.ndarray
    q_lo: np.ndarray
    q_hi: np.ndarray
    j3_fanuc_lo: float
    j3_fanuc_hi: float
    qd_max: np.ndarray
    tau_max: np.ndarray
    wrist_moment_allow: np.ndarray
    wrist_inertia_allow: np.ndarray
    link_mass: np.ndarray
    link_com: np.ndarray
    link_inertia: np.ndarray
    base_mass: float
    payload: Payload | None
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    flange_offset_m: float
    gravity: np.ndarray
    gear_ratio: np.ndarray
    motor_inertia: np.ndarray
    gear_stiffness: np.ndarray
    gear_damping: np.ndarray
    coulomb: np.ndarray
    viscous: np.ndarray
    coulomb_smoothing: float
    balancer: np.ndarray
    j6_unlimited: bool = False
    payload_warnings: tuple[str, ...] = field(default=())
    drive_gain: np.ndarray = field(default_factory=lambda: _ro(np.ones(6)))
    extra_mass: float = 0.0
    extra_com: np.ndarray = field(default_factory=lambda: _ro(np.zeros(3)))

    @property
    def d6(self) -> float:
        return float(self.dh[5, 0])

    def check_pose(self, q, field_name: str = "q") -> None:
        """Raise RobotInputError if q (rad) violates a joint limit (message names the joint)."""
        q = np.asarray(q, dtype=float)
        for i in range(6):
            if i == 2:
                continue
            if not (self.q_lo[i] - 1e-9 <= q[i] <= self.q_hi[i] + 1e-9):
                raise RobotInputError(
                    f"{field_name}: {JOINTS[i]} = {math.degrees(q[i]):.3f} deg outside its limit "
                    f"[{math.degrees(self.q_lo[i]):.1f}, {math.degrees(self.q_hi[i]):.1f}] deg")
        j3f = -(q[1] + q[2])
        if not (self.j3_fanuc_lo - 1e-9 <= j3f <= self.j3_fanuc_hi + 1e-9):
            raise RobotInputError(
                f"{field_name}: J3 (FANUC, from horizontal: -(q2+q3)) = {math.degrees(j3f):.3f} deg outside "
                f"its limit [{math.degrees(self.j3_fanuc_lo):.1f}, {math.degrees(self.j3_fanuc_hi):.1f}] deg")


def _merge(m1, c1, I1, m2, c2, I2):
    """Combine two rigid bodies (COM c, inertia about own COM, same axes)."""
    m = m1 + m2
    c = (m1 * c1 + m2 * c2) / m
    def shift(mm, cc):
        d = cc - c
        return mm * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    return m, c, I1 + shift(m1, c1) + I2 + shift(m2, c2)


def load_model(payload: Payload | None = None, path: str | Path | None = None, j6_unlimited: bool = False,
               warn: bool = True) -> RobotModel:
    """Read the robot data file and attach ``payload`` (None = bare flange).

    j6_unlimited: J6 without position limit (slip rings), needed for continuous roll.
    A payload beyond the wrist allowances gives RobotPayloadWarning (joint and margin named).
    """
    p = Path(path) if path is not None else DATA_FILE
    try:
        data = tomllib.loads(p.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise RobotInputError(f"robot data file {str(p)!r}: {e}") from None
    try:
        kin, lim, wr, lk, dt, bal = (data[k] for k in ("kinematics", "limits", "wrist", "links", "drivetrain",
                                                       "balancer"))
        dh = np.column_stack([kin["d_m"], kin["a_m"], np.radians(kin["alpha_deg"]),
                              np.radians(kin["theta_offset_deg"])])
        q_lo = np.radians(np.array(lim["position_lo_deg"], dtype=float))
        q_hi = np.radians(np.array(lim["position_hi_deg"], dtype=float))
        j3lo = math.radians(lim["j3_fanuc_lo_deg"])
        j3hi = math.radians(lim["j3_fanuc_hi_deg"])
        link_mass = np.array(lk["mass_kg"], dtype=float)
        link_com = np.array(lk["com_m"], dtype=float)
        link_inertia = np.array([np.diag(v) for v in lk["inertia_diag_kgm2"]], dtype=float)
        ratio = np.array(dt["gear_ratio"], dtype=float)
        rotor = np.array(dt["rotor_inertia_kgm2"], dtype=float)
    except (KeyError, TypeError, ValueError) as e:
        raise RobotInputError(f"robot data file {str(p)!r}: missing or malformed entry ({e})") from None
    if dh.shape != (6, 4) or link_com.shape != (6, 3) or link_inertia.shape != (6, 3, 3):
        raise RobotInputError(f"robot data file {str(p)!r}: expected 6 joints in every table")
    # J3 box in our coordinates valid for every J2: q3 = -J3_fanuc - q2
    q_lo[2] = -j3hi - q_lo[1]
    q_hi[2] = -j3lo - q_hi[1]
    if j6_unlimited:
        q_lo[5], q_hi[5] = -math.inf, math.inf

    mass = link_mass.copy()
    com = link_com.copy()
    inertia = link_inertia.copy()
    offset = 0.0
    msgs: list[str] = []
    if payload is not None:
        offset = payload.flange_offset_m
        m, c, I = _merge(mass[5], com[5], inertia[5], payload.mass_kg, payload.com_flange(),
                         np.asarray(payload.inertia_com_M))
        mass[5], com[5], inertia[5] = m, c, I
        msgs = check_wrist_allowances(payload, float(dh[5, 0]), wr["moment_Nm"], wr["inertia_kgm2"], warn=warn)

    g = float(kin.get("gravity_m_s2", 9.81))
    model = RobotModel(
        name=str(data.get("name", p.stem)), dh=_ro(dh), q_lo=_ro(q_lo), q_hi=_ro(q_hi),
        j3_fanuc_lo=j3lo, j3_fanuc_hi=j3hi,
        qd_max=_ro(np.radians(lim["velocity_deg_s"])), tau_max=_ro(lim["torque_limit_Nm"]),
        wrist_moment_allow=_ro(wr["moment_Nm"]), wrist_inertia_allow=_ro(wr["inertia_kgm2"]),
        link_mass=_ro(link_mass), link_com=_ro(link_com), link_inertia=_ro(link_inertia),
        base_mass=float(lk.get("base_mass_kg", 0.0)), payload=payload,
        mass=_ro(mass), com=_ro(com), inertia=_ro(inertia), flange_offset_m=float(offset),
        gravity=_ro([0.0, 0.0, -g]),
        gear_ratio=_ro(ratio), motor_inertia=_ro(rotor * ratio ** 2),
        gear_stiffness=_ro(dt["gear_stiffness_Nm_rad"]), gear_damping=_ro(np.zeros(6)),
        coulomb=_ro(dt["coulomb_Nm"]), viscous=_ro(dt["viscous_Nm_s_rad"]),
        coulomb_smoothing=float(dt["coulomb_smoothing_rad_s"]),
        balancer=_ro([bal["anchor_height_m"], bal["arm_radius_m"], bal["preload_N"], bal["stiffness_N_m"]]),
        j6_unlimited=bool(j6_unlimited), payload_warnings=tuple(msgs),
    )
    # gear damping from the damping ratio: D = 2 zeta sqrt(K J_red), J_red = Jm Jl / (Jm + Jl),
    # Jl the link-side diagonal inertia at the zero pose
    from robomould.robot.dynamics import mass_matrix
    jl = np.diag(mass_matrix(model, np.zeros(6)))
    jm = model.motor_inertia
    jred = jm * jl / (jm + jl)
    damp = 2.0 * float(dt["gear_damping_ratio"]) * np.sqrt(model.gear_stiffness * jred)
    return replace(model, gear_damping=_ro(damp))


def with_payload(model: RobotModel, payload: Payload | None, warn: bool = True) -> RobotModel:
    """The same robot data with another payload."""
    return load_model(payload, j6_unlimited=model.j6_unlimited, warn=warn)


def with_drivetrain(model: RobotModel, coulomb=None, viscous=None, gear_stiffness=None, rotor_inertia=None,
                    balancer_preload=None, balancer_stiffness=None, drive_gain=None, extra_mass: float = 0.0,
                    extra_com=(0.0, 0.0, 0.0)) -> RobotModel:
    """The model with drive-train data replaced (None = keep the data file's) and a point mass
    ``extra_mass`` [kg] at ``extra_com`` (flange frame, m) merged into body 6.  Per-joint lists
    must have six entries; rotor_inertia is motor side (link side = x gear_ratio^2).  The gear
    damping keeps its damping ratio (D scales with sqrt(K J_red))."""
    def six(name, v):
        a = np.asarray(v, dtype=float)
        if a.shape != (6,):
            raise RobotInputError(f"robot.{name} = {list(np.ravel(a))!r}: expected 6 values (one per joint)")
        return a
    rep = {}
    if coulomb is not None:
        rep["coulomb"] = _ro(six("coulomb_Nm", coulomb))
    if viscous is not None:
        rep["viscous"] = _ro(six("viscous_Nm_s_rad", viscous))
    if drive_gain is not None:
        rep["drive_gain"] = _ro(six("drive_gain", drive_gain))
    K, Jm = model.gear_stiffness, model.motor_inertia
    K2 = six("gear_stiffness_Nm_rad", gear_stiffness) if gear_stiffness is not None else K
    Jm2 = six("rotor_inertia_kgm2", rotor_inertia) * model.gear_ratio ** 2 if rotor_inertia is not None else Jm
    if gear_stiffness is not None or rotor_inertia is not None:
        from robomould.robot.dynamics import mass_matrix
        jl = np.diag(mass_matrix(model, np.zeros(6)))
        red_old, red_new = Jm * jl / (Jm + jl), Jm2 * jl / (Jm2 + jl)
        rep["gear_damping"] = _ro(model.gear_damping * np.sqrt(K2 * red_new / (K * red_old)))
        rep["gear_stiffness"] = _ro(K2)
        rep["motor_inertia"] = _ro(Jm2)
    bal = np.array(model.balancer)
    if balancer_preload is not None:
        bal[2] = float(balancer_preload)
    if balancer_stiffness is not None:
        bal[3] = float(balancer_stiffness)
    rep["balancer"] = _ro(bal)
    if extra_mass != 0.0:
        c = np.asarray(extra_com, dtype=float)
        m5, c5 = model.mass[5], model.com[5]
        m = m5 + extra_mass
        if m <= 0:
            raise RobotInputError(f"robot.payload_extra_mass_kg = {extra_mass!r} kg: body 6 with the mould "
                                  f"weighs {m5:.3f} kg; the sum must stay > 0")
        com = (m5 * c5 + extra_mass * c) / m
        d5, d = c5 - com, c - com
        I = (model.inertia[5] + m5 * (d5 @ d5 * np.eye(3) - np.outer(d5, d5))
             + extra_mass * (d @ d * np.eye(3) - np.outer(d, d)))
        mass, coms, inert = np.array(model.mass), np.array(model.com), np.array(model.inertia)
        mass[5], coms[5], inert[5] = m, com, I
        rep.update(mass=_ro(mass), com=_ro(coms), inertia=_ro(inert), extra_mass=float(extra_mass),
                   extra_com=_ro(c))
    return replace(model, **rep)
