"""The drum kind of ``robomould diagnose``: a measured DAOR-vs-rpm table against the claimed powder.

Stages (docs/detective.md, "drum"):

1. **Nominal** -- the claimed powder (the scenario's [powder], the drum's sphere radius) simulated at
   every measured speed with ``replicates`` seeds (master.studies.drumcache: one cached run per
   speed and seed), giving per statistic c and speed s the nominal mean x0_cs and the pooled
   run-to-run variance tau_c^2 (S (K - 1) degrees of freedom; at least the runs' mean within-run
   sampling variance: std^2/N for the mean, 1/(2(N-1)) for a log spread).  Statistics: mean DAOR (deg), the
   image-to-image spread (log of daor_std_deg) when the table gives it, the cohesive index (log)
   when the table gives it (our own definition: only for tables from our analysis).
2. **Detect and locate** -- z_cs = (m_cs - x0_cs) / sqrt(v_cs), v_cs = tau_c^2 (1 + 1/K) + e_cs
   (e: the measurement's own variance beyond a simulated run's, daor_std^2/N - the runs' mean
   within-run variance, >= 0, plus ``floor_deg``^2 for the mean).  A realisation of the nominal
   process gives sum_s z_cs^2 / S ~ F(S, S(K-1)) (exact for Gaussian, homoscedastic runs); a
   statistic is flagged at p < alpha / (statistics tested) (Bonferroni), a speed where its own
   F(1, S(K-1)) p-value is below the same level.
3. **Explain** -- per candidate (drum_candidates) a space-filling design of ``design`` values over
   its bounds (calibrate._design: seeded, so the runs are shared by every table) run at every
   speed, plus the nominal runs where the nominal value lies in the bounds; one GP per statistic
   and speed (calibrate._Surrogate); the fit minimises the surrogate chi2 with variance e_cs +
   2 tau_c^2 (the table is one realisation of the flow; the surrogate, resting on one or two runs
   where the fit lands, carries another run's scatter), its 95 % CI is t_0.975(S (K - 1)) sigma
   (tau^2 is estimated from K seeds, not known) from the Gauss-Newton curvature (calibrate.curvature);
   leave-one-speed-out hold-out:
   the whitened RMS over the held-out speeds of (prediction from the other speeds' fit - measured)
   against the nominal's.  ``refine`` rounds (default 2) of sequential design: every candidate
   whose chi2 drop is significant is run at its fitted value (the design's seed) and refitted with
   that run added, so the surrogate is exact where the fit lands (a 1-D design of a few values
   misses a steep response, e.g. cohesion near the clumping transition).  A candidate is accepted when its chi2 drop exceeds chi2_1(0.95) and its
   hold-out RMS falls by at least ``HOLDOUT_GAIN``; the accepted are ranked by chi2 (one parameter
   each: no penalty needed; among those the table cannot tell apart, a fit inside its search range
   above one at a bound).  Another accepted candidate is **indistinguishable** from the best
   when the table cannot reject it: within ``INDISTINGUISHABLE`` of the best (Delta AIC <= 2), or
   within ``PLAUSIBLE`` (relative likelihood exp(-Delta/2) above 5 %) while its own residual is
   within noise (chi2 p >= alpha) -- the surrogates are fitted to seeded runs, so a few chi2 units
   between two candidates that both reproduce the table are not evidence; the separating
   measurement is named.  Pairs (two parameters, AIC) only with >= 5 speeds,
   when the best single still leaves a residual beyond noise.
4. **Scatter at the fit** -- the chosen fit's value run on ``replicates`` seeds: their pooled
   run-to-run variance tau_fit^2 (a missing effect changes the flow's own scatter: rolling resistance
   and cohesion make a slow bed slump intermittently) replaces the nominal's in the variance of the
   chi2, the runs join the surrogate (whose own scatter at the fit is then tau_fit^2 / K), and the
   fit is made again: the reported value and its CI (t quantile at tau_fit^2's degrees of freedom)
   are that fit's; the detection, acceptance and ranking stay those of stage 3.
5. **Show** -- the replicates at the fitted value (confirm: their mean per speed), improved.toml (the scenario with the
   mould-valid keys: drum_candidates.mould_values, never the cell's wall friction), verdict.json,
   report.md, daor_vs_rpm.png (measured / nominal / fitted with spreads), and the cost.
"""
from __future__ import annotations

import itertools
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from robomould.master.detective.drum_candidates import DRUM_CANDIDATES, SEPARATE_DRUM
from robomould.master.detective.verdict import VerdictView
from robomould.master.studies.calibrate import (Measured, _design, _minimise, _Surrogate, _to_unit, curvature,
                                                read_measured)
from robomould.scenario.errors import UserError

__all__ = ["diagnose_drum", "DrumVerdict", "STATISTICS", "HOLDOUT_GAIN", "INDISTINGUISHABLE", "PLAUSIBLE"]

ALPHA = 0.05
#: refinement rounds: each candidate with a significant chi2 drop is run at its fitted value and refitted
REFINE = 2
#: accepted candidates must lower the leave-one-speed-out whitened RMS by at least this fraction
HOLDOUT_GAIN = 0.1
#: chi2 difference below which two fits are the same on this table (Delta AIC <= 2, one parameter each)
INDISTINGUISHABLE = 2.0
#: chi2 difference up to which a second candidate whose own residual is within noise stays plausible
#: (relative likelihood exp(-6/2) = 5 %)
PLAUSIBLE = 6.0
STATISTICS = ("mean_daor", "spread", "cohesive_index")
_WORDS = {"mean_daor": "mean DAOR", "spread": "image-to-image spread", "cohesive_index": "cohesive index"}


def _stat(res: dict, c: str) -> float:
    """Statistic ``c`` of one run: deg, or the log of the spread / cohesive index (a scale quantity)."""
    if c == "mean_daor":
        return float(res["daor_deg"])
    v = res["daor_std_deg"] if c == "spread" else res["cohesive_index"]
    return math.log(max(float(v), 1e-6))


def _within_var(res: dict, c: str) -> float:
    """Sampling variance of statistic ``c`` within one run of N images."""
    n = max(int(res["images"]), 2)
    if c == "mean_daor":
        return float(res["daor_std_deg"]) ** 2 / n
    return 1.0 / (2.0 * (n - 1)) if c == "spread" else 0.0


