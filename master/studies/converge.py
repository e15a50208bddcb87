"""Convergence of the co-simulation in the coupling interval (``robomould converge``).

For a scenario, run the co-simulation at a sequence of halving intervals (e.g. 32 ... 0.5 ms)
with an ENSEMBLE of ``seeds`` runs at every interval (``powder.seed`` = base + s, s = 0 ...
seeds - 1), all sampled at one output rate (the largest interval), and compare the ensembles.

Metrics of one run (:func:`wrench_and_ring_metrics`): mean and RMS of the powder wrench (force and
torque, world axes), mean and RMS of the joint-5 and joint-6 torques, the interface energy
residual E_res = W_robot(T) + W_powder(T) - (same at the first kept sample) [J] (the work that
flowed into both sides of the power bond, 0 for exact coupling: master/cosim/energy.py), the
mid-section ring profile (36 points of ring.csv) and the thickness grid (240 points of
thickness.csv), both relative thickness.

Per metric and interval h the ensemble mean m(h) and its standard error SE = SD / sqrt(n); the
difference from the finest interval, D(h) = m(h) - m(h_f), with a 95 % confidence interval:

- scalars: Welch's t interval, D +- t_{0.975, nu} sqrt(SE_h^2 + SE_f^2), nu by Welch-Satterthwaite;
- profiles (P points): D = RMS over points of the mean difference d, and as half-width the RMS that
  the seed noise alone exceeds with 5 % probability (D resolved: above it).  A chi-square argument
  with an effective number of points: with no difference Q = sum_j d_j^2 has mean E = tr Sigma_d and
  variance 2 tr Sigma_d^2 (Sigma_d = Sigma_a/n_a + Sigma_b/n_b, the covariance of d over points), so
  Q ~ (E/nu) chi^2_nu with nu = (tr Sigma_d)^2 / tr Sigma_d^2 between 1 (all points move together)
  and P (independent points); tr Sigma^2 estimated without bias (Bai & Saranadasa 1996), and E's
  own estimate (Welch-Satterthwaite w degrees of freedom per point) turns chi^2_nu / nu into
  F(nu, nu w), as the t does for a scalar.  The neighbouring points of a profile are correlated
  (the thickness kernel smooths over several), so P independent points would claim differences
  too readily (measured with 8 seeds: 19 % / 24 % false claims at a nominal 5 % on smoothed /
  random-walk profiles); a bootstrap over 8 seeds of whole profiles has only n - 1 directions and
  was far too wide (0.5 % on independent points); this threshold 4-8 % on all three
  (tests/test_converge_ensemble.py).

D(h) is *resolved* where its CI excludes 0.  The observed order p is the weighted least-squares fit
of D(h) = C (h^p - h_f^p) over the resolved intervals (the log|D| vs log h slope, corrected for the
finest interval's own error, which a plain log-log fit would fold in: for p = 1, D(1 ms) = C (1 - 0.5) ms
against a finest 0.5 ms), with its 95 % interval; "not resolved" with fewer than two resolved points.

Verdict per metric: h* = the largest interval such that D(h) is unresolved for every h <= h* (None
when already the interval next to the finest is resolved); and a separate flag *growing* when |D|
or the successive difference |m(h) - m(h/2)| rises monotonically, resolved, across >= 3 intervals
as h shrinks -- never to be read as converged: root-cause it.

The DEM and the robot sub-step each interval with ceil(h/dt) steps of h/N, so the engines' own steps
would change with h (default bed: 1.25e-4 s at 0.5 ms, 1.48e-4 s at 16 ms) and mix a time-step error
into the coupling error.  The study therefore fixes ``powder.time_step_s`` and
``robot.internal_step_s`` (``fixed_steps``): each the largest step not above the scenario's that
divides the finest interval (hence every interval) into whole ticks; ``fix_steps=False`` keeps the
old behaviour for comparison.

The runs are independent: ``robomould converge`` runs them one after the other in its own process,
or with ``--workers N`` / ``--scheduler ADDRESS`` side by side on Dask workers
(``master.studies.runner.Runner``), one numba thread each as the scenario says.  A finished run
leaves ``converge_run.json`` (scenario digest, version) in its folder; a rerun reuses it, and a run
cut off mid-way continues from its checkpoint.

The older successive-difference view (``differences``, ``orders``, ``converged_from`` against the
seed spread ``noise``) is kept on the ensemble means for the original wrench/torque/ring metrics.
"""
from __future__ import annotations

