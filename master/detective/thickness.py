"""robomould diagnose thickness: a part's wall-thickness scan against a run -- where they differ, what
the run has wrong, the fit improved (docs/detective.md, section Thickness).

Stages (each a function below; ``diagnose_thickness`` chains them):

1. **Inputs.** SCAN ``axial_m,angle_deg,thickness_mm`` (mm absolute; any points on the cylindrical part,
   read strictly by compare.load_measured) and RUN_DIR (compare.load_run: thickness.csv; results.h5 for
   the mesh, the wall-contact map and the thermal model's contact fractions).
2. **Registration** as ``robomould compare``: the scan's angle a lies at offset + a (or offset - a,
   mirror) in M.  A mark is only placed to a few degrees, so every model (the nominal one included)
   is fitted with a registration nuisance delta in [-window, window] (default 10 deg) about the given
   offset; compare's free best alignment over the whole circle is reported beside it and never applied:
   a free offset would hide a swap of thick and thin sides.
3. **Noise** from the scan itself: local roughness of the residual r = scan - run (each point against
   a plane fitted to its k = 8 nearest neighbours on the unwrapped cylinder, scaled by the plane's
   leverage; the RMS), so unknown instrument noise needs no input; readings beyond OUTLIER_Z robust
   sigmas of that plane (MAD) are screened out first, one at a time, at most OUTLIER_MAX_SHARE of the
   points (reported in ``located.outliers``); the simulator's own scatter from
   replicate runs of other seeds where given (``replicate``: one run folder or several; per smooth
   mode, the variance over the nominal and replicate runs, R = replicates degrees of freedom).
4. **Detect**: the residual's energy in smooth modes (angle harmonics 0..3 x axial Legendre 0..2 over
   the scan's extent, rank-truncated for a partial scan) against its null distribution (noise and
   scatter per mode, the noise estimate's own spread), false-alarm rate ALPHA.
5. **Locate**: axial stations, angle sectors, the thick side of the residual (first harmonic), ends vs
   middle, and the region (axial band x angle arc) around its extreme.
6. **Explain**: each candidate variant (thickness_candidates.py) evaluated at a small design of values,
   a cubic interpolating surrogate per scan point, the value and delta that minimise the squared
   misfit (thermal variants: the fitted value is evaluated exactly, added to the design and the fit
   repeated, up to REFINE_ROUNDS times); a 95 % CI from the surrogate's Jacobian A (value and delta):
   cov = M^-1 A^T Sigma A M^-1, M = A^T A, Sigma = the larger of the point noise and the misfit
   variance on the diagonal plus, with replicates, the simulator's smooth scatter B diag(c) B^T (c
   per mode: twice the run-to-run variance -- the part is one realisation of the flow, the run it is
   compared with another), with Student's t on the Satterthwaite degrees of freedom of that sum
   (each mode's variance known to R degrees of freedom: one replicate gives wide intervals, honestly);
   the surrogate's own error (the fit's shift under a piecewise-linear interpolant) is added in
   quadrature; the named in-model candidate's design is then made twice as dense (its midpoints) and
   refitted; where the residual after the first finding still exceeds the noise, each other exact
   candidate is fitted with the first in place and the pair refitted in turn (a second finding);
   hold-out: alternate axial stations (alternate 30 deg sectors for a one-station
   scan) fitted on one half, RMS on the other before/after.  Candidates whose misfits differ by less
   than the chi^2_1 95 % quantile (in noise units) are indistinguishable, with the measurement that
   separates them.
7. **Show**: verdict.json (verdict.schema.json, kind thickness), report.md, improved.toml (the run's
   scenario with the fitted keys), residual maps.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robomould.master.analysis.compare import SimulatedRun, best_alignment, load_measured, load_run, to_mould_angle
from robomould.master.detective.thickness_candidates import THICKNESS_CANDIDATES, Forward, Param1
from robomould.master.detective.verdict import VerdictView
from robomould.scenario.errors import UserError
from robomould.scenario.schema import Scenario
from robomould.scenario.thickness import KernelMap, Points

__all__ = ["ThicknessRun", "load_thickness_run", "read_scan", "Sampler", "roughness_sigma", "smooth_basis",
           "detect", "chaos_modes", "design_check", "locate", "fit_variant", "diagnose_thickness", "ALPHA",
           "screen_outliers", "local_residuals", "interpolation_half",
           "SEPARATE_THICKNESS"]

ALPHA = 0.05               # false-alarm rate of the detection
CHI2_1_95 = 3.841          # chi^2 with 1 dof, 95 %: two candidates closer than this are indistinguishable
MIN_POINTS = 12
REFINE_ROUNDS = 2          # thermal variants: fitted values added to the design and refitted
JOINT_ROUNDS = 2           # two findings at once: their values refitted in turn, each with the other in place
OUTLIER_Z = 5.0            # a reading beyond this many robust sigmas of its neighbours' plane is screened out
OUTLIER_MAX_SHARE = 0.05   # ... at most this share of the scan's points

#: the measurement that separates two candidates that fit a scan equally (the pair, sorted)
SEPARATE_THICKNESS = {
    ("heater_zone", "tack_temperature"): "a PIAT (internal air temperature) trace of the cycle: a zone's power "
                                         "moves the air curve, the tack temperature only where deposition starts",
    ("heater_zone", "mould_wall"): "wall temperatures of the zone (thermocouple or IR) during heating: a thinner "
                                   "wall heats faster with the same power, a zone error changes the power",
    ("mould_wall", "tack_temperature"): "an ultrasonic wall-thickness check of the bare mould over the region",
    ("rocking_angle", "roll_speed"): "a second part made with another motion (the rocking angle moves the "
                                     "thick band axially, the roll speed the circumference)",
    ("motion_timing", "roll_speed"): "a part made with another roll speed at the same turns per half-rock",
    **{tuple(sorted(("gauge_scale", o))): "the gauge on a reference block of the part's HDPE of known thickness "
                                           "(or a cut-out of known area weighed against the shot weight)"
       for o in ("heater_zone", "tack_temperature", "mould_wall", "motion_timing", "rocking_angle", "roll_speed",
                 "powder_friction")},
}


def _sep(a: str, b: str) -> str:
    key = tuple(sorted((a, b)))
    return SEPARATE_THICKNESS.get(key, "a scan of the other side of the part, or a second part made with "
                                       "another motion")


# ------------------------------------------------------------------------------ inputs
@dataclass(frozen=True, eq=False)
class ThicknessRun:
    """A run folder's wall: scenario, mesh (frame M), per-face impulse, contact fraction (thermal),
    and whether the basis is absolute (the run has the thermal model's thickness_mm)."""

    path: Path
    sc: Scenario
    sim: SimulatedRun
    vertices: np.ndarray
    faces: np.ndarray
    area: np.ndarray
    impulse: np.ndarray
    phi: np.ndarray | None

    @property
    def absolute(self) -> bool:
        return self.sim.grid_mm is not None and self.phi is not None


def load_thickness_run(run_dir) -> ThicknessRun:
    """RUN_DIR's thickness tables (compare.load_run: a folder without thickness.csv is refused) and
    its results.h5 wall-contact map and thermal contact fractions."""
    import h5py
    sim = load_run(run_dir)
    d = Path(run_dir)
    h5 = d / "results.h5"
    if not h5.is_file():
        raise UserError(f"run folder {str(d)!r} has no results.h5 (the mesh and wall-contact map the candidates "
                        "re-evaluate)")
    try:
        with h5py.File(h5, "r") as f:
            if "wall_contact/faces" not in f:
                raise UserError(f"{h5}: no wall_contact group (is the run finished?)")
            v = f["wall_contact/vertices"][()]
            fa = f["wall_contact/faces"][()]
            area = f["wall_contact/face_area"][()]
            imp = f["wall_contact/face_impulse"][()]
            phi = f["thermal/contact_fraction"][()] if "thermal/contact_fraction" in f else None
    except OSError as e:
        raise UserError(f"{h5}: cannot be read as HDF5 ({e})") from None
    from robomould.master.analysis.compare import _scenario_of
    sc = _scenario_of(d)[0]
    return ThicknessRun(d, sc, sim, v, fa, area, imp, phi)


def read_scan(path, run: ThicknessRun) -> tuple[Points, np.ndarray]:
    """The scan's points (part frame: angle from the mark) and thicknesses [mm]; at least MIN_POINTS
    points on >= 3 distinct angles, all on the cylindrical part."""
    pts, mm = load_measured(path, run.sim.length_m)
    if len(pts) < MIN_POINTS:
        raise UserError(f"{path}: {len(pts)} points; a diagnosis needs at least {MIN_POINTS}")
    if np.unique(np.round(np.mod(pts.angle_deg, 360.0), 3)).size < 3:
        raise UserError(f"{path}: the points cover fewer than 3 distinct angles")
    return pts, np.asarray(mm, float)


# ------------------------------------------------------------------------------ sampling
class Sampler:
    """Face maps -> values at the scan points for each registration offset of a grid delta_k in
    [-window, window] (step ``step_deg``): kernel averages (scenario/thickness.KernelMap, the run's
    own operator) in mm (absolute), or normalised by their mean over the points (relative)."""

    def __init__(self, run: ThicknessRun, pts: Points, offset_deg: float, mirror: bool, window_deg: float,
                 step_deg: float = 1.0):
        n = max(1, int(round(window_deg / step_deg)))
        self.deltas = np.linspace(-window_deg, window_deg, 2 * n + 1) if window_deg > 0 else np.zeros(1)
        self.pts = pts
        self.absolute = run.absolute
        self.ops = []
        for d in self.deltas:
            ang = to_mould_angle(pts.angle_deg, offset_deg + (-d if mirror else d), mirror)
            self.ops.append(KernelMap((run.vertices, run.faces), Points(pts.axial_m, ang).wall_positions(
                run.sim.radius_m)))
        self.area = run.area

    def __call__(self, per_area: np.ndarray) -> np.ndarray:
        """(K offsets, n points)."""
        out = np.array([op.apply(np.asarray(per_area, float) * op.area) for op in self.ops])
        if self.absolute:
            return 1e3 * out
        return out / out.mean(axis=1, keepdims=True)


# ------------------------------------------------------------------------------ noise
def _surface_xy(pts: Points, radius_m: float) -> np.ndarray:
    return np.column_stack([pts.axial_m, np.radians(pts.angle_deg) * radius_m])


def roughness_sigma(pts: Points, values, radius_m: float, k: int = 8) -> float:
    """Point noise sigma from local roughness: each value against the plane fitted to its ``k``
    nearest neighbours (chordal distance on the cylinder), e / sqrt(1 + leverage) has variance
    sigma^2 for independent noise; sigma^2 = their mean square (a noise that grows with the
    thickness counts at its mean level, as the smooth modes see it).  A smooth field leaves only its
    curvature over a neighbourhood (conservative: it raises sigma)."""
    return float(np.sqrt(np.mean(local_residuals(pts, values, radius_m, k) ** 2)))


def screen_outliers(pts: Points, values, radius_m: float, z: float = OUTLIER_Z,
                    max_share: float = OUTLIER_MAX_SHARE, k: int = 8) -> np.ndarray:
    """Readings unlike their neighbours (a gauge that lost coupling, a typing slip): boolean mask of
    the points whose local residual (:func:`local_residuals`) exceeds ``z`` robust sigmas (1.4826 x
    the median absolute residual), taken one at a time, the worst first, each removal followed by a
    new pass (an outlier inflates its neighbours' residuals too); at most ``max_share`` of the points
    -- beyond that the noise is heavy-tailed, not a few bad readings, and nothing more is removed.
    ``z`` = 0: no screening."""
    y = np.asarray(values, float)
    out = np.zeros(y.size, bool)
    if not z:
        return out
    cap = int(max_share * y.size)
    while out.sum() < cap:
        keep = np.flatnonzero(~out)
        e = local_residuals(Points(pts.axial_m[keep], pts.angle_deg[keep]), y[keep], radius_m, k)
        sig = 1.4826 * float(np.median(np.abs(e)))
        i = int(np.argmax(np.abs(e)))
        if not (sig > 0 and abs(e[i]) > z * sig):
            break
        out[keep[i]] = True
    return out


def local_residuals(pts: Points, values, radius_m: float, k: int = 8) -> np.ndarray:
    """Each value against the plane fitted to its ``k`` nearest neighbours, scaled by
    1 / sqrt(1 + leverage) (variance sigma^2 for independent noise of sigma): (n,)."""
    from scipy.spatial import cKDTree
    y = np.asarray(values, float)
    n = y.size
    k = min(k, n - 1)
    xyz = pts.wall_positions(radius_m)
    _, idx = cKDTree(xyz).query(xyz, k + 1)
    th = np.radians(pts.angle_deg)
    e = np.empty(n)
    for i in range(n):       # once per scan point (hundreds), not per step
        nb = idx[i, 1:]
        dz = pts.axial_m[nb] - pts.axial_m[i]
        ds = radius_m * ((th[nb] - th[i] + np.pi) % (2 * np.pi) - np.pi)
        X = np.column_stack([np.ones(k), dz, ds])
        G = X.T @ X
        if np.linalg.cond(G) > 1e10:   # neighbours on a line: fit along it only
            X = np.column_stack([np.ones(k), dz + ds])
            G = X.T @ X
        beta = np.linalg.solve(G, X.T @ y[nb])
        lev = np.linalg.solve(G, np.eye(G.shape[0])[0])[0]
        e[i] = (y[i] - beta[0]) / np.sqrt(1.0 + lev)
    return e


def smooth_basis(pts_m: Points) -> np.ndarray:
    """(n, K) orthonormal columns spanning angle harmonics 0..3 x axial Legendre 0..2 (degrees below
    the number of distinct stations) over the scan's extent, rank-truncated (a partial scan)."""
    th = np.radians(pts_m.angle_deg)
    z = pts_m.axial_m
    zs = np.unique(np.round(z, 4))
    span = np.ptp(z)
    u = (z - z.mean()) / (0.5 * span) if span > 0 else np.zeros_like(z)
    leg = [np.ones_like(u), u, 0.5 * (3 * u ** 2 - 1)][:max(1, min(3, zs.size))]
    ang = [np.ones_like(th)] + [f(m * th) for m in (1, 2, 3) for f in (np.cos, np.sin)]
    B = np.column_stack([a * p for a in ang for p in leg])
    U, s, _ = np.linalg.svd(B, full_matrices=False)
    return U[:, s > 1e-6 * s[0]]


def detect(r: np.ndarray, B: np.ndarray, sigma: float, n_eff_sigma: float, scatter: np.ndarray | None = None,
           alpha: float = ALPHA, seed: int = 0, scatter_dof: int | None = None) -> tuple[bool, float, float]:
    """Smooth-mode energy, studentised by the variance each mode is expected to carry: T = sum_k
    (B^T r)_k^2 / (sigma^2 + c_k) (c_k, ``scatter``: the variance the simulator's scatter puts on
    the residual's mode k, from replicates, :func:`chaos_modes`; None or 0: unknown), against its null
    by parametric bootstrap -- each draw a fresh residual (sigma^2 + c_k) chi^2_1 per mode over fresh
    estimates of both, sigma^2 chi^2_nu / nu (nu = n_eff_sigma) and c_k chi^2_R / R (R =
    ``scatter_dof``, the replicates) -- so the estimates' own spread is in the null.  Without
    replicates T = |B^T r|^2 / sigma^2 over chi^2_K / (chi^2_nu / nu).  Returns (mismatch, p-value, T)."""
    K = B.shape[1]
    c_k = np.zeros(K) if scatter is None else np.asarray(scatter, dtype=float)
    R = int(scatter_dof) if scatter_dof else None
    cr = B.T @ r
    T = float(np.sum(cr ** 2 / (sigma ** 2 + c_k)))
    rng = np.random.default_rng(seed)
    N = 20000
    coef2 = (sigma ** 2 + c_k)[None] * rng.chisquare(1, (N, K))
    s2 = sigma ** 2 * rng.chisquare(n_eff_sigma, N)[:, None] / n_eff_sigma
    chat = c_k[None] * (rng.chisquare(R, (N, K)) / R if R else 1.0)
    draws = (coef2 / (s2 + chat)).sum(axis=1)
    p = float((np.sum(draws >= T) + 1) / (draws.size + 1))
    return bool(p < alpha), p, T


def chaos_modes(maps: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, float, int]:
    """The simulator's scatter from runs of one scenario on different seeds (``maps``: (R + 1, n), the
    nominal run first) as it reaches a residual scan - run: per smooth mode k, c_k = 2 s_k^2 (s_k^2
    the run-to-run variance of the mode's coefficient, ddof 1: the part and the run are two
    independent realisations), and the same for the rest (the rough part, a mean over the points).
    Returns (c (K,), rough variance, R degrees of freedom)."""
    maps = np.asarray(maps, dtype=float)
    if maps.ndim != 2 or maps.shape[0] < 2:
        raise ValueError("chaos_modes needs the nominal run and at least one replicate")
    coef = maps @ B                                    # (R + 1, K)
    rough = maps - coef @ B.T
    c = 2.0 * coef.var(axis=0, ddof=1)
    rough_var = 2.0 * float(rough.var(axis=0, ddof=1).mean())
    return c, rough_var, int(maps.shape[0] - 1)


# ------------------------------------------------------------------------------ locate
def _stations(z: np.ndarray, max_bins: int = 10) -> np.ndarray:
    """Station index per point: distinct axial positions (to 1 mm), binned into at most ``max_bins``
    equal bands when a scan has more (scattered points)."""
    zr = np.round(z, 3)
    u = np.unique(zr)
    if u.size <= max_bins:
        return np.searchsorted(u, zr)
    edges = np.linspace(z.min(), z.max(), max_bins + 1)
    return np.clip(np.searchsorted(edges, z, side="right") - 1, 0, max_bins - 1)


def locate(pts_m: Points, r: np.ndarray, smooth: np.ndarray, length_m: float, unit: str) -> dict:
    """Where the residual r (scan - run, at the scan points in M) lives: per station, per 30 deg sector,
    its first-harmonic thick side, ends vs middle, and the region around its extreme."""
    z, a = pts_m.axial_m, np.mod(pts_m.angle_deg, 360.0)
    st = _stations(z)
    zs = np.array([z[st == i].mean() for i in range(st.max() + 1)])
    st_mean = np.array([r[st == i].mean() for i in range(zs.size)])
    st_rms = np.array([np.sqrt(np.mean(r[st == i] ** 2)) for i in range(zs.size)])
    sec = (a // 30).astype(int)
    sectors = [{"from_deg": 30 * s, "to_deg": 30 * s + 30, "mean": float(r[sec == s].mean()), "points": int((sec == s).sum())}
               for s in range(12) if np.any(sec == s)]
    th = np.radians(a)
    A = np.column_stack([np.ones_like(th), np.cos(th), np.sin(th)])
    c0, c1, s1 = np.linalg.lstsq(A, r, rcond=None)[0]
    side = float(np.mod(np.degrees(np.arctan2(s1, c1)), 360.0))
    amp = float(np.hypot(c1, s1))
    half = 0.5 * length_m
    ends = np.abs(z) > 0.5 * half
    ends_mean = float(r[ends].mean()) if ends.any() else None
    mid_mean = float(r[~ends].mean()) if (~ends).any() else None
    # the region: the box around the smooth residual's extreme that keeps >= half of it
    i0 = int(np.argmax(np.abs(smooth)))
    sgn = np.sign(smooth[i0]) or 1.0
    sm_st = np.array([(sgn * smooth[st == i]).mean() for i in range(zs.size)])
    k0 = int(st[i0])
    lo = hi = k0
    while lo > 0 and sm_st[lo - 1] >= 0.5 * sm_st[k0]:
        lo -= 1
    while hi < zs.size - 1 and sm_st[hi + 1] >= 0.5 * sm_st[k0]:
        hi += 1
    z0 = -half - 1.0 if lo == 0 else 0.5 * (zs[lo - 1] + zs[lo])      # an end station: its dome too
    z1 = half + 1.0 if hi == zs.size - 1 else 0.5 * (zs[hi] + zs[hi + 1])
    band = (st >= lo) & (st <= hi)
    arc = _arc(a[band], sgn * smooth[band], a[i0])
    peak = float(smooth[i0])
    side_words = (f"thicker than the run around {side:.0f} deg and thinner around {(side + 180) % 360:.0f} deg "
                  f"(first harmonic {amp:.3g} {unit})")
    ax_words = f"strongest at axial {z[i0]:+.3f} m, angle {a[i0]:.0f} deg (smooth residual {peak:+.3g} {unit})"
    em = ("" if ends_mean is None or mid_mean is None else
          f"; outer half of the cylinder {ends_mean:+.3g} {unit}, middle {mid_mean:+.3g} {unit}")
    words = (f"scan - run {c0:+.3g} {unit} on average, {side_words}; {ax_words}{em}; region axial "
             f"[{max(z0, -half):+.3f}, {min(z1, half):+.3f}] m{' (with its dome)' if lo == 0 or hi == zs.size - 1 else ''}, "
             + ("all the way round" if arc is None else f"angles {arc[0]:.0f}..{arc[1]:.0f} deg"))
    return {"words": words, "unit": unit, "mean_residual": float(c0), "thick_side_deg": side,
            "first_harmonic_amplitude": amp,
            "stations": [{"axial_m": float(zz), "mean": float(m), "rms": float(s)}
                         for zz, m, s in zip(zs, st_mean, st_rms)],
            "sectors_M": sectors, "ends_mean": ends_mean, "middle_mean": mid_mean,
            "peak": {"axial_m": float(z[i0]), "angle_deg": float(a[i0]), "smooth_residual": peak},
            "region": {"axial_m": [float(z0), float(z1)], "angle_deg": None if arc is None else [float(x) for x in arc]}}


def _arc(a: np.ndarray, s: np.ndarray, a_peak: float):
    """The contiguous arc (30 deg sectors) around ``a_peak`` whose sector means of s keep >= half of the
    peak sector's; None when it covers (nearly) all the way round or the sectors are too few."""
    sec = (a // 30).astype(int) % 12
    have = np.array([np.any(sec == k) for k in range(12)])
    if have.sum() < 3:
        return None
    m = np.array([s[sec == k].mean() if have[k] else -np.inf for k in range(12)])
    k0 = int(a_peak // 30) % 12
    lo = hi = 0
    while lo < 11 and m[(k0 - lo - 1) % 12] >= 0.5 * m[k0]:
        lo += 1
    while hi < 11 - lo and m[(k0 + hi + 1) % 12] >= 0.5 * m[k0]:
        hi += 1
    if lo + hi + 1 >= 10:
        return None
    return (30.0 * (k0 - lo)) % 360.0, (30.0 * (k0 + hi + 1)) % 360.0 or 360.0


# ------------------------------------------------------------------------------ fit
@dataclass
class VariantFit:
    """One candidate variant fitted to the scan: value, delta [deg], CI, misfits, hold-out RMS."""

    param: Param1
    design: np.ndarray
    value: float
    delta_deg: float
    half95: float
    ssr: float
    rms: float
    at_bound: bool
    holdout_before: float = float("nan")
    holdout_after: float = float("nan")
    fit_before: float = float("nan")
    fit_after: float = float("nan")
    confirmed_rms: float | None = None
    extra: dict = field(default_factory=dict)

    @property
    def resolved(self) -> bool:
        """False where the re-simulated design does not resolve the key (:func:`design_check`): the
        value is then no estimate."""
        return self.extra.get("design_check", {}).get("resolved", True)


class Surrogate:
    """The sampled maps Y (m design values, K offsets, n points) as a function of the value: a
    natural cubic spline through them (``kind="cubic"``: exact maps, the thermal designs), piecewise
    linear (``"linear"``, the other reasonable interpolant :func:`interpolation_half` compares with),
    or per point the least-squares quadratic in the value (``"smooth"``: re-simulated maps of four
    values or more, which scatter run to run -- an interpolant through them follows the scatter: the
    tiny scenario's densified designs fitted friction at 0.510 and 0.700 for 0.559 and 0.618 with
    the cubic, 0.559 and 0.625 with the quadratic)."""

    def __init__(self, design: np.ndarray, Y: np.ndarray, kind: str = "cubic"):
        from scipy.interpolate import CubicSpline, PchipInterpolator, make_interp_spline
        self.design, self.Y = design, Y
        self.c = None
        if kind == "smooth" and design.size >= 4:
            self.shape = Y.shape[1:]
            self.c = np.polyfit(design, Y.reshape(design.size, -1), 2)     # (3, K n): v^2, v, 1
        elif kind == "linear":
            self.f = make_interp_spline(design, Y, k=1, axis=0)
        else:
            self.f = (CubicSpline(design, Y, axis=0, bc_type="natural") if design.size >= 3
                      else PchipInterpolator(design, Y, axis=0))

    def __call__(self, v):
        if self.c is None:
            return self.f(v)
        v = np.asarray(v, float)
        out = np.multiply.outer(v * v, self.c[0]) + np.multiply.outer(v, self.c[1]) + self.c[2]
        return out.reshape(v.shape + self.shape)

    def deriv(self, v):
        if self.c is None:
            return self.f.derivative()(v)
        v = np.asarray(v, float)
        return (np.multiply.outer(2.0 * v, self.c[0]) + self.c[1]).reshape(v.shape + self.shape)


def _best(s: Surrogate, y: np.ndarray, mask: np.ndarray, lo: float, hi: float, n_grid: int = 241):
    """Minimise sum over ``mask`` of (y - s(v, delta))^2 over v in [lo, hi] x the delta grid
    (grid, then a parabola in v and in delta); returns (v, k_float, ssr)."""
    vg = np.linspace(lo, hi, n_grid)
    pred = s(vg)[:, :, mask]                          # (G, K, n)
    ssr = ((pred - y[mask]) ** 2).sum(axis=2)           # (G, K)
    g, k = np.unravel_index(int(np.argmin(ssr)), ssr.shape)
    v = vg[g]
    if 0 < g < n_grid - 1:
        a, b, c = ssr[g - 1, k], ssr[g, k], ssr[g + 1, k]
        den = a - 2 * b + c
        if den > 0:
            v = vg[g] + 0.5 * (a - c) / den * (vg[1] - vg[0])
    kf = _refine(ssr[g], k)
    pred = _at(s, v, kf)[mask]
    return float(v), kf, float(((pred - y[mask]) ** 2).sum()), g in (0, n_grid - 1)


def _at(s: Surrogate, v: float, kf: float) -> np.ndarray:
    """Surrogate prediction (n,) at value v and fractional offset index kf (linear between offsets)."""
    return _interp_k(s(v), kf)


def _refine(ssr: np.ndarray, k: int) -> float:
    """Fractional index of a minimum: the parabola through the grid minimum and its neighbours."""
    if 0 < k < ssr.size - 1:
        a, b, c = ssr[k - 1], ssr[k], ssr[k + 1]
        den = a - 2 * b + c
        if den > 0:
            return k + 0.5 * (a - c) / den
    return float(k)


def _interp_k(Yk: np.ndarray, kf: float) -> np.ndarray:
    """Maps (K, n) at a fractional offset index (linear between neighbouring offsets)."""
    k0 = int(np.clip(np.floor(kf), 0, Yk.shape[0] - 1))
    k1 = min(k0 + 1, Yk.shape[0] - 1)
    w = kf - k0
    return (1 - w) * Yk[k0] + w * Yk[k1]


def _nominal_fit(Y0: np.ndarray, y: np.ndarray, mask: np.ndarray):
    """The nominal map (K, n) with only the registration nuisance: (fractional k, ssr, prediction)."""
    ssr = ((Y0[:, mask] - y[mask]) ** 2).sum(axis=1)
    kf = _refine(ssr, int(np.argmin(ssr)))
    pred = _interp_k(Y0, kf)
    return kf, float(((pred[mask] - y[mask]) ** 2).sum()), pred


def fit_variant(param: Param1, design: np.ndarray, Y: np.ndarray, y: np.ndarray, s2: float, deltas: np.ndarray,
                fit_mask: np.ndarray, hold_mask: np.ndarray, Y0: np.ndarray, chaos=None) -> VariantFit:
    """Fit ``param`` on all points (value, CI) and on the fit half (hold-out RMS before/after).

    ``s2``: the per-point noise variance; ``chaos``: None, or (B, c, rough, R) -- the smooth basis,
    the simulator scatter's variance per mode and on the rough rest, its degrees of freedom
    (:func:`chaos_modes`) -- for the CI's sandwich covariance (module doc, stage 6)."""
    s = Surrogate(design, Y, kind="smooth" if getattr(param, "dem", False) else "cubic")
    allm = np.ones(y.size, bool)
    v, kf, ssr, at_bound = _best(s, y, allm, param.lo, param.hi)
    step = deltas[1] - deltas[0] if deltas.size > 1 else 1.0
    jv = np.asarray(s.deriv(v))
    k0 = int(np.clip(round(kf), 0, deltas.size - 1))
    Jv = jv[k0]
    if deltas.size > 1:
        Yv = s(v)
        kk = np.clip([k0 - 1, k0 + 1], 0, deltas.size - 1)
        Jd = (Yv[kk[1]] - Yv[kk[0]]) / ((kk[1] - kk[0]) * step)
        A = np.column_stack([Jv, Jd])
    else:
        A = Jv[:, None]
    n = y.size
    half_stat = _half95(A, s2, ssr, n, chaos)
    half_interp = interpolation_half(s, design, Y, y, param, v, k0, chaos)
    half = float(np.hypot(half_stat, half_interp))
    delta = float(np.interp(kf, np.arange(deltas.size), deltas))
    out = VariantFit(param, design, v, delta, half, ssr, float(np.sqrt(ssr / n)), bool(at_bound))
    out.extra.update(half95_statistical=float(half_stat), half95_interpolation=float(half_interp), jacobian=A)
    # hold-out: fitted on one half of the stations, judged on the other
    vf, kff, _, _ = _best(s, y, fit_mask, param.lo, param.hi)
    _, _, before = _nominal_fit(Y0, y, fit_mask)
    after = _at(s, vf, kff)
    rms = lambda e, m: float(np.sqrt(np.mean(e[m] ** 2)))  # noqa: E731
    out.holdout_before = rms(y - before, hold_mask)
    out.holdout_after = rms(y - after, hold_mask)
    out.fit_before = rms(y - before, fit_mask)
    out.fit_after = rms(y - after, fit_mask)
    return out


def interpolation_half(s: Surrogate, design: np.ndarray, Y: np.ndarray, y: np.ndarray, param: Param1,
                       v: float, k: int, chaos=None) -> float:
    """The surrogate's own error in the fitted value: how far the fit moves when the design maps are
    interpolated piecewise linearly instead of by the cubic spline.  Both pass through every design
    map; between them they differ by the response's curvature (the linear one's error is ~ h^2 f''/8
    for spacing h, the spline's of the same order with three values), which the design resolves
    only at its values.  Counted as a 95 % half-width, added in quadrature to the statistical one:
    zero for a response linear in the value, and it shrinks as the design is refined near the fit.
    With ``chaos`` (re-simulated maps that scatter) the difference is scaled by the share of the
    interior maps' departure from their neighbours' line that exceeds the scatter's expectation
    (registration offset index ``k``).  Blind where the design values happen to lie on a line."""
    if design.size < 3:
        return 0.0
    lin = Surrogate(design, Y, kind="linear")
    v_lin, _, _, _ = _best(lin, y, np.ones(y.size, bool), param.lo, param.hi)
    d = abs(v_lin - v)
    rows = _interior_departures(design, Y, k, chaos)
    if chaos is not None and rows and getattr(param, "dem", True):
        # re-simulated maps scatter: part of their departure from a line is the scatter, which the
        # statistical half-width already counts; only the excess is curvature (a thermal design's
        # maps share one DEM run: their departure is all curvature)
        dep2 = sum(r[1] for r in rows)
        scat2 = sum(r[3] for r in rows)
        d *= np.sqrt(max(0.0, 1.0 - scat2 / dep2)) if dep2 > 0 else 0.0
    return float(d)


def _half95(A: np.ndarray, s2: float, ssr: float, n: int, chaos, col: int = 0) -> float:
    """Half-width of the value's 95 % CI (column ``col`` of A): sandwich covariance with the point variance
    (the larger of ``s2`` -- less the smooth scatter, counted per mode -- and the misfit variance) and,
    with ``chaos``, the smooth scatter per mode; Student's t on the Satterthwaite degrees of freedom."""
    from scipy.stats import t as student_t
    try:
        Minv = np.linalg.inv(A.T @ A)
    except np.linalg.LinAlgError:
        return float("inf")
    dof_pts = max(n - A.shape[1] - 1, 1)
    if chaos is None:
        var = max(s2, ssr / dof_pts)
        return float(1.96 * np.sqrt(max(var * Minv[col, col], 0.0)))
    B, c, _rough, R = chaos
    var = max(s2 - float(np.sum(c)) / n, ssr / dof_pts)   # (s2's smooth share is in the modes below)
    v_pts = var * Minv[col, col]
    g = (Minv @ A.T @ B)[col]                             # the value's sensitivity to each mode's coefficient
    a = g ** 2 * np.asarray(c)
    total = v_pts + float(a.sum())
    if not total > 0:
        return 0.0
    nu = total ** 2 / (v_pts ** 2 / max(5.0, 0.5 * n) + float(np.sum(a ** 2)) / R)
    return float(student_t.ppf(0.975, nu) * np.sqrt(total))


def _interior_departures(design: np.ndarray, Y: np.ndarray, k: int, chaos):
    """Per interior design value j: (j, mean square departure of its map from the line through its
    neighbours', mean square change across the neighbours, the departure's mean square expected from
    the runs' scatter alone -- None without replicates), at registration offset index ``k``."""
    rows = []
    for j in range(1, len(design) - 1):
        w = (design[j] - design[j - 1]) / (design[j + 1] - design[j - 1])
        line = (1 - w) * Y[j - 1, k] + w * Y[j + 1, k]
        dep2 = float(np.mean((Y[j, k] - line) ** 2))
        change2 = float(np.mean((Y[j + 1, k] - Y[j - 1, k]) ** 2))
        scat2 = None
        if chaos is not None:
            _B, c, rough, _R = chaos
            one = 0.5 * (rough + float(np.sum(c)) / Y.shape[-1])      # one realisation's variance per point
            scat2 = (1 + w ** 2 + (1 - w) ** 2) * one
        rows.append((j, dep2, change2, scat2))
    return rows


def design_check(design: np.ndarray, Y: np.ndarray, k: int, chaos) -> dict:
    """Whether a re-simulated design resolves its key's response: each interior design map against the
    line through its neighbours (at registration offset index ``k``).  Unresolved where, at some
    interior value, that departure is larger than the runs' scatter allows (F at 99 % on the K smooth
    modes against the scatter's R K degrees of freedom, with replicates; not judged without) *and*
    than half the change across the two neighbours -- the response then bends back within the
    design's spacing, and a cubic through three such maps fits noise (the surrogate's minimum is then
    no estimate of the key).  Returns the worst interior value's {"resolved", "departure_rms",
    "change_rms", "scatter_rms" (None without replicates), "at_value"}: an unresolved one first, then
    the largest departure."""
    from scipy.stats import f as fisher_f
    rows = []
    for j, dep2, change2, scat2 in _interior_departures(design, Y, k, chaos):
        if scat2 is not None:
            B, _c, _rough, R = chaos
            K = B.shape[1]   # the departure's K smooth modes against a scatter known to R K degrees of freedom
            noisy = dep2 <= scat2 * fisher_f.ppf(0.99, K, R * K)
        else:
            noisy = False
        bad = (not noisy) and dep2 > 0.25 * change2
        rows.append({"resolved": not bad, "departure_rms": float(np.sqrt(dep2)), "change_rms": float(np.sqrt(change2)),
                     "scatter_rms": None if scat2 is None else float(np.sqrt(scat2)), "at_value": float(design[j])})
    if not rows:
        return {"resolved": True, "departure_rms": None, "change_rms": None, "scatter_rms": None, "at_value": None}
    return max(rows, key=lambda r: (not r["resolved"], r["departure_rms"]))


def holdout_split(pts: Points) -> tuple[np.ndarray, np.ndarray]:
    """Fit / hold-out masks: alternate axial stations, or alternate 30 deg sectors for one station."""
    st = _stations(pts.axial_m)
    if st.max() >= 1:
        fit = st % 2 == 0
    else:
        fit = (np.mod(pts.angle_deg, 360.0) // 30).astype(int) % 2 == 0
    return fit, ~fit


# ------------------------------------------------------------------------------ the diagnosis
@dataclass
class ThicknessVerdict(VerdictView):
    data: dict
    table: dict
    improved: Scenario | None


def diagnose_thickness(scan, run_dir, out=None, angle_offset_deg: float = 0.0, mirror: bool = False,
                       window_deg: float = 10.0, max_resims: int = 10, candidates=None, replicate=None,
                       figures: bool = True, resim_fn=None, design_thermal: int = 4,
                       design_dem: int = 3, outlier_z: float = OUTLIER_Z) -> ThicknessVerdict:
    """Diagnose SCAN (a path) against RUN_DIR; with ``out`` write verdict.json, report.md, improved.toml,
    figures, and keep re-simulations there (resumable).  ``candidates``: names to consider (default
    all); ``max_resims``: cap on new co-simulations (0: thermal candidates only); ``replicate``: a run
    folder, or a list of them, of the same scenario on other seeds (the simulator's scatter: detection
    and CIs; more replicates, narrower honest CIs); ``outlier_z``: readings screened out beyond this
    many robust sigmas of their neighbours (0: none)."""
    w0 = time.perf_counter()
    if not np.isfinite(angle_offset_deg):
        raise UserError(f"--angle-offset = {angle_offset_deg!r} deg: must be finite")
    if not (np.isfinite(window_deg) and 0.0 <= window_deg <= 45.0):
        raise UserError(f"--registration-window = {window_deg!r} deg: allowed [0, 45]")
    if max_resims < 0:
        raise UserError(f"--max-resims = {max_resims}: must be >= 0")
    if not (outlier_z == 0 or (np.isfinite(outlier_z) and 3.0 <= outlier_z <= 20.0)):
        raise UserError(f"--outlier-sigmas = {outlier_z!r}: allowed 0 (off) or 3 .. 20")
    if not 3 <= int(design_dem) <= 9:
        raise UserError(f"--design-dem = {design_dem}: allowed 3 .. 9 (values per re-simulated candidate)")
    names = list(THICKNESS_CANDIDATES) if candidates is None else list(candidates)
    for nm in names:
        if nm not in THICKNESS_CANDIDATES:
            raise UserError(f"candidate {nm!r}: allowed {', '.join(THICKNESS_CANDIDATES)}")
    run = load_thickness_run(run_dir)
    pts, y = read_scan(scan, run)
    reps = [] if replicate is None else ([replicate] if isinstance(replicate, (str, Path)) else list(replicate))
    rep_runs = [load_thickness_run(rp) for rp in reps]
    for rp, rr in zip(reps, rep_runs):
        if rr.faces.shape != run.faces.shape:
            raise UserError(f"--replicate {rp}: its mesh has {len(rr.faces)} faces, the run's {len(run.faces)}")
    unit = "mm" if run.absolute else "(relative)"
    y_read = y
    if not run.absolute:
        y = y / y.mean()
    outp = Path(out) if out is not None else None
    if outp is not None:
        outp.mkdir(parents=True, exist_ok=True)
    fwd = Forward(run, (outp / "resim") if outp is not None else None, resim_fn)
    sampler = Sampler(run, pts, angle_offset_deg, mirror, window_deg)
    Y0 = sampler(fwd.faces(run.sc))                    # nominal, every offset (K, n)
    k_nom, ssr0, pred0 = _nominal_fit(Y0, y, np.ones(y.size, bool))
    bad = screen_outliers(pts, y - pred0, run.sim.radius_m, outlier_z)
    outliers = {"rule": f"local residual beyond {outlier_z:g} robust sigmas of the neighbours' plane, at most "
                        f"{OUTLIER_MAX_SHARE:.0%} of the points" if outlier_z else "off (--outlier-sigmas 0)",
                "count": int(bad.sum()),
                "points": [{"axial_m": float(pts.axial_m[i]), "angle_deg": float(pts.angle_deg[i]),
                            "thickness": float(y_read[i]), "residual": float((y - pred0)[i])}
                           for i in np.flatnonzero(bad)]}
    if bad.any():   # the diagnosis goes on without them
        if MIN_POINTS > int((~bad).sum()):
            raise UserError(f"{scan}: {int((~bad).sum())} points left after screening {int(bad.sum())} "
                            f"outliers; a diagnosis needs at least {MIN_POINTS}")
        pts = Points(pts.axial_m[~bad], pts.angle_deg[~bad])
        y = y_read[~bad] if run.absolute else y_read[~bad] / y_read[~bad].mean()
        sampler = Sampler(run, pts, angle_offset_deg, mirror, window_deg)
        Y0 = sampler(fwd.faces(run.sc))
        k_nom, ssr0, pred0 = _nominal_fit(Y0, y, np.ones(y.size, bool))
    delta0 = float(np.interp(k_nom, np.arange(sampler.deltas.size), sampler.deltas))
    ang_m = to_mould_angle(pts.angle_deg, angle_offset_deg + (-delta0 if mirror else delta0), mirror)
    pts_m = Points(pts.axial_m, ang_m, "scan (frame M)")
    r0 = y - pred0
    sigma_e = roughness_sigma(pts, r0, run.sim.radius_m)
    sigma_e = max(sigma_e, 1e-9 * max(1.0, float(np.abs(y).mean())))
    B = smooth_basis(pts_m)
    chaos = None
    scat = {}           # detect's scatter arguments
    scatter_note = "unknown (no replicate run given): the CIs count the scan's noise only"
    if rep_runs:
        maps = [pred0] + [_interp_k(sampler(Forward(rr).faces(rr.sc)), k_nom) for rr in rep_runs]
        c_modes, rough_var, R = chaos_modes(np.array(maps), B)
        chaos = (B, c_modes, rough_var, R)
        scat = {"scatter": c_modes, "scatter_dof": R}
        scatter_note = (f"from {R} replicate run{'s' * (R > 1)} ({', '.join(str(r) for r in reps)}): RMS scatter "
                        f"of scan - run {np.sqrt(rough_var + c_modes.sum() / y.size):.3g} {unit}, "
                        f"{R} degree{'s' * (R > 1)} of freedom per smooth mode"
                        + ("; one replicate is one sample of the scatter per mode: false alarms ran at 2 in 10 "
                           "null parts with one, 0 in 10 with two (docs/detective.md) -- give two or more"
                           if R == 1 else ""))
    n_eff = max(5.0, 0.5 * y.size)        # neighbouring roughness residuals share points: about n/2 independent
    mismatch, p, T = detect(r0, B, sigma_e, n_eff, **scat)
    smooth = B @ (B.T @ r0)
    located = locate(pts_m, r0, smooth, run.sim.length_m, unit)
    s2 = sigma_e ** 2 + (0.0 if chaos is None else rough_var + float(c_modes.sum()) / y.size)
    located.update(outliers=outliers, alpha=ALPHA, p_value=p, smooth_mode_statistic=T, modes=int(B.shape[1]),
                   noise_sigma=sigma_e, simulator_scatter=scatter_note,
                   registration={"given_offset_deg": float(angle_offset_deg), "mirror": bool(mirror),
                                 "window_deg": float(window_deg), "fitted_delta_deg": delta0})
    meas_rel = y / y.mean()
    try:
        ba = best_alignment(run.sim, pts, meas_rel)
    except (UserError, ValueError, FloatingPointError):  # a diagnostic only (a flat scan has no correlation)
        ba = {}
    located["registration"].update({k: v for k, v in ba.items()})
    fit_mask, hold_mask = holdout_split(pts)
    fits, skipped = [], {}

    def exact(prm: Param1, design: np.ndarray) -> VariantFit:
        """A variant evaluated without re-simulation: its design, then its fitted value evaluated and
        added to the design, refitted (a thermal value costs one cycle)."""
        Y = np.array([sampler(prm.wall(fwd, run.sc, v)) for v in design])
        f = fit_variant(prm, design, Y, y, s2, sampler.deltas, fit_mask, hold_mask, Y0, chaos)
        for _ in range(REFINE_ROUNDS):
            if np.min(np.abs(design - f.value)) < 0.01 * (prm.hi - prm.lo):
                break
            yv = sampler(prm.wall(fwd, run.sc, f.value))
            order = np.argsort(np.append(design, f.value))
            design, Y = np.append(design, f.value)[order], np.concatenate([Y, yv[None]])[order]
            f = fit_variant(prm, design, Y, y, s2, sampler.deltas, fit_mask, hold_mask, Y0, chaos)
        return f

    resim_budget = max_resims
    if mismatch:
        for nm in names:
            cand = THICKNESS_CANDIDATES[nm]
            why = cand.applicable(run)
            if why is not None:
                skipped[nm] = why
                continue
            for prm in cand.variants(run, located):
                design = prm.design(design_dem if prm.dem else design_thermal)
                if prm.dem:
                    need = sum(1 for v in design if v != prm.nominal)
                    if need > resim_budget:
                        skipped[nm] = (f"re-simulation cap reached ({max_resims}; --max-resims): {need} needed"
                                       if max_resims else "in-model candidates off (--max-resims 0)")
                        continue
                    resim_budget -= need
                    try:
                        maps = [fwd.faces(run.sc) if v == prm.nominal else
                                fwd.resim(run.sc.with_values(prm.overrides(v)), f"{prm.label}={v:.6g}")
                                for v in design]
                    except ValueError as e:   # UserError, FMUError: a variant the co-simulation refuses, said so
                        skipped[nm] = f"re-simulation failed: {str(e).splitlines()[0][:300]}"
                        continue
                    Y = np.array([sampler(m) for m in maps])
                    f = fit_variant(prm, design, Y, y, s2, sampler.deltas, fit_mask, hold_mask, Y0, chaos)
                    f.extra["design_check"] = design_check(design, Y, int(round(k_nom)), chaos)
                    f.extra["maps"] = Y
                    fits.append(f)
                    continue
                fits.append(exact(prm, design))
    # best variant per candidate, ranked by misfit
    crit = lambda f: f.ssr / s2 + 2.0 * f.param.extra_dof  # noqa: E731  (AIC: data-chosen numbers cost 2 each)
    best: dict[str, VariantFit] = {}
    for f in fits:
        if f.param.effect not in best or crit(f) < crit(best[f.param.effect]):
            best[f.param.effect] = f
    ranked = sorted(best.values(), key=crit)
    findings, groups, hints, unexplained, unresolved = [], [], [], None, {}
    improved = None
    top = second = None
    if mismatch:
        ok = [f for f in ranked if ssr0 / s2 - crit(f) > CHI2_1_95 and f.holdout_after < f.holdout_before]
        if ok:
            top = ok[0]
            if top.param.dem and top.resolved:
                top, used, why = _densify_resimulated(top, fwd, run, sampler, y, s2, fit_mask, hold_mask, Y0, chaos,
                                                      resim_budget)
                resim_budget -= used
                if why is not None:
                    top.extra["not_densified"] = why
                best[top.param.effect] = top
                ranked = sorted(best.values(), key=crit)
            if not top.param.dem:   # re-evaluate the fitted value exactly (no surrogate)
                top.confirmed_rms = float(np.sqrt(np.mean((y - _predict(top, sampler, fwd, run)) ** 2)))
            findings.append(_finding(top, ssr0, s2, y.size))
            same = [f.param.effect for f in ok[1:] if crit(f) - crit(top) < CHI2_1_95]
            if same:
                groups.append([top.param.effect] + same)
                hints += [_sep(top.param.effect, o) for o in same]
            # a design that does not resolve its key names the effect (the residual is most like it) but
            # not its value: no improved scenario from it
            # a measurement nuisance (the gauge) changes no key: nothing to improve in the run
            improved = (run.sc.with_values(top.param.overrides(top.value))
                        if top.resolved and top.param.reading is None else None)
            still, p_after, _ = detect(y - _predict(top, sampler, fwd, run), B, sigma_e, n_eff, **scat)
            located["p_value_after"] = p_after
            second = None
            if still and not top.param.dem:
                # a second effect beside the first (a gauge error and a physics one, two thermal errors):
                # each other exact candidate fitted with the first's change in place; the pair's values
                # then refitted in turn (JOINT_ROUNDS), since the first was fitted as if alone
                tried2 = []
                for nm in names:
                    cand = THICKNESS_CANDIDATES[nm]
                    if cand.dem or nm == top.param.effect or cand.applicable(run) is not None:
                        continue
                    for prm in cand.variants(run, located):
                        both = _on_top_of(top.param, top.value, prm)
                        if both is not None:
                            f2 = exact(both, prm.design(design_thermal))
                            f2.extra["own_param"] = prm
                            tried2.append(f2)
                gain2 = lambda f: (top.ssr - f.ssr) / s2 - 2.0 * f.param.extra_dof  # noqa: E731
                ok2 = sorted((f for f in tried2 if gain2(f) > CHI2_1_95 and f.holdout_after < top.holdout_after),
                             key=lambda f: -gain2(f))
                if ok2:
                    p1, p2 = top.param, ok2[0].extra["own_param"]
                    f1, f2 = top, ok2[0]
                    for _ in range(JOINT_ROUNDS):
                        f1 = exact(_on_top_of(p2, f2.value, p1), p1.design(design_thermal))
                        f2 = exact(_on_top_of(p1, f1.value, p2), p2.design(design_thermal))
                    # the pair's CIs from their joint Jacobian (each was fitted with the other held: its
                    # own CI alone would leave out their correlation)
                    A2 = f2.extra["jacobian"]
                    A = np.column_stack([f1.extra["jacobian"][:, 0], A2])   # (value 1, value 2, delta)
                    for col, f in ((0, f1), (1, f2)):
                        hs = _half95(A, s2, f2.ssr, y.size, chaos, col=col)
                        f.extra["half95_statistical"] = hs
                        f.half95 = float(np.hypot(hs, f.extra["half95_interpolation"]))
                    second = f2
                    alone2 = best.get(p2.effect)     # the second's effect fitted alone, stage 1
                    findings[0] = _finding(f1, alone2.ssr if alone2 is not None else ssr0, s2, y.size)
                    findings[0]["scenario_keys"] = p1.overrides(f1.value)
                    fd = _finding(f2, top.ssr, s2, y.size)
                    fd["scenario_keys"] = p2.overrides(f2.value)
                    fd["on_top_of"] = p1.effect
                    fd["holdout_rms_before"] = top.holdout_after     # "before": with the first finding alone
                    fd["confirmed_rms"] = float(np.sqrt(np.mean((y - _predict(f2, sampler, fwd, run)) ** 2)))
                    findings.append(fd)
                    # both findings' keys (a gauge's are none: the physics' alone)
                    improved = run.sc.with_values({**p1.overrides(f1.value), **p2.overrides(f2.value)})
                    still, p_after, _ = detect(y - _predict(f2, sampler, fwd, run), B, sigma_e, n_eff, **scat)
                    located["p_value_after"] = p_after
            if still:
                what = top.param.effect + ("" if second is None else f" and {second.param.effect}")
                unexplained = (f"partly unexplained: after {what} the residual still exceeds the noise "
                               f"(p = {p_after:.3g})")
        else:
            unexplained = f"unexplained, located at {located['words']}"
        unresolved = {f.param.effect: (f"its re-simulated design does not resolve the key's response (at "
                                       f"{f.extra['design_check']['at_value']:.4g} the run departs from its "
                                       f"neighbours' line by RMS {f.extra['design_check']['departure_rms']:.3g}, more "
                                       f"than the scatter and half their change): its value {f.value:.4g} is not an "
                                       "estimate (CI: the whole range; no improved.toml from it); a denser design "
                                       "(--design-dem 5) or a narrower range would tell")
                      for f in ranked if not f.resolved and ssr0 / s2 - crit(f) > CHI2_1_95}
    cost = {"resimulations": fwd.resims, "resimulations_reused": fwd.resims_cached,
            "resimulation_wall_s": fwd.resim_s, "thermal_evaluations": fwd.thermal_evals,
            "thermal_wall_s": fwd.thermal_s, "wall_s": time.perf_counter() - w0, "max_resimulations": max_resims}
    rms_nom = float(np.sqrt(ssr0 / y.size))
    _, _, pred_fit = _nominal_fit(Y0, y, fit_mask)      # the nominal on the hold-out half, delta from the fit half
    hold_nom = float(np.sqrt(np.mean((y - pred_fit)[hold_mask] ** 2)))
    data = {"schema_version": "1.0", "kind": "thickness", "mismatch": bool(mismatch), "located": located,
            "findings": findings, "indistinguishable": groups, "separating_motion": hints,
            "unresolved_designs": unresolved,
            "unexplained": unexplained, "not_applicable": skipped,
            "holdout_rms_nominal": hold_nom,
            "holdout_rms_final": findings[-1]["holdout_rms_after"] if findings else hold_nom,
            "candidates_tried": [_summary(f, ssr0, s2) for f in ranked],
            "recording": {"source": str(scan), "points": int(y.size), "basis": "absolute" if run.absolute else "relative",
                          "unit": unit, "rms_nominal": rms_nom},
            "model": {"run": str(run.path), "scenario": run.sc.source}, "cost": cost}
    table = {"axial_m": pts.axial_m, "angle_deg": pts.angle_deg, "angle_m_deg": ang_m, "measured": y,
             "nominal": pred0, "residual": r0}
    if top is not None:
        table["fitted"] = _predict(second if second is not None else top, sampler, fwd, run)
    v = ThicknessVerdict(data, table, improved)
    if outp is not None:
        write_thickness_outputs(v, outp, figures=figures)
    cost["wall_s"] = time.perf_counter() - w0
    return v


def _densify_resimulated(f: VariantFit, fwd: Forward, run: ThicknessRun, sampler: Sampler, y: np.ndarray,
                         s2: float, fit_mask: np.ndarray, hold_mask: np.ndarray, Y0: np.ndarray, chaos,
                         budget: int):
    """The named in-model candidate's design made twice as dense (a run at each midpoint of its
    design values) and refitted: between design values the fit interpolates the DEM's response, and
    three values see too little of its bend (the default scenario's rocking angle, fitted at 57.55 deg
    for 56 through 40 / 50 / 60 deg, lands at 55.82 with 45 and 55 added).  Midpoints, not a run at
    the fit: a run next to a design value makes the interpolant follow the two runs' scatter (a run at
    55.82 beside 55 put the fit at 55.15 with a CI of +-0.2).  Returns (the fit, number of new
    runs, None | why not)."""
    p = f.param
    mids = 0.5 * (f.design[1:] + f.design[:-1])
    if mids.size > budget:
        return f, 0, f"the re-simulation cap leaves {budget} run(s), the denser design needs {mids.size}"
    try:
        ms = [fwd.resim(run.sc.with_values(p.overrides(float(v))), f"{p.label}={float(v):.6g}") for v in mids]
    except ValueError as e:   # UserError, FMUError: a midpoint refused; the first design's fit stands
        return f, 0, f"re-simulation of the denser design failed: {str(e).splitlines()[0][:300]}"
    order = np.argsort(np.concatenate([f.design, mids]))
    design = np.concatenate([f.design, mids])[order]
    Y = np.concatenate([f.extra["maps"], np.array([sampler(m) for m in ms])])[order]
    g = fit_variant(p, design, Y, y, s2, sampler.deltas, fit_mask, hold_mask, Y0, chaos)
    # the check judges the coarse design's spacing (at half of it, the runs' scatter is a larger part of
    # every departure and the least-squares quadratic does not pass through it anyway)
    g.extra.update(design_check=f.extra["design_check"], maps=Y, densified=[float(v) for v in mids],
                   value_before_densifying=f.value)
    return g, int(mids.size), None


def _on_top_of(t: Param1, tv: float, p: Param1) -> Param1 | None:
    """``p`` evaluated with ``t`` at value ``tv`` in place: both scenario changes, and a gauge's
    reading over either; None where the pair cannot be combined exactly (a re-simulated one, the same
    effect, two gauges)."""
    from dataclasses import replace
    if t.dem or p.dem or t.effect == p.effect or (t.reading is not None and p.reading is not None):
        return None
    keys = t.overrides(tv)
    over = (lambda v, k=keys, f=p.overrides: {**k, **f(v)})
    if t.reading is not None:
        return replace(p, overrides=over, reading=lambda v, w, r=t.reading: r(tv, w))
    return replace(p, overrides=over)


def _predict(f: VariantFit, sampler: Sampler, fwd: Forward, run: ThicknessRun) -> np.ndarray:
    """The fitted variant's map at the scan points (thermal: re-evaluated exactly; in-model: the
    surrogate through the design's sampled maps, as fitted) at its fitted registration offset."""
    kf = float(np.interp(f.delta_deg, sampler.deltas, np.arange(sampler.deltas.size)))
    if not f.param.dem:
        return _interp_k(sampler(f.param.wall(fwd, run.sc, f.value)), kf)
    return _at(Surrogate(f.design, f.extra["maps"], kind="smooth"), f.value, kf)


def _ci(f: VariantFit) -> list[float]:
    """The value's 95 % CI within the candidate's range (a wall cannot be thinner than its range
    allows); the whole range where the design does not resolve the key."""
    if not f.resolved:
        return [float(f.param.lo), float(f.param.hi)]
    return [float(max(f.value - f.half95, f.param.lo)), float(min(f.value + f.half95, f.param.hi))]


def _summary(f: VariantFit, ssr0: float, s2: float) -> dict:
    return {"effect": f.param.effect, "variant": f.param.variant, "parameter": f.param.label, "value": f.value,
            "ci95": _ci(f), "misfit_gain_noise_units": (ssr0 - f.ssr) / s2,
            "rms": f.rms, "holdout_rms_before": f.holdout_before, "holdout_rms_after": f.holdout_after,
            "at_bound": f.at_bound, "registration_delta_deg": f.delta_deg, "design": [float(x) for x in f.design],
            **({"ci95_half_parts": {"statistical": f.extra["half95_statistical"],
                                    "interpolation": f.extra["half95_interpolation"]}}
               if "half95_statistical" in f.extra else {}),
            **({"design_check": f.extra["design_check"]} if "design_check" in f.extra else {}),
            **({"densified": f.extra["densified"], "value_before_densifying": f.extra["value_before_densifying"]}
               if "densified" in f.extra else {}),
            **({"not_densified": f.extra["not_densified"]} if "not_densified" in f.extra else {})}


def _finding(f: VariantFit, ssr0: float, s2: float, n: int) -> dict:
    p = f.param
    keys = p.overrides(f.value)
    ident = bool(f.resolved and np.isfinite(f.half95) and not f.at_bound and
                 f.half95 < 0.15 * max(abs(f.value - p.nominal), abs(p.hi - p.lo) / 2))
    out = {"effect": p.effect, "parameters": {p.label: float(f.value)},
           "ci95": {p.label: _ci(f)}, "value_resolved": bool(f.resolved),
           "identifiable": {p.label: ident}, "nominal": {p.label: float(p.nominal)},
           "scenario_keys": keys, "where": dict(p.where), "variant": p.variant,
           "about": "recording" if p.reading is not None else "model",
           "criterion": float(f.ssr / s2), "criterion_gain": float((ssr0 - f.ssr) / s2),
           "fit_rms_before": float(np.sqrt(ssr0 / n)), "fit_rms_after": f.rms,
           "holdout_rms_before": f.holdout_before, "holdout_rms_after": f.holdout_after,
           "registration_delta_deg": f.delta_deg, "at_bound": f.at_bound, "re_simulated": p.dem}
    if f.confirmed_rms is not None:
        out["confirmed_rms"] = f.confirmed_rms
    return out


# ------------------------------------------------------------------------------ show
def write_thickness_outputs(v: ThicknessVerdict, out: Path, figures: bool = True) -> None:
    """verdict.json, report.md, improved.toml (when a finding was made), thickness_residual.csv and
    residual_maps.png."""
    d = v.data
    (out / "verdict.json").write_text(json.dumps(d, indent=2, default=float) + "\n")
    cols = [c for c in ("axial_m", "angle_deg", "angle_m_deg", "measured", "nominal", "fitted", "residual")
            if c in v.table]
    np.savetxt(out / "thickness_residual.csv", np.column_stack([v.table[c] for c in cols]), delimiter=",",
               header=",".join(cols), comments="", fmt="%.9g")
    if v.improved is not None:
        (out / "improved.toml").write_text(v.improved.to_toml())
    (out / "report.md").write_text(report_text(d))
    if figures:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from robomould.master.analysis import plots
        pm = Points(v.table["axial_m"], v.table["angle_m_deg"], "M")
        panels = [("scan - run", v.table["residual"])]
        if "fitted" in v.table:
            panels.append((f"scan - fitted ({d['findings'][0]['effect']})", v.table["measured"] - v.table["fitted"]))
        lim = float(np.max(np.abs(v.table["residual"]))) or 1.0
        fig, axs = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 3.8), constrained_layout=True,
                                squeeze=False)
        for ax, (title, val) in zip(axs[0], panels):
            plots.heatmap(ax, pm, val, -lim, lim, cmap="RdBu_r", title=title,
                          label=f"difference [{d['recording']['unit'].strip('()')}]")
        plots.save(fig, out / "residual_maps.png")


def report_text(d: dict) -> str:
    loc, cost = d["located"], d["cost"]
    lines = ["# robomould diagnose thickness", "",
             f"scan {d['recording']['source']} ({d['recording']['points']} points, basis {d['recording']['basis']}) "
             f"against run {d['model']['run']}", "",
             f"- noise sigma (scan roughness) {loc['noise_sigma']:.3g} {loc['unit']}; simulator scatter "
             f"{loc['simulator_scatter']}",
             f"- outliers screened out ({loc['outliers']['rule']}): {loc['outliers']['count']}"
             + "".join(f"; axial {q['axial_m']:+.3f} m angle {q['angle_deg']:.1f} deg read {q['thickness']:.4g} "
                       f"(residual {q['residual']:+.3g})" for q in loc["outliers"]["points"]),
             f"- registration: given offset {loc['registration']['given_offset_deg']:g} deg, fitted nuisance "
             f"{loc['registration']['fitted_delta_deg']:+.1f} deg (window +-{loc['registration']['window_deg']:g}); "
             f"diagnostic best alignment (not applied) {loc['registration'].get('best_offset_deg')}",
             f"- detection: smooth-mode statistic {loc['smooth_mode_statistic']:.1f} over {loc['modes']} modes, "
             f"p = {loc['p_value']:.3g} -> {'MISMATCH' if d['mismatch'] else 'no mismatch beyond the noise'}",
             f"- where: {loc['words']}", ""]
    for f in d["findings"]:
        (k, val), = f["parameters"].items()
        ci = f["ci95"][k]
        lines += [f"## finding: {f['effect']} {f['variant']}".rstrip(), "",
                  f"{k} = {val:.4g} (95 % CI {ci[0]:.4g} .. {ci[1]:.4g}; nominal {f['nominal'][k]:.4g}); "
                  f"keys {f['scenario_keys']}",
                  f"RMS {f['fit_rms_before']:.4g} -> {f['fit_rms_after']:.4g}; hold-out {f['holdout_rms_before']:.4g} -> "
                  f"{f['holdout_rms_after']:.4g}" + (f"; re-evaluated exactly {f['confirmed_rms']:.4g}"
                                                     if "confirmed_rms" in f else ""), ""]
    for g, h in zip(d["indistinguishable"], d["separating_motion"]):
        lines.append(f"- indistinguishable on this scan: {' / '.join(g)}; separate them with {h}")
    if d["unexplained"]:
        lines.append(f"- {d['unexplained']}")
    for nm, why in d.get("unresolved_designs", {}).items():
        lines.append(f"- {nm}: {why}")
    lines += ["", "| candidate | parameter | value | 95 % CI | gain [noise units] | hold-out before -> after |",
              "|---|---|---|---|---|---|"]
    for c in d["candidates_tried"]:
        lines.append(f"| {c['effect']} {c['variant']} | {c['parameter']} | {c['value']:.4g} | {c['ci95'][0]:.4g} .. "
                     f"{c['ci95'][1]:.4g} | {c['misfit_gain_noise_units']:.1f} | {c['holdout_rms_before']:.4g} -> "
                     f"{c['holdout_rms_after']:.4g} |")
    for nm, why in d["not_applicable"].items():
        lines.append(f"- {nm}: not tried ({why})")
    lines += ["", f"cost: {cost['resimulations']} re-simulations ({cost['resimulation_wall_s']:.1f} s, "
                  f"{cost['resimulations_reused']} reused), {cost['thermal_evaluations']} thermal cycles "
                  f"({cost['thermal_wall_s']:.1f} s), total {cost['wall_s']:.1f} s", ""]
    return "\n".join(lines)
