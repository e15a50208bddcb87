"""Scenario: the one configuration object, from TOML and CLI to the FMU parameters.

A scenario has sections ``robot``, ``mould``, ``motion``, ``powder`` and ``cosim``.
Every key is declared once below with its default, unit, allowed range and meaning;
an unknown key, a wrong type or an out-of-range value raises :class:`ScenarioError`
naming the key, the value and the allowed range.  Values are stored in the units
their names say (``_deg``, ``_rpm``, ``_m``, ``_kg`` ...); conversion to SI happens
where the models are built, never here.

The names are a public interface (scripts, sweeps, other tools use them): do not
rename a key, add new ones.
"""
from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import tomli_w

__all__ = ["Field", "Scenario", "ScenarioError", "SCHEMA", "parse_value", "short"]


class ScenarioError(ValueError):
    """A scenario key is unknown, mistyped or out of range (message names it)."""


SHORT = 60  # characters of a bad value a message quotes (a 50 MB value is not echoed in full)


def short(value: Any, limit: int = SHORT) -> str:
    """``repr(value)``, cut to ``limit`` characters with the total length said when longer: its
    first third and last two thirds, so that a long path keeps its file name."""
    text = repr(value)
    if len(text) <= limit:
        return text
    head = limit // 3
    return f"{text[:head]}...{text[len(text) - (limit - head):]} ({len(text)} characters)"