import csv
import inspect
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from robomould.scenario.errors import UserError
from robomould.scenario.schema import Scenario
from robomould.scenario.ticks import exact_ticks

#: the metrics of the successive-difference view (the original study)
METRICS = ("force_mean_N", "force_rms_N", "torque_mean_Nm", "torque_rms_Nm", "tau5_rms_Nm", "tau6_rms_Nm",
           "ring_profile")
#: every metric of the ensemble study: scalars, then the profiles (PROFILES)
ENSEMBLE_METRICS = ("force_mean_N", "force_rms_N", "torque_mean_Nm", "torque_rms_Nm", "tau5_mean_Nm", "tau5_rms_Nm",
                    "tau6_mean_Nm", "tau6_rms_Nm", "energy_residual_J", "ring_profile", "thickness_grid")
PROFILES = ("ring_profile", "thickness_grid")
#: marks a finished run of the study in its folder (what a rerun reuses)
DONE_FILE = "converge_run.json"
CONFIDENCE = 0.95


def sampling_interval(intervals: Sequence[float]) -> float:
    """The common sampling interval: the largest interval, which every other must divide."""
    big = max(intervals)
    kb = exact_ticks(big, "interval")
    for h in intervals:
        if kb % exact_ticks(h, "interval"):
            raise UserError(f"converge intervals: {h} s does not divide {big} s; use halving intervals "
                            "(e.g. 0.008 0.004 0.002 0.001)")
    return big


def dividing_step(finest: float, step: float) -> float:
    """The largest step <= ``step`` that divides ``finest`` into a whole number of whole 1 ns ticks."""
    kf = exact_ticks(finest, "finest interval")
    n = max(1, math.ceil(finest / step * (1.0 - 1e-12)))
    while kf % n:
        n += 1
    return kf / n / 1e9


def fixed_steps(scenario: Scenario, finest: float) -> dict[str, float]:
    """The DEM and robot steps held fixed across a study whose finest interval is ``finest`` (module doc)."""
    from robomould.scenario.build import dem_params
    return {"powder.time_step_s": dividing_step(finest, dem_params(scenario).time_step()),
            "robot.internal_step_s": dividing_step(finest, scenario.robot.internal_step_s)}


def wrench_and_ring_metrics(run_dir: Path, skip_s: float = 0.0) -> dict[str, np.ndarray | float]:
    """Convergence metrics of one run (ENSEMBLE_METRICS, module doc) from its results.h5, ring.csv and
    thickness.csv (samples at t >= skip_s; the profiles where the tables exist)."""
    import h5py

    from robomould.master.analysis.thickness import read_points_csv
    with h5py.File(run_dir / "results.h5", "r") as f:
        t = f["time"][()]
        w = f["powder/wrench"][()]
        tau = f["robot/tau"][()]
        works = [f[k][()].reshape(len(t), -1)[:, 0] for k in ("interface/work_robot", "interface/work_powder")
                 if k in f]
    sel = t >= skip_s
    w, tau = w[sel], tau[sel]
    fnorm, tnorm = np.linalg.norm(w[:, :3], axis=1), np.linalg.norm(w[:, 3:], axis=1)
    out: dict[str, np.ndarray | float] = {
        "force_mean_N": float(np.linalg.norm(w[:, :3].mean(axis=0))),
        "force_rms_N": float(np.sqrt(np.mean(fnorm ** 2))),
        "torque_mean_Nm": float(np.linalg.norm(w[:, 3:].mean(axis=0))),
        "torque_rms_Nm": float(np.sqrt(np.mean(tnorm ** 2))),
        "tau5_mean_Nm": float(np.mean(tau[:, 4])),
        "tau5_rms_Nm": float(np.sqrt(np.mean(tau[:, 4] ** 2))),
        "tau6_mean_Nm": float(np.mean(tau[:, 5])),
        "tau6_rms_Nm": float(np.sqrt(np.mean(tau[:, 5] ** 2))),
    }
    if len(works) == 2:
        res = (works[0] + works[1])[sel]
        out["energy_residual_J"] = float(res[-1] - res[0])
    for name, key in (("ring.csv", "ring_profile"), ("thickness.csv", "thickness_grid")):
        if (run_dir / name).is_file():
            _, values = read_points_csv(run_dir / name, "relative_thickness", positive=False)
            out[key] = np.asarray(values, dtype=float)
    return out


