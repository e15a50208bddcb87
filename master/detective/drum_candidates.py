"""The drum kind's candidates: the powder physics a DAOR-vs-rpm table can reveal, one parameter each.

A candidate names the parameter it fits (the calibration's name, master.studies.calibrate
FIT_PARAMETERS), its search bounds, the signature it predicts on the table's statistics (mean DAOR,
image-to-image spread, cohesive index), and how its fitted value is carried to the mould
(``mould_values``: scenario keys, or {} when it is not transferable).  Adding a member is a small
class and a line in ``DRUM_CANDIDATES``.

Cohesion transfer (docs/detective.md, "Bond number").  SJKR: F_coh = k A with A = pi R delta the
contact area of two equal spheres of radius R at overlap delta (dem.contact.sjkr_area_pp); the
overlap under the sphere's own weight W = m g by the Hertz law W = (4/3) E* sqrt(R/2) delta^(3/2).
The granular Bond number of that contact,
    Bo = F_coh / W = (3/4) k (sqrt(2) pi / E*)^(2/3) (rho g)^(-1/3) R^(-1/3),
is held between the drum's spheres and the mould's: k_mould = k_drum (R_mould / R_drum)^(1/3)
(same material, so the same E* and rho).
"""
from __future__ import annotations

import math

from robomould.master.studies.calibrate import FIT_PARAMETERS

__all__ = ["DrumCandidate", "DRUM_CANDIDATES", "bond_number", "cohesion_for_radius", "SEPARATE_DRUM"]


def bond_number(ced_j_m3: float, radius_m: float, youngs_pa: float, poisson: float, density_kg_m3: float,
                g: float = 9.81) -> float:
    """Bo = F_coh / (m g) of two equal spheres pressed by one sphere's weight (module doc)."""
    e_star = youngs_pa / (2.0 * (1.0 - poisson ** 2))
    return 0.75 * ced_j_m3 * (math.sqrt(2.0) * math.pi / e_star) ** (2.0 / 3.0) * (density_kg_m3 * g) ** (-1.0 / 3.0) \
        * radius_m ** (-1.0 / 3.0)


def cohesion_for_radius(ced_j_m3: float, from_radius_m: float, to_radius_m: float) -> float:
    """The cohesion energy density at ``to_radius_m`` with the Bond number of ``ced_j_m3`` at
    ``from_radius_m`` (same material): k (R_to / R_from)^(1/3)."""
    return float(ced_j_m3) * (float(to_radius_m) / float(from_radius_m)) ** (1.0 / 3.0)


class DrumCandidate:
    """One effect: ``effect`` (verdict name), ``param`` (calibration name), ``key`` (scenario key),
    ``signature`` (statistic -> predicted change), ``mould_values``."""

    effect: str = ""
    param: str = ""
    signature: dict = {}

    @property
    def key(self) -> str:
        return f"powder.{self.param}"

    def bounds(self, scenario, radius_m: float) -> tuple[float, float]:
        """Search range at the drum's sphere radius (calibrate's defaults)."""
        return FIT_PARAMETERS[self.param][0]

    def nominal(self, scenario) -> float:
        return float(getattr(scenario.powder, self.param))

    def mould_values(self, value: float, drum_radius_m: float, scenario) -> tuple[dict, str]:
        """(scenario keys -> value for the mould, how it was carried)."""
        return {self.key: float(value)}, "as fitted (a material constant, independent of the sphere size)"


class RollingResistance(DrumCandidate):
    effect, param = "rolling_resistance", "rolling_friction"
    signature = {"mean_daor": "raised at every speed by about the same amount",
                 "spread": "about unchanged", "cohesive_index": "about unchanged"}

    def mould_values(self, value, drum_radius_m, scenario):
        # epsd2 torque mu_r R* |Fn|: a ratio of lengths, the same coefficient at any sphere size
        keys = {self.key: float(value), "powder.rolling_model": "epsd2" if value > 0 else "off"}
        return keys, "as fitted (epsd2's mu_r is dimensionless: the torque scales with R |Fn|)"


class Cohesion(DrumCandidate):
    effect, param = "cohesion", "cohesion_energy_density"
    signature = {"mean_daor": "raised most at the lowest speeds",
                 "spread": "raised (intermittent slumping)", "cohesive_index": "raised (rough interface)"}

    #: largest Bond number searched: beyond a few the bed moves as clumps and the interface has no angle
    BOND_MAX = 3.0

    def bounds(self, scenario, radius_m):
        """(0, the energy density of Bond number BOND_MAX at the drum's radius): the physical range in
        the one dimensionless group that sets cohesive flow, whatever the sphere size."""
        p = scenario.powder
        bo1 = bond_number(1.0, radius_m, p.youngs_modulus_pa, p.poisson_ratio, p.density_kg_m3)
        return 0.0, float(f"{self.BOND_MAX / bo1:.4g}")

    def mould_values(self, value, drum_radius_m, scenario):
        r_mould = float(scenario.powder.particle_radius_m)
        k = cohesion_for_radius(value, drum_radius_m, r_mould)
        keys = {self.key: k, "powder.cohesion_model": "sjkr" if k > 0 else "off"}
        return keys, (f"same Bond number: {value:.4g} J/m^3 on the drum's {1e3 * drum_radius_m:g} mm spheres x "
                      f"({1e3 * r_mould:g} / {1e3 * drum_radius_m:g})^(1/3) = {k:.4g} J/m^3 on the mould's")


class SlidingFriction(DrumCandidate):
    effect, param = "sliding_friction", "mu_pp"
    signature = {"mean_daor": "shifted at every speed, saturating at high friction (spheres cannot reach a high "
                              "DAOR by friction alone)", "spread": "about unchanged", "cohesive_index": "about unchanged"}


DRUM_CANDIDATES: dict[str, DrumCandidate] = {c.effect: c for c in (RollingResistance(), Cohesion(), SlidingFriction())}

#: which extra measurement separates two candidates that fit a table equally (pair sorted)
SEPARATE_DRUM = {
    ("cohesion", "rolling_resistance"): "measure at lower speeds (cohesion raises DAOR most at low speed, rolling "
                                        "resistance at every speed) and give the image-to-image spread (cohesion "
                                        "slumps intermittently)",
    ("rolling_resistance", "sliding_friction"): "measure at more and higher speeds, where friction alone saturates "
                                                "and rolling resistance keeps the angle rising",
    ("cohesion", "sliding_friction"): "measure at lower speeds and give the spread (cohesion slumps there, friction "
                                      "does not)",
}