@dataclass
class Table:
    """The measured statistics: ``stats`` names, ``m`` (n_stats, S), ``extra`` (n_stats, S) the
    measurement variance beyond a simulated run's."""
    measured: Measured
    stats: list
    m: np.ndarray
    images: int

    @property
    def rpm(self):
        return [float(r) for r in self.measured.rpm]


def _table(meas: Measured, images: int) -> Table:
    stats = ["mean_daor"]
    rows = [np.asarray(meas.daor_deg, dtype=float)]
    if meas.daor_std_deg is not None:
        stats.append("spread")
        rows.append(np.log(np.maximum(meas.daor_std_deg, 1e-6)))
    if meas.cohesive_index is not None:
        stats.append("cohesive_index")
        rows.append(np.log(np.maximum(meas.cohesive_index, 1e-6)))
    return Table(meas, stats, np.array(rows), int(images))


@dataclass
class Nominal:
    x0: np.ndarray         # (n_stats, S) mean over the replicate runs
    tau2: np.ndarray       # (n_stats,) pooled run-to-run variance
    within: np.ndarray     # (n_stats, S) mean within-run sampling variance
    runs: list             # [seed][speed] result dicts
    dof: int


def _nominal(table: Table, runs) -> Nominal:
    K, S = len(runs), len(table.rpm)
    X = np.array([[[_stat(runs[k][s], c) for s in range(S)] for c in table.stats] for k in range(K)])
    W = np.array([[[_within_var(runs[k][s], c) for s in range(S)] for c in table.stats] for k in range(K)])
    x0 = X.mean(axis=0)
    dof = S * (K - 1)
    # a run's statistic is never known better than its own images tell (a few seeds can show less
    # scatter by chance, and a spread scatters more where the flow turns intermittent)
    tau2 = np.maximum(np.sum((X - x0[None]) ** 2, axis=(0, 2)) / dof, W.mean(axis=(0, 2)))
    return Nominal(x0, np.maximum(tau2, 1e-12), W.mean(axis=0), runs, dof)


def _variance(table: Table, nom: Nominal, floor_deg: float, K: int) -> np.ndarray:
    """v_cs of the module doc: the variance of (measured - nominal mean) under the nominal process."""
    meas = table.measured
    e = np.zeros_like(table.m)
    for i, c in enumerate(table.stats):
        if c == "mean_daor":
            own = (meas.daor_std_deg ** 2 / table.images) if meas.daor_std_deg is not None else np.zeros(len(table.rpm))
            e[i] = np.maximum(own - nom.within[i], 0.0) + floor_deg ** 2
        elif c == "spread":
            e[i] = np.maximum(1.0 / (2.0 * max(table.images - 1, 1)) - nom.within[i], 0.0)
    return nom.tau2[:, None] * (1.0 + 1.0 / K) + e


def detect(table: Table, nom: Nominal, v: np.ndarray, alpha: float = ALPHA) -> tuple[bool, dict]:
    """F tests per statistic (module doc, stage 2); returns (mismatch, located)."""
    from scipy.stats import f as fdist
    S = len(table.rpm)
    z = (table.m - nom.x0) / np.sqrt(v)
    level = alpha / len(table.stats)
    per_stat, flagged_stats, flagged_speeds = {}, [], set()
    for i, c in enumerate(table.stats):
        T = float(np.sum(z[i] ** 2) / S)
        p = float(fdist.sf(T, S, nom.dof))
        ps = [float(fdist.sf(z[i, s] ** 2, 1, nom.dof)) for s in range(S)]
        fl = p < level
        per_stat[c] = {"F": T, "dof": [S, nom.dof], "p_value": p, "flagged": bool(fl),
                       "run_to_run_std": float(math.sqrt(nom.tau2[i])),
                       "unit": "deg" if c == "mean_daor" else "log"}
        if fl:
            flagged_stats.append(c)
            flagged_speeds |= {s for s in range(S) if ps[s] < level}
        per_stat[c]["p_value_per_speed"] = ps
    per_speed = []
    for s, r in enumerate(table.rpm):
        row = {"rpm": r, "flagged": s in flagged_speeds}
        for i, c in enumerate(table.stats):
            row[c] = {"measured": float(table.m[i, s]), "nominal": float(nom.x0[i, s]), "z": float(z[i, s]),
                      "p_value": per_stat[c]["p_value_per_speed"][s]}
        per_speed.append(row)
    mismatch = bool(flagged_stats)
    if mismatch:
        parts = []
        for c in flagged_stats:
            i = table.stats.index(c)
            sp = [s for s in sorted(flagged_speeds) if per_stat[c]["p_value_per_speed"][s] < level] or \
                [int(np.argmax(np.abs(z[i])))]
            unit = " deg" if c == "mean_daor" else " (log)"
            diffs = ", ".join(f"{table.rpm[s]:g} rpm {table.m[i, s] - nom.x0[i, s]:+.3g}{unit}" for s in sp)
            side = "above" if np.mean(table.m[i] - nom.x0[i]) > 0 else "below"
            parts.append(f"{_WORDS[c]} {side} the nominal powder's ({diffs})")
        words = "; ".join(parts)
    else:
        words = "no statistic beyond the nominal powder's run-to-run scatter"
    located = {"speeds_rpm": [table.rpm[s] for s in sorted(flagged_speeds)], "statistics": flagged_stats,
               "tested": list(table.stats), "per_statistic": per_stat, "per_speed": per_speed, "alpha": alpha,
               "replicates": int(len(nom.runs)), "words": words}
    return mismatch, located


# ------------------------------------------------------------------------------------ explain
@dataclass
class Fit:
    effects: tuple
    names: list
    bounds: dict
    best: dict
    sigma: dict
    chi2_before: float
    chi2_after: float
    holdout_before: float
    holdout_after: float
    predicted: np.ndarray          # (n_stats, S) surrogate at the fit
    n_points: int
    aic: float = 0.0
    accepted: bool = False
    reason: str = ""
    extra: dict = field(default_factory=dict)


