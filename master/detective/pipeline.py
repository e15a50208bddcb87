"""diagnose(): recording + nominal model -> Verdict (condition, noise, detect, locate, explain, show).

Each stage is its own function (stages.py, explain.py, show.py); this module only chains them and
builds the Verdict (verdict.json follows master/detective/verdict.schema.json).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robomould.master.detective import stages
from robomould.master.detective.candidates import CANDIDATES, EXTENSIONS, Context, lookup
from robomould.master.detective.explain import IDENTIFIABLE, Fit, fit_set, greedy
from robomould.master.detective.plant import Plant, plant_from_scenario, plant_from_urdf, to_model_convention
from robomould.master.detective.recording import Recording, read_recording
from robomould.master.detective.verdict import VerdictView
from robomould.scenario.errors import UserError

__all__ = ["diagnose", "Verdict", "SCHEMA_VERSION"]

SCHEMA_VERSION = "1.0"

#: what motion separates two effects that fit a recording equally (the pair, sorted)
SEPARATE = {
    ("gravity_balancer", "payload"): "move J2 over a wide range (the balancer torque follows sin q2 through the "
                                     "spring length, a payload follows the arm's gravity lever)",
    ("gravity_balancer", "drive_gain"): "move J2 through the vertical (the balancer torque vanishes there, a gain "
                                        "error scales the gravity torque)",
    ("drive_gain", "payload"): "accelerate the wrist joints hard (a payload adds inertia and gravity in a fixed "
                               "ratio, a gain scales the whole torque)",
    ("joint_friction", "sensor_delay"): "hold constant speeds for a while (friction stays, a delay acts only where "
                                        "the torque changes)",
    ("rotor_inertia", "sensor_delay"): "vary accelerations at constant torque rate (inertia follows q'', a delay "
                                       "the torque's rate)",
    ("sensor_delay", "torque_filter"): "move faster, with torque content near 1/(2 pi T) (a filter attenuates there, "
                                       "a delay only shifts); or record the motor currents unfiltered",
    ("joint_friction", "torque_filter"): "hold constant speeds for a while (friction stays, a filter acts only where "
                                         "the torque changes)",
    ("rotor_inertia", "torque_filter"): "vary accelerations at constant torque rate (inertia follows q'', a filter "
                                        "the torque's rate)",
    ("drive_gain", "rotor_inertia"): "move at constant speed under gravity (a gain scales gravity, a rotor does not)",
    ("payload", "rotor_inertia"): "tilt the wrist under gravity at rest (a payload has weight, a rotor none)",
}


@dataclass
class Verdict(VerdictView):
    """The detective's answer (``data`` is the verdict.json object) and what show() needs."""

    data: dict
    plant: Plant
    ctx: Context
    nominal: Fit
    final: Fit


def _rms(r, mask):
    return float(np.sqrt(np.mean(r[mask] ** 2))) if mask.any() else 0.0


def _per_channel(r, mask):
    return [float(v) for v in np.sqrt(np.mean(r[mask] ** 2, axis=0))]


def _values(ctx, cand, params, x, half):
    """Scenario keys (per-joint keys as lists over all joints, nominal where not fitted) -> value, CI,
    identifiable.  A stiffness fitted as its compliance c = 1/K reports K with CI [1/(c+h), 1/(c-h)]
    (the key's bound where c - h <= 0)."""
    plant = ctx.plant
    values, ci, ident = {}, {}, {}
    for p, v, h in zip(params, x, half):
        ok = bool(h < IDENTIFIABLE * abs(v)) if v != 0 else False
        if p.inverse:
            lo_v, hi_v = 1.0 / (v + h), (1.0 / (v - h) if v - h > 0 else 1.0 / p.lo)
            v, iv = 1.0 / v, [float(lo_v), float(hi_v)]
        else:
            iv = [float(v - h), float(v + h)]
        nominal = plant.values.get(p.key)
        if p.index is None:
            values[p.key], ci[p.key], ident[p.key] = float(v), iv, ok
            continue
        if p.key not in values:
            base = list(nominal) if isinstance(nominal, (list, tuple)) and nominal else [p.off] * plant.n
            if p.inverse and not (isinstance(nominal, (list, tuple)) and nominal):
                base = [1.0 / p.off] * plant.n
            values[p.key] = [float(b) for b in base]
            ci[p.key] = [None] * len(base)
            ident[p.key] = [None] * len(base)
        values[p.key][p.index] = float(v)
        ci[p.key][p.index] = iv
        ident[p.key][p.index] = ok
    return values, ci, ident


