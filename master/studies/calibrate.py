"""Fit the powder to measured DAOR vs drum speed (``robomould calibrate``).

Model.  For each measured speed s the simulated DAOR d_s(theta) of the drum (dem.drum.run_drum) is
a noisy, expensive function of the free parameters theta (a subset of mu_pp, mu_pw = the drum
wall, rolling_friction (epsd2 mu_r), cohesion_energy_density (SJKR)).  Each d_s gets its own
Gaussian-process surrogate (:class:`GP`: Matern-5/2 kernel with one length scale per parameter
on the unit box, constant mean, noise = the run's own standard error (image std / sqrt(images))
plus a learned extra variance; hyper-parameters by maximum marginal likelihood, scipy L-BFGS-B).

Objective: chi2(theta) = sum_s (mu_s(theta) - m_s)^2 / sigma_s^2, with m_s the measured DAOR,
mu_s the GP mean and sigma_s^2 = (measured std_s)^2 / n_images + tau_s^2 (tau_s^2 the GP's learned
run-to-run variance; measured std absent: ``sigma_floor_deg``).

Search.  A scaled Latin-hypercube design (scipy.stats.qmc, seeded) of ``n_initial`` candidates,
then ``rounds`` rounds of ``batch`` candidates, each the minimiser over a Sobol set (+ L-BFGS-B
polish) of the optimistic bound  a(theta) = sum_s ((mu_s - m_s)^2 - kappa var_s) / sigma_s^2,
the batch filled by the "kriging believer" (each chosen point enters the GPs with its predicted
mean before the next is chosen).  Every candidate is a simulator run at every measured speed
(``master.studies.drum.candidate_daor``), submitted through ``master.studies.runner.Runner`` (a
LocalCluster by default, or --scheduler), and appended to
OUT/candidates.csv (flushed) as soon as it finishes; re-running with the same OUT and settings
re-uses the rows already there (resume).

Result.  theta* = argmin of the GP-mean chi2; its uncertainty from the curvature of that
surrogate objective (Gauss-Newton): Cov = (J^T W J)^-1, J = d mu_s / d theta (finite differences
of the GP means), W = diag(1/sigma_s^2) -- a 1-sigma, locally linear estimate (infinite for a
parameter the data do not constrain).  A confirmation run of the simulator at theta* gives the
residual per speed (simulated - measured); it joins the data, and where theta* then moves by more
than its 1-sigma it is confirmed again (at most CONFIRM_ROUNDS runs: a GP optimum in a gap of the
design is a promise no run has seen).  Files: OUT/powder.toml ([powder] material only: no
particle radius, no drum-wall friction; a scenario file ``robomould run`` accepts),
OUT/calibration.json, OUT/candidates.csv, OUT/calibration.png (measured vs fitted DAOR).
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from robomould.scenario.errors import UserError
from robomould.master.analysis.tables import number

__all__ = ["FIT_PARAMETERS", "Measured", "read_measured", "parse_fit", "parse_bounds", "GP",
           "CalibrationResult", "calibrate", "powder_toml"]

# name -> (default bounds, unit, meaning)
FIT_PARAMETERS: dict[str, tuple[tuple[float, float], str, str]] = {
    "mu_pp": ((0.05, 1.0), "-", "particle-particle sliding friction (powder.mu_pp)"),
    "mu_pw": ((0.05, 1.0), "-", "particle-drum wall sliding friction (the cell's own; not written to powder.toml)"),
    "rolling_friction": ((0.0, 0.3), "-", "epsd2 rolling resistance mu_r (powder.rolling_friction)"),
    "cohesion_energy_density": ((0.0, 2e5), "J/m^3", "SJKR cohesion energy density (powder.cohesion_energy_density)"),
}
ALIASES = {"mu_r": "rolling_friction", "rolling": "rolling_friction", "rolling_resistance": "rolling_friction",
           "cohesion": "cohesion_energy_density", "ced": "cohesion_energy_density", "mu_wall": "mu_pw"}
DEFAULT_FIT = ("mu_pp", "rolling_friction")


# --------------------------------------------------------------------------- measured data
@dataclass(frozen=True)
class Measured:
    """Measured DAOR per speed (rpm, deg); std over the images and cohesive index where given."""
    rpm: np.ndarray
    daor_deg: np.ndarray
    daor_std_deg: np.ndarray | None = None
    cohesive_index: np.ndarray | None = None
    source: str = ""


# speeds closer than this are one speed (the drum's speed is not set finer): not distinct data
MIN_SPEED_STEP_RPM = 0.1


TABLE_COLUMNS = ("rpm", "daor_deg", "daor_std_deg", "cohesive_index")


def read_measured(path, strict: bool = False) -> Measured:
    """Read ``rpm,daor_deg[,daor_std_deg,cohesive_index]``; every problem is a one-line UserError
    naming the file, row, column and value.  ``strict`` (the diagnosis): a column other than those
    is an error, DAOR must lie in (0, 90) and at least two distinct speeds are needed (one speed
    cannot tell a trend with speed from an offset)."""
    from robomould.master.analysis.tables import csv_rows
    p = Path(path)
    numbered = csv_rows(p, "measured DAOR file")
    rows = [r for _, r in numbered]
    if not rows:
        raise UserError(f"measured DAOR file {p}: empty; expected a header row 'rpm,daor_deg' and one row per speed")
    head = [h.strip() for h in rows[0]]
    missing = [c for c in ("rpm", "daor_deg") if c not in head]
    if missing:
        raise UserError(f"measured DAOR file {p}: missing column(s) {', '.join(missing)}; found columns "
                        f"{', '.join(repr(h) for h in head)}; expected rpm,daor_deg[,daor_std_deg,cohesive_index]")
    if strict:
        other = [h for h in head if h not in TABLE_COLUMNS]
        if other:
            raise UserError(f"measured DAOR file {p}: unknown column(s) {', '.join(repr(h) for h in other)}; "
                            f"allowed {','.join(TABLE_COLUMNS)}")
    cols = {c: head.index(c) for c in TABLE_COLUMNS if c in head}
    data: dict[str, list[float]] = {c: [] for c in cols}
    for (n, row) in numbered[1:]:
        if len(row) > len(head):
            raise UserError(f"measured DAOR file {p}, line {n}: {len(row)} cells but the header has {len(head)} "
                            f"({','.join(head)}); remove the extra cells or name their column")
        for c, k in cols.items():
            cell = row[k].strip() if k < len(row) else ""
            v = number(cell, f"measured DAOR file {p}, line {n}: {c} = ")
            if c == "rpm" and not 0 < v <= 200:
                raise UserError(f"measured DAOR file {p}, line {n}: rpm = {cell}: allowed (0, 200]")
            if c == "daor_deg" and not (0 < v < 90 if strict else 0 <= v < 90):
                raise UserError(f"measured DAOR file {p}, line {n}: daor_deg = {cell}: allowed "
                                f"{'(0, 90)' if strict else '[0, 90)'}")
            if c in ("daor_std_deg", "cohesive_index") and v < 0:
                raise UserError(f"measured DAOR file {p}, line {n}: {c} = {cell}: allowed >= 0")
            if strict and c == "daor_std_deg" and v == 0:   # the diagnosis compares spreads on a log scale
                raise UserError(f"measured DAOR file {p}, line {n}: daor_std_deg = {cell}: allowed > 0 (a flowing "
                                "bed's angle varies from image to image; leave the column out where the spread "
                                "was not measured)")
            data[c].append(v)
    if not data["rpm"]:
        raise UserError(f"measured DAOR file {p}: header only, no measured speeds")
    rpm = np.array(data["rpm"])
    if len(set(rpm.tolist())) != len(rpm):
        dup = sorted({v for v in rpm.tolist() if rpm.tolist().count(v) > 1})
        raise UserError(f"measured DAOR file {p}: speed(s) {dup} rpm given more than once; one row per speed")
    order = np.sort(rpm)
    close = np.flatnonzero(np.diff(order) < MIN_SPEED_STEP_RPM)
    if close.size:
        a, b = order[close[0]], order[close[0] + 1]
        raise UserError(f"measured DAOR file {p}: speeds {a:g} and {b:g} rpm are closer than {MIN_SPEED_STEP_RPM:g} "
                        "rpm, one speed for the drum; one row per distinct speed")
    if strict and len(rpm) < 2:
        raise UserError(f"measured DAOR file {p}: one speed ({rpm[0]:g} rpm); a diagnosis needs at least two "
                        "distinct speeds (an offset at one speed fits any candidate)")
    get = lambda c: np.array(data[c]) if c in data else None  # noqa: E731
    return Measured(rpm, get("daor_deg"), get("daor_std_deg"), get("cohesive_index"), str(p))


def parse_fit(names: Sequence[str] | None, n_speeds: int) -> list[str]:
    """Canonical free-parameter names; more free parameters than measured speeds is refused."""
    out = []
    for raw in (names or DEFAULT_FIT):
        for nm in str(raw).replace(",", " ").split():
            key = ALIASES.get(nm, nm)
            if key not in FIT_PARAMETERS:
                raise UserError(f"--fit {nm!r}: unknown parameter; allowed {', '.join(FIT_PARAMETERS)}")
            if key in out:
                raise UserError(f"--fit: {key} given twice")
            out.append(key)
    if not out:
        raise UserError("--fit: no parameter given")
    if len(out) > n_speeds:
        raise UserError(f"--fit {' '.join(out)}: {len(out)} free parameters but only {n_speeds} measured speed(s); "
                        f"need at least as many speeds as free parameters")
    return out


def parse_bounds(items: Sequence[str], names: Sequence[str]) -> dict[str, tuple[float, float]]:
    """``NAME=LO:HI`` items over the defaults of FIT_PARAMETERS."""
    b = {n: FIT_PARAMETERS[n][0] for n in names}
    for it in items or []:
        nm, sep, rng = it.partition("=")
        nm = ALIASES.get(nm.strip(), nm.strip())
        lo, sep2, hi = rng.partition(":")
        if not sep or not sep2:
            raise UserError(f"--bounds {it!r}: expected NAME=LO:HI, e.g. mu_pp=0.1:0.9")
        if nm not in b:
            raise UserError(f"--bounds {it!r}: {nm!r} is not a fitted parameter ({', '.join(names)})")
        try:
            lo_v, hi_v = float(lo), float(hi)
        except ValueError:
            raise UserError(f"--bounds {it!r}: LO and HI must be numbers") from None
        if not (math.isfinite(lo_v) and math.isfinite(hi_v) and 0 <= lo_v < hi_v):
            raise UserError(f"--bounds {it!r}: need 0 <= LO < HI, finite")
        b[nm] = (lo_v, hi_v)
    return b


# --------------------------------------------------------------------------- Gaussian process
class GP:
    """GP regression on the unit box: Matern-5/2 ARD kernel, constant mean, per-point known noise
    ``noise`` (variance, y units) plus a learned homoscedastic variance; y standardised inside.

    Hyper-parameters (log signal variance, log length scales, log extra noise) maximise the log
    marginal likelihood  -1/2 y^T K^-1 y - sum log diag(L) - n/2 log 2 pi  (L-BFGS-B, restarts).
    """

    def __init__(self, X, y, noise=None, seed: int = 0, restarts: int = 4):
        from scipy.optimize import minimize
        self.X = np.atleast_2d(np.asarray(X, dtype=float))
        y = np.asarray(y, dtype=float)
        self.mu, self.sd = float(np.mean(y)), float(np.std(y)) or 1.0
        self.y = (y - self.mu) / self.sd
        n, d = self.X.shape
        self.known = np.zeros(n) if noise is None else np.asarray(noise, dtype=float) / self.sd ** 2
        rng = np.random.default_rng(seed)
        lo = np.r_[math.log(0.05), np.full(d, math.log(0.05)), math.log(1e-6)]
        hi = np.r_[math.log(20.0), np.full(d, math.log(5.0)), math.log(1.0)]
        best = None
        starts = [np.r_[0.0, np.full(d, math.log(0.3)), math.log(0.01)]]
        starts += [rng.uniform(lo, hi) for _ in range(restarts)]
        for s in starts:
            r = minimize(self._nll, s, method="L-BFGS-B", bounds=list(zip(lo, hi)))
            if best is None or r.fun < best.fun:
                best = r
        self.theta = best.x
        self._factor()

    def _k(self, A, B, theta):
        ls = np.exp(theta[1:-1])
        D = (A[:, None, :] - B[None, :, :]) / ls
        r = np.sqrt(np.sum(D * D, axis=2))
        s5 = math.sqrt(5.0) * r
        return math.exp(theta[0]) * (1.0 + s5 + s5 * s5 / 3.0) * np.exp(-s5)

    def _cov(self, theta):
        K = self._k(self.X, self.X, theta)
        K[np.diag_indices_from(K)] += self.known + math.exp(theta[-1]) + 1e-10
        return K

    def _nll(self, theta):
        try:
            L = np.linalg.cholesky(self._cov(theta))
        except np.linalg.LinAlgError:
            return 1e25
        a = np.linalg.solve(L.T, np.linalg.solve(L, self.y))
        return float(0.5 * self.y @ a + np.sum(np.log(np.diag(L))) + 0.5 * len(self.y) * math.log(2 * math.pi))

    def _factor(self):
        self.L = np.linalg.cholesky(self._cov(self.theta))
        self.alpha = np.linalg.solve(self.L.T, np.linalg.solve(self.L, self.y))

    @property
    def extra_noise_var(self) -> float:
        """Learned run-to-run variance (y units^2) beyond the points' known noise."""
        return math.exp(self.theta[-1]) * self.sd ** 2

    def predict(self, Xs):
        """Mean and variance of the latent function (noise excluded) at Xs (m, d)."""
        Xs = np.atleast_2d(np.asarray(Xs, dtype=float))
        Ks = self._k(Xs, self.X, self.theta)
        m = Ks @ self.alpha
        v = np.linalg.solve(self.L, Ks.T)
        var = np.maximum(math.exp(self.theta[0]) - np.sum(v * v, axis=0), 1e-12)
        return self.mu + self.sd * m, var * self.sd ** 2

    def with_point(self, x, y, noise: float) -> "GP":
        """The posterior with one more observation, hyper-parameters kept (kriging believer)."""
        g = object.__new__(GP)
        g.__dict__.update(self.__dict__)
        g.X = np.vstack([self.X, np.atleast_2d(x)])
        g.y = np.r_[self.y, (float(y) - self.mu) / self.sd]
        g.known = np.r_[self.known, noise / self.sd ** 2]
        g._factor()
        return g


