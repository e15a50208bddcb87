"""The GranuDrum study behind ``robomould drum`` and ``robomould calibrate``: the powder of a
scenario with ``--set powder.KEY=V`` overrides (:func:`drum_scenario`), the cell and protocol
(:func:`cell_and_protocol`), the drum speeds that match a scenario's mould (Froude number), the drum
run with its DAOR-vs-rpm plot and JSON summary (:func:`run_study`), and one calibration candidate's
DAOR per speed (:func:`candidate_daor`).  The CLI modules only parse arguments and print.

Froude number of the mould (``mould_froude``).  Fr = Omega^2 R / g with R the liner radius
(``mould.liner_radius_m``) and Omega the rate at which the mould turns about its own axis z_M:
Omega(t) = omega_M(t) . z_M(t), omega_M = J_w(q) q' the mould's angular velocity (world axes, the
angular rows of the geometric Jacobian) and z_M the third column of its orientation from the
robot's forward kinematics, along the scenario's reference motion over one period.  That is the
rotation that carries the powder round the wall as a drum does; the rock about J5 tilts the axis
and turns no powder round it.  With the wrist's J5 axis perpendicular to J6 (= z_M),
omega_M . z_M = q5' (z_5 . z_6) + q6' = q6' exactly: the roll rate of J6.  The drum speeds that
reproduce the mould's regime are those with the same Froude number (with the drum's radius).

``match_froude_rpm``: the mould's Froude numbers over the period span [Fr_05, Fr_max] (5th
percentile of the time samples, which leaves out the brief stops at the reversals, and the
maximum); n speeds spaced geometrically in Fr over that span, each converted with the drum radius:
rpm = 60/(2 pi) sqrt(Fr g / R_drum).  A span narrower than ``min_ratio`` (default 4, a factor 2
in rpm) is widened geometrically about its centre to ``min_ratio``, so the speeds are distinct
enough to tell DAOR-vs-speed trends apart (the default scenario's mould sees Fr 0.0114-0.0121).
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from robomould.scenario.errors import UserError

__all__ = ["MouldFroude", "mould_froude", "rpm_for_froude", "match_froude_rpm", "drum_powder", "POWDER_KEYS",
           "material_overrides", "drum_scenario", "CELL_OPTIONS", "cell_and_protocol", "candidate_daor",
           "run_study", "plot_daor_vs_rpm"]

G = 9.81

# [powder] keys the drum takes from --set: the material.  The rest belong to the cell or the run.
POWDER_KEYS = ("density_kg_m3", "youngs_modulus_pa", "poisson_ratio", "restitution", "mu_pp", "rolling_model",
               "rolling_friction", "cohesion_model", "cohesion_energy_density", "limit_force", "radius_spread",
               "time_step_s")
_NOT_POWDER = {"mass_kg": "--fill (the drum's fill level)", "particle_radius_m": "--radius-mm",
               "mu_pw": "--mu-wall (the drum wall's own friction)", "seed": "--seed", "threads": "--threads",
               "wall_cohesion_energy_density": "nothing: the mould wall's cohesion is not the drum wall's, which "
                                               "is taken non-cohesive"}


@dataclass(frozen=True)
class MouldFroude:
    """Froude numbers the mould sees over one motion period (dimensionless), with the radius used."""
    radius_m: float
    omega_max_rad_s: float      # largest rate about the mould axis, |omega_M . z_M|
    fr_min: float
    fr_p05: float
    fr_median: float
    fr_max: float


def mould_froude(scenario, n_samples: int = 2001, g: float = G) -> MouldFroude:
    """Fr(t) = (omega_M(t) . z_M(t))^2 R / g over one period of the scenario's motion (module doc)."""
    from robomould.robot.kinematics import frames, jacobian
    from robomould.scenario.build import make_model, make_motion
    if scenario.mould.geometry != "liner":
        raise UserError("--match-froude: needs mould.geometry = 'liner' (the Froude number uses "
                        "mould.liner_radius_m); a mesh mould has no single radius")
    model = make_model(scenario, warn=False)
    motion = make_motion(scenario)
    period = 2.0 * motion.half_rock_time
    om = np.empty(n_samples)
    for k in range(n_samples):
        q, qd, _ = motion.reference(period * k / (n_samples - 1))
        w = jacobian(model, q)[3:] @ qd           # mould angular velocity, world axes
        om[k] = w @ frames(model, q)[0][6][:, 2]  # about z_M (the flange's z, J6)
    fr = om * om * scenario.mould.liner_radius_m / g
    return MouldFroude(float(scenario.mould.liner_radius_m), float(np.max(np.abs(om))),
                       float(fr.min()), float(np.percentile(fr, 5)), float(np.median(fr)), float(fr.max()))


def rpm_for_froude(fr, diameter_m: float, g: float = G):
    """Drum speed (rpm) of Froude number ``fr`` in a drum of ``diameter_m``: inverse of Fr = Omega^2 R / g."""
    return 60.0 / (2.0 * math.pi) * np.sqrt(np.asarray(fr, dtype=float) * g / (0.5 * diameter_m))


