"""The GranuDrum study behind ``robomould drum``: powder from a scenario, the drum speeds that match
a scenario's mould (Froude number), the drum run, the DAOR-vs-rpm plot and a JSON summary.

Froude number of the mould (``mould_froude``).  Fr = Omega^2 R / g with R the liner radius
(``mould.liner_radius_m``) and Omega the magnitude of the mould's angular velocity in the world,
which the rock (J5) and roll (J6) reference speeds make together: Omega(t) = vee(dR_M/dt R_M^T),
R_M the mould orientation from the robot's forward kinematics along the scenario's motion,
differentiated numerically over one full period.  The powder feels the centripetal part of that
rotation against gravity as the drum's powder does, so the drum speeds that reproduce the mould's
regime are those with the same Froude number (same Omega^2 R / g, with the drum's radius).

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

__all__ = ["MouldFroude", "mould_froude", "rpm_for_froude", "match_froude_rpm", "drum_powder",
           "run_study", "plot_daor_vs_rpm"]

G = 9.81


@dataclass(frozen=True)
class MouldFroude:
    """Froude numbers the mould sees over one motion period (dimensionless), with the radius used."""
    radius_m: float
    omega_max_rad_s: float
    fr_min: float
    fr_p05: float
    fr_median: float
    fr_max: float


def mould_froude(scenario, n_samples: int = 2001, g: float = G) -> MouldFroude:
    """Fr(t) = |Omega_M(t)|^2 R / g over one period of the scenario's motion (see module doc)."""
    from robomould.scenario.build import make_model, make_motion
    from robomould.robot.kinematics import frames
    if scenario.mould.geometry != "liner":
        raise UserError("--match-froude: needs mould.geometry = 'liner' (the Froude number uses "
                        "mould.liner_radius_m); a mesh mould has no single radius")
    model = make_model(scenario, warn=False)
    motion = make_motion(scenario)
    period = 2.0 * motion.half_rock_time
    t = period * np.arange(n_samples) / (n_samples - 1)
    rots = np.empty((n_samples, 3, 3))
    for k, tk in enumerate(t):
        q, _, _ = motion.reference(float(tk))
        rots[k] = frames(model, q)[0][6]
    dR = np.gradient(rots, t, axis=0)
    W = np.einsum("kij,klj->kil", dR, rots)  # dR R^T, skew-symmetric
    om = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)
    fr = np.sum(om * om, axis=1) * scenario.mould.liner_radius_m / g
    return MouldFroude(float(scenario.mould.liner_radius_m), float(np.sqrt(np.max(np.sum(om * om, axis=1)))),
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
    """DemParams of the scenario's powder material with the drum's particle radius (SI)."""
    from robomould.scenario.build import dem_params
    return dem_params(scenario.with_values({"powder.particle_radius_m": float(radius_m)}))


def plot_daor_vs_rpm(path, rpm, daor_deg, std_deg=None, label: str = "simulation", other=None,
                     title: str = "") -> Path:
    """DAOR against rpm with error bars; ``other`` = (rpm, daor, std, label) drawn beside it."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5.5, 4), dpi=110)
    series = [(rpm, daor_deg, std_deg, label, "o-")]
    if other is not None:
        series.append((*other, "s--"))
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
              progress=None, extra: dict | None = None):
    """Run the drum at every speed (dem.drum.run_drum: steady state, snapshots, daor.csv, one image
    per speed, drum.h5), then write DIR/daor_vs_rpm.png and DIR/drum.json (rows with regimes,
    steady flags, spin-up times, the per-image angles, and ``extra``, e.g. the Froude match)."""
    from robomould.dem.daor import flow_regimes
    from robomould.dem.drum import run_drum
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