def _surrogate(table: Table, nom: Nominal, X, R, seed: int, floor_deg: float, K: int, at_fit_runs: int = 1):
    """One GP per (statistic, speed) column over the design runs R[point][speed]; ``at_fit_runs``: the
    seeds run at the fitted value (the surrogate's own scatter there is tau^2 / at_fit_runs)."""
    C, S = len(table.stats), len(table.rpm)
    D = np.array([[_stat(R[p][s], c) for c in table.stats for s in range(S)] for p in range(len(R))])
    # the GP's known noise per point: within-run sampling variance (raised to tau^2 inside _Surrogate)
    Sd = np.array([[math.sqrt(_within_var(R[p][s], c)) for c in table.stats for s in range(S)] for p in range(len(R))])
    N = np.ones_like(Sd)
    tau2 = np.repeat(nom.tau2, S)
    v = _variance(table, nom, floor_deg, K)
    # the measurement's own part, plus the surrogate's: each design value is one run, one realisation
    # of the granular flow, and a GP over a few values rests on one or two of them where the fit
    # lands -- its error there is of the order of one run's scatter, tau^2, beside the table's own
    # tau^2 (which _Surrogate adds); without it the CIs came out narrower than the fits' errors
    meas_var = (v - nom.tau2[:, None] * (1.0 + 1.0 / K)).ravel() + np.repeat(nom.tau2, S) / max(int(at_fit_runs), 1)
    m = Measured(np.tile(table.rpm, C), table.m.ravel())
    return _Surrogate(np.asarray(X), D, Sd, N, tau2, m, 0.0, 1, seed, meas_var=meas_var)


def _chi2_cols(sur, U, cols):
    mu, _ = sur.predict(U)
    return np.sum((mu[:, cols] - sur.m[cols]) ** 2 / sur.sigma2[cols], axis=1)


def _profile_ci(sur, u_best, lo: float, hi: float, q: float, n_grid: int = 301) -> list[float]:
    """The 1-D profile interval around the fit: the values whose chi2 lies within ``q`` of the least,
    each column's variance raised by the surrogate's own predictive variance there (where the GP
    rests on single seeded runs, a wiggle between them is one run's scatter, not information: a
    local curvature read off such a wiggle gave a CI of +-12 % on a plateau of the response where
    the truth lay 30 % below the fit).  The fitted value is always inside.  Parameter units."""
    U = np.linspace(0.0, 1.0, n_grid)[:, None]
    mu, var = sur.predict(U)
    c2 = np.sum((mu - sur.m) ** 2 / (sur.sigma2 + var), axis=1)
    ok = c2 <= c2.min() + q
    a = b = int(np.argmin(c2))
    while a > 0 and ok[a - 1]:
        a -= 1
    while b < n_grid - 1 and ok[b + 1]:
        b += 1
    ua, ub = min(U[a, 0], float(u_best[0])), max(U[b, 0], float(u_best[0]))
    return [float(lo + ua * (hi - lo)), float(lo + ub * (hi - lo))]


def fit_effects(effects: tuple, table: Table, nom: Nominal, runs_for, scenario, radius_m: float, n_design: int,
                seed: int, floor_deg: float, K: int, extra_points=(), points=None, extra_runs=(),
                at_fit_runs: int = 1) -> Fit:
    """Fit the candidates ``effects`` together (module doc, stage 3); ``extra_points``: values run
    besides the design (the refinement rounds' fitted values); ``points``: the design's values
    instead of the shared space-filling one (the confirmation in the final cell: values around the
    screening's fit); ``extra_runs``: (value, runs per speed) made on other seeds (the replicates at
    the fit, stage 4), with ``at_fit_runs`` seeds in all there."""
    from scipy.stats import chi2 as chi2dist
    cands = [DRUM_CANDIDATES[e] for e in effects]
    names = [c.param for c in cands]
    bounds = {c.param: c.bounds(scenario, radius_m) for c in cands}
    d = len(names)
    design = [dict(p) for p in points] if points is not None else _design(names, bounds, n_design * d, seed + 17 * d)
    design += [dict(p) for p in extra_points]
    R = runs_for(design)                                    # [point][speed]
    X = [_to_unit(v, names, bounds) for v in design]
    for v, rs in extra_runs:
        X.append(_to_unit(v, names, bounds))
        R.append(list(rs))
    nominal_v = {c.param: c.nominal(scenario) for c in cands}
    if all(bounds[n][0] <= nominal_v[n] <= bounds[n][1] for n in names):
        for rs in nom.runs:                                 # the replicates are runs at the nominal value
            X.append(_to_unit(nominal_v, names, bounds))
            R.append(rs)
    ok = [i for i, r in enumerate(R) if all(x is not None for x in r)]
    X, R = [X[i] for i in ok], [R[i] for i in ok]
    if len(X) < 3:
        raise UserError(f"diagnose drum: only {len(X)} design run(s) of {'+'.join(effects)} succeeded")
    sur = _surrogate(table, nom, np.array(X), R, seed, floor_deg, K, at_fit_runs)
    C, S = len(table.stats), len(table.rpm)
    allc = np.arange(C * S)
    u = _minimise(lambda U: _chi2_cols(sur, U, allc), d, seed + 7)
    best = {n: float(bounds[n][0] + u[j] * (bounds[n][1] - bounds[n][0])) for j, n in enumerate(names)}
    _, sigma = curvature(sur, u, names, bounds)
    mu = sur.predict(u[None, :])[0][0]
    profile = None
    if d == 1:      # a profile interval beside the curvature's (the CI is the hull of both: _finding)
        from scipy.stats import t as student
        profile = _profile_ci(sur, u, *bounds[names[0]], float(student.ppf(0.975, nom.dof)) ** 2)
    x0 = nom.x0.ravel()
    chi2_before = float(np.sum((x0 - sur.m) ** 2 / sur.sigma2))
    chi2_after = float(np.sum((mu - sur.m) ** 2 / sur.sigma2))
    # leave one speed out: fit on the other speeds, predict the held-out speed's statistics
    held, before = [], []
    for s in range(S):
        cols_s = np.array([i * S + s for i in range(C)])
        fit_c = np.setdiff1d(allc, cols_s)
        us = _minimise(lambda U: _chi2_cols(sur, U, fit_c), d, seed + 31 + s, n_sobol=256, n_polish=2)
        mus = sur.predict(us[None, :])[0][0]
        held += list((mus[cols_s] - sur.m[cols_s]) / np.sqrt(sur.sigma2[cols_s]))
        before += list((x0[cols_s] - sur.m[cols_s]) / np.sqrt(sur.sigma2[cols_s]))
    hb, ha = float(np.sqrt(np.mean(np.square(before)))), float(np.sqrt(np.mean(np.square(held))))
    f = Fit(tuple(effects), names, bounds, best, sigma, chi2_before, chi2_after, hb, ha, mu.reshape(C, S), len(X),
            aic=chi2_after + 2 * d)
    drop, need = chi2_before - chi2_after, float(chi2dist.ppf(1 - ALPHA, d))
    if drop <= need:
        f.reason = f"chi2 drop {drop:.3g} <= {need:.3g} (chi2_{d}, 95 %)"
    elif ha > (1.0 - HOLDOUT_GAIN) * hb:
        f.reason = f"hold-out RMS {hb:.3g} -> {ha:.3g}: less than {100 * HOLDOUT_GAIN:g} % better"
    else:
        f.accepted = True
    f.extra["significant"] = bool(drop > need)    # the chi2 drop alone (refinement's criterion)
    f.extra["chi2_residual_p"] = float(chi2dist.sf(chi2_after, max(C * S - d, 1)))
    f.extra["refined_at"] = [dict(p) for p in extra_points]
    f.extra["points"] = None if points is None else [dict(p) for p in points]
    f.extra["dof"] = int(nom.dof)
    f.extra["profile_ci"] = profile
    return f


