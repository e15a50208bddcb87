"""Thickness candidates: what a run may have wrong about a part's wall (one class each + a registry line).

A candidate offers one or more *variants*, each one number (``Param1``): the scenario keys it sets for
a value and its bounds.  Two families:

- thermal (``heater_zone``, ``tack_temperature``, ``mould_wall``): the thermal model runs after the DEM
  period and does not act back on it, so a variant is re-evaluated exactly by re-running only the
  heating cycle (robomould.scenario.thermal.run_cycle) on the run's stored contact fractions -- no DEM;
- in-model (``motion_timing``, ``rocking_angle``, ``roll_speed``, ``powder_friction``): a value needs a
  new co-simulation (master/job/run.run_scenario), cached in the diagnosis folder so a killed
  diagnosis resumes;
- measurement (``gauge_scale``): the scan, not the run, is off; the run's wall is mapped as the
  instrument reads it (``Param1.reading``) and no scenario key changes.

Every variant's forward model returns the wall per mesh face (frame M): the final layer thickness [m]
(absolute basis, the run has the thermal model) or the compressive impulse per area [N s/m^2]
(relative basis).  The registry's names are the verdict's effect names (verdict.schema.json).
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from robomould.scenario.errors import UserError
from robomould.scenario.schema import Scenario

__all__ = ["Param1", "ThicknessCandidate", "THICKNESS_CANDIDATES", "thickness_candidate", "Forward"]


@dataclass(frozen=True, eq=False)
class Param1:
    """One fitted number of a candidate variant: ``label`` (what the verdict calls it, with its unit),
    bounds [lo, hi], ``nominal`` (the run's value: no change), ``overrides(v)`` -> scenario keys for
    value v, ``where``: the variant's extra description (the zone, the region), ``dem``: needs
    re-simulation."""

    effect: str
    variant: str
    label: str
    lo: float
    hi: float
    nominal: float
    overrides: Callable[[float], dict]
    where: dict = field(default_factory=dict)
    dem: bool = False
    extra_dof: int = 0   # numbers chosen from the data beyond the value (a located region's ends): AIC penalty
    #: a measurement nuisance, not the run's physics: value v maps the run's wall per face as the
    #: instrument reads it (None: the physics candidates, whose value goes through ``overrides``);
    #: its finding writes no improved scenario
    reading: Callable[[float, np.ndarray], np.ndarray] | None = None

    def wall(self, fwd: "Forward", sc: Scenario, v: float) -> np.ndarray:
        """The wall per face for value ``v`` of a variant evaluated without re-simulation (thermal or
        measurement): the thermal cycle at the overridden keys, then as the instrument reads it."""
        w = fwd.faces(sc.with_values(self.overrides(v)))
        return w if self.reading is None else self.reading(v, w)

    def design(self, n: int) -> np.ndarray:
        """``n`` values over [lo, hi] with the nominal among them (it costs nothing: the run itself)."""
        v = np.linspace(self.lo, self.hi, n)
        v[np.argmin(np.abs(v - self.nominal))] = self.nominal
        return np.unique(v)


class Forward:
    """The run's forward models: ``faces(sc)`` -> the wall per mesh face for the scenario ``sc``
    (thermal: the heating cycle on the run's contact fractions; layer thickness [m], or on a
    relative run the impulse per area).  ``resim(sc)`` re-simulates a scenario (in-model variants)
    into ``cache_dir``; both count their evaluations and time."""

    def __init__(self, run, cache_dir: Path | None = None, resim_fn=None):
        self.run = run
        self.cache_dir = cache_dir
        self.resim_fn = resim_fn
        self.thermal_evals = 0
        self.thermal_s = 0.0
        self.resims = 0
        self.resims_cached = 0   # finished re-simulations found in the folder (a resumed diagnosis)
        self.resim_s = 0.0
        self._memo: dict = {}

    def faces(self, sc: Scenario) -> np.ndarray:
        key = sc.digest()
        if key in self._memo:
            return self._memo[key]
        run = self.run
        if not run.absolute:
            out = run.impulse / run.area   # thermal keys do not change the contact proxy
        else:
            from robomould.scenario.thermal import ScaledContact, build_shell, run_cycle
            t0 = time.perf_counter()
            shell = build_shell(sc, run.vertices, run.faces)
            out = run_cycle(sc, shell, ScaledContact(run.phi, sc.thermal.pool_contact_exponent)).thickness_m()
            self.thermal_evals += 1
            self.thermal_s += time.perf_counter() - t0
        self._memo[key] = out
        return out

    def resim(self, sc: Scenario, tag: str) -> np.ndarray:
        """The wall per face of a new co-simulation of ``sc`` (folder ``cache_dir/tag``; a finished one
        is reused: its scenario.toml must be ``sc``'s)."""
        import h5py
        if self.cache_dir is None:
            raise UserError("in-model candidates re-simulate: give the diagnosis an output folder")
        d = self.cache_dir / tag
        if ("resim", tag) in self._memo:      # asked again within this diagnosis
            return self._memo[("resim", tag)]
        done = d / "resim_done.json"
        if not (done.is_file() and (d / "scenario.toml").is_file()
                and (d / "scenario.toml").read_text() == sc.to_toml()):
            t0 = time.perf_counter()
            fn = self.resim_fn
            if fn is None:
                from robomould.master.job.run import run_scenario
                # (no pictures: a re-simulation is read for its maps, never looked at)
                fn = lambda s, o: run_scenario(s, o, progress=False, fmu_dir=self.cache_dir / "fmus",  # noqa: E731
                                               figures=False)
            fn(sc, d)
            wall = time.perf_counter() - t0
            self.resims += 1
            self.resim_s += wall
            done.write_text(json.dumps({"wall_s": wall}))
        else:
            self.resims_cached += 1
        with h5py.File(d / "results.h5", "r") as f:
            if self.run.absolute:
                if "thermal/thickness" not in f:
                    raise UserError(f"{d}: re-simulation has no thermal/thickness (thermal.enabled off?)")
                out = f["thermal/thickness"][()]
            else:
                out = f["wall_contact/face_impulse"][()] / f["wall_contact/face_area"][()]
        if out.shape != self.run.area.shape:
            raise UserError(f"{d}: the re-simulation's mesh has {out.size} faces, the run's {self.run.area.size}")
        self._memo[("resim", tag)] = out
        return out


class ThicknessCandidate:
    """Base class: ``name``, ``doc``, ``dem`` (needs re-simulation); ``applicable(run)`` (None or
    why not), ``variants(run, located)`` -> list of Param1 (one number each)."""

    name = ""
    doc = ""
    dem = False

    def applicable(self, run) -> str | None:
        if not self.dem and not run.absolute:
            return "the run has no thermal model (thickness_mm): thermal candidates need it"
        return None

    def variants(self, run, located: dict) -> list[Param1]:
        raise NotImplementedError


THICKNESS_CANDIDATES: dict[str, ThicknessCandidate] = {}


def thickness_candidate(cls):
    THICKNESS_CANDIDATES[cls.name] = cls()
    return cls


def _zones(sc: Scenario):
    from robomould.scenario.thermal import scenario_zones
    return scenario_zones(sc) if sc.thermal.heating == "zones" else []


@thickness_candidate
class HeaterZone(ThicknessCandidate):
    """A heater zone delivers another power (power control: factor f on its schedule, 0.5..1.5) or
    holds another set-point (set-point control: offset, -40..+40 degC).  One variant per zone: the
    fit chooses the zone."""

    name = "heater_zone"
    doc = "heater zone power (power control) or set-point (set-point control) error; the zone chosen by the fit"

    def applicable(self, run):
        why = super().applicable(run)
        if why is None and not _zones(run.sc):
            return "the scenario heats with an oven (thermal.heating = 'oven'): no heater zones"
        return why

    def variants(self, run, located):
        sc = run.sc
        power = sc.thermal.zone_control == "power"
        out = []
        for zone, _ in _zones(sc):
            k = int(zone.name.removeprefix("thermal.zone"))
            key = f"thermal.zone{k}_power_W" if power else f"thermal.zone{k}_setpoint_degC"
            sched = list(sc[key])
            if power:
                ov = (lambda f, key=key, s=sched: {key: [f * x for x in s]})
                p = Param1(self.name, f"zone{k}", f"zone{k}.power_factor", 0.5, 1.5, 1.0, ov)
            else:
                ov = (lambda d, key=key, s=sched: {key: [x + d for x in s]})
                p = Param1(self.name, f"zone{k}", f"zone{k}.setpoint_offset_degC", -40.0, 40.0, 0.0, ov)
            p.where.update(zone=zone.name, axial_m=list(zone.axial_m) if zone.axial_m else None,
                           angle_deg=list(zone.angle_deg) if zone.angle_deg else None, key=key)
            out.append(p)
        return out


@thickness_candidate
class TackTemperature(ThicknessCandidate):
    """The polymer turns tacky at another temperature (thermal.tack_degC, +-30 degC, at most the melting
    point)."""

    name = "tack_temperature"
    doc = "polymer tack temperature error (thermal.tack_degC)"

    def variants(self, run, located):
        t = run.sc.thermal
        lo, hi = t.tack_degC - 30.0, min(t.tack_degC + 30.0, t.melt_degC)
        return [Param1(self.name, "", "thermal.tack_degC", lo, hi, float(t.tack_degC),
                       lambda v: {"thermal.tack_degC": float(v)})]


@thickness_candidate
class MouldWall(ThicknessCandidate):
    """The mould wall has another thickness over a region (thermal.wall_region_*), the number its wall
    thickness (0.4..1.6 x thermal.wall_thickness_m).  Regions, one variant each (the fit chooses): the
    axial band x angle arc where the residual lives (``located['region']``: the box around the smooth
    residual's extreme that keeps at least half of it, all the way round; its two ends are numbers taken
    from the data, so its misfit is ranked with an AIC penalty of 2 per end) and each heater zone's
    panel."""

    name = "mould_wall"
    doc = "mould wall thickness error over a region located from the residual (thermal.wall_region_*)"

    def applicable(self, run):
        why = super().applicable(run)
        t = run.sc.thermal
        if why is None and (t.wall_region_axial_m or t.wall_region_angle_deg):
            return "the scenario already has a wall region (thermal.wall_region_*)"
        return why

    def variants(self, run, located):
        regions = []
        reg = located.get("region")
        if reg:   # an axial band all the way round (its two ends come from the data: 2 dof more)
            regions.append(("located", reg["axial_m"], []))
        for zone, _ in _zones(run.sc):   # a zone's own panel is a natural unit of a mould's wall
            if zone.axial_m is not None or zone.angle_deg is not None:
                # a zone over the whole length holds (-inf, inf): the keys' range, +-10 m, is the same wall
                ax = [float(np.clip(x, -10.0, 10.0)) for x in (zone.axial_m or (-10.0, 10.0))]
                regions.append((zone.name.removeprefix("thermal."), ax, list(zone.angle_deg or [])))
        e = float(run.sc.thermal.wall_thickness_m)
        out, seen = [], set()
        for name, ax, an in regions:
            if (tuple(ax), tuple(an)) in seen:
                continue
            seen.add((tuple(ax), tuple(an)))
            ov = (lambda v, ax=ax, an=an: {"thermal.wall_region_axial_m": [float(x) for x in ax],
                                           "thermal.wall_region_angle_deg": [float(x) for x in an],
                                           "thermal.wall_region_thickness_m": float(v)})
            lo = _feasible_lo(run, ov, 0.4 * e, e)
            if lo is None:
                continue
            p = Param1(self.name, f"region {name}", "thermal.wall_region_thickness_m", lo, 1.6 * e, e, ov,
                       extra_dof=2 if name == "located" else 0)
            p.where.update(region=name, axial_m=[float(x) for x in ax], angle_deg=[float(x) for x in an] or None)
            out.append(p)
        return out


@thickness_candidate
class GaugeScale(ThicknessCandidate):
    """The scan reads every wall thicker or thinner by one factor (0.8..1.25): an ultrasonic gauge set
    to another sound velocity than the part's (HDPE's varies by grade and temperature by several per
    cent), or a shot weight other than the run's.  A measurement nuisance: it maps the run's wall as
    read, re-evaluates nothing, and a finding of it changes no scenario key -- the physics candidates
    redistribute a fixed powder mass, this one changes all of it at once."""

    name = "gauge_scale"
    doc = "the scan reads every thickness x a factor (gauge sound velocity, or the shot weight)"

    def applicable(self, run):
        if not run.absolute:
            return "a relative run compares shapes (normalised by the mean): a common factor is invisible"
        return None

    def variants(self, run, located):
        return [Param1(self.name, "", "gauge.scale_factor", 0.8, 1.25, 1.0, lambda v: {},
                       reading=lambda v, wall: float(v) * wall)]


def _feasible_lo(run, overrides, lo: float, nominal: float) -> float | None:
    """The smallest value in [lo, nominal] the scenario accepts for a thermal key: a thinner wall holds
    less heat, and a set-point zone's proportional loop is refused once gain x step / capacity > 1
    (scenario/thermal.CellHeating); bisection on that check (no cycle is run).  None: the region
    covers no face."""
    from robomould.scenario.schema import ScenarioError
    from robomould.scenario.thermal import CellHeating, build_shell

    def ok(v):
        sc = run.sc.with_values(overrides(v))
        CellHeating(sc, build_shell(sc, run.vertices, run.faces))
    try:
        ok(lo)
        return lo
    except ScenarioError as err:
        if "covers no face" in str(err):
            return None
    a, b = lo, nominal
    for _ in range(12):
        m = 0.5 * (a + b)
        try:
            ok(m)
            b = m
        except ScenarioError:
            a = m
    return b


class _InModel(ThicknessCandidate):
    """An in-model key varied over a relative band about its nominal value (re-simulation)."""

    dem = True
    key = ""
    rel = 0.2
    lo_abs = 1e-9
    hi_abs = float("inf")

    def applicable(self, run):
        return None

    def variants(self, run, located):
        v0 = float(run.sc[self.key])
        lo, hi = max(v0 * (1 - self.rel), self.lo_abs), min(v0 * (1 + self.rel), self.hi_abs)
        lo, hi = _feasible(run.sc, self.key, v0, lo), _feasible(run.sc, self.key, v0, hi)
        if lo == hi:
            return []
        return [Param1(self.name, "", self.key, lo, hi, v0, lambda v, k=self.key: {k: float(v)}, dem=True)]


def _feasible(sc, key: str, v0: float, end: float, iters: int = 12) -> float:
    """``end`` if the scenario with ``key = end`` passes the pre-flight checks (joint position and
    speed limits of the motion, ...), else the feasible value nearest to it between the run's own
    ``v0`` and ``end`` (bisection): a design value the robot cannot perform is never re-simulated
    (the default scenario's 2 turns per half-rock +20 % would swing J6 beyond +-360 deg)."""
    from robomould.scenario.build import preflight

    def ok(v):
        try:
            preflight(sc.with_values({key: float(f"{v:.6g}")}))
            return True
        except ValueError:   # ScenarioError, RobotInputError, DemInputError: the value is refused
            return False
    if ok(end):
        return end
    good, bad = v0, end
    for _ in range(iters):
        mid = 0.5 * (good + bad)
        good, bad = (mid, bad) if ok(mid) else (good, mid)
    return float(f"{good:.6g}")


@thickness_candidate
class MotionTiming(_InModel):
    name = "motion_timing"
    doc = "motion period: turns of axis 6 per half-rock (motion.rotations_per_half_rock), +-20 %"
    key = "motion.rotations_per_half_rock"


@thickness_candidate
class RockingAngle(_InModel):
    name = "rocking_angle"
    doc = "full swing of axis 5 (motion.rocking_angle_deg), +-20 %"
    key = "motion.rocking_angle_deg"


@thickness_candidate
class RollSpeed(_InModel):
    name = "roll_speed"
    doc = "roll speed of axis 6 (motion.roll_speed_rpm), +-20 %"
    key = "motion.roll_speed_rpm"


@thickness_candidate
class PowderFriction(_InModel):
    name = "powder_friction"
    doc = "particle-particle sliding friction (powder.mu_pp), +-40 %, at most 1"
    key = "powder.mu_pp"
    rel = 0.4
    hi_abs = 1.0
