"""Show: the improved scenario (or parameter file), its re-evaluation, verdict.json, report.md, figures.

The improved scenario is the input scenario with every kept finding's parameters written as
scenario keys and its effect added to robot.extra_physics (payload is in-model: its keys act
always); it is then re-read and re-evaluated from scratch (plant_from_scenario) on the same
recording, so the hold-out RMS reported for it is that of the file written, not of the fit.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from robomould.master.detective.candidates import CANDIDATES, Context

__all__ = ["write_outputs", "improved_values", "validate", "SCHEMA_FILE"]

SCHEMA_FILE = Path(__file__).with_name("verdict.schema.json")


def improved_values(verdict) -> dict:
    """Parameter name -> value of every kept finding, with the new robot.extra_physics."""
    plant = verdict.plant
    vals: dict = {}
    effects = set(plant.on)
    for f in verdict.data["findings"]:
        if CANDIDATES[f["effect"]].channel:     # the recording's, not the robot's: no scenario key
            continue
        vals.update(f["parameters"])
        if not CANDIDATES[f["effect"]].always_on:
            effects.add(f["effect"])
    if plant.keyspace == "scenario":
        order = [e for e in CANDIDATES if e in effects]
        vals["robot.extra_physics"] = order + sorted(effects - set(order))
    else:
        vals["extra_physics"] = sorted(effects)
    return vals


def _improved_scenario(verdict):
    vals = improved_values(verdict)
    sc = verdict.plant.scenario
    return sc.with_values({k: v for k, v in vals.items()})


def reevaluate(verdict, scenario) -> float:
    """Hold-out whitened RMS of ``scenario``'s nominal model on the verdict's recording (through the
    recording channel the verdict found, e.g. a torque filter)."""
    from robomould.master.detective.plant import plant_from_scenario
    ctx0 = verdict.ctx
    plant = plant_from_scenario(scenario)
    plant.external = verdict.plant.external      # the run's powder wrench stays
    ctx = Context(plant, ctx0.data)
    model = ctx.tau_nominal
    for f in verdict.data["findings"]:      # the recording channel's findings act on every model's torques
        c = CANDIDATES[f["effect"]]
        if c.channel:
            model = model + c.contribution(ctx, np.array([f["parameters"][p.key] for p in c.params(ctx)]))
    r = (ctx.tau - model) / ctx0.sigma[None, :]
    h = ctx0.data.hold
    return float(np.sqrt(np.mean(r[h] ** 2)))


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, (np.floating, float)):
        return float(o) if math.isfinite(float(o)) else None
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


def validate(obj) -> None:
    """Raise jsonschema.ValidationError when ``obj`` does not follow verdict.schema.json."""
    import jsonschema
    jsonschema.validate(obj, json.loads(SCHEMA_FILE.read_text()))


def write_outputs(verdict, out: Path, figures: bool = True) -> None:
    import tomli_w
    out.mkdir(parents=True, exist_ok=True)
    plant = verdict.plant
    if verdict.data["findings"]:
        if plant.keyspace == "scenario":
            sc = _improved_scenario(verdict)
            (out / "improved.toml").write_text(sc.to_toml())
            verdict.data["improved"] = {"file": "improved.toml", "holdout_rms_reevaluated": reevaluate(verdict, sc)}
        else:
            vals = _jsonable(improved_values(verdict))
            (out / "improved_parameters.toml").write_text(
                "# parameters of the detective's findings for the URDF robot (docs/detective.md)\n" + tomli_w.dumps(vals))
            verdict.data["improved"] = {"file": "improved_parameters.toml"}
    data = _jsonable(verdict.data)
    verdict.data = data
    (out / "verdict.json").write_text(json.dumps(data, indent=1))
    figs = _figures(verdict, out) if figures else []
    (out / "report.md").write_text(report_text(verdict, figs))


def _fmt(v):
    if isinstance(v, list):
        return "[" + ", ".join("-" if x is None else f"{x:.4g}" for x in v) + "]"
    return f"{v:.4g}"


def _ci(c):
    if c and isinstance(c[0], (list, type(None))):
        return "[" + ", ".join("-" if x is None else f"{x[0]:.4g}..{x[1]:.4g}" for x in c) + "]"
    return f"{c[0]:.4g}..{c[1]:.4g}"


def report_text(verdict, figs) -> str:
    d = verdict.data
    L = [f"# Diagnosis of {d['recording']['source']}", "",
         f"Model: {d['model']['name']} ({d['model']['joints']} joints, effects on: "
         f"{', '.join(d['model']['extra_physics_on']) or 'none'}). Recording: {d['recording']['samples']} samples, "
         f"{d['recording']['rate_hz']:.4g} Hz, {d['recording']['duration_s']:.4g} s.", ""]
    loc = d["located"]
    L += ["## What differs, where", ""]
    if not d["mismatch"]:
        pv = ", ".join(f"J{x['joint']} {x['p_value']:.3g}" for x in loc["per_joint"])
        L += [f"No mismatch beyond noise at a {100 * loc['alpha']:g} % false-alarm rate: no physics is added. "
              f"Per-joint p-values: {pv}.", ""]
    else:
        L += [f"Mismatch beyond noise at J{', J'.join(str(j) for j in loc['joints'])} "
              f"({100 * loc['alpha']:g} % false-alarm rate, Bonferroni over joints). {loc['words']}.", ""]
        L += ["| joint | whitened RMS | p-value | moving | dominant frequencies [Hz] |", "|---|---|---|---|---|"]
        for x in loc["per_joint"]:
            L.append(f"| J{x['joint']} | {x['whitened_rms']:.3g} | {x['p_value']:.3g} | {x['moving']} | "
                     f"{', '.join(f'{f:.3g}' for f in x['dominant_frequencies_hz'])} |")
        L.append("")
    if d["findings"]:
        L += ["## Which effect", ""]
        for i, f in enumerate(d["findings"], 1):
            L += [f"{i}. **{f['effect']}** at J{', J'.join(str(j) for j in f['joints'])}: hold-out whitened RMS "
                  f"{f['holdout_rms_before']:.3g} -> {f['holdout_rms_after']:.3g} (fit blocks {f['fit_rms_before']:.3g}"
                  f" -> {f['fit_rms_after']:.3g}), criterion gain {f.get('criterion_gain', 0):.1f}", ""]
            for k, v in f["parameters"].items():
                L.append(f"   - `{k}` = {_fmt(v)}  (95 % CI {_ci(f['ci95'][k])}; identifiable: {f['identifiable'][k]})")
            L.append("")
    if d["indistinguishable"]:
        L += ["## Indistinguishable on this recording", ""]
        for g, h in zip(d["indistinguishable"], d.get("separating_motion", [])):
            L.append(f"- {' / '.join(g)}: {h}")
        L.append("")
    if d["unexplained"]:
        L += ["## Unexplained", "", d["unexplained"], ""]
    L += ["## Before / after", "", f"Hold-out whitened RMS: nominal {d['holdout_rms_nominal']:.3g}, with the findings "
          f"{d['holdout_rms_final']:.3g}" + (f", improved file re-evaluated {d['improved']['holdout_rms_reevaluated']:.3g}"
                                             if "improved" in d and "holdout_rms_reevaluated" in d["improved"] else "")
          + ".", ""]
    for fg in figs:
        L.append(f"![{fg}]({fg})")
    return "\n".join(L) + "\n"


def _figures(verdict, out: Path) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ctx, data = verdict.ctx, verdict.ctx.data
    t = data.t[data.idx]
    n = ctx.plant.n
    before, after = verdict.nominal.resid_w, verdict.final.resid_w
    names = []
    qd = data.at("qd")
    for tag, xs, xlabel in (("time", [t] * n, "time [s]"), ("velocity", [qd[:, j] for j in range(n)],
                                                             "joint velocity [rad/s]")):
        fig, axes = plt.subplots(n, 1, figsize=(8, 1.6 * n), sharex=(tag == "time"))
        axes = np.atleast_1d(axes)
        for j in range(n):
            ax = axes[j]
            ax.plot(xs[j], before[:, j], ".", ms=2, label="nominal", color="tab:red")
            ax.plot(xs[j], after[:, j], ".", ms=2, label="with findings", color="tab:blue")
            ax.set_ylabel(f"J{j + 1}")
        axes[0].legend(loc="upper right", fontsize=7)
        axes[-1].set_xlabel(xlabel)
        fig.suptitle(f"whitened torque residual vs {tag} (hold-out and fit samples)")
        fig.tight_layout()
        name = f"residual_vs_{tag}.png"
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        names.append(name)
    return names