def indistinguishable(best: Fit, other: Fit) -> bool:
    """Whether the table cannot reject ``other`` in favour of ``best`` (module doc, stage 3)."""
    if len(other.effects) != len(best.effects):
        return False
    delta = other.aic - best.aic
    return delta <= INDISTINGUISHABLE or (delta <= PLAUSIBLE and other.extra["chi2_residual_p"] >= ALPHA)


def choose(fits: list[Fit]) -> tuple[Fit | None, list[list[str]]]:
    """The accepted fit of lowest AIC (chi2 + 2 d) and the group indistinguishable from it; within the
    group a fit inside its search range ranks above one at a bound."""
    acc = sorted((f for f in fits if f.accepted), key=lambda f: f.aic)
    if not acc:
        return None, []
    best = acc[0]
    same = [f for f in acc[1:] if indistinguishable(best, f)]
    inside = [f for f in same if not at_bound(f)]
    if at_bound(best) and inside:
        # a fit at its search bound has run out of its plausible range (its optimum may lie beyond it):
        # among fits the table cannot tell apart, one inside its range is the better explanation
        same = [best] + [f for f in same if f is not inside[0]]
        best = inside[0]
    groups = [["+".join(best.effects)] + ["+".join(f.effects) for f in same]] if same else []
    return best, groups


def at_bound(fit: Fit) -> bool:
    """Whether any fitted value lies at its search bound (within 0.1 % of the range)."""
    return any(min(v - fit.bounds[n][0], fit.bounds[n][1] - v) < 1e-3 * (fit.bounds[n][1] - fit.bounds[n][0])
               for n, v in fit.best.items())


# ------------------------------------------------------------------------------------ verdict
@dataclass
class DrumVerdict(VerdictView):
    data: dict
    fits: list
    best: Fit | None


def _finding(fit: Fit, e: str, table: Table, scenario, radius_m: float, confirm, refit: Fit | None = None,
             scatter: dict | None = None) -> dict:
    """The verdict's record of effect ``e`` of the chosen ``fit``: its value and CI from ``refit`` (the
    fit again with the replicates at the fitted value, stage 4) when given; ``confirm``: the runs at
    the fit, [seed][speed]; ``scatter``: the run-to-run scatter there and the nominal's."""
    from scipy.stats import t as student

    from robomould.master.detective.explain import IDENTIFIABLE
    c = DRUM_CANDIDATES[e]
    vf = refit or fit
    v, s = vf.best[c.param], vf.sigma[c.param]
    lo, hi = fit.bounds[c.param]
    # the chi2's variances rest on tau^2 estimated from a few seeds (S (K - 1) degrees of freedom),
    # not known: Student's t quantile, not the normal's 1.96 (2.26 at 9 dof, 2.45 at 6)
    half = float(student.ppf(0.975, vf.extra["dof"])) * s
    ci = [max(lo, v - half), min(hi, v + half)] if math.isfinite(half) else [lo, hi]
    prof = vf.extra.get("profile_ci")
    if prof is not None:    # never narrower than the profile interval (a curvature can be a wiggle's)
        ci = [min(ci[0], prof[0]), max(ci[1], prof[1])]
    if math.isfinite(half):     # "identifiable" judges the longer side (a bound clips the CI, not the doubt)
        half = max(half, v - ci[0], ci[1] - v)
    mould, how = c.mould_values(v, radius_m, scenario)
    out = {"effect": e, "parameters": {c.key: v}, "ci95": {c.key: [float(x) for x in ci]},
           "identifiable": {c.key: bool(math.isfinite(half) and v != 0 and half < IDENTIFIABLE * abs(v))},
           "at_bound": {c.key: bool(min(v - lo, hi - v) < 1e-3 * (hi - lo))},
           "bounds": {c.key: [lo, hi]}, "signature": dict(c.signature),
           "criterion": float(fit.aic), "chi2_before": fit.chi2_before, "chi2_after": fit.chi2_after,
           "holdout_rms_before": fit.holdout_before, "holdout_rms_after": fit.holdout_after,
           "surrogate_deg": [float(x) for x in vf.predicted[0]],
           "mould": {"keys": mould, "rule": how}}
    if refit is not None:
        out["ranking_fit"] = {c.key: fit.best[c.param]}     # the value the ranking's chi2 refers to
    if scatter is not None:
        out["scatter_at_fit"] = scatter
    if confirm:
        S = len(confirm[0])
        rows = [[rs[k] for rs in confirm if rs[k] is not None] for k in range(S)]
        out["confirmed_seeds"] = [len(r) for r in rows]
        out["confirmed_deg"] = [float(np.mean([x["daor_deg"] for x in r])) if r else None for r in rows]
        out["confirmed_std_deg"] = [float(np.mean([x["daor_std_deg"] for x in r])) if r else None for r in rows]
        out["confirmed_seed_std_deg"] = [float(np.std([x["daor_deg"] for x in r], ddof=1)) if len(r) > 1 else None
                                         for r in rows]
        out["confirmed_residual_deg"] = [None if c_ is None else float(c_ - m)
                                         for c_, m in zip(out["confirmed_deg"], table.measured.daor_deg)]
    return out