# --------------------------------------------------------------------------- the calibration
@dataclass
class CalibrationResult:
    names: list
    best: dict
    sigma: dict
    covariance: list
    at_bound: dict
    rpm: list
    measured_deg: list
    surrogate_deg: list
    confirmed_deg: list
    confirmed_std_deg: list
    residual_deg: list
    chi2_surrogate: float
    n_evaluations: int
    correlation: list = field(default_factory=list)
    out_dir: str = ""
    files: dict = field(default_factory=dict)


class _Log:
    """OUT/candidates.csv: one row per evaluated candidate, appended and flushed."""

    def __init__(self, path: Path, names, rpm, setup_key: str):
        self.path, self.names, self.rpm = path, list(names), list(rpm)
        self.header = (["index", "kind", "setup", "seed"] + self.names + [f"daor_{r:g}" for r in self.rpm]
                       + [f"std_{r:g}" for r in self.rpm] + [f"n_{r:g}" for r in self.rpm]
                       + [f"steady_{r:g}" for r in self.rpm] + ["ok", "wall_s", "error"])
        self.setup = setup_key
        self.rows = []
        same = False
        if path.is_file():
            with open(path, newline="") as f:
                rd = csv.DictReader(f)
                same = rd.fieldnames == self.header
                if same:
                    self.rows = [r for r in rd if r["setup"] == setup_key and r["ok"] == "True"]
            if not same:  # another calibration's log (other parameters or speeds): keep it aside
                path.replace(path.with_name(f"candidates-{time.strftime('%Y%m%d-%H%M%S')}.csv"))
        if not same:
            path.write_text(",".join(self.header) + "\n")
        self.f = open(path, "a", newline="")
        self.w = csv.writer(self.f)

    @staticmethod
    def key(values: dict, names, seed) -> str:
        return "|".join(f"{float(values[n]):.6g}" for n in names) + f"|{int(seed)}"

    def lookup(self, values: dict, seed: int):
        k = self.key(values, self.names, seed)
        for r in self.rows:
            if self.key({n: float(r[n]) for n in self.names}, self.names, r["seed"]) == k:
                return {"ok": True, "daor": [float(r[f"daor_{s:g}"]) for s in self.rpm],
                        "std": [float(r[f"std_{s:g}"]) for s in self.rpm],
                        "n": [int(float(r[f"n_{s:g}"])) for s in self.rpm],
                        "steady": [r[f"steady_{s:g}"] == "True" for s in self.rpm], "wall_s": float(r["wall_s"]),
                        "resumed": True}
        return None

    def append(self, index: int, kind: str, seed: int, values: dict, res: dict):
        n = len(self.rpm)
        ok = bool(res.get("ok"))
        get = lambda k: res.get(k) if ok else [""] * n  # noqa: E731
        row = ([index, kind, self.setup, int(seed)] + [f"{float(values[k]):.6g}" for k in self.names]
               # full precision (repr round-trips): a resumed fit must see the very numbers the first one did
               + [repr(float(v)) if ok else "" for v in get("daor")] + [repr(float(v)) if ok else "" for v in get("std")]
               + list(get("n")) + list(get("steady")) + [ok, f"{res.get('wall_s', float('nan')):.2f}",
                                                          "" if ok else res.get("error", "")])
        self.w.writerow(row)
        self.f.flush()
        os.fsync(self.f.fileno())

    def close(self):
        self.f.close()