def _finding(ctx, fit: Fit, before: Fit, name: str, final: Fit) -> dict:
    """The finding of ``name``: its parameters from the ``final`` joint fit of every kept effect
    (an extension of it there, e.g. joint_friction with Stribeck, when one was kept), its RMS
    before/after from the greedy step that added it (``before`` -> ``fit``)."""
    use = name if name in final.params else next(e.name for b, e in EXTENSIONS.items() if b == name)
    cand = lookup(use)
    extra = {}
    if hasattr(cand, "report"):
        values, ci, ident, extra = cand.report(ctx, final.x[use], final.cov[use])
    else:
        values, ci, ident = _values(ctx, cand, final.params[use], final.x[use], final.half[use])
    joints = [j + 1 for j in cand.joints_of(ctx)]
    if not joints:
        gain = np.mean(before.resid_w ** 2, axis=0) - np.mean(fit.resid_w ** 2, axis=0)
        joints = [int(j) + 1 for j in np.flatnonzero(gain > 0.05 * max(1e-300, gain.max()))]
    fm, hm = ctx.data.fit, ctx.data.hold
    out = {"effect": cand.effect, "joints": joints, "parameters": values, "ci95": ci, "identifiable": ident,
           "criterion": float(fit.criterion), "criterion_gain": float(before.criterion - fit.criterion),
           "fit_rms_before": _rms(before.resid_w, fm), "fit_rms_after": _rms(fit.resid_w, fm),
           "holdout_rms_before": _rms(before.resid_w, hm), "holdout_rms_after": _rms(fit.resid_w, hm),
           "holdout_rms_per_channel_before": _per_channel(before.resid_w, hm),
           "holdout_rms_per_channel_after": _per_channel(fit.resid_w, hm)}
    out.update(extra)
    return out


def load_plant(scenario=None, urdf=None) -> Plant:
    if urdf is not None:
        return plant_from_urdf(urdf)
    from robomould.scenario.schema import Scenario
    sc = scenario if isinstance(scenario, Scenario) or scenario is None else Scenario.load(scenario)
    return plant_from_scenario(sc if sc is not None else Scenario())