@dataclass(frozen=True)
class Field:
    """Declaration of one scenario key.

    kind: "float", "int", "bool", "str", "floats" (list of floats), "strs" (list of names),
    "float_or_auto" (a float, or the string "auto") or "int_or_auto" (an integer, or "auto").
    lo/hi: inclusive bounds unless lo_open/hi_open; for lists they bound each element.
    choices: allowed strings for "str" / allowed names for "strs".
    length: exact list length for "floats" (None = any).
    """

    default: Any
    kind: str
    unit: str
    doc: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] | None = None
    length: int | None = None

    def range_text(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        lo = "-inf" if self.lo is None else repr(self.lo)
        hi = "inf" if self.hi is None else repr(self.hi)
        txt = ("(" if self.lo_open else "[") + lo + ", " + hi + (")" if self.hi_open else "]")
        if self.kind in ("float_or_auto", "int_or_auto"):
            txt = "'auto' or " + txt
        if self.length is not None:
            txt = f"{self.length} values each in {txt}"
        return txt

    def _check_number(self, key: str, x: Any, whole: Any) -> float:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise ScenarioError(f"{key} = {short(whole)}: expected a number in {self.unit}, allowed {self.range_text()}")
        try:
            x = float(x)
        except OverflowError:  # an integer beyond any float
            raise ScenarioError(f"{key} = {short(whole)} {self.unit}: out of range, allowed {self.range_text()}") from None
        if not math.isfinite(x):
            raise ScenarioError(f"{key} = {short(whole)}: not finite; allowed {self.range_text()}")
        bad = False
        if self.lo is not None and (x < self.lo or (self.lo_open and x == self.lo)):
            bad = True
        if self.hi is not None and (x > self.hi or (self.hi_open and x == self.hi)):
            bad = True
        if bad:
            raise ScenarioError(f"{key} = {short(whole)} {self.unit}: out of range, allowed {self.range_text()}")
        return x

    def validate(self, key: str, value: Any) -> Any:
        k = self.kind
        if k == "float":
            return self._check_number(key, value, value)
        if k == "float_or_auto":
            if value == "auto":
                return "auto"
            return self._check_number(key, value, value)
        if k == "int_or_auto" and value == "auto":
            return "auto"
        if k in ("int", "int_or_auto"):
            if isinstance(value, bool) or not isinstance(value, int):
                if isinstance(value, float) and value.is_integer():
                    value = int(value)
                else:
                    raise ScenarioError(f"{key} = {short(value)}: expected an integer, allowed {self.range_text()}")
            self._check_number(key, value, value)
            return int(value)
        if k == "bool":
            if not isinstance(value, bool):
                raise ScenarioError(f"{key} = {short(value)}: expected true or false")
            return value
        if k == "str":
            if not isinstance(value, str):
                raise ScenarioError(f"{key} = {short(value)}: expected a string")
            if self.choices is not None and value not in self.choices:
                raise ScenarioError(f"{key} = {short(value)}: unknown option, allowed {self.range_text()}")
            return value
        if k == "floats":
            if not isinstance(value, (list, tuple)):
                raise ScenarioError(f"{key} = {short(value)}: expected a list of numbers, allowed {self.range_text()}")
            if self.length is not None and len(value) != self.length:
                raise ScenarioError(f"{key} = {short(value)}: expected {self.length} values, got {len(value)}")
            return [self._check_number(key, v, value) for v in value]
        if k == "strs":
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
                raise ScenarioError(f"{key} = {short(value)}: expected a list of names, allowed {self.range_text()}")
            for v in value:
                if self.choices is not None and v not in self.choices:
                    raise ScenarioError(f"{key}: unknown option {short(v)}, allowed {self.range_text()}")
            return list(value)
        raise AssertionError(f"bad field kind {k}")


F = Field
INF = math.inf

# --- the schema -----------------------------------------------------------------------
# Each section is its own block; keep new keys inside the section they belong to.

ROBOT = {
    "home_pose_deg": F([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], "floats", "deg",
                       "Joint angles J1..J6 of the home pose (our joint coordinates, see docs/conventions.md); "
                       "the mould axis must be horizontal there. Axis 5 rocks symmetrically about it.",
                       lo=-360.0, hi=360.0, length=6),
    "drive": F("pd_feedforward", "str", "-", "Servo structure of every joint.",
               choices=("pd_feedforward", "cascade")),
    "drive_bandwidth_hz": F(8.0, "float", "Hz", "Closed-loop bandwidth of the joint servos.",
                            lo=0.1, hi=200.0),
    "drive_damping_ratio": F(1.0, "float", "-", "Damping ratio of the joint servo loops.",
                             lo=0.05, hi=10.0),
    "extra_physics": F([], "strs", "-",
                       "Switchable extra physics, off by default: joint_friction (Coulomb + viscous), "
                       "joint_elasticity (gear spring-damper between motor and link), gravity_balancer "
                       "(J2 spring), sensor_delay, drive_gain (recorded torque = drive_gain x true torque), "
                       "rotor_inertia (reflected rotor inertia on a rigid joint, link side).",
                       choices=("joint_friction", "joint_elasticity", "gravity_balancer", "sensor_delay",
                                "drive_gain", "rotor_inertia")),
    "sensor_delay_s": F(0.002, "float", "s", "Measurement delay of the joint sensors (with extra_physics "
                        "'sensor_delay').", lo=0.0, hi=0.1),
    "coulomb_Nm": F([], "floats", "N m", "Coulomb friction per joint, link side (with 'joint_friction'); "
                    "empty = the robot data file's coulomb_Nm.", lo=0.0, hi=1e5),
    "viscous_Nm_s_rad": F([], "floats", "N m s/rad", "Viscous friction per joint, link side (with "
                          "'joint_friction'); empty = the data file's viscous_Nm_s_rad.", lo=0.0, hi=1e6),
    "gear_stiffness_Nm_rad": F([], "floats", "N m/rad", "Drive-train torsional stiffness per joint, link side "
                               "(with 'joint_elasticity'); empty = the data file's gear_stiffness_Nm_rad.",
                               lo=0.0, hi=1e10, lo_open=True),
    "rotor_inertia_kgm2": F([], "floats", "kg m^2", "Rotor inertia per joint, motor side (link side = x "
                            "gear_ratio^2; with 'joint_elasticity' or 'rotor_inertia'); empty = the data file's "
                            "rotor_inertia_kgm2.", lo=0.0, hi=10.0),
    "balancer_preload_N": F("auto", "float_or_auto", "N", "J2 balancer spring preload F0 (with "
                            "'gravity_balancer'); 'auto' = the data file's preload_N.", lo=0.0, hi=1e6),
    "balancer_stiffness_N_m": F("auto", "float_or_auto", "N/m", "J2 balancer spring rate k (with "
                                "'gravity_balancer'); 'auto' = the data file's stiffness_N_m.", lo=0.0, hi=1e8),
    "drive_gain": F([], "floats", "-", "Per joint recorded / true torque (with 'drive_gain': a torque "
                    "constant or current-sensor scale error); empty = 1 for every joint.", lo=0.0, hi=5.0,
                    lo_open=True),
    "payload_extra_mass_kg": F(0.0, "float", "kg", "A point mass on the flange beyond the mould (tooling, "
                               "hoses, a payload error); negative = the mould model is too heavy. Always "
                               "active (in-model), 0 = none.", lo=-1000.0, hi=1000.0),
    "payload_extra_com_m": F([0.0, 0.0, 0.0], "floats", "m", "Position of payload_extra_mass_kg in the flange "
                             "frame (DH frame 6: z along the J6 axis).", lo=-3.0, hi=3.0, length=3),
    "stribeck_Nm": F([], "floats", "N m", "Stribeck excess of static over Coulomb friction per joint, link side "
                     "(with 'joint_friction': tau_f = (coulomb + stribeck exp(-(q'/v_st)^2)) tanh(q'/v_s) + viscous "
                     "q'); empty = 0 (no Stribeck term).", lo=0.0, hi=1e5),
    "stribeck_velocity_rad_s": F([], "floats", "rad/s", "Stribeck velocity v_st per joint (with stribeck_Nm); "
                                 "empty = 0.2 rad/s.", lo=0.0, hi=10.0, lo_open=True),
    "link_mass_delta_kg": F([], "floats", "kg", "Correction of each moving body's mass (in-model; body 6 = the "
                            "flange link), added to the data file's; empty = none. Frames and order: "
                            "docs/detective.md (link_inertials).", lo=-1e4, hi=1e4),
    "link_first_moment_delta_kg_m": F([], "floats", "kg m", "Correction of each body's first moment m c, 3 per "
                                      "body (x, y, z in the exported URDF's link frame); empty = none.",
                                      lo=-1e5, hi=1e5),
    "link_inertia_delta_kgm2": F([], "floats", "kg m^2", "Correction of each body's inertia about its URDF link "
                                 "frame's origin, 6 per body (xx, xy, xz, yy, yz, zz); empty = none.",
                                 lo=-1e6, hi=1e6),
    "internal_step_s": F(5e-4, "float", "s", "Step of the robot's own integrator.", lo=1e-6, hi=1e-2),
    "j6_unlimited": F(False, "bool", "-", "true: J6 has no position limit (slip rings), needed for a "
                      "continuous roll (motion.alternate = false); false: the datasheet +-360 deg."),
}

MOULD = {
    "mass_kg": F(80.0, "float", "kg", "Mass of mould and frame (rigid payload on the flange).",
                 lo=0.0, hi=1000.0, lo_open=True),
    "flange_offset_m": F(0.75, "float", "m", "Distance from the flange to M's origin (the liner centre) "
                         "along the J6 axis.", lo=0.0, hi=3.0),
    "geometry": F("liner", "str", "-", "Mould shape: the built-in hydrogen-tank liner or a user mesh.",
                  choices=("liner", "mesh")),
    "mesh_path": F("", "str", "-", "STL/OBJ/PLY mesh in frame M (metres) when geometry = 'mesh'."),
    "liner_radius_m": F(0.16, "float", "m", "Inner radius of the liner's cylinder and domes.",
                        lo=0.01, hi=2.0),
    "liner_length_m": F(0.80, "float", "m", "Length of the liner's cylindrical part (domes excluded).",
                        lo=0.0, hi=10.0),
    "mesh_segments": F(48, "int", "-", "Triangles around the circumference of the built-in liner mesh.",
                       lo=8, hi=512),
    "inertia_kgm2": F([], "floats", "kg m^2", "Principal inertia (Ixx, Iyy, Izz about M's origin, M axes); "
                      "empty = thin shell of mass_kg over the mould mesh.", lo=0.0, hi=1e4),
}

MOTION = {
    "rocking_angle_deg": F(50.0, "float", "deg", "FULL swing of axis 5 between its two outermost "
                           "positions (symmetric about the home pose: +-half of it).",
                           lo=0.0, hi=300.0, lo_open=True),
    "rotations_per_half_rock": F(2.0, "float", "-", "Turns of axis 6 while axis 5 goes from one outermost "
                                 "position to the other.", lo=0.0, hi=100.0, lo_open=True),
    "roll_speed_rpm": F(8.0, "float", "rpm", "Mean roll speed of axis 6 over a half-rock (half-rock time = "
                        "rotations_per_half_rock / speed); the cruise between the smooth reversals is slightly "
                        "higher, see docs/robot.md.", lo=0.0, hi=100.0, lo_open=True),
    "alternate": F(True, "bool", "-", "true: axis 6 turns back on the way back; false: keeps turning "
                   "(needs an unlimited J6, as with slip rings)."),
    "periods": F(1.0, "float", "-", "Number of full rock periods (there and back).", lo=0.0, hi=1000.0,
                 lo_open=True),
    "blend_time_s": F(1.0, "float", "s", "Duration of each smooth (half-sine, continuous acceleration) "
                      "reversal of axes 5 and 6, centred on the outermost positions; at most a half-rock.",
                      lo=0.0, hi=60.0, lo_open=True),
}

POWDER = {
    "mass_kg": F(5.0, "float", "kg", "Powder mass in the mould.", lo=0.0, hi=1000.0, lo_open=True),
    "particle_radius_m": F(0.01, "float", "m", "Sphere radius (mean, for a size distribution).",
                           lo=1e-5, hi=0.1),
    "radius_spread": F(0.0, "float", "-", "Relative half-width of a uniform radius distribution "
                       "(0 = monodisperse).", lo=0.0, hi=0.5),
    "density_kg_m3": F(916.0, "float", "kg/m^3", "Particle material density (HDPE).", lo=1.0, hi=20000.0),
    "youngs_modulus_pa": F(5e6, "float", "Pa", "Young's modulus (soft, so the step is not microseconds).",
                           lo=1e3, hi=1e12),
    "poisson_ratio": F(0.3, "float", "-", "Poisson's ratio.", lo=0.0, hi=0.5, hi_open=True),
    "restitution": F(0.5, "float", "-", "Coefficient of restitution (particle-particle and particle-wall).",
                     lo=0.0, hi=1.0, lo_open=True),
    "mu_pp": F(0.8, "float", "-", "Sliding friction particle-particle (the paper's mu_s-s).", lo=0.0, hi=10.0),
    "mu_pw": F(0.3, "float", "-", "Sliding friction particle-mould wall (the paper's mu_s-b).",
               lo=0.0, hi=10.0),
    "rolling_model": F("off", "str", "-", "Rolling resistance model: off, or LIGGGHTS' epsd2.",
                       choices=("off", "epsd2")),
    "rolling_friction": F(0.0, "float", "-", "Rolling resistance coefficient mu_r (with rolling_model = "
                          "'epsd2').", lo=0.0, hi=1.0),
    "cohesion_model": F("off", "str", "-", "Cohesion model: off, or LIGGGHTS' sjkr.", choices=("off", "sjkr")),
    "cohesion_energy_density": F(0.0, "float", "J/m^3", "Cohesion energy density k particle-particle (with "
                                 "cohesion_model = 'sjkr').", lo=0.0, hi=1e8),
    "wall_cohesion_energy_density": F(0.0, "float", "J/m^3", "Cohesion energy density particle-wall (with "
                                      "cohesion_model = 'sjkr'); its own key, as a wall is another material than "
                                      "the grain; 0 = no cohesion at the wall.", lo=0.0, hi=1e8),
    "limit_force": F(False, "bool", "-", "true: normal force limited at zero (LIGGGHTS limitForce on); "
                     "false: may turn tensile near separation (LIGGGHTS default)."),
    "time_step_s": F("auto", "float_or_auto", "s", "DEM time step; 'auto' = a fixed fraction of the "
                     "Rayleigh time.", lo=0.0, hi=1e-2, lo_open=True),
    "seed": F(1, "int", "-", "Random seed for filling (same seed, same run).", lo=0, hi=2**31 - 1),
    "threads": F("auto", "int_or_auto", "-", "numba threads for the DEM kernels; 'auto' = measured during "
                 "the run: the faster of 1, 2, ... up to the cores this process may use, divided among the runs "
                 "that share them (a study's worker gets cores / workers; dem/threads.py, "
                 "scenario.build.dem_threads). Capped at the cores numba sees.", lo=1, hi=1024),
}

COSIM = {
    "coupling_interval_s": F(2e-3, "float", "s", "Communication step between the FMUs (fixed scheme; "
                             "initial step for the adaptive one).", lo=1e-6, hi=1.0),
    "end_time_s": F("auto", "float_or_auto", "s", "End time; 'auto' = motion.periods full periods.",
                    lo=0.0, hi=1e6, lo_open=True),
    "algorithm": F("jacobi", "str", "-", "Coupling scheme.",
                   choices=("jacobi", "gauss_seidel_robot_first", "gauss_seidel_powder_first",
                            "iterative")),
    "extrapolation": F("zoh", "str", "-", "Input approximation of every connection: zero-order hold or "
                       "linear extrapolation.", choices=("zoh", "linear")),
    "adaptive": F(False, "bool", "-", "Adapt the interval to the interface energy residual."),
    "adaptive_tolerance_j": F(1e-3, "float", "J", "Target interface energy residual per step.",
                              lo=0.0, hi=1e6, lo_open=True),
    "min_interval_s": F(1e-4, "float", "s", "Smallest interval of the adaptive scheme.", lo=1e-6, hi=1.0),
    "max_interval_s": F(1e-2, "float", "s", "Largest interval of the adaptive scheme.", lo=1e-6, hi=1.0),
    "output_interval_s": F(0.01, "float", "s", "Sampling interval of recorded results.", lo=1e-6, hi=10.0),
    "checkpoint_interval_s": F(5.0, "float", "s", "Simulated time between FMU-state checkpoints.",
                               lo=0.0, hi=1e6, lo_open=True),
    "settle_time_s": F(1.0, "float", "s", "Bed settling time before the motion starts.", lo=0.0, hi=100.0),
    "max_iterations": F(20, "int", "-", "Iterative scheme: most iterations per step (rollback with FMU "
                        "states) before the step counts as not converged.", lo=1, hi=1000),
    "iteration_rtol": F(1e-6, "float", "-", "Iterative scheme: relative change of every exchanged value "
                        "below which a step has converged.", lo=1e-15, hi=1.0, lo_open=False),
    "iteration_atol": F(1e-9, "float", "-", "Iterative scheme: absolute change (in each value's SI unit) "
                        "below which a step has converged.", lo=0.0, hi=1e6),
}

# [thermal]: the heated mould wall and the polymer it grows (robomould.thermal; docs/thermal.md).
# Temperatures are in degC (the process's unit; -273.15 degC is absolute zero and refused); every
# schedule is a list of values at the times of thermal.schedule_times_s (one value = constant).
ZERO_C = -273.15
MAX_ZONES = 4  # heater zones a scenario (and the MouldThermal FMU) carries: thermal.zone1_* .. zone4_*

THERMAL = {
    "enabled": F(True, "bool", "-", "Run the thermal model after the DEM period: wall temperatures, the polymer "
                 "layer in mm and the cycle time to pool exhaustion (docs/thermal.md)."),
    "wall_material": F("steel", "str", "-", "Mould wall material: handbook rho, c, k (Incropera & DeWitt, table "
                       "A.1: AISI 1010 steel; aluminium 6061).", choices=("steel", "aluminium")),
    "wall_thickness_m": F(0.003, "float", "m", "Mould wall thickness (lumped through it: Biot number h e / k << 1, "
                          "checked).", lo=0.0, hi=0.05, lo_open=True),
    "wall_region_axial_m": F([], "floats", "m", "A region of the wall with its own thickness "
                             "(wall_region_thickness_m): axial range [z0, z1] along z_M; with wall_region_angle_deg "
                             "empty too = no region (the mismatch detective's mould_wall finding writes it).",
                             lo=-10.0, hi=10.0),
    "wall_region_angle_deg": F([], "floats", "deg", "The region's angle range [a0, a1] about z_M from x_M (may "
                               "wrap through 0); empty = all the way round.", lo=-360.0, hi=360.0),
    "wall_region_thickness_m": F("auto", "float_or_auto", "m", "Wall thickness inside the region; 'auto' = "
                                 "wall_thickness_m.", lo=0.0, hi=0.05, lo_open=True),
    "wall_density_kg_m3": F("auto", "float_or_auto", "kg/m^3", "Wall density; 'auto' = wall_material's.",
                            lo=100.0, hi=25000.0),
    "wall_specific_heat_J_kgK": F("auto", "float_or_auto", "J/(kg K)", "Wall specific heat; 'auto' = "
                                  "wall_material's.", lo=10.0, hi=5000.0),
    "wall_conductivity_W_mK": F("auto", "float_or_auto", "W/(m K)", "Wall conductivity (also along the shell "
                                "between faces); 'auto' = wall_material's.", lo=0.01, hi=1000.0),
    "heating": F("zones", "str", "-", "What heats the mould: the robotic cell's heater zones, or an oven (air "
                 "temperature schedule).", choices=("zones", "oven")),
    "schedule_times_s": F([0.0], "floats", "s", "Times of every schedule's points (strictly increasing; "
                          "piecewise linear between, held before the first and after the last).", lo=0.0, hi=1e6),
    "oven_air_degC": F([300.0], "floats", "degC", "Oven air temperature schedule (with heating = 'oven').",
                       lo=ZERO_C, hi=1000.0, lo_open=True),
    "oven_h_W_m2K": F(20.0, "float", "W/(m^2 K)", "Oven air -> wall coefficient, convective + linearised "
                      "radiative (with heating = 'oven'; Crawford & Throne 2002: 10-30).", lo=0.0, hi=1000.0),
    "zone_control": F("setpoint", "str", "-", "Heater zones driven by a power schedule, or by a set-point schedule "
                      "through a proportional controller of zone_gain_W_K limited to [0, zone_max_power_W].",
                      choices=("power", "setpoint")),
}
for _k in range(1, MAX_ZONES + 1):
    THERMAL.update({
        f"zone{_k}_axial_m": F([], "floats", "m", f"Heater zone {_k}: axial range [z0, z1] along z_M (frame M); "
                               "empty = the whole length.", lo=-10.0, hi=10.0),
        f"zone{_k}_angle_deg": F([], "floats", "deg", f"Heater zone {_k}: angle range [a0, a1] about z_M from x_M "
                                 "(right-handed, may wrap through 0); empty = all the way round.",
                                 lo=-360.0, hi=360.0),
        f"zone{_k}_mesh_group": F("", "str", "-", f"Heater zone {_k}: a face group of the user mesh (the name of "
                                  "a 'g' or 'o' group of the OBJ file mould.mesh_path) in place of the axial and "
                                  "angle ranges; '' = none."),
        f"zone{_k}_power_W": F([], "floats", "W", f"Heater zone {_k}: power schedule "
                               "spread evenly over the zone's area (zone_control = 'power'); empty = no zone "
                               f"{_k}.", lo=0.0, hi=1e6),
        f"zone{_k}_setpoint_degC": F([250.0] if _k == 1 else [], "floats", "degC", f"Heater zone {_k}: wall temperature set-point schedule "
                                     "(zone_control = 'setpoint'); empty = no zone " f"{_k}.",
                                     lo=ZERO_C, hi=1000.0, lo_open=True),
    })
THERMAL.update({
    "controller_fmu": F("", "str", "-", "An external zone controller FMU (path) in place of the built-in "
                        "proportional law: inputs zone<k>.setpoint, zone<k>.temperature [K], outputs zone<k>.power "
                        "[W] (docs/fmus.md; examples/zone_pi_controller.py); '' = built-in."),
    "zone_max_power_W": F(8000.0, "float", "W", "Largest power of a set-point-controlled zone.", lo=0.0, hi=1e6,
                          lo_open=True),
    "zone_gain_W_K": F(500.0, "float", "W/K", "Proportional gain of the set-point controller: power = gain x "
                       "(set-point - zone's mean wall temperature), limited.", lo=0.0, hi=1e7, lo_open=True),
    "fan_level": F([0.0], "floats", "-", "Cooling fans' level schedule, 0 (off) to 1 (full); acts evenly on the "
                   "rotating mould.", lo=0.0, hi=1.0),
    "fan_h_W_m2K": F(40.0, "float", "W/(m^2 K)", "Wall -> ambient coefficient of the fans at full level.",
                     lo=0.0, hi=1000.0),
    "loss_h_W_m2K": F(8.0, "float", "W/(m^2 K)", "Wall -> ambient coefficient at all times (natural convection "
                      "+ linearised radiation of the outside).", lo=0.0, hi=1000.0),
    "ambient_degC": F(20.0, "float", "degC", "Ambient (cell) air temperature.", lo=ZERO_C, hi=1000.0,
                      lo_open=True),
    "initial_degC": F(20.0, "float", "degC", "Temperature of wall, internal air and powder at the cycle start.",
                      lo=ZERO_C, hi=1000.0, lo_open=True),
    "h_air_W_m2K": F(10.0, "float", "W/(m^2 K)", "Wall (or layer) -> internal air coefficient (natural "
                     "convection in a slowly turning mould).", lo=0.0, hi=1000.0, lo_open=True),
    "h_contact_W_m2K": F(100.0, "float", "W/(m^2 K)", "Wall (or layer) -> touching powder contact coefficient "
                         "(order of magnitude of powder beds on a hot wall; calibrate against a PIAT trace).",
                         lo=0.0, hi=1e5, lo_open=True),
    "tack_degC": F(110.0, "float", "degC", "HDPE tack temperature: powder sticks to a surface above it "
                   "(Crawford & Throne, Rotational Molding Technology, 2002).", lo=ZERO_C, hi=1000.0,
                   lo_open=True),
    "melt_degC": F(130.0, "float", "degC", "HDPE peak melting temperature (Crawford & Throne 2002); >= "
                   "tack_degC.", lo=ZERO_C, hi=1000.0, lo_open=True),
    "polymer_specific_heat_J_kgK": F(2300.0, "float", "J/(kg K)", "HDPE specific heat averaged over the heating "
                                     "range (Crawford & Throne 2002). The solid density is powder.density_kg_m3.",
                                     lo=100.0, hi=10000.0),
    "polymer_latent_heat_J_kg": F(2.0e5, "float", "J/kg", "HDPE latent heat of melting (Crawford & Throne 2002).",
                                  lo=0.0, hi=1e6),
    "polymer_conductivity_W_mK": F(0.4, "float", "W/(m K)", "Conductivity of the deposited HDPE layer "
                                   "(Crawford & Throne 2002).", lo=0.01, hi=10.0),
    "cycle_end_s": F("auto", "float_or_auto", "s", "End of the heating cycle; 'auto' = when the powder pool is "
                     "exhausted (at most max_cycle_s).", lo=0.0, hi=1e6, lo_open=True),
    "max_cycle_s": F(3600.0, "float", "s", "Cap of an 'auto' cycle: a pool that outlasts it is reported, not "
                     "hidden.", lo=0.0, hi=1e6, lo_open=True),
    "time_step_s": F(10.0, "float", "s", "Thermal time step (backward Euler, first order).", lo=0.01, hi=600.0),
    "map_times_s": F([], "floats", "s", "Times of the stored wall-temperature maps (increasing); empty = six "
                     "evenly spaced over the cycle, its end included.", lo=0.0, hi=1e6),
    "contact_coverage_kappa": F(0.0, "float", "-", "Coarse-graining rule: each face's contact fraction is divided "
                                "by the chance that a face under the bed carries a sphere contact, 1 - exp(-kappa "
                                "A_f / (pi r^2)), r = powder.particle_radius_m, so the cycle no longer depends on the "
                                "sphere size (docs/thermal.md, coarse-graining: 0.58 measured on the default liner); "
                                "0 = off, the contact fraction as the DEM counts it.", lo=0.0, hi=100.0),
    "pool_contact_exponent": F(0.33, "float", "-", "Pool depletion: each face's contact fraction is the simulated "
                               "period's times (pool mass / charge)^exponent; 0.33: the wetted arc of a bed segment "
                               "in a horizontal cylinder grows as its fill^(1/3) (docs/thermal.md). Below 1, so a "
                               "pool empties in finite time.", lo=0.0, hi=3.0),
})

# every [thermal] key acts only with the model on; the heating and control options under their switch
THERMAL_NEEDS: tuple[tuple[str, str, tuple], ...] = tuple(
    [(f"thermal.{k}", "thermal.enabled", (True,)) for k in THERMAL if k != "enabled"]
    + [(f"thermal.{k}", "thermal.heating", ("oven",)) for k in ("oven_air_degC", "oven_h_W_m2K")]
    + [(f"thermal.{k}", "thermal.heating", ("zones",)) for k in THERMAL
       if k.startswith("zone")]
    + [(f"thermal.zone{i}_power_W", "thermal.zone_control", ("power",)) for i in range(1, MAX_ZONES + 1)]
    + [(f"thermal.{k}", "thermal.zone_control", ("setpoint",)) for k in
       [f"zone{i}_setpoint_degC" for i in range(1, MAX_ZONES + 1)] + ["zone_max_power_W", "zone_gain_W_K",
                                                                       "controller_fmu"]]
    + [("thermal.max_cycle_s", "thermal.cycle_end_s", ("auto",))]
    + [(f"thermal.zone{i}_mesh_group", "mould.geometry", ("mesh",)) for i in range(1, MAX_ZONES + 1)])


def _check_range(key: str, v, unit: str) -> None:
    """A [from, to] range key of [thermal] (a heater zone's, the wall region's): empty, or two values,
    an axial one increasing."""
    if v and len(v) != 2:
        raise ScenarioError(f"thermal.{key} = {short(v)}: expected 2 values [from, to] in {unit}, or an empty list")
    if unit == "m" and v and not v[0] < v[1]:
        raise ScenarioError(f"thermal.{key} = {short(v)} m: expected z0 < z1")


def _check_thermal(t: Mapping[str, Any], explicit: frozenset[str]) -> None:
    """[thermal] consistency the per-key ranges cannot see (the mesh-dependent zone checks, overlap
    and coverage, are robomould.scenario.thermal.thermal_preflight's)."""
    if not t["enabled"]:
        return
    if t["tack_degC"] > t["melt_degC"]:
        raise ScenarioError(f"thermal.tack_degC = {t['tack_degC']!r} degC is above thermal.melt_degC = "
                            f"{t['melt_degC']!r} degC: powder turns tacky before it melts (tack <= melt)")
    times = t["schedule_times_s"]
    if not times:
        raise ScenarioError("thermal.schedule_times_s = []: give at least one time (e.g. [0.0] for constant schedules)")
    for i in range(1, len(times)):
        if not times[i] > times[i - 1]:
            raise ScenarioError(f"thermal.schedule_times_s = {short(times)}: out of order at point {i + 1} "
                                f"({times[i]!r} s after {times[i - 1]!r} s); times must increase strictly")
    schedules = ["fan_level"] + (["oven_air_degC"] if t["heating"] == "oven" else [])
    zone_keys = [f"zone{k}_{'power_W' if t['zone_control'] == 'power' else 'setpoint_degC'}"
                 for k in range(1, MAX_ZONES + 1)]
    if t["heating"] == "zones":
        schedules += [k for k in zone_keys if t[k]]
        if not any(t[k] for k in zone_keys):
            raise ScenarioError(f"thermal.heating = 'zones' with thermal.zone_control = {t['zone_control']!r} needs "
                                f"at least one heater zone: give thermal.{zone_keys[0]} (a schedule)")
        for k in range(1, MAX_ZONES + 1):
            group = t[f"zone{k}_mesh_group"]
            if group and not t[zone_keys[k - 1]]:
                raise ScenarioError(f"thermal.zone{k}_mesh_group = {group!r} has no effect: heater zone {k} has no "
                                    f"schedule; give thermal.{zone_keys[k - 1]} or remove thermal.zone{k}_mesh_group")
            if group and (t[f"zone{k}_axial_m"] or t[f"zone{k}_angle_deg"]):
                raise ScenarioError(f"thermal.zone{k}_mesh_group = {group!r} together with thermal.zone{k}_axial_m / "
                                    f"_angle_deg: a zone is either a face group or ranges; give one of them")
            for rng, unit in (("axial_m", "m"), ("angle_deg", "deg")):
                key = f"zone{k}_{rng}"
                v = t[key]
                if v and not t[zone_keys[k - 1]]:
                    raise ScenarioError(f"thermal.{key} = {short(v)} has no effect: heater zone {k} has no "
                                        f"schedule; give thermal.{zone_keys[k - 1]} or remove thermal.{key}")
                _check_range(key, v, unit)
    _check_range("wall_region_axial_m", t["wall_region_axial_m"], "m")
    _check_range("wall_region_angle_deg", t["wall_region_angle_deg"], "deg")
    for key in schedules:
        v = t[key]
        if len(v) not in (1, len(times)):
            raise ScenarioError(f"thermal.{key} = {short(v)}: {len(v)} values for the {len(times)} times of "
                                "thermal.schedule_times_s (give one value per time, or one value for a constant)")
    maps = t["map_times_s"]
    for i in range(1, len(maps)):
        if not maps[i] > maps[i - 1]:
            raise ScenarioError(f"thermal.map_times_s = {short(maps)}: out of order at point {i + 1}; "
                                "times must increase strictly")
    end = t["cycle_end_s"] if t["cycle_end_s"] != "auto" else t["max_cycle_s"]
    if maps and maps[-1] > end:
        raise ScenarioError(f"thermal.map_times_s: {maps[-1]!r} s lies after the cycle's end ({end!r} s, "
                            f"thermal.{'cycle_end_s' if t['cycle_end_s'] != 'auto' else 'max_cycle_s'})")
    if t["time_step_s"] > end:
        raise ScenarioError(f"thermal.time_step_s = {t['time_step_s']!r} s is longer than the cycle ({end!r} s)")

SCHEMA: dict[str, dict[str, Field]] = {
    "robot": ROBOT, "mould": MOULD, "motion": MOTION, "powder": POWDER, "cosim": COSIM,
    "thermal": THERMAL,
}


def parse_value(key: str, text: str) -> Any:
    """Parse a CLI string for ``key`` (e.g. from ``--set key=value``) with TOML syntax rules."""
    field = _field(key)
    if "\n" in text or "\r" in text:
        raise ScenarioError(f"{key} = {short(text)}: one line expected (a value, not TOML text)")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text  # bare word: a string option
    except RecursionError:
        raise ScenarioError(f"{key} = {short(text)}: nested too deeply") from None
    except ValueError as e:  # e.g. an integer of more digits than Python converts
        raise ScenarioError(f"{key} = {short(text)}: not a valid value ({short(str(e), 80)})") from None
    return field.validate(key, value)


def _field(key: str) -> Field:
    sec, _, name = key.partition(".")
    if sec not in SCHEMA:
        raise ScenarioError(f"unknown scenario section {sec!r} in key {key!r}; sections: {', '.join(SCHEMA)}")
    if name not in SCHEMA[sec]:
        raise ScenarioError(f"unknown scenario key {key!r}; keys of [{sec}]: {', '.join(SCHEMA[sec])}")
    return SCHEMA[sec][name]


class _Section:
    __slots__ = ("_name", "_values")

    def __init__(self, name: str, values: dict[str, Any]):
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_values", values)

    def __getattr__(self, item: str) -> Any:
        try:
            return self._values[item]
        except KeyError:
            raise AttributeError(f"scenario has no key {self._name}.{item}") from None

    def __setattr__(self, key, value):
        raise AttributeError("scenarios are immutable; use Scenario.with_values()")

    def as_dict(self) -> dict[str, Any]:
        return dict(self._values)


# Options that act only under a switch: (key, switch key, the switch's values that enable it).
# A key the user set explicitly to a value other than its default while its switch is off has
# no effect, and silently ignoring it would hide a mistake: it is refused, naming the switch.
NEEDS_SWITCH: tuple[tuple[str, str, tuple], ...] = (
    ("powder.rolling_friction", "powder.rolling_model", ("epsd2",)),
    ("powder.cohesion_energy_density", "powder.cohesion_model", ("sjkr",)),
    ("powder.wall_cohesion_energy_density", "powder.cohesion_model", ("sjkr",)),
    ("robot.sensor_delay_s", "robot.extra_physics", ("sensor_delay",)),
    ("cosim.adaptive_tolerance_j", "cosim.adaptive", (True,)),
    ("cosim.min_interval_s", "cosim.adaptive", (True,)),
    ("cosim.max_interval_s", "cosim.adaptive", (True,)),
    ("cosim.max_iterations", "cosim.algorithm", ("iterative",)),
    ("cosim.iteration_rtol", "cosim.algorithm", ("iterative",)),
    ("cosim.iteration_atol", "cosim.algorithm", ("iterative",)),
    ("mould.mesh_path", "mould.geometry", ("mesh",)),
    ("mould.liner_radius_m", "mould.geometry", ("liner",)),
    ("mould.liner_length_m", "mould.geometry", ("liner",)),
    ("mould.mesh_segments", "mould.geometry", ("liner",)),
) + THERMAL_NEEDS


def _switched_on(switch_value: Any, enabling: tuple) -> bool:
    if isinstance(switch_value, list):  # a list of names (robot.extra_physics): any of them
        return any(v in switch_value for v in enabling)
    return switch_value in enabling


class Scenario:
    """Immutable, validated scenario.  ``sc.motion.rocking_angle_deg`` or ``sc["motion.rocking_angle_deg"]``.

    ``explicit`` is the set of dotted keys the user gave (in the file, ``--set``, a sweep's
    ``--vary``); every other key holds its default.  The checks that refuse an option without
    effect, and a value a scheme would otherwise clamp, apply to explicit keys only, so a
    default never turns a valid scenario into an error.  Default ``explicit``: the keys in
    ``data``.
    """

    def __init__(self, data: Mapping[str, Mapping[str, Any]] | None = None, source: str = "<defaults>",
                 explicit: frozenset[str] | set[str] | None = None):
        if data is not None and not isinstance(data, Mapping):
            raise ScenarioError(f"scenario {source}: expected tables of keys, got {type(data).__name__}")
        data = dict(data or {})
        values: dict[str, dict[str, Any]] = {}
        for sec in data:
            if sec not in SCHEMA:
                raise ScenarioError(f"unknown scenario section [{str(sec)[:SHORT]}] in {source}; sections: {', '.join(SCHEMA)}")
            if not isinstance(data[sec], Mapping):
                raise ScenarioError(f"[{sec}] in {source} must be a table")
        given_keys = set()
        for sec, fields in SCHEMA.items():
            given = dict(data.get(sec, {}))
            for name in given:
                if name not in fields:
                    raise ScenarioError(f"unknown scenario key {sec}.{str(name)[:SHORT]} in {source}; "
                                        f"keys of [{sec}]: {', '.join(fields)}")
                given_keys.add(f"{sec}.{name}")
            values[sec] = {name: f.validate(f"{sec}.{name}", given.get(name, f.default))
                           for name, f in fields.items()}
        self.explicit: frozenset[str] = frozenset(given_keys if explicit is None else explicit)
        c = values["cosim"]
        if c["adaptive"] and "cosim.coupling_interval_s" not in self.explicit:
            # the initial adaptive interval's default is the fixed default brought into [min, max]
            # (a derived default, not a clamp of a value the user gave)
            c["coupling_interval_s"] = min(max(c["coupling_interval_s"], c["min_interval_s"]), c["max_interval_s"])
        self._values = values
        self.source = source
        for sec in SCHEMA:
            setattr(self, sec, _Section(sec, values[sec]))
        self._check_consistency()

    def is_explicit(self, key: str) -> bool:
        """True when the user gave ``key`` (file, --set, --vary); False when it holds its default."""
        _field(key)
        return key in self.explicit

    def _check_consistency(self) -> None:
        c = self._values["cosim"]
        if c["min_interval_s"] > c["max_interval_s"]:
            raise ScenarioError(f"cosim.min_interval_s = {c['min_interval_s']} exceeds cosim.max_interval_s = "
                                f"{c['max_interval_s']}")
        m = self._values["mould"]
        if m["geometry"] == "mesh" and not m["mesh_path"]:
            raise ScenarioError("mould.geometry = 'mesh' needs mould.mesh_path")
        if m["inertia_kgm2"] and len(m["inertia_kgm2"]) != 3:
            raise ScenarioError(f"mould.inertia_kgm2 = {short(m['inertia_kgm2'])}: expected 3 values or an empty list")
        _check_thermal(self._values["thermal"], self.explicit)
        for key, switch, enabling in NEEDS_SWITCH:
            if key not in self.explicit or self[key] == _field(key).default:
                continue
            if not _switched_on(self[switch], enabling):
                want = enabling[0]
                how = (f"add {want!r} to {switch}" if isinstance(self[switch], list)
                       else f"set {switch} = {_toml_word(want)}")
                raise ScenarioError(f"{key} = {short(self[key])} has no effect with {switch} = "
                                    f"{_toml_word(self[switch])}; {how} to use it, or remove {key}")
        from robomould.scenario.errors import UserError
        from robomould.scenario.ticks import exact_ticks
        try:  # intervals the master counts in whole 1 ns ticks
            for k in ("coupling_interval_s", "output_interval_s", "min_interval_s", "max_interval_s"):
                exact_ticks(c[k], f"cosim.{k}")
        except UserError as e:
            raise ScenarioError(str(e)) from None
        if (c["adaptive"] and "cosim.coupling_interval_s" in self.explicit
                and not c["min_interval_s"] <= c["coupling_interval_s"] <= c["max_interval_s"]):
            raise ScenarioError(f"cosim.coupling_interval_s = {c['coupling_interval_s']!r} s (the adaptive scheme's "
                                f"initial interval) lies outside [cosim.min_interval_s, cosim.max_interval_s] = "
                                f"[{c['min_interval_s']!r}, {c['max_interval_s']!r}] s")

    # --- construction ---------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> "Scenario":
        """Read a TOML scenario (None = all defaults) and apply dotted-key overrides."""
        data: dict[str, dict[str, Any]] = {}
        source = "<defaults>"
        if path is not None:
            p = Path(path)
            if str(path) == "":
                raise ScenarioError("scenario file '': empty path; give a scenario TOML file or leave it out")
            if p.is_dir():
                raise ScenarioError(f"scenario file {short(str(p))} is a folder; give the scenario TOML file "
                                    f"inside it (e.g. {str(p / 'scenario.toml')!r})")
            if not p.exists():
                raise ScenarioError(f"scenario file {short(str(p))} does not exist")
            if not p.is_file():  # a device or a pipe: /dev/zero would be read forever, /dev/null run the defaults
                raise ScenarioError(f"scenario file {short(str(p))} is not a regular file (a device or pipe); give "
                                    "the scenario TOML file")
            try:
                raw = p.read_bytes()
            except OSError as e:
                raise ScenarioError(f"scenario file {short(str(p))} cannot be read ({e.strerror or e})") from None
            data = _parse_toml(raw, f"scenario file {short(str(p))}")
            source = str(p)
        sc = cls(data, source)
        return sc.with_values(overrides) if overrides else sc

    @classmethod
    def from_toml_text(cls, text: str, source: str = "<text>") -> "Scenario":
        return cls(_parse_toml(text, f"scenario {source}"), source)

    def with_values(self, overrides: Mapping[str, Any], explicit: bool = True) -> "Scenario":
        """A new scenario with dotted keys replaced (values validated, strings parsed as TOML).
        ``explicit``: the keys count as given by the user (False for values a study derives)."""
        data = {sec: dict(v) for sec, v in self._values.items()}
        for key, value in overrides.items():
            _field(key)
            if isinstance(value, str):
                value = parse_value(key, value)
            sec, _, name = key.partition(".")
            data[sec][name] = value
        new = set(self.explicit) | (set(overrides) if explicit else set())
        return Scenario(data, self.source + " + overrides", explicit=new)

    # --- access and identity ----------------------------------------------------------
    def __getitem__(self, key: str) -> Any:
        _field(key)
        sec, _, name = key.partition(".")
        return self._values[sec][name]

    def as_dict(self) -> dict[str, dict[str, Any]]:
        return {sec: dict(v) for sec, v in self._values.items()}

    def to_toml(self) -> str:
        return tomli_w.dumps(self.as_dict())

    def digest(self) -> str:
        """Stable hash of every value (the sweep's key for a finished run)."""
        return hashlib.sha256(self.to_toml().encode()).hexdigest()[:16]

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Scenario) and self._values == other._values

    def __repr__(self) -> str:
        return f"Scenario(source={self.source!r}, digest={self.digest()})"

    # --- derived quantities used by several parts --------------------------------------
    def half_rock_time_s(self) -> float:
        """Time for axis 5 to go from one outermost position to the other."""
        m = self._values["motion"]
        return m["rotations_per_half_rock"] / (m["roll_speed_rpm"] / 60.0)

    def end_time_s(self) -> float:
        c = self._values["cosim"]["end_time_s"]
        if c != "auto":
            return float(c)
        return 2.0 * self.half_rock_time_s() * self._values["motion"]["periods"]