def match_froude_rpm(scenario, diameter_m: float, n_speeds: int = 3, min_ratio: float = 4.0,
                     g: float = G) -> tuple[list[float], MouldFroude]:
    """Drum speeds (rpm, rounded to 0.1) spanning the mould's Froude numbers (module doc)."""
    if int(n_speeds) < 1:
        raise UserError(f"--n-speeds = {n_speeds}: must be >= 1")
    mf = mould_froude(scenario, g=g)
    lo, hi = max(mf.fr_p05, 1e-12), max(mf.fr_max, 1e-12)
    if hi / lo < min_ratio:
        c = math.sqrt(lo * hi)
        lo, hi = c / math.sqrt(min_ratio), c * math.sqrt(min_ratio)
    frs = [lo] if n_speeds == 1 else list(np.geomspace(lo, hi, int(n_speeds)))
    rpm = [round(float(r), 1) for r in rpm_for_froude(frs, diameter_m, g)]
    if any(r <= 0 or r > 200 for r in rpm):
        raise UserError(f"--match-froude: the mould's Froude numbers {mf.fr_p05:.3g}-{mf.fr_max:.3g} need drum "
                        f"speeds {rpm} rpm, outside (0, 200] rpm")
    return rpm, mf


def drum_powder(scenario, radius_m: float):
    """DemParams of the scenario's powder material with the drum's particle radius (SI).  The
    particle-wall cohesion is the mould wall's (another material than the drum's): 0 here, as the
    drum wall's friction is the cell's own (DrumCell.mu_wall), not powder.mu_pw."""
    from robomould.scenario.build import dem_params
    return dem_params(scenario.with_values({"powder.particle_radius_m": float(radius_m)})).replace(
        wall_cohesion_energy_density=0.0)


def material_overrides(values: dict) -> dict:
    """Dotted [powder] overrides with their models switched on: a rolling_friction (cohesion
    energy density) given without powder.rolling_model (cohesion_model) selects 'epsd2' ('sjkr')
    when > 0 and 'off' when 0, so a coefficient set is a coefficient used."""
    ov = dict(values)
    for coef, model, on in (("powder.rolling_friction", "powder.rolling_model", "epsd2"),
                            ("powder.cohesion_energy_density", "powder.cohesion_model", "sjkr")):
        if coef in ov and model not in ov:
            from robomould.scenario.schema import parse_value
            v = parse_value(coef, ov[coef]) if isinstance(ov[coef], str) else ov[coef]
            ov[coef], ov[model] = v, (on if v > 0 else "off")
    return ov


def drum_scenario(path=None, sets: dict | None = None):
    """The scenario of ``path`` (None: the defaults) with ``sets`` (dotted key -> value, the
    ``--set`` options) applied through :func:`material_overrides`; only [powder] material keys
    (POWDER_KEYS) are accepted, an other key is a UserError naming it and what to use instead."""
    from robomould.scenario.schema import Scenario
    for key in sets or {}:
        sec, _, name = key.partition(".")
        if sec == "powder" and name in _NOT_POWDER:
            raise UserError(f"--set {key}: not a powder material key here; the drum sets it with "
                            f"{_NOT_POWDER[name]}")
        if sec != "powder" or name not in POWDER_KEYS:
            raise UserError(f"--set {key}: the drum takes only powder material keys: "
                            + ", ".join(f"powder.{k}" for k in POWDER_KEYS))
    sc = Scenario.load(path)
    return sc.with_values(material_overrides(sets)) if sets else sc


# cell_and_protocol's options, named as the CLI's (mm, s): the drum and calibrate parsers carry them
CELL_OPTIONS = ("diameter_mm", "width_mm", "mu_wall", "fill", "radius_mm", "segments", "snapshots", "interval_s",
                "interval_deg", "probe_interval_s", "window", "max_spinup_s", "pixel_mm", "central_fraction", "ramp", "threads")


def cell_and_protocol(*, diameter_mm: float, width_mm: float, mu_wall: float, fill: float, radius_mm: float,
                      segments: int, snapshots: int, interval_s: float, probe_interval_s: float, window: int,
                      max_spinup_s: float, pixel_mm: float, central_fraction: float, ramp: str,
                      threads: int | None, interval_deg: float | None = None):
    """(DrumCell, DrumProtocol) in SI from the options in mm and s; lengths, intervals and the
    thread count are checked here (a UserError naming the option), the rest by dem.drum."""
    from robomould.dem.drum import DrumCell, DrumProtocol
    for name, v in (("diameter_mm", diameter_mm), ("width_mm", width_mm), ("radius_mm", radius_mm),
                    ("pixel_mm", pixel_mm), ("interval_s", interval_s)):
        if not v > 0:
            raise UserError(f"--{name.replace('_', '-')} = {v}: must be > 0")
    if interval_deg is not None and not 0 < interval_deg <= 360:
        raise UserError(f"--interval-deg = {interval_deg}: allowed (0, 360] deg of drum rotation")
    if threads is not None and threads < 1:
        raise UserError(f"--threads = {threads}: must be >= 1")
    cell = DrumCell(diameter_m=1e-3 * diameter_mm, width_m=1e-3 * width_mm, mu_wall=mu_wall, fill_level=fill,
                    segments=segments)
    proto = DrumProtocol(n_snapshots=snapshots, snapshot_interval_s=interval_s, probe_interval_s=probe_interval_s,
                         window=window, max_spinup_s=max_spinup_s, pixel_m=1e-3 * pixel_mm,
                         central_fraction=central_fraction, ramp=ramp, snapshot_angle_deg=interval_deg)
    return cell, proto


