"""The main job's thermal part: the heating cycle after the DEM period, its results and pictures.

``thermal_outputs(sc, out, (vertices, faces), face_contact_time, duration_s)`` integrates the cycle of the
scenario's ``[thermal]`` section (robomould.scenario.thermal: the simulated period's contact
fractions, rescaled for pool depletion), writes the ``thermal/`` group of results.h5 (datasets
below, each with unit, shape and frame attributes, through scenario/h5series.write_const), books
its own time on the ``thermal`` line of timing.json and returns the cycle.  ``thickness_mm`` maps
the final layer onto measurement points with the project's one kernel operator
(scenario/thickness.KernelMap), so mm and relative thickness use the same points and kernel.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from robomould.scenario.schema import Scenario
from robomould.scenario.thermal import (C_TO_K, CycleResult, ScaledContact, build_shell, contact_fraction,
                                        coverage_corrected, run_cycle)
from robomould.scenario.thickness import DEFAULT_KERNEL_RADIUS_M, KernelMap, Points

__all__ = ["DATASETS", "thermal_outputs", "thickness_mm", "mm_columns", "face_map_at", "thermal_pictures",
           "summary_line"]

# results.h5 thermal/<name>: (unit, shape, frame, description); k steps (the start included),
# nz heater zones, m maps, nf mesh faces (wall_contact/faces)
DATASETS = {
    "time": ("s", "(k,)", "-", "cycle time of each step end (0 = cycle start)"),
    "air_temperature": ("K", "(k,)", "-", "internal air node: the PIAT trace"),
    "pool_temperature": ("K", "(k,)", "-", "powder pool temperature"),
    "wall_temperature_mean": ("K", "(k,)", "-", "area-mean wall temperature"),
    "pool_mass": ("kg", "(k,)", "-", "powder left in the pool (pool + deposit = powder.mass_kg)"),
    "deposited_fraction": ("-", "(k,)", "-", "deposited mass / charge"),
    "zone_temperature": ("K", "(k, nz)", "-", "area-mean wall temperature of each heater zone (attribute zones)"),
    "zone_power": ("W", "(k, nz)", "-", "heater power of each zone over the step ending at time"),
    "map_time": ("s", "(m,)", "-", "times of the wall maps"),
    "wall_temperature_map": ("K", "(m, nf)", "M (mesh faces)", "wall temperature per face at map_time"),
    "deposit_map": ("kg/m^2", "(m, nf)", "M (mesh faces)", "deposited polymer per area at map_time"),
    "thickness": ("m", "(nf,)", "M (mesh faces)", "final layer thickness = deposit / powder.density_kg_m3"),
    "contact_fraction": ("-", "(nf,)", "M (mesh faces)", "share of the DEM period each face was pressed by powder "
                         "(divided by the face's sphere coverage when thermal.contact_coverage_kappa > 0; full pool; "
                         "scaled by (pool fraction)^thermal.pool_contact_exponent during the cycle)"),
}


def face_map_at(mesh, points: Points, radius_m: float, kernel_radius_m: float = DEFAULT_KERNEL_RADIUS_M):
    """A function (nf,) per-area quantity -> its kernel average at ``points`` (same kernel as the
    relative thickness)."""
    op = KernelMap(mesh, points.wall_positions(radius_m), kernel_radius_m)
    return lambda per_area: op.apply(np.asarray(per_area, float) * op.area)


def thickness_mm(cycle: CycleResult, mesh, points: Points, radius_m: float) -> np.ndarray:
    """Final layer thickness [mm] at ``points`` (kernel average of deposit / solid density)."""
    return 1e3 * face_map_at(mesh, points, radius_m)(cycle.thickness_m())


def thermal_outputs(sc: Scenario, out: Path, mesh, face_contact_time, duration_s: float) -> CycleResult | None:
    """``mesh`` = (vertices, faces) of the DEM's wall (frame M).  Run the cycle (None when thermal.enabled is false); results.h5 ``thermal/`` group and the
    ``thermal`` line of timing.json (the cycle's own time and its share of the main job's)."""
    import h5py

    from robomould.scenario.h5series import write_const
    if not sc.thermal.enabled:
        return None
    shell = build_shell(sc, *mesh)
    phi = contact_fraction(face_contact_time, duration_s)
    if sc.thermal.contact_coverage_kappa > 0:  # the coarse-graining rule (docs/thermal.md)
        phi = coverage_corrected(phi, shell.area, sc.powder.particle_radius_m, sc.thermal.contact_coverage_kappa)
    control = FmuController(sc.thermal.controller_fmu, sc) if sc.thermal.controller_fmu else None
    try:
        cycle = run_cycle(sc, shell, ScaledContact(phi, sc.thermal.pool_contact_exponent), control=control)
    finally:
        if control is not None:
            control.close()
    data = {"time": cycle.time, "air_temperature": cycle.T_air, "pool_temperature": cycle.T_pool,
            "wall_temperature_mean": cycle.T_mean, "pool_mass": cycle.pool_kg,
            "deposited_fraction": cycle.deposited_fraction, "zone_temperature": cycle.zone_T,
            "zone_power": cycle.zone_power, "map_time": cycle.map_time, "wall_temperature_map": cycle.T_map,
            "deposit_map": cycle.deposit_map, "thickness": cycle.thickness_m(), "contact_fraction": phi}
    with h5py.File(out / "results.h5", "r+") as f:
        if "thermal" in f:
            del f["thermal"]
        g = f.create_group("thermal")
        for name, (unit, shape, frame, doc) in DATASETS.items():
            write_const(g, name, data[name], unit, shape, frame, doc)
        g["zone_temperature"].attrs["zones"] = ",".join(cycle.zone_names)
        g.attrs["cycle_s"] = cycle.cycle_s
        g.attrs["exhausted_s"] = -1.0 if cycle.exhausted_s is None else cycle.exhausted_s
        g.attrs["exhausted_s_note"] = "step end at which the pool was empty (-1: not exhausted); resolution " \
                                      "thermal.time_step_s"
        g.attrs["contact_duration_s"] = float(duration_s)
    timing_path = out / "timing.json"
    timing = json.loads(timing_path.read_text()) if timing_path.is_file() else {}
    job = float(timing.get("wall_s", 0.0))
    timing["thermal"] = {"thermal_s": cycle.wall_s, "fraction_of_main_job": cycle.wall_s / job if job > 0 else None,
                         "steps": int(cycle.time.size - 1), "faces": int(shell.n)}
    timing_path.write_text(json.dumps(timing, indent=2))
    if sc.thermal.cycle_end_s == "auto" and cycle.exhausted_s is None:
        print(f"robomould run: warning: the powder pool was not exhausted by thermal.max_cycle_s = "
              f"{sc.thermal.max_cycle_s:g} s ({100 * cycle.deposited_fraction[-1]:.1f} % deposited): the part "
              "is unfinished", file=sys.stderr)
    return cycle


def mm_columns(cycle: CycleResult | None, mesh, tables, radius_m: float) -> dict[str, dict]:
    """The ``thickness_mm`` column of each thickness table (``{}`` each without a cycle)."""
    if cycle is None or tables is None:
        return {"grid": {}, "ring": {}}
    return {name: {"thickness_mm": thickness_mm(cycle, mesh, pts, radius_m)} for name, (pts, _) in tables.items()}


def summary_line(cycle: CycleResult) -> str:
    th = cycle.thickness_m() * 1e3
    a = cycle.shell.area
    ex = "not exhausted" if cycle.exhausted_s is None else f"pool exhausted at {cycle.exhausted_s / 60:.1f} min"
    return (f"thermal: cycle {cycle.cycle_s / 60:.1f} min, {ex}, {100 * cycle.deposited_fraction[-1]:.1f} % "
            f"deposited, mean layer {float(th @ a / a.sum()):.2f} mm (max {th.max():.2f}), peak air "
            f"{cycle.T_air.max() - C_TO_K:.0f} degC; {cycle.wall_s:.2f} s")


def thermal_pictures(sc: Scenario, out: Path, cycle: CycleResult, mesh, grid: Points | None,
                     grid_mm: np.ndarray | None) -> None:
    """thickness_mm_heatmap.png (final layer in mm), wall_temperature_maps.png (at the map
    times), layer_buildup.png (deposited fraction and mean layer vs time), temperature_traces.png
    (air/PIAT, pool, mean wall, zones; zone powers)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robomould.master.analysis import plots
    if grid is not None and grid_mm is not None:
        plots.heatmap_grid_figure([(f"rocking angle {sc.motion.rocking_angle_deg:g} deg", grid, grid_mm)],
                                  out / "thickness_mm_heatmap.png", suptitle="wall thickness [mm] (unwrapped)",
                                  label="thickness [mm]")
        avg = face_map_at(mesh, grid, sc.mould.liner_radius_m)
        panels = [(f"t = {t / 60:.1f} min", grid, avg(T) - C_TO_K) for t, T in zip(cycle.map_time, cycle.T_map)]
        plots.heatmap_grid_figure(panels, out / "wall_temperature_maps.png", suptitle="wall temperature [degC]",
                                  label="wall temperature [degC]")
    a = cycle.shell.area
    tmin = cycle.time / 60.0
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    a1.plot(tmin, 100 * cycle.deposited_fraction)
    a1.set_ylabel("deposited [% of charge]")
    a1.set_title("layer build-up")
    mean_mm = 1e3 * (cycle.deposit_map @ a) / a.sum() / cycle.shell.polymer.rho_solid
    a2.plot(cycle.map_time / 60.0, mean_mm, "o-", label="mean")
    a2.plot(cycle.map_time / 60.0, 1e3 * cycle.deposit_map.max(axis=1) / cycle.shell.polymer.rho_solid, "s--",
            label="thickest face")
    a2.set_ylabel("layer [mm]")
    a2.set_xlabel("cycle time [min]")
    a2.legend(fontsize=8)
    fig.tight_layout()
    plots.save(fig, out / "layer_buildup.png")
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    a1.plot(tmin, cycle.T_air - C_TO_K, label="internal air (PIAT)")
    a1.plot(tmin, cycle.T_pool - C_TO_K, label="powder pool")
    a1.plot(tmin, cycle.T_mean - C_TO_K, label="wall (mean)")
    for k, name in enumerate(cycle.zone_names):
        a1.plot(tmin, cycle.zone_T[:, k] - C_TO_K, ls="--", label=f"{name} wall")
    p = cycle.shell.polymer
    a1.axhline(p.tack_K - C_TO_K, color="0.5", lw=0.8, ls=":", label="tack")
    a1.set_ylabel("temperature [degC]")
    a1.legend(fontsize=7)
    a1.set_title("temperatures")
    for k, name in enumerate(cycle.zone_names):
        a2.step(tmin, cycle.zone_power[:, k], where="pre", label=name)
    a2.set_ylabel("zone power [W]")
    a2.set_xlabel("cycle time [min]")
    if cycle.zone_names:
        a2.legend(fontsize=7)
    fig.tight_layout()
    plots.save(fig, out / "temperature_traces.png")


