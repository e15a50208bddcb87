"""Heater zones and schedules: what the robotic cell's resistors and fans do to the mould wall.

A ``Schedule`` is a piecewise-linear function of time through (time_s, value) points, held
constant before the first and after the last.  A ``Zone`` is a region of the mould surface in
frame M — an axial range [z0, z1] along z_M and an angle range [a0, a1] about z_M from x_M
(degrees, right-handed; a range may wrap through 0) — or an explicit set of faces, heated with a
power schedule [W] spread evenly over its area.  ``zone_faces`` assigns the faces of a mesh by
their centroids; overlapping zones and zones that cover no face are errors.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robomould.thermal.errors import ThermalInputError

__all__ = ["Schedule", "Zone", "zone_faces", "zone_flux"]


@dataclass(frozen=True, eq=False)
class Schedule:
    """Piecewise-linear value(t) through points (``times_s`` strictly increasing, ``values``)."""

    times_s: np.ndarray
    values: np.ndarray
    name: str = "schedule"

    def __post_init__(self):
        t = np.array(self.times_s, float).reshape(-1)
        v = np.array(self.values, float).reshape(-1)
        if t.size == 0 or t.size != v.size:
            raise ThermalInputError(f"{self.name}: {t.size} times but {v.size} values (need the same number, >= 1)")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise ThermalInputError(f"{self.name}: times and values must be finite")
        bad = np.where(np.diff(t) <= 0)[0]
        if bad.size:
            i = int(bad[0])
            raise ThermalInputError(f"{self.name}: times out of order at point {i + 2} ({t[i + 1]:g} s after "
                                    f"{t[i]:g} s); times must increase strictly")
        object.__setattr__(self, "times_s", t)
        object.__setattr__(self, "values", v)

    @classmethod
    def constant(cls, value: float, name: str = "schedule") -> "Schedule":
        return cls(np.array([0.0]), np.array([value]), name)

    def __call__(self, t: float) -> float:
        return float(np.interp(t, self.times_s, self.values))


@dataclass(frozen=True, eq=False)
class Zone:
    """A heater zone: ``power`` schedule [W] over the faces it covers (see module doc)."""

    name: str
    power: Schedule
    axial_m: tuple[float, float] | None = None
    angle_deg: tuple[float, float] | None = None
    faces: tuple[int, ...] | None = None

    def __post_init__(self):
        if self.faces is None and self.axial_m is None and self.angle_deg is None:
            raise ThermalInputError(f"zone {self.name!r}: give an axial range, an angle range or a face group")
        if self.axial_m is not None and not (self.axial_m[0] < self.axial_m[1]):
            raise ThermalInputError(f"zone {self.name!r}: axial range {tuple(self.axial_m)} m must have z0 < z1")
        if np.any(self.power.values < 0):
            raise ThermalInputError(f"zone {self.name!r}: heater power must be >= 0 W")

    def covers(self, centroid: np.ndarray) -> np.ndarray:
        n = len(centroid)
        if self.faces is not None:
            m = np.zeros(n, bool)
            idx = np.asarray(self.faces, int)
            if idx.size and (idx.min() < 0 or idx.max() >= n):
                raise ThermalInputError(f"zone {self.name!r}: face index out of range 0..{n - 1}")
            m[idx] = True
            return m
        m = np.ones(n, bool)
        if self.axial_m is not None:
            m &= (centroid[:, 2] >= self.axial_m[0]) & (centroid[:, 2] <= self.axial_m[1])
        if self.angle_deg is not None:
            a = np.degrees(np.arctan2(centroid[:, 1], centroid[:, 0])) % 360.0
            a0, a1 = self.angle_deg[0] % 360.0, self.angle_deg[1] % 360.0
            m &= ((a >= a0) & (a <= a1)) if a0 <= a1 else ((a >= a0) | (a <= a1))
        return m


def zone_faces(zones, centroid) -> np.ndarray:
    """(n_zones, n_faces) boolean membership; refuses overlaps and empty zones by name."""
    c = np.asarray(centroid, float)
    masks = np.array([z.covers(c) for z in zones]).reshape(len(zones), len(c))
    for k, z in enumerate(zones):
        if not masks[k].any():
            raise ThermalInputError(f"zone {z.name!r} covers no face of the mould (check its ranges, frame M)")
    both = masks.sum(axis=0) > 1
    if both.any():
        f = int(np.argmax(both))
        names = [z.name for k, z in enumerate(zones) if masks[k, f]]
        raise ThermalInputError(f"zones {' and '.join(repr(n) for n in names)} overlap ({int(both.sum())} faces, "
                                f"e.g. face {f}); a face belongs to one zone at most")
    return masks


def zone_flux(zones, centroid, area):
    """flux(t) -> (n,) [W/m^2]: each zone's power spread evenly over its area (0 outside zones)."""
    masks = zone_faces(zones, centroid)
    zone_area = masks @ np.asarray(area, float)

    def flux(t: float) -> np.ndarray:
        p = np.array([z.power(t) for z in zones])
        return (p / zone_area) @ masks

    return flux