def _at_fit(fit: Fit, table: Table, nom: Nominal, runs_for, sc, radius_m: float, design: int, seed: int,
            floor_deg: float, K: int, say):
    """Stage 4's replicates: ``K`` seeds at the fitted value, the run-to-run scatter there (tau_fit^2,
    pooled over the speeds, S (K - 1) degrees of freedom), and the fit again with those runs in the
    surrogate and tau_fit^2 in its variance: the table is one realisation of the *fitted* flow, whose
    scatter a missing effect may change (rolling resistance and cohesion make the slow bed slump
    intermittently; in the 34 mm cell two seeds at mu_r 0.17 differed by 8.7 deg at 11 rpm against the
    nominal's seed sd of ~2.3 deg), so a CI on the nominal's scatter is too narrow there.  Returns
    (refit or None when fewer than 2 seeds ran, the runs [seed][speed], scatter record or None)."""
    pt = {k: float(f"{v:.6g}") for k, v in fit.best.items()}
    seeds = [seed + k for k in range(K)]
    say("replicates at the fit: " + ", ".join(f"{k} {v:.4g}" for k, v in pt.items()) + f", {K} seeds")
    reps = runs_for([pt] * K, seeds)
    ok = [(sd, rs) for sd, rs in zip(seeds, reps) if all(r is not None for r in rs)]
    if len(ok) < 2:
        return None, reps, None
    at = _nominal(table, [rs for _, rs in ok])
    nom_fit = Nominal(nom.x0, at.tau2, at.within, nom.runs, at.dof)
    again = pt in fit.extra["refined_at"]      # the design seed's run there is already in the surrogate
    extra = [(pt, rs) for sd, rs in ok if not (again and sd == seed)]
    refit = fit_effects(fit.effects, table, nom_fit, runs_for, sc, radius_m, design, seed, floor_deg, K,
                        extra_points=fit.extra["refined_at"], points=fit.extra["points"], extra_runs=extra,
                        at_fit_runs=len(ok))
    scatter = {"value": pt, "seeds": len(ok), "dof": int(at.dof),
               "run_to_run_std": {c: float(math.sqrt(at.tau2[i])) for i, c in enumerate(table.stats)},
               "nominal_run_to_run_std": {c: float(math.sqrt(nom.tau2[i])) for i, c in enumerate(table.stats)},
               "unit": {c: "deg" if c == "mean_daor" else "log" for c in table.stats}}
    return refit, reps, scatter


def _explain(names, table: Table, nom: Nominal, runs_for, sc, radius_m: float, design: int, seed: int,
             floor_deg: float, K: int, refine: int, say, points_for=None) -> list[Fit]:
    """Stage 3 for every candidate of ``names``: a fit on the design (``points_for(name)``, or the
    shared space-filling one), then ``refine`` rounds of sequential design (module doc)."""
    extra = {n: [] for n in names}

    def fit_one(n, rnd=0):
        say(f"explain: {n}" + (f" (refinement {rnd})" if rnd else ""))
        return fit_effects((n,), table, nom, runs_for, sc, radius_m, design, seed, floor_deg, K,
                           extra_points=extra[n], points=points_for(n) if points_for else None)
    by_name = {n: fit_one(n) for n in names}
    for rnd in range(1, int(refine) + 1):
        # sequential design: run each candidate that lowers chi2 significantly at its fitted
        # value and fit it again with that run added (the surrogate is then exact where it
        # matters); a candidate given no new point keeps its fit
        grown = []
        for n, f in by_name.items():
            pt = {k: float(f"{v:.6g}") for k, v in f.best.items()}
            if f.extra["significant"] and pt not in extra[n]:
                extra[n].append(pt)
                grown.append(n)
        if not grown:
            break
        for n in grown:
            by_name[n] = fit_one(n, rnd)
    return [by_name[n] for n in names]


#: the confirmation design in the final cell: the screening's fit and this far either side of it,
#: as a fraction of the candidate's search range (the final cell's value may lie off the screen's)
CONFIRM_HALF_WIDTH = 0.2
#: at most this many of the screen's candidates are confirmed in the final cell
SCREEN_KEEP = 2
#: refinement rounds in the final cell (the screen refined already; one run at the final cell's fit
#: makes its surrogate exact there)
FINAL_REFINE = 1


def screen_speeds(rpm, cell, screen_cell) -> list[float]:
    """The screening cell's speeds: the same Froude numbers, Fr = omega^2 R / g, so
    rpm_screen = rpm sqrt(D / D_screen) (6 significant digits: one speed, one cache entry)."""
    f = math.sqrt(float(cell.diameter_m) / float(screen_cell.diameter_m))
    return [float(f"{float(r) * f:.6g}") for r in rpm]


def _around(fit: Fit, half: float) -> list[dict]:
    """Three design values ``half`` of the search range apart, centred on the fit -- or as near it as
    the bounds allow (a fit at a bound gets its two neighbours inside)."""
    (n, v), = fit.best.items()
    lo, hi = fit.bounds[n]
    h = half * (hi - lo)
    c = min(hi - h, max(lo + h, v))
    return [{n: float(f"{c + k * h:.6g}")} for k in (-1, 0, 1)]


def _per_point(sims, rpm, seed: int):
    """``runs_for(points, seeds=None)``: every point at every speed of ``rpm`` through ``sims``
    (seed ``seed`` unless given per point), as [point][speed]."""
    S = len(rpm)

    def runs_for(points: list[dict], seeds=None) -> list[list]:
        seeds = seeds or [seed] * len(points)
        flat = sims.get([(p, r, sd) for p, sd in zip(points, seeds) for r in rpm])
        return [flat[i * S:(i + 1) * S] for i in range(len(points))]
    return runs_for