def diagnose(recording: Recording | str | Path, scenario=None, urdf=None, joint_convention: str = "model",
             torque_side: str = "link", out: str | Path | None = None, figures: bool = True, run=None) -> Verdict:
    """Diagnose a robot recording against the scenario's FANUC (or ``urdf``'s robot); with ``out``
    write verdict.json, report.md, improved.toml (or improved_parameters.toml) and figures there.
    ``run``: a run folder whose powder wrench acts on the mould (master/detective/powder.py; its
    scenario is the nominal one unless ``scenario`` is given)."""
    rec = recording if isinstance(recording, Recording) else read_recording(recording)
    rec.check()
    if run is not None:
        if urdf is not None:
            raise UserError("--run with --urdf: a run's powder wrench acts on the scenario's FANUC and mould; "
                            "give --scenario (or nothing: the run's own scenario) instead of --urdf")
        from robomould.master.detective.powder import load_run_wrench
        rw = load_run_wrench(run)
        if scenario is None:
            from robomould.master.analysis.compare import _scenario_of
            scenario = _scenario_of(Path(run))[0]
    plant = load_plant(scenario, urdf)
    if rec.n != plant.n:
        raise UserError(f"{rec.source}: {rec.n} joints recorded (q1..q{rec.n}), the model {plant.name!r} has "
                        f"{plant.n}")
    q, tau = to_model_convention(rec.q, rec.tau, plant, joint_convention, torque_side)
    run_info = None
    if run is not None:
        from robomould.master.detective.powder import align
        from robomould.scenario.build import make_model
        align(rw, rec.t, q)
        model = make_model(plant.scenario, warn=False)
        plant.external = lambda t, qq: rw.torque(model, t, qq)
        run_info = {"source": rw.source, "offset_s": float(rw.offset), "motion_misfit_rad": float(rw.misfit_rad)}
    data = stages.condition(rec.t, q, tau, rec.qd)
    ctx = Context(plant, data)
    data.sigma = stages.noise_sigma(data, ctx.tau - ctx.tau_nominal)
    ctx.sigma = data.sigma
    nominal = fit_set(ctx, ())
    pool = [c for c in CANDIDATES.values() if c.applicable(ctx) is None]
    cols = [c.jacobian(ctx, c.initial(ctx, nominal.resid_w * data.sigma) if not c.linear else ctx.x_nominal(c))
            for c in pool]
    mismatch, p, thr = stages.detect(nominal.resid_w, cols)
    located = stages.locate(data, nominal.resid_w, p, thr, plant.smoothing)
    located["alpha"] = stages.ALPHA
    located["noise_sigma_Nm"] = [float(v) for v in data.sigma]
    findings, groups, unexplained, skipped = [], [], None, {}
    final = nominal
    if mismatch:
        nominal, kept, skipped, groups = greedy(ctx)
        before = nominal
        final = kept[-1] if kept else nominal
        replaced: dict = {}
        for f in kept:
            ext = next((b for b, e in EXTENSIONS.items() if e.name == f.added), None)
            if ext is not None:   # a refinement of an earlier finding: reported inside it
                base = next(x for x in findings if x["effect"] == ext)
                base.update({k: v for k, v in _finding(ctx, f, before, ext, final).items()
                             if k in ("parameters", "ci95", "identifiable")})
                base["extension"] = {"name": f.added.split("+")[1], "criterion_gain": float(before.criterion - f.criterion),
                                     "holdout_rms_before": _rms(before.resid_w, data.hold),
                                     "holdout_rms_after": _rms(f.resid_w, data.hold)}
            else:
                name = f.added or f.names[-1]
                if name not in final.params and not any(e.name in final.params for b, e in EXTENSIONS.items()
                                                         if b == name):
                    # superseded later by a candidate that contains it (joint_elasticity holds rotor_inertia)
                    sup = next(nm for nm in final.names if name in lookup(nm).subsumes)
                    replaced.setdefault(sup, []).append(name)
                else:
                    findings.append(_finding(ctx, f, before, name, final))
            before = f
        for x in findings:
            if x["effect"] in replaced:
                x["replaces"] = replaced[x["effect"]]
        hold = data.hold
        cols_h = [c[hold] for c in cols]
        still, p_after, _ = stages.detect(final.resid_w[hold], cols_h)
        located["p_value_after"] = [float(v) for v in p_after]
        if not kept:
            unexplained = f"unexplained, located at {located['words']}"
        elif still:
            js = [j + 1 for j in range(plant.n) if p_after[j] < thr]
            unexplained = (f"partly unexplained: after {', '.join(f['effect'] for f in findings)} the hold-out "
                           f"residual still differs at {', '.join(f'J{j}' for j in js)}")
    hints = []
    for g in groups:
        for other in g[1:]:
            key = tuple(sorted((g[0], other)))
            hints.append(SEPARATE.get(key, "a motion that moves the joints where their regressors differ"))
    verdict = {"schema_version": SCHEMA_VERSION, "kind": "robot", "mismatch": bool(mismatch), "located": located,
               "findings": findings, "indistinguishable": groups, "separating_motion": hints,
               "unexplained": unexplained, "not_applicable": skipped,
               "recording_channel": {k: v for f in findings if lookup(f["effect"]).channel
                                     for k, v in f["parameters"].items()},
               "holdout_rms_nominal": _rms(nominal.resid_w, data.hold),
               "holdout_rms_final": _rms(final.resid_w, data.hold),
               "recording": {"source": rec.source, "samples": int(rec.t.size), "rate_hz": float(rec.rate_hz),
                             "duration_s": float(rec.t[-1] - rec.t[0]), "filter_window_samples": int(data.window),
                             "analysis_samples": int(data.idx.size)},
               "model": {"name": plant.name, "joints": plant.n, "keyspace": plant.keyspace,
                         "extra_physics_on": sorted(plant.on), "powder_run": run_info}}
    v = Verdict(verdict, plant, ctx, nominal, final)
    if out is not None:
        from robomould.master.detective.show import write_outputs
        write_outputs(v, Path(out), figures=figures)
    return v


