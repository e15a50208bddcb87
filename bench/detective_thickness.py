"""The thickness detective's scorecard: concealed thermal effects and gauge errors at random values, and nulls.

Cases on a small scenario (tests/thickness_gen.TINY: one tiny co-simulation is the nominal run): a
heater zone (random zone, power factor 0.7..0.85 or 1.15..1.4), the tack temperature (nominal +-8..25
degC), a zone panel's wall thickness (0.5..0.75 or 1.3..1.6 x nominal) or a gauge that reads every wall
x 0.9..0.96 or 1.04..1.12 (the nominal part), each in a scan of scattered
points with proportional and additive noise and a mark misplaced by up to 6 deg (tests/thickness_gen.
make_scan: the project's thermal model, not the diagnosis's sampler); nulls: the nominal physics with
other noise and offsets.  Scores: top-1 (the first finding is the truth, or an indistinguishable set
holding it), identifiable values (CI half-width < 15 % of the change from nominal) within 15 % of
the change, the truth inside the 95 % CI, hold-out RMS
down, null false alarms (a mismatch flagged at all), cost.

``thickness_scorecard(cases, nulls, seed, work)`` returns the numbers (bench/detective.py may call it);
``python bench/detective_thickness.py [--cases N] [--nulls N] [--in-model N [--in-model-nulls M]]``
prints them, the last line ``detective_thickness_top1: X fpr: Y`` (with ``in_model_top1: A
in_model_fpr: B`` when in-model cases ran: motion and powder-friction errors in co-simulated parts,
``in_model_scorecard``).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import thickness_gen as G  # noqa: E402

from robomould.master.detective.thickness import diagnose_thickness  # noqa: E402
from robomould.scenario.schema import Scenario  # noqa: E402


def _case(rng, sc: Scenario, kind: str):
    """(overrides, effect, parameter label, true value, nominal value)."""
    if kind == "heater_zone":
        k = int(rng.integers(1, 4))
        f = float(rng.choice([rng.uniform(0.7, 0.85), rng.uniform(1.15, 1.4)]))
        key = f"thermal.zone{k}_power_W"
        return {key: [f * x for x in sc[key]]}, kind, f"zone{k}.power_factor", f, 1.0
    if kind == "tack_temperature":
        t0 = sc.thermal.tack_degC
        d = float(rng.uniform(8, 25)) * float(rng.choice([-1, 1]))
        t = min(t0 + d, sc.thermal.melt_degC - 1.0)
        return {"thermal.tack_degC": t}, kind, "thermal.tack_degC", t, t0
    if kind == "gauge_scale":   # the scan, not the part: every reading x a factor
        f = float(rng.choice([rng.uniform(0.9, 0.96), rng.uniform(1.04, 1.12)]))
        return {"gauge_scale": f}, kind, "gauge.scale_factor", f, 1.0
    k = int(rng.integers(1, 4))
    e0 = sc.thermal.wall_thickness_m
    e = e0 * float(rng.choice([rng.uniform(0.5, 0.75), rng.uniform(1.3, 1.6)]))
    return ({"thermal.wall_region_axial_m": list(sc[f"thermal.zone{k}_axial_m"]),
             "thermal.wall_region_thickness_m": e}, "mould_wall", "thermal.wall_region_thickness_m", e, e0)


def thickness_scorecard(cases: int = 12, nulls: int = 10, seed: int = 0, work: str | Path | None = None,
                        run_dir: str | Path | None = None, verbose: bool = True) -> dict:
    """Diagnose ``cases`` concealed thermal effects and gauge errors (the four kinds in turn) and ``nulls`` null scans
    against the tiny nominal run (made in ``work`` unless ``run_dir`` is given); returns the scores."""
    from robomould.master.job.run import run_scenario
    warnings.simplefilter("ignore")
    work = Path(work or tempfile.mkdtemp(prefix="thickness_bench_"))
    t0 = time.perf_counter()
    if run_dir is None:
        run_dir = work / "run"
        run_scenario(Scenario.load(overrides=G.TINY), run_dir, progress=False, fmu_dir=work / "fmus")
    run_dir = Path(run_dir)
    t_run = time.perf_counter() - t0
    sc = Scenario.load(run_dir / "scenario.toml")
    rng = np.random.default_rng(seed)
    kinds = ["heater_zone", "tack_temperature", "mould_wall", "gauge_scale"]
    top1 = within = inside = down = n_ident = extra = 0
    walls = []
    for i in range(cases):
        over, effect, label, truth, nom = _case(rng, sc, kinds[i % len(kinds)])
        gauge = over.pop("gauge_scale", 1.0)
        scan = G.make_scan(run_dir, work / f"case{i}.csv", over or None, seed=1000 + i,
                           offset_deg=float(rng.uniform(-6, 6)), gauge_scale=gauge)
        w = time.perf_counter()
        d = diagnose_thickness(scan, run_dir, max_resims=0, figures=False).data
        walls.append(time.perf_counter() - w)
        ok = bool(d["findings"]) and (d["findings"][0]["effect"] == effect
                                      or any(effect in g for g in d["indistinguishable"]))
        c = next((x for x in d["candidates_tried"] if x["effect"] == effect), None)
        good = c is not None and c["parameter"] == label
        change = abs(truth - nom)
        ident = good and 0.5 * (c["ci95"][1] - c["ci95"][0]) < 0.15 * change   # the identifiable
        w15 = ident and abs(c["value"] - truth) <= 0.15 * change
        n_ident += ident
        ci = good and c["ci95"][0] <= truth <= c["ci95"][1]
        dn = good and c["holdout_rms_after"] < c["holdout_rms_before"]
        top1 += ok
        extra += len(d["findings"]) > 1      # one effect was concealed: a second finding is a false one
        within += w15
        inside += ci
        down += dn
        if verbose:
            print(f"case {i}: {effect} {label} = {truth:.4g} -> top {d['findings'][0]['effect'] if d['findings'] else None}"
                  + "".join(f" then {x['effect']}" for x in d["findings"][1:])
                  + f", fitted {c['value'] if good else float('nan'):.4g} CI "
                  f"{[round(x, 4) for x in c['ci95']] if good else None}, hold-out "
                  f"{c['holdout_rms_before'] if good else float('nan'):.3g} -> "
                  f"{c['holdout_rms_after'] if good else float('nan'):.3g} mm [{walls[-1]:.1f} s]", flush=True)
    alarms = 0
    for j in range(nulls):
        scan = G.make_scan(run_dir, work / f"null{j}.csv", None, seed=5000 + j, offset_deg=float(rng.uniform(-6, 6)))
        w = time.perf_counter()
        d = diagnose_thickness(scan, run_dir, max_resims=0, figures=False).data
        walls.append(time.perf_counter() - w)
        alarms += bool(d["mismatch"])   # any alarm counts, a finding or not
    res = {"cases": cases, "nulls": nulls, "top1": top1 / max(cases, 1), "identifiable": n_ident, "within_15pct_of_identifiable": within / max(n_ident, 1),
           "ci_covers": inside / max(cases, 1), "holdout_down": down / max(cases, 1), "second_findings": extra,
           "null_false_alarms": alarms, "fpr": alarms / max(nulls, 1), "nominal_run_s": t_run,
           "diagnosis_s_mean": float(np.mean(walls)) if walls else 0.0, "total_s": time.perf_counter() - t0,
           "run_dir": str(run_dir)}
    if verbose:
        print(f"top-1 {top1}/{cases}, identifiable (CI half-width < 15 % of the change) {n_ident}, of them within "
              f"15 % {within}/{n_ident}, CI covers {inside}/{cases}, "
              f"hold-out RMS down {down}/{cases}, a (false) second finding {extra}/{cases}; nulls with a finding "
              f"{alarms}/{nulls}; nominal run "
              f"{t_run:.1f} s, a diagnosis {res['diagnosis_s_mean']:.1f} s on average, total {res['total_s']:.0f} s")
    return res


def pairs_scorecard(cases: int, run_dir, seed: int = 0, verbose: bool = True) -> dict:
    """A thermal effect (the three kinds in turn, drawn as in the single cases) and a gauge error (x
    0.9..0.96 or 1.04..1.12) in one scan of a *finished* part (the nominal run with a cycle long enough
    to exhaust the pool: thermal changes then redistribute a fixed mass).  Scores: both named (the two
    findings are the two effects), both CIs holding their truths, the residual explained after both."""
    warnings.simplefilter("ignore")
    t0 = time.perf_counter()
    fin = G.finished_copy(run_dir, Path(tempfile.mkdtemp(prefix="thickness_pairs_")) / "run")
    sc = Scenario.load(fin / "scenario.toml")
    rng = np.random.default_rng(seed + 77)
    kinds = ["heater_zone", "tack_temperature", "mould_wall"]
    both = covers = explained = 0
    for i in range(cases):
        over, effect, label, truth, _ = _case(rng, sc, kinds[i % 3])
        g = float(rng.choice([rng.uniform(0.9, 0.96), rng.uniform(1.04, 1.12)]))
        scan = G.make_scan(fin, fin.parent / f"pair{i}.csv", over, seed=3000 + i, offset_deg=float(rng.uniform(-6, 6)),
                           gauge_scale=g)
        w = time.perf_counter()
        d = diagnose_thickness(scan, fin, max_resims=0, figures=False).data
        got = {f["effect"]: f for f in d["findings"]}
        ok = set(got) == {effect, "gauge_scale"}
        ci = ok and all(got[e]["ci95"][k][0] <= t <= got[e]["ci95"][k][1]
                        for e, k, t in ((effect, label, truth), ("gauge_scale", "gauge.scale_factor", g)))
        both += ok
        covers += bool(ci)
        explained += d["unexplained"] is None
        if verbose:
            found = ", ".join(f"{f['effect']} {list(f['parameters'].values())[0]:.4g} CI "
                              f"{[round(x, 4) for x in list(f['ci95'].values())[0]]}" for f in d["findings"])
            print(f"pair {i}: {effect} {label} = {truth:.4g} + gauge x {g:.4g} -> {found or 'nothing'}; "
                  f"{'explained' if d['unexplained'] is None else d['unexplained']} [{time.perf_counter() - w:.1f} s]",
                  flush=True)
    res = {"pairs": cases, "both_named": both, "both_cis_cover": covers, "explained": explained,
           "total_s": time.perf_counter() - t0}
    if verbose:
        print(f"pairs (thermal effect + gauge, finished part): both named {both}/{cases}, both CIs cover "
              f"{covers}/{cases}, residual explained {explained}/{cases}; total {res['total_s']:.0f} s")
    return res


IN_MODEL = {"rocking_angle": ("motion.rocking_angle_deg", 0.08, 0.18),
            "roll_speed": ("motion.roll_speed_rpm", 0.08, 0.18),
            "motion_timing": ("motion.rotations_per_half_rock", 0.08, 0.18),
            "powder_friction": ("powder.mu_pp", 0.15, 0.35)}


def in_model_scorecard(cases: int = 8, nulls: int = 2, seed: int = 0, work: str | Path | None = None,
                       max_resims: int = 10, verbose: bool = True, replicates: int = 1) -> dict:
    """Concealed in-model effects: each part is a co-simulation of the tiny scenario with one motion or
    powder key changed (``IN_MODEL``: relative change drawn in the band, either sign, inside the
    candidate's range) on another DEM seed than the nominal run, scanned as the thermal cases are; the
    diagnosis gets ``replicates`` runs of the nominal on further seeds for the simulator's scatter (its
    CIs' degrees of freedom) and re-simulates (the
    design runs are shared between cases through one output folder, as a resumed diagnosis shares them).
    Nulls: the nominal scenario on further seeds.  Returns the scores and the cost."""
    from robomould.master.job.run import run_scenario
    warnings.simplefilter("ignore")
    work = Path(work or tempfile.mkdtemp(prefix="thickness_inmodel_"))
    rng = np.random.default_rng(seed + 77)
    t0 = time.perf_counter()
    base = Scenario.load(overrides=G.TINY)

    def run(sc, name):
        d = work / name
        if not (d / "thickness.csv").is_file():
            run_scenario(sc, d, progress=False, fmu_dir=work / "fmus")
        return d
    nominal = run(base, "nominal")
    if not 1 <= replicates <= 9:
        raise SystemExit(f"--replicates = {replicates}: allowed 1 .. 9 (the parts' seeds start 10 above the nominal's)")
    replicate = [run(base.with_values({"powder.seed": base.powder.seed + 1 + r}), "replicate" + (f"{r}" if r else ""))
                 for r in range(replicates)]
    t_run = time.perf_counter() - t0
    kinds = list(IN_MODEL)
    top1 = within = inside = down = n_ident = alarms = unresolved = 0
    walls, resims = [], 0
    shared = work / "diagnosis"          # its resim/ folder holds the design runs every case re-uses
    for i in range(cases + nulls):
        null = i >= cases
        effect = None if null else kinds[i % len(kinds)]
        over = {"powder.seed": base.powder.seed + 10 + i}
        truth = nom = None
        if effect:
            key, lo, hi = IN_MODEL[effect]
            nom = float(base[key])
            sign = 1.0 if rng.uniform() < 0.5 else -1.0
            if key == "powder.mu_pp" and nom * (1 + hi) > 1.0:
                sign = -1.0      # the candidate's range stops at mu = 1
            truth = float(f"{nom * (1 + sign * rng.uniform(lo, hi)):.4g}")
            over[key] = truth
        part = run(base.with_values(over), f"part{i}")
        scan = G.make_scan(part, work / f"scan{i}.csv", None, seed=3000 + i, offset_deg=float(rng.uniform(-6, 6)))
        w = time.perf_counter()
        d = diagnose_thickness(scan, nominal, out=shared, max_resims=max_resims, replicate=replicate,
                               figures=False).data
        walls.append(time.perf_counter() - w)
        resims += d["cost"]["resimulations"]
        top = d["findings"][0]["effect"] if d["findings"] else None
        if null:
            alarms += bool(d["mismatch"])
            if verbose:
                print(f"in-model null {i - cases}: {'FALSE ALARM ' + str(top) if d['mismatch'] else 'no finding'} "
                      f"[{walls[-1]:.0f} s]", flush=True)
            continue
        ok = top == effect or any(effect in g and len(g) <= 2 for g in d["indistinguishable"])
        c = next((x for x in d["candidates_tried"] if x["effect"] == effect), None)
        change = abs(truth - nom)
        ident = c is not None and 0.5 * (c["ci95"][1] - c["ci95"][0]) < 0.15 * change
        n_ident += ident
        within += ident and abs(c["value"] - truth) <= 0.15 * change
        resolved = c is not None and c.get("design_check", {}).get("resolved", True)
        unresolved += c is not None and not resolved
        inside += resolved and c["ci95"][0] <= truth <= c["ci95"][1]   # (an unresolved one's range covers by fiat)
        down += c is not None and c["holdout_rms_after"] < c["holdout_rms_before"]
        top1 += ok
        if verbose:
            fit = (f"fitted {c['value']:.4g}{'' if resolved else ' (design unresolved)'} CI "
                   f"{[round(x, 4) for x in c['ci95']]}, hold-out "
                   f"{c['holdout_rms_before']:.3g} -> {c['holdout_rms_after']:.3g}") if c else "not tried"
            print(f"in-model case {i}: {effect} {key} {nom:.4g} -> {truth:.4g}: top {top} "
                  f"{'ok' if ok else 'MISS'} {d['indistinguishable'] or ''}; {fit} "
                  f"[{walls[-1]:.0f} s, {d['cost']['resimulations']} re-simulations]", flush=True)
    res = {"cases": cases, "nulls": nulls, "top1": top1 / max(cases, 1), "identifiable": n_ident,
           "within_15pct_of_identifiable": within / max(n_ident, 1), "ci_covers": inside / max(cases, 1),
           "holdout_down": down / max(cases, 1), "designs_unresolved": unresolved, "null_false_alarms": alarms, "fpr": alarms / max(nulls, 1),
           "runs_s": t_run, "diagnosis_s_mean": float(np.mean(walls)) if walls else 0.0, "resimulations": resims,
           "total_s": time.perf_counter() - t0}
    if verbose:
        print(f"in-model top-1 {top1}/{cases}, identifiable {n_ident}, of them within 15 % {within}/{n_ident}, "
              f"CI covers {inside}/{cases} (designs unresolved {unresolved}), hold-out RMS down {down}/{cases}; "
              f"nulls with a finding "
              f"{alarms}/{nulls}; nominal + {replicates} replicate(s) {t_run:.0f} s, {resims} re-simulations in all, a diagnosis "
              f"{res['diagnosis_s_mean']:.0f} s on average (part runs included in the total), total "
              f"{res['total_s']:.0f} s")
    return res


def default_scenario_case(work=None, factor: float = 1.12, replicates: int = 1, design_dem: int = 3,
                          candidates=None, out_name: str = "diagnosis"):
    """The issue's cost case: a scan of a part made on the default scenario at ``factor`` x its
    rocking angle, on another DEM seed, diagnosed against the default run with ``replicates`` runs of
    it on further seeds and up to 10 re-simulations (8 for the designs, 2 to make the named one's twice as dense).  Prints the verdict, the cost and
    ``thickness_diagnosis_s: X``.  ``design_dem``, ``candidates``: as the diagnosis's (a denser
    design of the rocking angle alone re-uses the 3-value design's runs: same folder names)."""
    import json

    from robomould.master.job.run import run_scenario
    w = Path(work or tempfile.mkdtemp(prefix="thickdefault-"))
    w.mkdir(parents=True, exist_ok=True)
    base = Scenario()

    def run(sc, name):
        d = w / name
        if not (d / "thickness.csv").is_file():
            t = time.perf_counter()
            run_scenario(sc, d, progress=False, fmu_dir=w / "fmus")
            print(f"{name} run {time.perf_counter() - t:.1f} s", flush=True)
        return d
    nominal = run(base, "nominal")
    if not 1 <= replicates <= 3:
        raise SystemExit(f"--replicates = {replicates}: allowed 1 .. 3 with --default-scenario (the part's seed is 5 "
                         "above the nominal's)")
    replicate = [run(base.with_values({"powder.seed": base.powder.seed + 1 + r}), "replicate" + (f"{r}" if r else ""))
                 for r in range(replicates)]
    truth = base.motion.rocking_angle_deg * factor
    part = run(base.with_values({"powder.seed": base.powder.seed + 5, "motion.rocking_angle_deg": truth}), "part")
    scan = G.make_scan(part, w / "scan.csv", None, seed=11, offset_deg=2.5, n=240)
    t = time.perf_counter()
    v = diagnose_thickness(scan, nominal, out=w / out_name, max_resims=10, replicate=replicate, figures=False,
                           design_dem=design_dem, candidates=candidates)
    wall = time.perf_counter() - t
    d = v.data
    print(f"truth: motion.rocking_angle_deg = {truth:.4g} (nominal {base.motion.rocking_angle_deg:g})")
    print(f"located: {d['located'].get('words')}")
    for f in d["findings"]:
        print(f"finding: {f['effect']} {f['parameters']} CI {f['ci95']}, hold-out {f['holdout_rms_before']:.3g} -> "
              f"{f['holdout_rms_after']:.3g}")
    print(f"indistinguishable: {d['indistinguishable']}")
    print("cost: " + json.dumps(d["cost"]))
    print(f"thickness_diagnosis_s: {wall:.1f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=12)
    ap.add_argument("--nulls", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--run", default=None, help="an existing nominal run of tests/thickness_gen.TINY")
    ap.add_argument("--in-model", type=int, default=0, metavar="N",
                    help="also N concealed in-model cases (motion, powder friction; re-simulated)")
    ap.add_argument("--in-model-nulls", type=int, default=2)
    ap.add_argument("--pairs", type=int, default=0, metavar="N",
                    help="also N scans of a finished part with a thermal effect and a gauge error at once")
    ap.add_argument("--replicates", type=int, default=1,
                    help="in-model cases and --default-scenario: runs of the nominal on further seeds given to "
                         "each diagnosis")
    ap.add_argument("--work", default=None, help="folder for the runs (a rerun re-uses what is there)")
    ap.add_argument("--design-dem", type=int, default=3, help="--default-scenario: values per re-simulated candidate")
    ap.add_argument("--candidates", default=None, help="--default-scenario: only these candidates (comma-separated)")
    ap.add_argument("--default-scenario", action="store_true",
                    help="instead: one diagnosis on the default scenario (a part made at 1.12 x its rocking angle "
                         "on another seed; a replicate run; up to 10 re-simulations), with its cost")
    a = ap.parse_args(argv)
    if a.default_scenario:
        default_scenario_case(a.work, replicates=a.replicates, design_dem=a.design_dem,
                              candidates=a.candidates.split(",") if a.candidates else None,
                              out_name="diagnosis" if a.design_dem == 3 and not a.candidates
                              else f"diagnosis_d{a.design_dem}_{(a.candidates or 'all').replace(',', '+')}")
        return
    r = thickness_scorecard(a.cases, a.nulls, a.seed, run_dir=a.run)
    line = f"detective_thickness_top1: {r['top1']:.3f} fpr: {r['fpr']:.3f}"
    if a.pairs:
        pr = pairs_scorecard(a.pairs, r["run_dir"], a.seed)
        line += f" pairs_both_named: {pr['both_named'] / a.pairs:.3f}"
    if a.in_model:
        m = in_model_scorecard(a.in_model, a.in_model_nulls, a.seed, work=a.work, replicates=a.replicates)
        line += f" in_model_top1: {m['top1']:.3f} in_model_fpr: {m['fpr']:.3f}"
    print(line)


if __name__ == "__main__":
    main()