def _run_counts(sims) -> dict:
    """The run counts and worker seconds of one cell's DrumRuns (the verdict's cost keys)."""
    return {"simulations": int(sims.ran + sims.reused), "simulations_run": int(sims.ran),
            "simulations_from_cache": int(sims.reused), "worker_s": float(sims.wall_s),
            "worker_cpu_s": float(sims.cpu_s)}


def _screen(table: Table, nom: Nominal, names, screen_cell, cell, protocol, sc, radius_m: float, cache_dir,
            runner, K: int, seed: int, design: int, refine: int, floor_deg: float, say):
    """The screening pass (docs/detective.md, "Screening"): every candidate fitted in the smaller
    ``screen_cell`` at the same Froude numbers, on the measured table's departures from the final
    cell's nominal carried onto the screen's nominal (mean DAOR additively, spread and cohesive
    index as ratios: the statistics' own scales).  The two cells' absolute angles differ (side
    walls, size), their responses to a missing effect less so.  Returns (record, the candidates the
    final cell confirms: the screen's best and those it cannot reject, at most SCREEN_KEEP; failing
    any accepted, those whose chi2 drop is significant)."""
    from robomould.master.studies.drumcache import DrumRuns
    rpm_s = screen_speeds(table.rpm, cell, screen_cell)
    sims = DrumRuns(cache_dir, sc.to_toml(), radius_m, screen_cell, protocol, progress=say, runner=runner)
    runs_for = _per_point(sims, rpm_s, seed)
    try:
        say(f"screening cell {1e3 * screen_cell.diameter_m:g} mm x {1e3 * screen_cell.width_m:g} mm at "
            f"{', '.join(f'{r:g}' for r in rpm_s)} rpm: nominal powder, {K} seeds")
        nruns = runs_for([{}] * K, [seed + k for k in range(K)])
        if any(r is None for rs in nruns for r in rs):
            raise UserError("diagnose drum: a nominal run in the screening cell failed: "
                            + "; ".join(sims.failed)[:400])
        shell = Table(Measured(np.array(rpm_s), table.m[0]), table.stats, table.m, table.images)
        nom_s = _nominal(shell, nruns)
        m_s = nom_s.x0 + (table.m - nom.x0)
        meas = table.measured
        ms = Measured(np.array(rpm_s), m_s[0],
                      np.exp(m_s[table.stats.index("spread")]) if "spread" in table.stats else None,
                      np.exp(m_s[table.stats.index("cohesive_index")]) if "cohesive_index" in table.stats else None,
                      source=f"{meas.source} (carried to the screening cell)")
        table_s = Table(ms, table.stats, m_s, table.images)
        fits = _explain(names, table_s, nom_s, runs_for, sc, radius_m, design, seed, floor_deg, K, refine, say)
        best, groups = choose(fits)
        if best is not None:
            keep = [best.effects[0]] + [g for g in (groups[0][1:] if groups else [])]
        else:
            keep = [f.effects[0] for f in sorted(fits, key=lambda f: f.chi2_after) if f.extra["significant"]]
        keep = keep[:SCREEN_KEEP]
    finally:
        sims.close()
    record = {"cell": asdict(screen_cell), "protocol": asdict(protocol), "rpm": rpm_s,
              "table_daor_deg": [float(x) for x in m_s[0]], "nominal_daor_deg": [float(x) for x in nom_s.x0[0]],
              "kept": keep,
              "candidates_tried": [_tried(f) for f in fits],
              "cost": _run_counts(sims),
              "fits": {f.effects[0]: f for f in fits}}
    say("screening kept: " + (", ".join(keep) if keep else "none"))
    return record, keep


def _tried(f: Fit) -> dict:
    return {"effects": list(f.effects), "best": f.best, "sigma": f.sigma,
            "chi2_before": f.chi2_before, "chi2_after": f.chi2_after, "aic": f.aic,
            "holdout_rms_before": f.holdout_before, "holdout_rms_after": f.holdout_after,
            "accepted": f.accepted, "reason": f.reason, "design_points": f.n_points,
            "refined_at": f.extra.get("refined_at", [])}