def distance(a, b) -> float:
    """|a - b| for scalars, RMS difference for profiles."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.sqrt(np.mean((a - b) ** 2)))


# --- the statistics of two ensembles --------------------------------------------------------------

@dataclass(frozen=True)
class Difference:
    """Difference of two ensembles' means with its 95 % CI [lo, hi] (metric's unit)."""
    value: float
    lo: float
    hi: float
    signal: float | None = None   # profiles: the RMS less the noise's expected part (what the order fit uses)

    @property
    def half_width(self) -> float:
        return 0.5 * (self.hi - self.lo)

    @property
    def upper_abs(self) -> float:
        """The largest |D| inside the CI."""
        return max(abs(self.lo), abs(self.hi))

    @property
    def resolved(self) -> bool:
        """The CI excludes 0."""
        return self.lo > 0.0 or self.hi < 0.0


def standard_error(samples) -> np.ndarray:
    """SE of the mean over axis 0 (seeds): sample SD (n - 1) / sqrt(n)."""
    x = np.asarray(samples, float)
    return np.std(x, axis=0, ddof=1) / math.sqrt(len(x))


def welch_difference(a, b, confidence: float = CONFIDENCE) -> Difference:
    """mean(a) - mean(b) with Welch's t interval (unequal variances): half-width
    t_{(1+c)/2, nu} sqrt(SE_a^2 + SE_b^2), nu = (SE_a^2 + SE_b^2)^2 / (SE_a^4/(n_a-1) + SE_b^4/(n_b-1))."""
    from scipy.stats import t as student
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 2 or len(b) < 2:
        raise UserError(f"converge: {min(len(a), len(b))} seed(s) in an ensemble; at least 2 are needed for a "
                        "confidence interval")
    va, vb = standard_error(a) ** 2, standard_error(b) ** 2
    d = float(a.mean() - b.mean())
    v = va + vb
    if v == 0.0:
        return Difference(d, d, d)
    nu = v ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))
    half = float(student.ppf(0.5 + 0.5 * confidence, nu) * math.sqrt(v))
    return Difference(d, d - half, d + half)


def _trace_sigma2(S: np.ndarray, n: int) -> float:
    """Unbiased estimate of tr(Sigma^2) from the sample covariance S (ddof 1) of n >= 3 samples
    (Bai & Saranadasa 1996): (n-1)^2 / ((n-2)(n+1)) (tr S^2 - (tr S)^2 / (n-1))."""
    return (n - 1) ** 2 / ((n - 2) * (n + 1)) * (float(np.sum(S * S)) - float(np.trace(S)) ** 2 / (n - 1))


def profile_difference(a, b, confidence: float = CONFIDENCE) -> Difference:
    """RMS over points of mean(a) - mean(b) for profiles a (n_a, P), b (n_b, P); half-width: the RMS the
    seed noise alone exceeds with probability 1 - confidence (module doc: Q = sum_j d_j^2 against
    E F(nu, nu w), nu = (tr Sigma_d)^2 / tr Sigma_d^2 the effective number of independent points)."""
    from scipy.stats import f as fisher
    a, b = np.asarray(a, float), np.asarray(b, float)
    na, nb = len(a), len(b)
    if na < 2 or nb < 2:
        raise UserError(f"converge: {min(na, nb)} seed(s) in an ensemble; at least 2 are needed for a "
                        "confidence interval")
    d = a.mean(axis=0) - b.mean(axis=0)
    p = d.size
    rms = math.sqrt(float(np.mean(d ** 2)))
    sa, sb = np.atleast_2d(np.cov(a, rowvar=False)), np.atleast_2d(np.cov(b, rowvar=False))
    va, vb = float(np.trace(sa)) / na, float(np.trace(sb)) / nb
    e = va + vb                                  # E[Q] under no difference: tr Sigma_d
    if e == 0.0:
        return Difference(rms, rms, rms)
    if min(na, nb) >= 3:
        t2 = _trace_sigma2(sa, na) / na ** 2 + _trace_sigma2(sb, nb) / nb ** 2 + 2.0 * float(np.sum(sa * sb)) / (na * nb)
    else:
        t2 = e ** 2                              # two seeds: assume fully correlated points (nu = 1)
    t2 = min(max(t2, e ** 2 / p), e ** 2)        # nu in [1, P]
    nu = e ** 2 / t2
    w = e ** 2 / (va ** 2 / (na - 1) + vb ** 2 / (nb - 1))   # Welch-Satterthwaite degrees of freedom of E
    half = math.sqrt(e * float(fisher.ppf(confidence, nu, nu * w)) / p)
    return Difference(rms, rms - half, rms + half, math.sqrt(max(rms ** 2 - e / p, 0.0)))


def ensemble_difference(a, b) -> Difference:
    """Welch for scalar samples (n,), the RMS with its noise threshold for profile samples (n, P)."""
    return welch_difference(a, b) if np.ndim(a) == 1 else profile_difference(a, b)


def fit_order(h: Sequence[float], d: Sequence[Difference], h_finest: float, confidence: float = CONFIDENCE):
    """Order p and its CI half-width from the resolved D(h) = C (h^p - h_f^p) (weighted least squares;
    a profile's D less its noise part, ``signal``;
    sigma = the CI half-width / 1.96, each point's own; the finest's error common to all is not
    modelled as a correlation).  None where fewer than two points are resolved."""
    from scipy.optimize import curve_fit
    from scipy.stats import norm
    pts = [(hi, di) for hi, di in zip(h, d)
           if di.resolved and abs(di.value if di.signal is None else di.signal) > 0.0]
    if len(pts) < 2:
        return None
    x = np.array([p[0] for p in pts]) / h_finest          # in units of the finest: well scaled
    y = np.array([abs(p[1].value if p[1].signal is None else p[1].signal) for p in pts])
    z = norm.ppf(0.5 + 0.5 * confidence)
    s = np.array([max(p[1].half_width / z, 1e-300) for p in pts])

    def model(x, logc, p):
        return np.exp(logc) * (x ** p - 1.0)
    # the starting slope from the two coarsest points
    p0 = max(0.1, math.log(y[0] / y[-1]) / math.log(x[0] / x[-1])) if y[-1] > 0 else 1.0
    try:
        popt, pcov = curve_fit(model, x, y, p0=[math.log(y[0] / (x[0] ** p0 - 1.0)), p0], sigma=s,
                               absolute_sigma=True, maxfev=20000)
    except (RuntimeError, ValueError):
        return None
    err = float(z * math.sqrt(pcov[1, 1])) if np.isfinite(pcov[1, 1]) else float("inf")
    return float(popt[1]), err


def growing(d: Sequence[Difference], run: int = 3) -> bool:
    """|value| rises monotonically, every point resolved, across >= ``run`` consecutive entries
    (ordered coarse -> fine)."""
    k = 0
    for i, x in enumerate(d):
        if x.resolved and (k == 0 or abs(x.value) > abs(d[i - 1].value)):
            k += 1
        elif x.resolved:
            k = 1
        else:
            k = 0
        if k >= run:
            return True
    return False


@dataclass
class Verdict:
    """Per metric: D against the finest at every coarser interval, the successive differences, the
    order, h* and the growing flag (module doc)."""
    against_finest: list[Difference]
    successive: list[Difference]
    order: tuple[float, float] | None
    converged_from: float | None
    growing: bool

    def text(self) -> str:
        if self.growing:
            return "growing: root-cause it"
        if self.converged_from is None:
            return "not converged (resolved at the interval next to the finest)"
        return f"converged (inside the ensemble's uncertainty) for h <= {self.converged_from * 1e3:g} ms"


# --- the study -----------------------------------------------------------------------------------

@dataclass
class ConvergenceStudy:
    intervals: list[float]
    metrics: list[dict]                       # per interval, finest last: the ensemble means
    noise: dict[str, float] = field(default_factory=dict)   # single-run seed spread at the reference interval (SD)
    one_way: dict | None = None
    samples: list[dict] = field(default_factory=list)       # per interval: metric -> (seeds, ...) array
    seeds: list[int] = field(default_factory=list)
    reference: float | None = None
    steps: dict = field(default_factory=dict)               # the fixed engine steps (empty: not fixed)

    # the successive-difference view of the original study (module doc)
    def differences(self) -> dict[str, list[float]]:
        """Successive differences d_i = |m(h_i) - m(h_{i+1})| per metric."""
        out = {}
        for k in METRICS:
            if all(k in m for m in self.metrics):
                out[k] = [distance(self.metrics[i][k], self.metrics[i + 1][k]) for i in range(len(self.metrics) - 1)]
        return out

    def orders(self) -> dict[str, list[float]]:
        out = {}
        for k, d in self.differences().items():
            out[k] = [math.log2(d[i] / d[i + 1]) if d[i] > 0 and d[i + 1] > 0 else float("nan")
                      for i in range(len(d) - 1)]
        return out

    def converged_from(self, noise_factor: float = 2.0) -> dict[str, float | None]:
        """Largest interval from which every successive difference is below noise_factor x the
        noise of a difference: two runs whose granular noise is independent (a changed
        interval decorrelates a chaotic flow as a changed seed does) differ by sqrt(2) x the
        single-run spread ``noise`` in RMS."""
        out = {}
        for k, d in self.differences().items():
            floor = noise_factor * math.sqrt(2.0) * self.noise.get(k, 0.0)
            ok = None
            for i in range(len(d) - 1, -1, -1):
                if d[i] <= floor:
                    ok = self.intervals[i]
                else:
                    break
            out[k] = ok
        return out

    @classmethod
    def from_samples(cls, intervals: Sequence[float], samples: Sequence[dict], reference: float | None = None,
                     seeds: Sequence[int] = ()) -> "ConvergenceStudy":
        """A study from its per-run metrics: ``samples[i][k]`` the (seeds, ...) values of metric k at
        intervals[i] (descending, finest last); the means and the reference's seed spread computed."""
        intervals = [float(h) for h in intervals]
        samples = [{k: np.asarray(v, float) for k, v in s.items()} for s in samples]
        metrics = [{k: np.mean(v, axis=0) if v.ndim > 1 else float(np.mean(v)) for k, v in s.items()}
                   for s in samples]
        reference = intervals[-1] if reference is None else reference
        n = len(next(iter(samples[0].values()))) if samples and samples[0] else 0
        res = cls(intervals, metrics, samples=samples, seeds=list(seeds) or list(range(n)), reference=reference)
        ref = samples[intervals.index(reference)]
        for k in ENSEMBLE_METRICS:
            if k in ref:
                # spread of a single run: RMS distance of each seed's value from the seeds' mean
                vals = ref[k]
                mean = np.mean(vals, axis=0)
                res.noise[k] = float(np.sqrt(np.mean([distance(v, mean) ** 2 for v in vals])
                                             * len(vals) / (len(vals) - 1)))
        return res

    # the ensemble view
    def ensemble_metrics(self) -> list[str]:
        """The metrics every run has (ENSEMBLE_METRICS order)."""
        return [k for k in ENSEMBLE_METRICS if self.samples and all(k in s for s in self.samples)]

    def mean_se(self, k: str) -> tuple[np.ndarray, np.ndarray]:
        """Per interval the ensemble mean and its SE: scalars (intervals,), profiles the RMS over points
        of the mean and sqrt(mean over points of SE^2)."""
        m = [np.mean(s[k], axis=0) for s in self.samples]
        e = [standard_error(s[k]) for s in self.samples]
        if k in PROFILES:
            return (np.array([math.sqrt(np.mean(x ** 2)) for x in m]),
                    np.array([math.sqrt(np.mean(x ** 2)) for x in e]))
        return np.array(m, float), np.array(e, float)

    def verdicts(self) -> dict[str, Verdict]:
        out = {}
        for k in self.ensemble_metrics():
            s = [x[k] for x in self.samples]
            fin = [ensemble_difference(s[i], s[-1]) for i in range(len(s) - 1)]
            suc = [ensemble_difference(s[i], s[i + 1]) for i in range(len(s) - 1)]
            ok = None
            for i in range(len(fin) - 1, -1, -1):
                if fin[i].resolved:
                    break
                ok = self.intervals[i]
            out[k] = Verdict(fin, suc, fit_order(self.intervals[:-1], fin, self.intervals[-1]), ok,
                             growing(fin) or growing(suc))
        return out

    def in_converged_range(self, h: float) -> dict[str, bool]:
        """Per metric: h <= h* and not growing."""
        return {k: (not v.growing and v.converged_from is not None and h <= v.converged_from + 1e-15)
                for k, v in self.verdicts().items()}