def powder_toml(scenario, values: dict) -> str:
    """[powder] material of ``scenario`` with the fitted values: no particle radius, no wall friction."""
    import tomli_w

    from robomould.master.studies.drum import material_overrides
    # mu_pw is the drum wall's friction: a cell value, not the mould's powder.mu_pw
    sc = scenario.with_values(material_overrides({f"powder.{k}": float(v) for k, v in values.items()
                                                  if k != "mu_pw"}))
    keep = ("density_kg_m3", "youngs_modulus_pa", "poisson_ratio", "restitution", "mu_pp", "rolling_model",
            "rolling_friction", "cohesion_model", "cohesion_energy_density", "limit_force")
    pw = {k: sc.powder.as_dict()[k] for k in keep}
    head = ("# robomould calibrate: powder material fitted to measured DAOR (docs/calibration.md).\n"
            "# Material parameters only: the particle radius and the mould-wall friction (powder.mu_pw) are\n"
            "# not calibrated here and keep their scenario values.  Use: robomould run powder.toml, or copy\n"
            "# this [powder] table into a scenario.\n")
    return head + tomli_w.dumps({"powder": pw})


def _design(names, bounds, n: int, seed: int) -> list[dict]:
    from scipy.stats import qmc
    u = qmc.LatinHypercube(d=len(names), seed=seed).random(n)
    return [_from_unit(row, names, bounds) for row in u]


