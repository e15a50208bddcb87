"""The mould as a rigid payload on the flange: mass properties and wrist-allowance check.

The mould frame M is the flange frame translated by ``flange_offset_m`` along the flange's
z (the J6 axis), so M's axes are the flange's (docs/conventions.md).  Mass properties are
those of a thin shell of uniform areal density over the mould mesh (the wall and frame of
the mould lumped onto its surface), or given directly.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from robomould.robot.errors import RobotInputError

__all__ = ["Payload", "RobotPayloadWarning", "shell_payload", "direct_payload", "wrist_loads",
           "check_wrist_allowances"]


class RobotPayloadWarning(UserWarning):
    """The payload exceeds a datasheet wrist allowance (moment or inertia of J4, J5 or J6)."""


@dataclass(frozen=True)
class Payload:
    """Rigid payload: mass (kg), centre of mass in M (m), inertia about the COM in M axes (kg m^2),
    and M's offset from the flange along the J6 axis (m)."""

    mass_kg: float
    com_M: np.ndarray
    inertia_com_M: np.ndarray
    flange_offset_m: float

    def __post_init__(self):
        for name in ("com_M", "inertia_com_M"):
            a = np.array(getattr(self, name), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if not (self.mass_kg > 0 and math.isfinite(self.mass_kg)):
            raise RobotInputError(f"mould.mass_kg = {self.mass_kg!r}: must be a finite number > 0")
        if not (0.0 <= self.flange_offset_m <= 3.0):
            raise RobotInputError(f"mould.flange_offset_m = {self.flange_offset_m!r} m: allowed [0, 3]")
        ev = np.linalg.eigvalsh(0.5 * (self.inertia_com_M + self.inertia_com_M.T))
        if ev.min() < -1e-12 * max(1.0, ev.max()):
            raise RobotInputError(f"mould inertia: not positive semi-definite (eigenvalues {ev})")

    def com_flange(self) -> np.ndarray:
        """COM in the flange frame (DH frame 6)."""
        return self.com_M + np.array([0.0, 0.0, self.flange_offset_m])


def shell_payload(mesh, mass_kg: float, flange_offset_m: float) -> Payload:
    """Mass properties of a thin shell of total ``mass_kg`` spread uniformly over ``mesh`` (frame M).

    Per triangle with vertices v1..v3 and area A:  int x dA = A (v1+v2+v3)/3 and
    int x x^T dA = A/12 (sum_k v_k v_k^T + s s^T), s = v1+v2+v3 (exact for a flat triangle);
    the shell inertia about M's origin is I = rho_A (tr(S) 1 - S), then shifted to the COM.
    """
    tri = np.asarray(mesh.triangles, dtype=float)          # (nf, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = float(area.sum())
    if not total > 0:
        raise RobotInputError("mould mesh: zero surface area")
    s = tri.sum(axis=1)                                     # (nf, 3)
    rho = mass_kg / total
    first = rho * np.einsum("f,fi->i", area, s) / 3.0
    com = first / mass_kg
    second = rho * (np.einsum("f,fki,fkj->ij", area, tri, tri) + np.einsum("f,fi,fj->ij", area, s, s)) / 12.0
    i_origin = np.trace(second) * np.eye(3) - second
    i_com = i_origin - mass_kg * (np.dot(com, com) * np.eye(3) - np.outer(com, com))
    return Payload(float(mass_kg), com, 0.5 * (i_com + i_com.T), float(flange_offset_m))


def direct_payload(mass_kg: float, inertia_kgm2, flange_offset_m: float) -> Payload:
    """Payload with its COM at M's origin and principal inertia (Ixx, Iyy, Izz) about it, M axes."""
    ii = np.asarray(inertia_kgm2, dtype=float)
    if ii.shape != (3,) or np.any(ii < 0) or not np.all(np.isfinite(ii)):
        raise RobotInputError(f"mould.inertia_kgm2 = {list(inertia_kgm2)!r}: expected 3 values >= 0")
    a, b, c = ii
    if a + b < c - 1e-12 or a + c < b - 1e-12 or b + c < a - 1e-12:
        raise RobotInputError(f"mould.inertia_kgm2 = {list(inertia_kgm2)!r}: violates the triangle inequality "
                              "of principal moments (each must be <= the sum of the other two)")
    return Payload(float(mass_kg), np.zeros(3), np.diag(ii), float(flange_offset_m))


def wrist_loads(payload: Payload, d6_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Worst-case static load moment (N m) and inertia (kg m^2) of the payload about J4, J5, J6.

    Datasheet convention: moment = m g L, L the distance of the payload's COM from the axis
    in the worst orientation; inertia about the axis.  The J4 and J5 axes both pass through
    the wrist centre, d6 behind the flange, and J4 becomes perpendicular to the tool axis
    when J5 = 90 deg, so both see the distance of the COM from the wrist centre.
    """
    g = 9.81
    c = payload.com_flange() + np.array([0.0, 0.0, d6_m])   # COM from the wrist centre, flange axes
    m = payload.mass_kg
    ic = payload.inertia_com_M
    r_wrist = float(np.linalg.norm(c))
    r_axis6 = float(np.hypot(c[0], c[1]))
    # inertia about an axis through the wrist centre perpendicular to z (worst of x, y) and about z6
    i_perp = max(ic[0, 0] + m * (c[1] ** 2 + c[2] ** 2), ic[1, 1] + m * (c[0] ** 2 + c[2] ** 2))
    i_6 = ic[2, 2] + m * r_axis6 ** 2
    moments = np.array([m * g * r_wrist, m * g * r_wrist, m * g * r_axis6])
    inertias = np.array([i_perp, i_perp, i_6])
    return moments, inertias


def check_wrist_allowances(payload: Payload, d6_m: float, moment_allow, inertia_allow,
                           warn: bool = True) -> list[str]:
    """Messages for every wrist allowance the payload exceeds (empty = within); warns each."""
    moments, inertias = wrist_loads(payload, d6_m)
    msgs = []
    for k, j in enumerate(("J4", "J5", "J6")):
        if moments[k] > moment_allow[k]:
            msgs.append(f"payload load moment about {j} = {moments[k]:.0f} N m exceeds the allowable "
                        f"{moment_allow[k]:.0f} N m by {moments[k] - moment_allow[k]:.0f} N m "
                        f"({100 * (moments[k] / moment_allow[k] - 1):.1f} %)")
        if inertias[k] > inertia_allow[k]:
            msgs.append(f"payload inertia about {j} = {inertias[k]:.1f} kg m^2 exceeds the allowable "
                        f"{inertia_allow[k]:.1f} kg m^2 by {inertias[k] - inertia_allow[k]:.1f} kg m^2 "
                        f"({100 * (inertias[k] / inertia_allow[k] - 1):.1f} %)")
    if warn:
        for m in msgs:
            warnings.warn(m, RobotPayloadWarning, stacklevel=3)
    return msgs