def _accepts(fn, name: str) -> bool:
    try:
        return name in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False


def _done(run_dir: Path, scenario: Scenario, one_way: bool) -> bool:
    """The run in ``run_dir`` finished with this scenario (and coupling) and this version."""
    from robomould.scenario.provenance import robomould_version
    try:
        rec = json.loads((run_dir / DONE_FILE).read_text())
    except (OSError, ValueError):
        return False
    return (rec.get("digest") == scenario.digest() and rec.get("one_way") == one_way
            and rec.get("robomould_version") == robomould_version() and (run_dir / "results.h5").is_file())


def complete_run(run, scenario: Scenario, run_dir: Path, one_way: bool, progress: bool = False) -> None:
    """One run of the study (the study skips those already finished, :func:`_done`): continued from
    its checkpoint where it was cut off and ``run`` takes ``resume``; DONE_FILE written last."""
    from robomould.scenario.provenance import robomould_version
    run_dir = Path(run_dir)
    (run_dir / DONE_FILE).unlink(missing_ok=True)
    kw = {"one_way": True} if one_way else {}
    if _accepts(run, "progress"):
        kw["progress"] = progress
    resumed = False
    if _accepts(run, "resume") and (run_dir / "checkpoint.rmstate").is_file():
        try:
            run(scenario, run_dir, resume=True, **kw)
            resumed = True
        except UserError:  # another scenario's or version's checkpoint: start afresh
            pass
    if not resumed:
        run(scenario, run_dir, **kw)
    (run_dir / DONE_FILE).write_text(json.dumps({"digest": scenario.digest(), "one_way": one_way,
                                                 "robomould_version": robomould_version()}))