def _from_unit(u, names, bounds) -> dict:
    # 6 significant digits: the values run are exactly those candidates.csv records (resume)
    return {nm: float(f"{bounds[nm][0] + float(np.clip(u[i], 0, 1)) * (bounds[nm][1] - bounds[nm][0]):.6g}")
            for i, nm in enumerate(names)}


def _to_unit(values: dict, names, bounds) -> np.ndarray:
    return np.array([(values[nm] - bounds[nm][0]) / (bounds[nm][1] - bounds[nm][0]) for nm in names])


class _Surrogate:
    """One GP per speed and the chi2 against the measurement."""

    def __init__(self, X, D, S, N, tau2, meas: Measured, sigma_floor_deg: float, meas_images: int, seed: int,
                 meas_var=None):
        """``meas_var``: the measurement variance per column when given (columns other than DAOR
        in degrees, e.g. a log spread: no degree floor); otherwise from the measured std."""
        self.gps = []
        for s in range(D.shape[1]):
            se2 = np.maximum((S[:, s] ** 2) / np.maximum(N[:, s], 1), tau2[s])
            self.gps.append(GP(X, D[:, s], noise=se2, seed=seed + s))
        self.m = meas.daor_deg
        ms = (meas.daor_std_deg ** 2 / max(meas_images, 1)) if meas.daor_std_deg is not None else \
            np.full(len(self.m), sigma_floor_deg ** 2)
        # measurement variance + the simulator's run-to-run variance (replicates) + what the GP adds
        self.tau2 = np.asarray(tau2, dtype=float)
        ms = np.maximum(ms, sigma_floor_deg ** 2) if meas_var is None else np.asarray(meas_var, dtype=float)
        self.sigma2 = ms + self.tau2 + np.array([g.extra_noise_var for g in self.gps])

    def predict(self, U):
        out = [g.predict(U) for g in self.gps]
        return np.stack([o[0] for o in out], axis=1), np.stack([o[1] for o in out], axis=1)

    def chi2(self, U, kappa: float = 0.0):
        mu, var = self.predict(U)
        return np.sum(((mu - self.m) ** 2 - kappa * var) / self.sigma2, axis=1)