def candidate_daor(values: dict, powder_toml_text: str, radius_m: float, cell: dict, protocol: dict, rpm: list,
                   seed: int) -> dict:
    """DAOR per speed of the drum (dem.drum.run_drum, no files) for one calibration candidate:
    ``values`` maps powder material names (mu_pp, rolling_friction, ...) to values, with mu_pw the
    drum wall's friction (DrumCell.mu_wall), over the powder of ``powder_toml_text``.  Returns
    {"daor", "std", "n" (images), "ci" (cohesive index), "steady"}, one entry per speed."""
    import warnings

    from robomould.dem.drum import DrumCell, DrumProtocol, run_drum
    from robomould.scenario.schema import Scenario
    sc = Scenario.from_toml_text(powder_toml_text, "calibration base powder")
    sc = sc.with_values(material_overrides({f"powder.{k}": float(v) for k, v in values.items() if k != "mu_pw"}))
    c = dict(cell)
    if "mu_pw" in values:
        c["mu_wall"] = float(values["mu_pw"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # no steady state: reported in the row
        rows = run_drum(drum_powder(sc, radius_m), list(rpm), DrumCell(**c), DrumProtocol(**protocol), seed=seed)
    return {"daor": [r.daor_deg for r in rows], "std": [r.daor_std_deg for r in rows],
            "n": [len(r.angles_deg) for r in rows], "ci": [r.cohesive_index for r in rows],
            "steady": [bool(r.steady) for r in rows]}


def plot_daor_vs_rpm(path, rpm, daor_deg, std_deg=None, label: str = "simulation", other=None,
                     title: str = "") -> Path:
    """DAOR against rpm with error bars; ``other`` = (rpm, daor, std, label) drawn beside it, or a
    list of such series."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5.5, 4), dpi=110)
    series = [(rpm, daor_deg, std_deg, label, "o-")]
    others = [] if other is None else (list(other) if isinstance(other, list) else [other])
    for o, fmt in zip(others, ("s--", "^:", "v-.", "d--")):
        series.append((*o, fmt))
    for r, d, s, lab, fmt in series:
        order = np.argsort(np.asarray(r, dtype=float))
        r = np.asarray(r, dtype=float)[order]
        d = np.asarray(d, dtype=float)[order]
        s = None if s is None else np.asarray(s, dtype=float)[order]
        ax.errorbar(r, d, yerr=s, fmt=fmt, capsize=3, label=lab)
    ax.set_xlabel("drum speed [rpm]")
    ax.set_ylabel("dynamic angle of repose [deg]")
    ax.set_title(title or "DAOR vs drum speed (mean +- std over the images)")
    ax.grid(alpha=0.3)
    ax.legend()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(p)
    plt.close(fig)
    return p


def run_study(params, rpm: Sequence[float], cell, protocol, out_dir, seed: int = 1, attrs: dict | None = None,
              progress=None, extra: dict | None = None, threads: int | None = None):
    """Run the drum at every speed with ``threads`` numba threads (None: every core this process may
    use; dem.drum.run_drum: steady state,
    snapshots, daor.csv, one image per speed, drum.h5), then write DIR/daor_vs_rpm.png and
    DIR/drum.json (rows with regimes, steady flags, spin-up times, the per-image angles, and
    ``extra``, e.g. the Froude match)."""
    from robomould.dem.daor import flow_regimes
    from robomould.dem.drum import run_drum
    from robomould.master.studies.runner import set_threads
    from robomould.scenario.build import usable_cores
    set_threads(usable_cores() if threads is None else threads)
    out = Path(out_dir)
    rows = run_drum(params, list(rpm), cell, protocol, out_dir=out, seed=seed, attrs=attrs, progress=progress)
    plot_daor_vs_rpm(out / "daor_vs_rpm.png", [r.rpm for r in rows], [r.daor_deg for r in rows],
                     [r.daor_std_deg for r in rows],
                     title=f"GranuDrum {1e3 * cell.diameter_m:g} x {1e3 * cell.width_m:g} mm, "
                           f"r = {1e3 * params.radius:g} mm")
    summary = {
        "rows": [dict(asdict(r), regimes=list(flow_regimes(r.froude))) for r in rows],
        "cell": asdict(cell), "protocol": asdict(protocol), "seed": int(seed),
        "powder": {k: v for k, v in asdict(params).items()},
        **(extra or {}),
        "provenance": dict(attrs or {}),
    }
    tmp = out / "drum.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    tmp.replace(out / "drum.json")
    return rows