def _one_run(run, scenario_toml: str, run_dir: str, one_way: bool) -> str:
    """One run of the study in a Dask worker (no progress bar: a worker has no terminal)."""
    complete_run(run, Scenario.from_toml_text(scenario_toml, f"converge run {run_dir}"), Path(run_dir), one_way)
    return run_dir


def run_folder(out_dir: Path, h: float, s: int) -> Path:
    """interval_<h>ms for the base seed (as the original study named it), interval_<h>ms_seed<s> else."""
    return out_dir / (f"interval_{h * 1e3:g}ms" + (f"_seed{s}" if s else ""))


def _plan(scenario: Scenario, intervals: Sequence[float], reference: float | None, seeds: int, one_way: bool,
          out_dir: Path, fix_steps: bool = True):
    """Every run of the study as (folder, scenario, one-way), all scenarios built (so validated)
    here, before the first run: a bad interval is refused before minutes of work, not after.
    Runs ordered interval-major (seed s of every interval before seed s + 1)."""
    intervals = [float(h) for h in intervals]
    from robomould.scenario.schema import SCHEMA
    for h in intervals:  # the schema's range first: 0 or a negative interval, named
        SCHEMA["cosim"]["coupling_interval_s"].validate("converge interval (cosim.coupling_interval_s)", h)
    intervals = sorted(intervals, reverse=True)
    if len(set(intervals)) != len(intervals):
        raise UserError(f"converge intervals {intervals}: an interval is given twice")
    if len(intervals) < 3:
        raise UserError(f"converge: {len(intervals)} intervals given; at least 3 are needed for an order")
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 2:
        raise UserError(f"converge seeds = {seeds!r}: at least 2 runs per interval are needed for a confidence "
                        "interval")
    sample = sampling_interval(intervals)
    reference = scenario.cosim.coupling_interval_s if reference is None else reference
    if reference not in intervals:
        raise UserError(f"converge: reference interval {reference} s is not among the intervals {intervals}")
    steps = fixed_steps(scenario, intervals[-1]) if fix_steps else {}
    base = scenario.with_values({"cosim.output_interval_s": sample, **steps}, explicit=False)
    jobs = [(run_folder(out_dir, h, s), base.with_values({"cosim.coupling_interval_s": h,
                                                          "powder.seed": scenario.powder.seed + s}), False)
            for s in range(seeds) for h in intervals]
    if one_way:
        jobs.append((out_dir / "one_way", base.with_values({"cosim.coupling_interval_s": reference}), True))
    return jobs, intervals, reference, steps