#: confirmation runs at most (the first, then one wherever the optimum moved with the last one)
CONFIRM_ROUNDS = 3


def _correlation(cov) -> list:
    c = np.asarray(cov, dtype=float)
    s = np.sqrt(np.abs(np.diag(c)))
    with np.errstate(invalid="ignore", divide="ignore"):
        r = c / np.outer(s, s)
    return [[float(x) if np.isfinite(x) else float("nan") for x in row] for row in r]


def _minimise(fun, d: int, seed: int, n_sobol: int = 1024, n_polish: int = 3) -> np.ndarray:
    from scipy.optimize import minimize
    from scipy.stats import qmc
    U = qmc.Sobol(d=d, seed=seed).random(n_sobol)
    f = fun(U)
    best_u, best_f = U[int(np.argmin(f))], float(np.min(f))
    for k in np.argsort(f)[:n_polish]:
        r = minimize(lambda u: float(fun(u[None, :])[0]), U[k], method="L-BFGS-B", bounds=[(0, 1)] * d)
        if r.fun < best_f:
            best_u, best_f = r.x, float(r.fun)
    return np.clip(best_u, 0, 1)


def curvature(sur: _Surrogate, u_best, names, bounds, columns=None) -> tuple[np.ndarray, dict]:
    """Gauss-Newton covariance of the surrogate chi2 at its optimum ``u_best``, in parameter units:
    Cov = (J^T W J)^-1, J = d mu_c / d theta (central differences of the GP means, one-sided at a
    bound), W = diag(1 / sigma_c^2) over the columns c (``columns``: a subset, e.g. the fitted
    speeds of a hold-out fit).  Returns (Cov, {name: 1-sigma}); inf where not constrained."""
    d = len(names)
    cols = np.arange(len(sur.gps)) if columns is None else np.asarray(columns)
    J = np.zeros((len(cols), d))
    for j, nm in enumerate(names):
        h = 1e-3
        up, dn = np.array(u_best, dtype=float), np.array(u_best, dtype=float)
        up[j] = min(1.0, up[j] + h)
        dn[j] = max(0.0, dn[j] - h)
        J[:, j] = (sur.predict(up[None, :])[0][0] - sur.predict(dn[None, :])[0][0])[cols] / \
            ((up[j] - dn[j]) * (bounds[nm][1] - bounds[nm][0]))
    H = J.T @ (J / sur.sigma2[cols][:, None])
    try:
        cov = np.linalg.inv(H) if np.linalg.cond(H) < 1e12 else np.full((d, d), np.inf)
    except np.linalg.LinAlgError:
        cov = np.full((d, d), np.inf)
    sigma = {nm: float(math.sqrt(cov[j, j])) if np.isfinite(cov[j, j]) and cov[j, j] >= 0 else float("inf")
             for j, nm in enumerate(names)}
    return cov, sigma


