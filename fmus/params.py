"""Scenario <-> FMU parameters: the one place where scenario keys become FMU variables.

Every FMU parameter is a scenario key (master/scenario.py) in SI units, its name the key
without the unit suffix (``motion.rocking_angle_deg`` -> ``motion.rocking_angle`` in rad,
``motion.roll_speed_rpm`` -> ``motion.roll_speed`` in rad/s, ``powder.mass_kg`` ->
``powder.mass`` in kg).  The table is generated from the schema, so a key added to a
section appears in the FMU without touching this file; description and allowed range
come from the schema too.

Kinds: float -> Real (value x factor), int -> Integer, bool -> Boolean, str -> String,
float_or_auto -> Real with 0 = "auto", int_or_auto -> Integer with 0 = "auto", strs -> String of
comma-separated names, floats -> one Real per component (``robot.home_pose.j1`` .. ``j6``; ``mould.inertia.xx/yy/zz`` with
all zeros = the empty list, i.e. "thin shell").

``start_values(scenario, fmu)`` gives the FMU values of a scenario (what a master sets);
``scenario_from_values(values, fmu)`` rebuilds the scenario inside the FMU (what
``make_robot`` / ``make_dem`` take).  deg/rpm round trips are exact to the last bit for
round values (50 deg, 8 rpm), else within one ulp.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Mapping

from robomould.scenario.schema import SCHEMA, Scenario, ScenarioError

__all__ = ["FmuParam", "fmu_params", "declare_params", "start_values", "scenario_from_values",
           "FMU_SECTIONS", "translate_error"]

# which scenario keys each FMU carries (section -> None = all keys, or the tuple of key names)
FMU_SECTIONS: dict[str, dict[str, tuple[str, ...] | None]] = {
    "RobotArm": {"robot": None, "mould": None, "motion": None},
    "PowderDEM": {"powder": None,
                  "mould": ("geometry", "mesh_path", "liner_radius_m", "liner_length_m", "mesh_segments"),
                  "cosim": ("settle_time_s",)},
}

# FMU names that do not follow the suffix rule
_RENAME = {"cosim.settle_time_s": "powder.settle_time"}
_COMPONENTS = {"robot.home_pose_deg": tuple(f"j{i}" for i in range(1, 7)),
               "mould.inertia_kgm2": ("xx", "yy", "zz"),
               **{f"robot.{k}": tuple(f"j{i}" for i in range(1, 7)) for k in (
                   "coulomb_Nm", "viscous_Nm_s_rad", "gear_stiffness_Nm_rad", "rotor_inertia_kgm2", "drive_gain",
                   "stribeck_Nm", "stribeck_velocity_rad_s", "link_mass_delta_kg")},
               "robot.link_first_moment_delta_kg_m": tuple(f"b{i}_{c}" for i in range(1, 7) for c in "xyz"),
               "robot.link_inertia_delta_kgm2": tuple(f"b{i}_{c}" for i in range(1, 7)
                                                      for c in ("xx", "xy", "xz", "yy", "yz", "zz")),
               "robot.payload_extra_com_m": ("x", "y", "z")}
# suffix -> (FMU unit, factor FMU value = factor x scenario value); longest first
_SUFFIX = [("_kg_m3", "kg/m3", 1.0), ("_kgm2", "kg.m2", 1.0), ("_deg", "rad", math.pi / 180.0),
           ("_rpm", "rad/s", 2.0 * math.pi / 60.0), ("_hz", "Hz", 1.0), ("_pa", "Pa", 1.0),
           ("_kg", "kg", 1.0), ("_m", "m", 1.0), ("_s", "s", 1.0), ("_j", "J", 1.0)]
# units of suffix-less keys, scenario text -> FMU unit string (fmus/build.py syntax)
_UNIT = {"-": "1", "J/m^3": "J/m3", "kg/m^3": "kg/m3", "kg m^2": "kg.m2", "Pa": "Pa", "s": "s", "m": "m",
         "kg": "kg", "Hz": "Hz", "J": "J", "N m": "N.m", "N m s/rad": "N.m.s/rad", "N m/rad": "N.m/rad"}


@dataclass(frozen=True)
class FmuParam:
    """One FMU parameter: ``name`` (FMU), ``key`` (scenario), ``kind`` (Real/Integer/Boolean/
    String), ``unit``, ``factor`` (FMU = factor x scenario), ``index`` (list component or None),
    ``auto`` (Real 0 means the scenario's "auto"), range, start and description."""

    name: str
    key: str
    kind: str
    unit: str
    factor: float
    index: int | None
    description: str
    start: Any
    lo: float = -math.inf
    hi: float = math.inf
    auto: bool = False
    choices: tuple[str, ...] | None = None

    def to_fmu(self, value: Any) -> Any:
        if self.kind == "Real":
            if self.auto and value == "auto":
                return 0.0
            if self.index is not None:
                value = value[self.index] if len(value) > self.index else 0.0
            return _scale(float(value), self.factor)
        if self.kind == "Integer" and self.auto:
            return 0 if value == "auto" else int(value)
        if self.kind == "String" and isinstance(value, (list, tuple)):
            return ",".join(value)
        return value


def _scale(x: float, f: float) -> float:
    if f == math.pi / 180.0:
        return math.radians(x)
    return x * f


def _unscale(x: float, f: float) -> float:
    if f == math.pi / 180.0:
        return math.degrees(x)
    return x / f


def _name_unit(key: str, field) -> tuple[str, str, float]:
    if key in _RENAME:
        base = _RENAME[key]
    else:
        base = key
    for suf, unit, factor in _SUFFIX:
        if key.endswith(suf):
            if key not in _RENAME:
                base = key[: -len(suf)]
            return base, unit, factor
    return base, _UNIT.get(field.unit, "1" if field.unit in ("", "-") else field.unit), 1.0


@lru_cache(maxsize=None)
def fmu_params(fmu: str) -> tuple[FmuParam, ...]:
    """The parameters of FMU ``fmu`` ("RobotArm" or "PowderDEM"), in schema order."""
    if fmu not in FMU_SECTIONS:
        raise KeyError(f"unknown FMU {fmu!r}; known: {', '.join(FMU_SECTIONS)}")
    out: list[FmuParam] = []
    for sec, names in FMU_SECTIONS[fmu].items():
        for name, f in SCHEMA[sec].items():
            if names is not None and name not in names:
                continue
            key = f"{sec}.{name}"
            base, unit, factor = _name_unit(key, f)
            doc = f"{f.doc} (scenario key {key})"
            lo = -math.inf if f.lo is None else _scale(float(f.lo), factor)
            hi = math.inf if f.hi is None else _scale(float(f.hi), factor)
            if f.kind == "float":
                out.append(FmuParam(base, key, "Real", unit, factor, None, doc, _scale(float(f.default), factor),
                                    lo, hi))
            elif f.kind == "float_or_auto":
                start = 0.0 if f.default == "auto" else _scale(float(f.default), factor)
                out.append(FmuParam(base, key, "Real", unit, factor, None, doc + "; 0 = auto", start,
                                    min(lo, 0.0), hi, auto=True))
            elif f.kind == "int":
                out.append(FmuParam(base, key, "Integer", "1", 1.0, None, doc, int(f.default), lo, hi))
            elif f.kind == "int_or_auto":
                start = 0 if f.default == "auto" else int(f.default)
                out.append(FmuParam(base, key, "Integer", "1", 1.0, None, doc + "; 0 = auto", start, min(lo, 0.0),
                                    hi, auto=True))
            elif f.kind == "bool":
                out.append(FmuParam(base, key, "Boolean", "1", 1.0, None, doc, bool(f.default)))
            elif f.kind == "str":
                out.append(FmuParam(base, key, "String", "1", 1.0, None,
                                    doc + (f"; one of {', '.join(f.choices)}" if f.choices else ""), f.default,
                                    choices=f.choices))
            elif f.kind == "strs":
                out.append(FmuParam(base, key, "String", "1", 1.0, None,
                                    doc + f"; comma-separated names from {', '.join(f.choices or ())}",
                                    ",".join(f.default), choices=f.choices))
            elif f.kind == "floats":
                comps = _COMPONENTS.get(key) or tuple(str(i + 1) for i in range(f.length or 0))
                if not comps:
                    raise AssertionError(f"scenario list key {key} needs component names in fmus/params.py")
                for i, c in enumerate(comps):
                    d = f.default[i] if i < len(f.default) else 0.0
                    extra = "; all components 0 = empty list (the scenario's default)" if f.length is None else ""
                    out.append(FmuParam(f"{base}.{c}", key, "Real", unit, factor, i,
                                        f"{f.doc} (component {c}; scenario key {key}){extra}",
                                        _scale(float(d), factor), lo, hi))
            else:
                raise AssertionError(f"scenario kind {f.kind!r} of {key} has no FMU mapping")
    return tuple(out)


def declare_params(slave, fmu: str) -> None:
    """Declare the FMU's scenario parameters on a fmus.base.RobomouldSlave.  Their ranges are
    declared for other tools, but validated once, by the schema (``scenario_from_values`` at
    initialisation): ``slave.schema_parameters`` names them so the base does not check them again."""
    slave.schema_parameters = frozenset(p.name for p in fmu_params(fmu))
    for p in fmu_params(fmu):
        if p.kind == "Real":
            slave.real(p.name, causality="parameter", unit=p.unit, description=p.description, start=p.start,
                       lo=p.lo, hi=p.hi)
        elif p.kind == "Integer":
            slave.integer(p.name, causality="parameter", description=p.description, start=p.start, lo=p.lo,
                          hi=p.hi)
        elif p.kind == "Boolean":
            slave.boolean(p.name, causality="parameter", description=p.description, start=p.start)
        else:
            slave.string(p.name, causality="parameter", description=p.description, start=p.start)


def start_values(scenario: Scenario, fmu: str) -> dict[str, Any]:
    """{FMU parameter name: value} reproducing ``scenario`` in FMU ``fmu``."""
    return {p.name: p.to_fmu(scenario[p.key]) for p in fmu_params(fmu)}


def scenario_from_values(values: Mapping[str, Any], fmu: str, base: Scenario | None = None) -> Scenario:
    """The scenario an FMU's parameter values describe (other keys from ``base`` or defaults).

    Raises ScenarioError naming the FMU parameter and the scenario key on a bad value."""
    data = (base or Scenario()).as_dict()
    lists: dict[str, list[float]] = {}
    for p in fmu_params(fmu):
        v = values[p.name]
        sec, _, name = p.key.partition(".")
        if p.kind == "Real":
            x = float(v)
            if p.index is not None:
                lists.setdefault(p.key, []).append(_unscale(x, p.factor))
                continue
            data[sec][name] = "auto" if (p.auto and x == 0.0) else _unscale(x, p.factor)
        elif p.kind == "Integer":
            data[sec][name] = "auto" if (p.auto and int(v) == 0) else int(v)
        elif p.kind == "Boolean":
            data[sec][name] = bool(v)
        elif SCHEMA[sec][name].kind == "strs":
            data[sec][name] = [s.strip() for s in str(v).split(",") if s.strip()]
        else:
            data[sec][name] = str(v)
    for key, comps in lists.items():
        sec, _, name = key.partition(".")
        f = SCHEMA[sec][name]
        data[sec][name] = [] if (f.length is None and all(c == 0.0 for c in comps)) else comps
    try:
        return Scenario(data, source=f"{fmu} FMU parameters")
    except ScenarioError as e:
        raise ScenarioError(translate_error(str(e), fmu)) from None


def translate_error(message: str, fmu: str) -> str:
    """Append the FMU parameter names to a message that names scenario keys (once: a message
    translated where it was raised passes through unchanged)."""
    if "(FMU parameter " in message:
        return message
    hits = []
    for p in fmu_params(fmu):
        if p.key in message and p.name not in hits:
            hits.append(p.name if p.index is None else p.name.rsplit(".", 1)[0] + ".*")
    if not hits:
        return message
    seen = list(dict.fromkeys(hits))
    return f"{message} (FMU parameter {', '.join(seen)}; FMU values are SI: rad, rad/s, m, kg, s)"