def check_plan(scenario: Scenario, intervals: Sequence[float], reference: float | None = None, seeds: int = 4,
               fix_steps: bool = True) -> dict:
    """Refuse a study whose intervals, reference or seeds are invalid, without running anything;
    returns the fixed engine steps."""
    return _plan(scenario, intervals, reference, seeds, True, Path("."), fix_steps)[3]


def study(scenario: Scenario, intervals: Sequence[float], out_dir: Path, *, seeds: int = 4,
          reference: float | None = None, one_way: bool = True, skip_s: float = 0.0,
          run: Callable | None = None, progress: bool = False, runner=None, fix_steps: bool = True) -> ConvergenceStudy:
    """Run the study (each run in out_dir/<label>, the FMUs built once into out_dir/fmus);
    returns the table.  ``run(scenario, dir, progress=, one_way=)`` defaults to the main job.
    The runs are independent: one after the other in this process, or side by side on the Dask
    workers of ``runner`` (a :class:`master.studies.runner.Runner`; ``run`` importable there).
    Finished runs in out_dir are reused."""
    out_dir = Path(out_dir)
    if run is None:
        import functools

        from robomould.master.job.run import ensure_fmus, run_scenario
        if runner is not None:
            ensure_fmus(out_dir / "fmus")  # once, here: workers building them side by side would race
        # no pictures per run: the study draws its own (converge.png); every data file is written
        run = functools.partial(run_scenario, fmu_dir=out_dir / "fmus", figures=False)
    jobs, intervals, reference, steps = _plan(scenario, intervals, reference, seeds, one_way, out_dir, fix_steps)
    todo = [j for j in jobs if not _done(*j)]
    if runner is None:
        for d, sc, ow in todo:
            complete_run(run, sc, d, ow, progress)
    else:
        for d, sc, ow in todo:
            runner.submit(d, _one_run, run, sc.to_toml(), str(d), ow)
        failed = [f"{d.name}: {res['error']}" for d, res in runner.completed() if not res["ok"]]
        if failed:
            raise UserError("converge: run(s) failed: " + "; ".join(failed))
    per_run = {d: wrench_and_ring_metrics(d, skip_s) for d, _, _ in jobs}
    samples = []
    for h in intervals:
        runs = [per_run[run_folder(out_dir, h, s)] for s in range(seeds)]
        samples.append({k: np.array([r[k] for r in runs], float) for k in ENSEMBLE_METRICS
                        if all(k in r for r in runs)})
    res = ConvergenceStudy.from_samples(intervals, samples, reference, [scenario.powder.seed + s for s in range(seeds)])
    res.steps = steps
    if one_way:
        res.one_way = wrench_and_ring_metrics(jobs[-1][0], skip_s)
    return res