def _toml_word(v: Any) -> str:
    return ("true" if v else "false") if isinstance(v, bool) else repr(v)


def _parse_toml(raw: bytes | str, what: str) -> dict:
    """TOML text (bytes: UTF-8, a leading BOM allowed) -> tables; anything else a ScenarioError."""
    if isinstance(raw, bytes):
        if b"\x00" in raw:
            raise ScenarioError(f"{what} is a binary file, not TOML text; give the scenario's .toml file")
        try:
            raw = raw.decode("utf-8-sig")
        except UnicodeDecodeError as e:
            raise ScenarioError(f"{what} is not UTF-8 text (byte {e.start}: {short(e.object[e.start:e.start + 4])}); "
                                "save it as UTF-8") from None
    try:
        return tomllib.loads(raw)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{what} is not valid TOML: {short(str(e), 200)}") from None
    except RecursionError:
        raise ScenarioError(f"{what} is not valid TOML: nested too deeply") from None
    except ValueError as e:  # e.g. an integer of more digits than Python converts
        raise ScenarioError(f"{what}: a value cannot be read ({short(str(e), 80)})") from None


def describe_schema(section: str | None = None) -> str:
    """Human-readable key list (for --help and docs)."""
    lines = []
    for sec, fields in SCHEMA.items():
        if section and sec != section:
            continue
        lines.append(f"[{sec}]")
        for name, f in fields.items():
            lines.append(f"  {name} = {f.default!r}  [{f.unit}] {f.range_text()}\n      {f.doc}")
    return "\n".join(lines)


def schema_markdown() -> str:
    """docs/scenario.md: every key with default, unit, range and meaning (generated)."""
    out = ["# Scenario keys", "",
           "Generated from `scenario/schema.py` by `python -m robomould.scenario.schema > docs/scenario.md`; a test "
           "checks it is current. Units as in the key's name or the unit column; ranges inclusive unless "
           "written with a parenthesis.", ""]
    for sec, fields in SCHEMA.items():
        out += [f"## [{sec}]", "", "| key | default | unit | allowed | meaning |", "|---|---|---|---|---|"]
        for name, f in fields.items():
            doc = f.doc.replace("|", "/")
            out.append(f"| `{sec}.{name}` | `{f.default!r}` | {f.unit} | {f.range_text()} | {doc} |")
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    print(schema_markdown())