class FmuController:
    """An external zone controller FMU as ``run_cycle``'s ``control``: per thermal step it sets
    ``zone<k>.setpoint`` (the scenario's set-point schedule at the step end, K; 0 for the zones
    the FMU has but the scenario does not define) and ``zone<k>.temperature`` (the zone's mean wall
    temperature at the step start, K), steps the FMU over the thermal step and returns its
    ``zone<k>.power`` outputs [W].  ``parameters``: start values of the FMU's parameters."""

    def __init__(self, path, sc: Scenario, parameters: dict | None = None):
        from robomould.master.cosim.slave import FMUSlave
        from robomould.scenario.thermal import scenario_zones
        self.zones = [s for _, s in scenario_zones(sc)]
        if sc.thermal.zone_control != "setpoint":
            from robomould.scenario.errors import UserError
            raise UserError("an external zone controller follows set-points: set thermal.zone_control = 'setpoint' "
                            "and give the zones' thermal.zone<k>_setpoint_degC schedules")
        self.fmu = FMUSlave(path, "controller")
        self.fmu.enter_init(0.0, parameters or {})
        self.fmu.exit_init()
        n = len(self.zones)
        self.inputs = [f"zone{k}.{q}" for k in range(1, n + 1) for q in ("setpoint", "temperature")]
        self.outputs = [f"zone{k}.power" for k in range(1, n + 1)]

    def __call__(self, t0: float, t1: float, zone_T) -> np.ndarray:
        vals = []
        for s, T in zip(self.zones, zone_T):
            vals += [s(t1), float(T)]
        self.fmu.set(self.inputs, vals)
        self.fmu.do_step(t0, t1 - t0)
        return np.asarray(self.fmu.get(self.outputs), float)

    def close(self) -> None:
        self.fmu.terminate()