def _unit(k: str) -> str:
    return "relative thickness" if k in PROFILES else k.rsplit("_", 1)[-1].replace("Nm", "N m")


def write_table(res: ConvergenceStudy, path: Path) -> Path:
    """converge.csv: one row per interval (finest last), then the rows order, converged_from_s,
    growing, noise_floor and one_way (columns in docs/studies.md)."""
    ks = res.ensemble_metrics()
    ver = res.verdicts()
    cols = ["interval_s"]
    for k in ks:
        cols += [k, f"{k}_se", f"{k}_diff_finest", f"{k}_ci95_lo", f"{k}_ci95_hi", f"{k}_resolved", f"{k}_diff_next"]
    ms = {k: res.mean_se(k) for k in ks}
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for i, h in enumerate(res.intervals):
            row = [h]
            for k in ks:
                v = ver[k]
                coarse = i < len(res.intervals) - 1
                fin, suc = (v.against_finest[i], v.successive[i]) if coarse else (None, None)
                row += [ms[k][0][i], ms[k][1][i], fin.value if fin else 0.0, fin.lo if fin else "",
                        fin.hi if fin else "", int(fin.resolved) if fin else "", suc.value if suc else ""]
            w.writerow(row)
        blank = [""] * 6

        def summary(label, cell, extra=lambda k: blank):
            w.writerow([label] + [x for k in ks for x in [cell(k)] + list(extra(k))])
        summary("order", lambda k: ver[k].order[0] if ver[k].order else "not resolved",
                lambda k: ["", "", ver[k].order[0] - ver[k].order[1], ver[k].order[0] + ver[k].order[1], "", ""]
                if ver[k].order else blank)
        summary("converged_from_s", lambda k: "" if ver[k].converged_from is None else ver[k].converged_from)
        summary("growing", lambda k: int(ver[k].growing))
        summary("noise_floor", lambda k: res.noise.get(k, ""))
        if res.one_way is not None:
            summary("one_way", lambda k: (math.sqrt(np.mean(np.asarray(res.one_way[k]) ** 2)) if k in PROFILES
                                          else res.one_way.get(k, "")) if k in res.one_way else "",
                    lambda k: ["", distance(res.one_way[k], res.metrics[-1][k]) if k in res.one_way else "",
                               "", "", "", ""])
    return path