def diagnose_drum(table_path, scenario=None, *, cell=None, protocol=None, radius_m: float = 1e-3, out=None,
                  cache=None, replicates: int = 3, design: int = 5, seed: int = 1, candidates=None,
                  measured_images: int | None = None, floor_deg: float = 0.25, client=None, scheduler=None,
                  n_workers: int | None = None, threads: int | None = None, figures: bool = True, progress=None,
                  full_cell_run_s: float | None = None, refine: int = REFINE, screen_cell=None,
                  screen_protocol=None) -> DrumVerdict:
    """Diagnose the DAOR table ``table_path`` against ``scenario``'s [powder] in the drum ``cell``
    (module doc).  ``cache``: the simulations' folder (default OUT/../drum-cache or runs/drum-cache).
    ``full_cell_run_s``: seconds of one single-speed run in the default cell, for the cost estimate.
    ``screen_cell``: a smaller DrumCell in which every candidate is screened first (``_screen``); the
    cell of the table then only runs the nominal powder and the kept candidates around the screen's
    fit (``_around``) with at most FINAL_REFINE refinement rounds, and no pairs; ``screen_protocol``:
    the screen's own protocol (default ``protocol``)."""
    from robomould.dem.drum import DrumCell, DrumProtocol
    from robomould.master.studies.drumcache import DrumRuns
    from robomould.scenario.schema import Scenario
    t0 = time.perf_counter()
    meas = read_measured(table_path, strict=True)
    sc = scenario if isinstance(scenario, Scenario) else Scenario.load(scenario)
    cell, protocol = cell or DrumCell(), protocol or DrumProtocol()
    if int(replicates) < 2:
        raise UserError(f"--replicates = {replicates}: need >= 2 (the nominal run-to-run scatter)")
    if int(design) < 3:
        raise UserError(f"--design = {design}: need >= 3 points per candidate")
    if not 0 <= int(refine) <= 10:
        raise UserError(f"--refine = {refine}: allowed 0..10 rounds")
    names = list(candidates or DRUM_CANDIDATES)
    for n in names:
        if n not in DRUM_CANDIDATES:
            raise UserError(f"--candidates {n!r}: unknown; allowed {', '.join(DRUM_CANDIDATES)}")
    images = int(measured_images or protocol.n_snapshots)
    table = _table(meas, images)
    say = progress or (lambda msg: None)
    cache_dir = Path(cache) if cache is not None else (Path(out).parent / "drum-cache" if out is not None
                                                      else Path("runs/drum-cache"))
    sims = DrumRuns(cache_dir, sc.to_toml(), radius_m, cell, protocol, progress=say,
                    runner_kw=dict(client=client, scheduler=scheduler, n_workers=n_workers, threads=threads))
    rpm, S, K = table.rpm, len(table.rpm), int(replicates)
    runs_for = _per_point(sims, rpm, seed)
    try:
        say(f"nominal powder: {K} seeds x {S} speeds")
        nruns = runs_for([{}] * K, [seed + k for k in range(K)])
        if any(r is None for rs in nruns for r in rs):
            raise UserError("diagnose drum: a nominal drum run failed: " + "; ".join(sims.failed)[:400])
        nom = _nominal(table, nruns)
        v = _variance(table, nom, floor_deg, K)
        mismatch, located = detect(table, nom, v)
        z0 = (table.m - nom.x0) / np.sqrt(v)
        say(f"located: {located['words']}")
        fits: list[Fit] = []
        best, groups, unexplained, confirm, screening = None, [], None, None, None
        refit = scatter = None
        if mismatch:
            if screen_cell is not None:
                screening, kept = _screen(table, nom, names, screen_cell, cell, screen_protocol or protocol, sc,
                                          radius_m, cache_dir, sims.runner(), K, seed, design, refine, floor_deg, say)
                say(f"final cell: {', '.join(kept) or 'no candidate'} around the screening's fit")
                fits = _explain(kept, table, nom, runs_for, sc, radius_m, design, seed, floor_deg, K,
                                min(int(refine), FINAL_REFINE), say,
                                points_for=lambda n: _around(screening["fits"][n], CONFIRM_HALF_WIDTH))
            else:
                fits = _explain(names, table, nom, runs_for, sc, radius_m, design, seed, floor_deg, K, refine, say)
            best, groups = choose(fits)
            if screen_cell is None and S >= 5 and (best is None or best.extra["chi2_residual_p"] < ALPHA):
                singles = [f.effects[0] for f in fits if f.accepted] or names
                for pair in itertools.combinations(singles, 2):
                    say(f"explain: {' + '.join(pair)}")
                    fits.append(fit_effects(pair, table, nom, runs_for, sc, radius_m, design, seed, floor_deg, K))
                best, groups = choose(fits)
            if best is None:
                unexplained = f"unexplained by {', '.join(names)}, located at: {located['words']}"
                if screening is not None:
                    unexplained += (f" (the screening cell kept {', '.join(screening['kept'])}" if screening["kept"]
                                    else " (the screening cell found no candidate") + ")"
            else:
                refit, confirm, scatter = _at_fit(best, table, nom, runs_for, sc, radius_m, design, seed, floor_deg,
                                                  K, say)
                if best.extra["chi2_residual_p"] < ALPHA:
                    unexplained = (f"partly unexplained: after {' + '.join(best.effects)} the residual chi2 "
                                   f"{best.chi2_after:.3g} is beyond noise (p = {best.extra['chi2_residual_p']:.2g})")
        findings = [_finding(best, e, table, sc, radius_m, confirm, refit, scatter) for e in best.effects] \
            if best else []
        hints = []
        for g in groups:
            for other in g[1:]:
                key = tuple(sorted((g[0], other)))
                hints.append(SEPARATE_DRUM.get(key, "more speeds, over a wider range"))
    finally:
        sims.close()
    wall = time.perf_counter() - t0
    per_run = sims.wall_s / sims.ran if sims.ran else float("nan")
    n_needed = sims.ran + sims.reused
    own = _run_counts(sims)
    cost = dict(own, wall_s=float(wall), per_run_s=float(per_run), cache=str(cache_dir))
    if screening is not None:
        cost["screening"], cost["final_cell"] = screening["cost"], own
        for k in own:
            cost[k] += screening["cost"][k]
    if full_cell_run_s:
        cost["full_cell_estimate_h_2_cores"] = float(n_needed * full_cell_run_s / 2 / 3600)
    data = {"schema_version": "1.0", "kind": "drum", "mismatch": bool(mismatch), "located": located,
            "findings": findings, "indistinguishable": groups, "separating_measurement": hints,
            "unexplained": unexplained,
            # whitened RMS of (nominal - measured) over every statistic and speed (z of the detection);
            # with a finding: the leave-one-speed-out RMS before / after it
            "holdout_rms_nominal": best.holdout_before if best else float(np.sqrt(np.mean(z0 ** 2))),
            "holdout_rms_final": best.holdout_after if best else float(np.sqrt(np.mean(z0 ** 2))),
            "candidates_tried": [_tried(f) for f in fits],
            "table": {"source": meas.source, "rpm": rpm, "daor_deg": [float(x) for x in meas.daor_deg],
                      "daor_std_deg": None if meas.daor_std_deg is None else [float(x) for x in meas.daor_std_deg],
                      "cohesive_index": None if meas.cohesive_index is None else
                      [float(x) for x in meas.cohesive_index], "images": images},
            "nominal": {"daor_deg": [float(x) for x in nom.x0[0]],
                        "daor_std_deg": [float(np.mean([r[s]["daor_std_deg"] for r in nom.runs])) for s in range(S)],
                        "seeds": [seed + k for k in range(K)]},
            "model": {"powder": {k: v for k, v in sc.powder.as_dict().items()}, "radius_m": float(radius_m),
                      "cell": asdict(cell), "protocol": asdict(protocol)},
            "cost": cost}
    if screening is not None:
        data["screening"] = {k: v for k, v in screening.items() if k != "fits"}
    verdict = DrumVerdict(data, fits, best)
    if out is not None:
        write_drum_outputs(verdict, Path(out), sc, figures=figures)
    return verdict


def improved_scenario(verdict: DrumVerdict, scenario):
    """The scenario with every finding's mould keys (drum_candidates.mould_values)."""
    vals = {}
    for f in verdict.data["findings"]:
        vals.update(f["mould"]["keys"])
    return scenario.with_values(vals) if vals else scenario