def calibrate(measured: Measured, names: Sequence[str], out_dir, *, base_scenario=None, radius_m: float = 1e-3,
              cell=None, protocol=None, bounds: dict | None = None, n_initial: int | None = None, rounds: int = 3,
              batch: int | None = None, seed: int = 1, scheduler: str | None = None, n_workers: int | None = None,
              client=None, connect_timeout_s: float = 5.0, sigma_floor_deg: float = 0.5,
              measured_images: int = 20, kappa: float = 2.0, replicates: int = 3, threads: int | None = None,
              progress=None) -> CalibrationResult:
    """Fit ``names`` to ``measured`` (see module doc); writes the files into ``out_dir``."""
    from robomould.dem.drum import DrumCell, DrumProtocol
    from robomould.master.studies.drum import candidate_daor, plot_daor_vs_rpm
    from robomould.master.studies.runner import Runner
    from robomould.scenario.provenance import provenance_attrs
    from robomould.scenario.schema import Scenario
    names = parse_fit(names, len(measured.rpm))
    base = base_scenario or Scenario()
    cell = cell or DrumCell()
    protocol = protocol or DrumProtocol()
    bounds = bounds or {n: FIT_PARAMETERS[n][0] for n in names}
    d = len(names)
    n_initial = int(n_initial or max(6, 4 * d + 2))
    if n_initial < 2 or rounds < 0 or replicates < 2:
        raise UserError(f"--initial = {n_initial} (need >= 2), --rounds = {rounds} (need >= 0), --replicates = "
                        f"{replicates} (need >= 2)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rpm = [float(r) for r in measured.rpm]
    cell_d, proto_d = asdict(cell), asdict(protocol)
    base_toml = base.to_toml()
    setup = hashlib.sha256(json.dumps([base_toml, radius_m, cell_d, proto_d, rpm, seed, names],
                                      sort_keys=True, default=str).encode()).hexdigest()[:12]
    log = _Log(out / "candidates.csv", names, rpm, setup)
    say = progress or (lambda msg: None)
    X, D, S, N, evals = [], [], [], [], []
    reps: list = []  # DAOR rows of the replicate runs (same parameters, other seeds)
    runner = None
    try:
        runner = Runner(client=client, scheduler=scheduler, n_workers=n_workers, threads=threads,
                        connect_timeout_s=connect_timeout_s, worker_wait_s=30.0)
        q = int(batch or runner.n_workers)

        def run_batch(cands: list):
            """cands: (values, seed, kind), evaluated in parallel; each logged as it finishes, all
            recorded in the batch's order once it is done (the order results come back in varies
            with the workers: the surrogate must not, or a resumed fit would not repeat this one)."""
            got = {}
            n_sub = 0
            for c, sd, kind in cands:
                i = len(evals) + len(got) + n_sub
                hit = log.lookup(c, sd)
                if hit is not None:
                    got[i] = (kind, c, hit)
                    continue
                runner.submit((i, c, sd, kind), candidate_daor, c, base_toml, radius_m, cell_d, proto_d, rpm, sd,
                              key=f"robomould-drum-{setup}-{kind}-{i}-{sd}")
                n_sub += 1
            for (i, c, sd, kind), res in runner.completed():
                if res.get("ok"):
                    res = dict(res.pop("value"), ok=True, wall_s=res["wall_s"])
                log.append(i, kind, sd, c, res)  # at full precision: a resumed fit reads these very numbers
                got[i] = (kind, c, res)
            for i in sorted(got):
                record(i, *got[i])

        def record(i, kind, c, res):
            evals.append((i, kind, c, res))
            if res.get("ok") and kind == "replicate":
                reps.append(res["daor"])
            if res.get("ok"):
                X.append(_to_unit(c, names, bounds))
                D.append(res["daor"])
                S.append(res["std"])
                N.append(res["n"])
                say(f"candidate {i} ({kind}): " + ", ".join(f"{k}={v:.4g}" for k, v in c.items())
                    + " -> DAOR " + ", ".join(f"{x:.2f}" for x in res["daor"]) + " deg"
                    + (" (from candidates.csv)" if res.get("resumed") else ""))
            else:
                say(f"candidate {i} ({kind}) FAILED: {res.get('error')}")

        design = _design(names, bounds, n_initial, seed)
        # the first design point is also run with other seeds: the simulator's run-to-run scatter
        run_batch([(c, seed, "design") for c in design]
                  + [(design[0], seed + k, "replicate") for k in range(1, replicates)])
        first = next((r for i, kd, c, r in evals if c is design[0] and kd == "design" and r.get("ok")), None)
        rows_rep = reps + ([first["daor"]] if first is not None else [])
        tau2 = (np.var(np.array(rows_rep), axis=0, ddof=1) if len(rows_rep) >= 2
                else np.full(len(rpm), sigma_floor_deg ** 2))

        def surrogate():
            return _Surrogate(np.array(X), np.array(D), np.array(S), np.array(N), tau2, measured, sigma_floor_deg,
                              measured_images, seed)
        for rnd in range(rounds):
            if len(X) < 2:
                break
            sur = surrogate()
            picks = []
            for b in range(q):
                u = _minimise(lambda U: sur.chi2(U, kappa), d, seed + 100 * rnd + b)
                picks.append(_from_unit(u, names, bounds))
                mu, _ = sur.predict(u[None, :])
                sur.gps = [g.with_point(u, mu[0, s], 0.0) for s, g in enumerate(sur.gps)]
            run_batch([(c, seed, f"round{rnd + 1}") for c in picks])
        if len(X) < 2:
            errs = "; ".join(str(r.get("error")) for *_, r in evals if not r.get("ok"))[:500]
            raise UserError(f"calibration: only {len(X)} candidate run(s) succeeded; {errs}")
        # confirmation run of the simulator at the optimum: the residual per speed.  The run joins
        # the data and the optimum is sought again; where it moves by more than its own 1-sigma
        # (at least 2 % of the range) the first optimum lay in a gap of the design, where a GP mean
        # reverts towards its constant mean, and the new one is confirmed (at most CONFIRM_ROUNDS runs)
        sur = surrogate()
        u_best = _minimise(lambda U: sur.chi2(U, 0.0), d, seed + 7)
        for attempt in range(CONFIRM_ROUNDS):
            best = _from_unit(u_best, names, bounds)
            n_before = len(evals)
            run_batch([(best, seed, "confirm")])
            conf = evals[-1][3] if len(evals) > n_before else {"ok": False}
            if not conf.get("ok"):
                break
            sur = surrogate()
            u_next = _minimise(lambda U: sur.chi2(U, 0.0), d, seed + 7)
            _, sig_next = curvature(sur, u_next, names, bounds)
            tol = np.array([max(0.02, sig_next[nm] / (bounds[nm][1] - bounds[nm][0])) for nm in names])
            if attempt == CONFIRM_ROUNDS - 1 or np.all(np.abs(u_next - u_best) <= tol):
                break
            say(f"the optimum moved from {', '.join(f'{v:.4g}' for v in best.values())} to "
                f"{', '.join(f'{v:.4g}' for v in _from_unit(u_next, names, bounds).values())} with the confirmation "
                "run: confirming there")
            u_best = u_next
        mu_best, _ = sur.predict(u_best[None, :])
        cov, sigma = curvature(sur, u_best, names, bounds)
        at_bound = {nm: bool(u_best[j] < 1e-3 or u_best[j] > 1 - 1e-3) for j, nm in enumerate(names)}
        conf_d = conf["daor"] if conf.get("ok") else [float("nan")] * len(rpm)
        conf_s = conf["std"] if conf.get("ok") else [float("nan")] * len(rpm)
    finally:
        log.close()
        if runner is not None:
            runner.close()

    res = CalibrationResult(
        names=list(names), best={k: float(v) for k, v in best.items()}, sigma=sigma,
        covariance=[[float(x) for x in row] for row in cov], at_bound=at_bound, rpm=rpm,
        measured_deg=[float(x) for x in measured.daor_deg], surrogate_deg=[float(x) for x in mu_best[0]],
        confirmed_deg=[float(x) for x in conf_d], confirmed_std_deg=[float(x) for x in conf_s],
        residual_deg=[float(a - b) for a, b in zip(conf_d, measured.daor_deg)],
        chi2_surrogate=float(sur.chi2(u_best[None, :])[0]), n_evaluations=len(evals), out_dir=str(out),
        correlation=_correlation(cov))
    (out / "powder.toml").write_text(powder_toml(base, {k: v for k, v in res.best.items()}))
    plot_daor_vs_rpm(out / "calibration.png", rpm, measured.daor_deg, measured.daor_std_deg, label="measured",
                     other=(rpm, conf_d, conf_s, "simulated at the fit"),
                     title="measured vs fitted DAOR: " + ", ".join(f"{k} = {v:.3g}" for k, v in res.best.items()))
    res.files = {"powder_toml": str(out / "powder.toml"), "calibration_json": str(out / "calibration.json"),
                 "candidates_csv": str(out / "candidates.csv"), "plot": str(out / "calibration.png")}
    info = dict(asdict(res), bounds={k: list(v) for k, v in bounds.items()}, cell=cell_d, protocol=proto_d,
                radius_m=radius_m, seed=seed, measured_file=measured.source, setup=setup,
                uncertainty="1-sigma from the Gauss-Newton curvature of the GP-mean chi2 at the optimum "
                            "(Cov = (J^T W J)^-1); inf = not constrained by the data",
                sigma2_deg2=[float(x) for x in sur.sigma2],
                run_to_run_std_deg=[float(math.sqrt(t)) for t in tau2], replicates=int(replicates),
                gp_extra_noise_deg=[math.sqrt(g.extra_noise_var) for g in sur.gps],
                provenance=provenance_attrs(base_toml))
    tmp = out / "calibration.json.tmp"
    tmp.write_text(json.dumps(info, indent=2, default=str) + "\n")
    tmp.replace(out / "calibration.json")
    return res