def write_json(res: ConvergenceStudy, path: Path) -> Path:
    """converge.json: intervals, seeds, the fixed engine steps and the verdict per metric."""
    ver = res.verdicts()
    doc = {"intervals_s": res.intervals, "seeds": res.seeds, "reference_interval_s": res.reference,
           "fixed_steps_s": res.steps, "confidence": CONFIDENCE, "metrics": {
               k: {"verdict": v.text(), "converged_from_s": v.converged_from, "growing": v.growing,
                   "order": None if v.order is None else {"p": v.order[0], "ci95_half": v.order[1]},
                   "diff_finest": [[d.value, d.lo, d.hi] for d in v.against_finest],
                   "diff_next": [[d.value, d.lo, d.hi] for d in v.successive]} for k, v in ver.items()}}
    path.write_text(json.dumps(doc, indent=1))
    return path


def format_table(res: ConvergenceStudy) -> str:
    """The printed table: per interval and metric D from the finest +- CI half-width (* resolved), then
    per metric the order and the verdict."""
    ver = res.verdicts()
    lines = []
    for k, v in ver.items():
        cells = " ".join(f"{h * 1e3:g}ms {d.value:+.3g}+-{d.half_width:.2g}{'*' if d.resolved else ''}"
                         for h, d in zip(res.intervals, v.against_finest))
        order = "not resolved" if v.order is None else f"{v.order[0]:.2f} +- {v.order[1]:.2f}"
        lines.append(f"{k:17s} [{_unit(k)}] D vs {res.intervals[-1] * 1e3:g} ms: {cells} | order {order} | {v.text()}")
    return "\n".join(lines)


def plot(res: ConvergenceStudy, path: Path) -> Path:
    """|D(h)| against the finest, log-log, one panel per metric: filled with its 95 % CI where
    resolved, an open marker at the CI's upper end where not; slope-1 and slope-2 guides."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robomould.master.analysis import plots
    ver = res.verdicts()
    n = len(ver)
    ncol = min(4, max(1, n))
    nrow = max(1, math.ceil(n / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.4 * ncol, 2.8 * nrow), squeeze=False)
    h = np.array(res.intervals[:-1]) * 1e3
    for ax, (k, v) in zip(axes.flat, ver.items()):
        d = v.against_finest
        up = np.array([x.upper_abs for x in d])
        lo = np.array([min(abs(x.lo), abs(x.hi)) if x.resolved else 0.0 for x in d])
        val = np.clip(np.array([abs(x.value) for x in d]), lo, up)
        r = np.array([x.resolved for x in d])
        if r.any():
            ax.errorbar(h[r], val[r], yerr=[val[r] - lo[r], up[r] - val[r]], fmt="o", color="C0", capsize=2,
                        label="resolved")
        if (~r).any():
            ax.plot(h[~r], up[~r], "v", mfc="none", color="C1", label="CI upper end (contains 0)")
        ref = up.max() if up.max() > 0 else 1.0
        hh = np.array([h.min(), h.max()])
        for p, ls in ((1, "--"), (2, ":")):
            ax.plot(hh, ref * (hh / hh.max()) ** p, "k" + ls, lw=0.7, label=f"slope {p}")
        if res.reference is not None:
            ax.axvline(res.reference * 1e3, color="0.6", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"{k} ({v.text().split(' (')[0].split(' for')[0]})", fontsize=8)
        ax.set_xlabel("interval [ms]", fontsize=8)
        ax.set_ylabel(f"|D| vs {res.intervals[-1] * 1e3:g} ms [{_unit(k)}]", fontsize=7)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    if n:
        axes.flat[0].legend(fontsize=6)
    fig.suptitle(f"coupling-interval convergence: {len(res.seeds)} seeds per interval, 95 % CI"
                 + (f"; DEM step {res.steps['powder.time_step_s']:.4g} s fixed" if res.steps else ""), fontsize=9)
    fig.tight_layout()
    return plots.save(fig, path)