def write_drum_outputs(verdict: DrumVerdict, out: Path, scenario, figures: bool = True) -> None:
    from robomould.master.detective.show import _jsonable
    out.mkdir(parents=True, exist_ok=True)
    d = verdict.data
    if d["findings"]:
        (out / "improved.toml").write_text(
            "# robomould diagnose drum: the scenario with the drum's findings carried to the mould\n"
            "# (docs/detective.md, drum kind); the drum cell's own wall friction is never written here.\n"
            + improved_scenario(verdict, scenario).to_toml())
        d["improved"] = {"file": "improved.toml",
                         "keys": {k: v for f in d["findings"] for k, v in f["mould"]["keys"].items()}}
    figs = []
    if figures:
        from robomould.master.studies.drum import plot_daor_vs_rpm
        t, n = d["table"], d["nominal"]
        others = [(t["rpm"], n["daor_deg"], n["daor_std_deg"], "nominal powder (mean of seeds)")]
        if d["findings"] and "confirmed_deg" in d["findings"][0]:
            f = d["findings"][0]
            at = f.get("scatter_at_fit", {}).get("value") or {k: v for x in d["findings"]
                                                              for k, v in x["parameters"].items()}
            lab = ", ".join(f"{k.split('.')[-1]} = {v:.3g}" for k, v in at.items())
            n_seeds = max(f.get("confirmed_seeds") or [1])
            others.append((t["rpm"], f["confirmed_deg"], f["confirmed_std_deg"],
                           f"at the fit: {lab}" + (f" ({n_seeds} seeds)" if n_seeds > 1 else "")))
        plot_daor_vs_rpm(out / "daor_vs_rpm.png", t["rpm"], t["daor_deg"], t["daor_std_deg"], label="measured",
                         other=others, title="diagnose drum: measured / nominal / fitted DAOR")
        figs.append("daor_vs_rpm.png")
    data = _jsonable(d)
    verdict.data = data
    (out / "verdict.json").write_text(json.dumps(data, indent=1))
    (out / "report.md").write_text(report_text(data, figs))


def report_text(d: dict, figs) -> str:
    loc = d["located"]
    L = [f"# Drum diagnosis of {d['table']['source']}", "",
         f"Speeds {', '.join(f'{r:g}' for r in d['table']['rpm'])} rpm; statistics tested: "
         f"{', '.join(_WORDS[c] for c in loc['tested'])}; nominal powder over {loc['replicates']} seeds.", "",
         "## What differs, where", "", ("Mismatch: " if d["mismatch"] else "") + loc["words"] + ".", "",
         "| rpm | measured DAOR | nominal DAOR | z | p |", "|---|---|---|---|---|"]
    for row in loc["per_speed"]:
        m = row["mean_daor"]
        L.append(f"| {row['rpm']:g} | {m['measured']:.2f} | {m['nominal']:.2f} | {m['z']:+.2f} | {m['p_value']:.3g} |")
    L.append("")
    if d["findings"]:
        L += ["## Which effect", ""]
        for f in d["findings"]:
            for k, v in f["parameters"].items():
                ci = f["ci95"][k]
                L.append(f"- **{f['effect']}**: `{k}` = {v:.4g} (95 % CI {ci[0]:.4g}..{ci[1]:.4g}); chi2 "
                         f"{f['chi2_before']:.3g} -> {f['chi2_after']:.3g}; leave-one-speed-out whitened RMS "
                         f"{f['holdout_rms_before']:.3g} -> {f['holdout_rms_after']:.3g}")
            L.append(f"  - in the mould: {f['mould']['keys']} ({f['mould']['rule']})")
            sc_ = f.get("scatter_at_fit")
            if sc_:
                L.append(f"  - run-to-run scatter of the mean DAOR at the fit: "
                         f"{sc_['run_to_run_std']['mean_daor']:.3g} deg over {sc_['seeds']} seeds (nominal powder: "
                         f"{sc_['nominal_run_to_run_std']['mean_daor']:.3g} deg); the CI rests on it")
            if f.get("confirmed_deg"):
                L.append("  - re-simulated at the fit (mean of the seeds): " + ", ".join(
                    f"{r:g} rpm {c:.2f} deg ({e:+.2f})" for r, c, e in
                    zip(d["table"]["rpm"], f["confirmed_deg"], f["confirmed_residual_deg"]) if c is not None))
        L.append("")
    scr = d.get("screening")
    if scr:
        L += [f"Screened first in a {1e3 * scr['cell']['diameter_m']:g} mm x {1e3 * scr['cell']['width_m']:g} mm "
              f"cell at {', '.join(f'{r:g}' for r in scr['rpm'])} rpm (the same Froude numbers); the table's "
              f"departures from the nominal carried there: {', '.join(f'{x:.2f}' for x in scr['table_daor_deg'])} "
              f"deg against its nominal {', '.join(f'{x:.2f}' for x in scr['nominal_daor_deg'])} deg.  Kept for "
              f"this cell: {', '.join(scr['kept']) or 'none'}.", ""]
        L += _tried_rows(scr["candidates_tried"]) + [""]
    if d["candidates_tried"]:
        L += _tried_rows(d["candidates_tried"]) + [""]
    for g, h in zip(d["indistinguishable"], d["separating_measurement"]):
        L.append(f"Indistinguishable on these speeds: {' / '.join(g)}; to separate them: {h}.")
    if d["unexplained"]:
        L += ["", d["unexplained"]]
    c = d["cost"]
    L += ["", f"Cost: {c['simulations']} drum runs ({c['simulations_run']} run, {c['simulations_from_cache']} from "
              f"the cache), {c['wall_s']:.0f} s wall.", ""]
    L += [f"![{f}]({f})" for f in figs]
    return "\n".join(L) + "\n"


def _tried_rows(tried) -> list[str]:
    L = ["| candidate | fit | chi2 | hold-out RMS | accepted |", "|---|---|---|---|---|"]
    for c in tried:
        L.append(f"| {'+'.join(c['effects'])} | {', '.join(f'{k} {v:.4g}' for k, v in c['best'].items())} | "
                 f"{c['chi2_before']:.3g} -> {c['chi2_after']:.3g} | {c['holdout_rms_before']:.3g} -> "
                 f"{c['holdout_rms_after']:.3g} | {'yes' if c['accepted'] else 'no: ' + c['reason']} |")
    return L
