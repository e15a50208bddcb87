"""The detective's first stages: align and condition, noise model, detect, locate.

Conditioning (``condition``): the recording is put on a uniform grid at its median rate (cubic
spline interpolation: irregular sampling tolerated; the time origin is dropped -- an inverse-dynamics
residual needs none, so an unknown clock offset does not matter without a powder run).  Gaps (an
interval longer than GAP_FACTOR median intervals and than a quarter of the derivative window:
dropped samples, a paused logger) are bridged by the grid but no analysis sample lies in them or
within the filters' reach of their edges (``gap_margin``), and the noise model ignores them.
Timestamps rounded to a clock resolution (e.g. 1 ms at 300 Hz) that are consistent with a regular
clock (every stamp within one resolution step of a straight line in the sample index) are replaced
by that line: the rounding is timing noise that q'' would amplify.  q', q''
come from a quintic Savitzky-Golay filter of SG_WINDOW_S (low bias; its noise is averaged next).
One smoothing filter h (a Gaussian of std WIDTH_S = 20 ms, at least 2 samples) is then applied to
BOTH sides: to the recorded torque, and to the model's torque evaluated along (q, q', q'') on a grid
of >= EVAL_RATE_HZ -- so every term, linear or not (centrifugal qd^2, friction tanh), sees the same
filter, and kinks of the jerk or friction steps cancel.  The analysis then uses samples 4 std apart
(``idx``): white noise there is decorrelated to e^-4, so least squares and its statistics apply.

Noise (``noise_sigma``): per joint, from the recording itself -- the robust spread (MAD) of the raw
torque minus its smoothed self, scaled to the filtered samples (for the kernel h with
centre weight h0: var(raw - smooth) = (1 - 2 h0 + sum h^2) s^2, var(smooth) = sum h^2 s^2), or, if larger, the
robust spread of the nominal residual's second differences over the analysis samples / sqrt(6)
(what enters through q); a floor of 0.1 % of the channel's RMS torque plus 0.01 % of the largest
channel's (a torque signal resolves no better).

Detect (``detect``): per joint, an F-test of the whitened residual against the span of every
candidate's regressor on that joint (and a constant; regressors that are mostly noise themselves
are left out, ``noise_dominated``), with the degrees of freedom shrunk by the
residual's lag-1 autocorrelation (coloured noise); a mismatch is claimed when a joint's p-value is
below ALPHA / n (Bonferroni: at most ALPHA false alarms over all joints).

Locate (``locate``): per joint the whitened RMS, the residual in motion phases (moving +/-,
reversals, acceleration peaks) and its dominant frequencies against the motion's fundamental.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal, stats
from scipy.interpolate import CubicSpline

from robomould.scenario.errors import UserError

__all__ = ["Conditioned", "condition", "noise_sigma", "detect", "locate", "ALPHA", "N_BLOCKS"]

ALPHA = 0.05
N_BLOCKS = 8
WIDTH_S = 0.02      # std of the Gaussian smoothing [s] (at least 2 samples)
EVAL_RATE_HZ = 1e9   # the model is evaluated on the full grid (a coarser one smooths differently), then smoothed
SG_WINDOW_S = 0.044  # quintic Savitzky-Golay window of the position derivatives [s]
GAP_FACTOR = 2.5     # an interval this many median intervals long (and >= SG_WINDOW_S / 4) is a gap


@dataclass
class Conditioned:
    """Fine uniform grid: t (Tf,) [s from the first sample], q, qd, qdd, tau (filtered), tau_raw
    (resampled) (Tf, n); fs [Hz]; window [samples]; idx (Nd,) analysis samples; block (Nd,) their
    hold-out block (0..N_BLOCKS-1), fit = even blocks, hold = odd; sigma (n,) filtered-noise std."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    tau_raw: np.ndarray
    fs: float
    window: int
    idx: np.ndarray
    block: np.ndarray
    c0: float            # sum h^2: variance of smoothed white noise / variance of the raw noise
    h0: float = 0.0      # centre weight of h
    ev: np.ndarray | None = None     # model-evaluation samples (fine-grid indices, ~EVAL_RATE_HZ)
    pos: np.ndarray | None = None    # the analysis samples as positions in ev
    h_ev: np.ndarray | None = None   # h sampled on the evaluation grid
    sigma: np.ndarray | None = None
    valid: np.ndarray | None = None  # (Tf,) fine-grid samples clear of the recording's gaps

    def smooth(self, a: np.ndarray) -> np.ndarray:
        """A model quantity on the evaluation grid (ne, ...) -> smoothed by h, at the analysis samples."""
        return _filt(a, self.h_ev)[self.pos]

    def shifted_ev(self, d: float):
        """(q, qd, qdd) at the evaluation times + d [s] (cubic interpolation in the fine grid)."""
        if getattr(self, "_splines", None) is None:
            self._splines = [CubicSpline(self.t, a, axis=0) for a in (self.q, self.qd, self.qdd)]
        ts = self.t[self.ev] + d
        return [f(ts) for f in self._splines]

    @property
    def fit(self) -> np.ndarray:
        return self.block % 2 == 0

    @property
    def hold(self) -> np.ndarray:
        return self.block % 2 == 1

    def at(self, name: str) -> np.ndarray:
        return getattr(self, name)[self.idx]


def gaussian_kernels(fs: float, width_s: float):
    """The smoothing kernel h (Gaussian, std ``width_s``, cut at 4 std) and its first and second
    time derivatives h', h'' sampled at rate fs, normalised on the discrete grid so that h keeps a
    constant, h' gives the slope of a ramp and h'' the curvature of a parabola exactly."""
    dt = 1.0 / fs
    half = max(3, int(math.ceil(4.0 * width_s * fs)))
    k = np.arange(-half, half + 1)
    x = k * dt
    g = np.exp(-0.5 * (x / width_s) ** 2)
    h = g / g.sum()
    h1 = -x / width_s ** 2 * g
    h2 = (x ** 2 / width_s ** 4 - 1.0 / width_s ** 2) * g
    h2 = h2 - h2.sum() / g.sum() * g            # no response to a constant
    # (h1 * q)(t) = sum_k h1[k] q(t - x_k): a ramp q = t gives -sum h1 x, a parabola t^2/2 gives sum h2 x^2 / 2
    h1 = h1 / (-(h1 * x).sum())
    h2 = h2 / ((h2 * x ** 2).sum() / 2.0)
    return h, h1, h2


def _filt(a, w):
    """(h * a) along time for a kernel w indexed -half..half (see gaussian_kernels)."""
    from scipy.ndimage import convolve1d
    return convolve1d(a, w, axis=0, mode="nearest")


def regular_clock(t) -> np.ndarray:
    """``t`` (from 0), or the straight line in the sample index that it rounds, when the stamps
    are multiples of a clock resolution r (1 us .. 10 ms, at least 1/20 of the median interval)
    and each lies within r of that line (a regular clock with rounded stamps).  Truly irregular
    sampling with exact stamps is left as it is."""
    t = np.asarray(t, float)
    dt = float(np.median(np.diff(t)))
    k = np.arange(t.size)
    for r in (1e-2, 1e-3, 1e-4, 1e-5, 1e-6):
        if r < dt / 20:
            break
        tol = 1e-9 + 8.0 * np.finfo(float).eps * float(np.abs(t).max()) / r  # the stamps' own float rounding
        if np.all(np.abs(t / r - np.round(t / r)) < tol):
            a, b = np.polyfit(k, t, 1)
            line = a * k + b
            if float(np.max(np.abs(t - line))) <= r:
                return line - line[0]
            break
    return t - t[0]


def gap_margin(fs: float, width_s: float) -> float:
    """How far [s] from a gap's edges the filters reach: half the derivative window, the smoothing
    kernel's half-width (4 std) and one sample."""
    return 0.5 * SG_WINDOW_S + 4.0 * width_s + 1.0 / fs


def _clear_of_gaps(t_rec, times, fs: float, margin: float) -> np.ndarray:
    """Mask of ``times`` that lie neither in a gap of the recording's stamps ``t_rec`` nor within
    ``margin`` of one."""
    d = np.diff(t_rec)
    gaps = np.nonzero(d > max(GAP_FACTOR / fs, 0.25 * SG_WINDOW_S))[0]
    ok = np.ones(times.shape, bool)
    for i in gaps:
        ok &= ~((times > t_rec[i] - margin) & (times < t_rec[i + 1] + margin))
    return ok


def condition(t, q, tau, qd=None, width_s: float | None = None) -> Conditioned:
    """Uniform grid, low-bias derivatives, matched Gaussian smoothing, gaps kept out (module doc)."""
    t = regular_clock(t)
    fs = 1.0 / float(np.median(np.diff(t)))
    nT = int(math.floor(t[-1] * fs)) + 1
    tu = np.arange(nT) / fs
    regular = t.size == nT and bool(np.allclose(t, tu, rtol=0.0, atol=1e-6 / fs))

    def res(a):
        # cubic spline: linear interpolation of jittered samples would add noise ~ q'' dt^2 / 8 to q,
        # which q'' amplifies
        return a if regular else CubicSpline(t, a, axis=0)(tu)
    qu, tauu = res(np.asarray(q, float)), res(np.asarray(tau, float))
    width = width_s if width_s is not None else max(WIDTH_S, 2.0 / fs)
    m = max(1, int(fs // EVAL_RATE_HZ))
    ev = np.arange(0, nT, m)
    h_ev = gaussian_kernels(fs / m, width)[0]
    h = gaussian_kernels(fs, width)[0]
    half_ev = h_ev.size // 2
    sp = max(1, int(round(4 * width * fs / m)))   # analysis spacing: white noise decorrelated to exp(-4)
    pos = np.arange(half_ev + 1, ev.size - half_ev - 1, sp)
    margin = gap_margin(fs, width)
    valid = _clear_of_gaps(t, tu, fs, margin)
    pos = pos[valid[ev[pos]]]
    if pos.size < 4 * N_BLOCKS:
        raise UserError(f"recording too short for its rate: {nT} samples at {fs:.4g} Hz give {pos.size} analysis "
                        f"samples; at least {4 * N_BLOCKS} are needed (8 hold-out blocks)")
    wsg = max(11, int(round(SG_WINDOW_S * fs)) | 1)
    sg = lambda a, d: signal.savgol_filter(a, wsg, 5, deriv=d, delta=1.0 / fs, axis=0, mode="interp")  # noqa: E731
    if qd is not None:
        qdu = res(np.asarray(qd, float))
        qs, qds, qdds = sg(qu, 0), sg(qdu, 0), sg(qdu, 1)
    else:
        qs, qds, qdds = sg(qu, 0), sg(qu, 1), sg(qu, 2)
    taus = _filt(tauu, h)
    block = np.minimum((np.arange(pos.size) * N_BLOCKS) // pos.size, N_BLOCKS - 1)
    return Conditioned(tu, qs, qds, qdds, taus, tauu, fs, int(sp * m), ev[pos], block, float(np.sum(h ** 2)),
                       float(h[h.size // 2]), ev=ev, pos=pos, h_ev=h_ev, valid=valid)


def noise_sigma(data: Conditioned, resid=None) -> np.ndarray:
    """Std [N m] of the noise at the analysis samples, per joint (module doc).  With ``resid``
    (Nd, n), the nominal residual there, the larger of the torque-only estimate and the spread of
    the residual's second differences (var = 6 s^2 for independent samples; a model error that
    varies slowly over the motion cancels): noise that enters through q (encoder noise through q'')
    shows only there."""
    e = data.tau_raw - data.tau
    if data.valid is not None:  # spline across a gap is no measurement
        e = np.where(data.valid[:, None], e, np.nan)
    e = e[data.window:-data.window]
    e = e[np.all(np.isfinite(e), axis=1)]
    mad = 1.4826 * np.median(np.abs(e - np.median(e, axis=0)), axis=0)
    s_raw = mad / math.sqrt(max(1e-12, 1.0 - 2.0 * data.h0 + data.c0))
    s = s_raw * math.sqrt(data.c0)
    if resid is not None:
        d2 = resid[2:] - 2 * resid[1:-1] + resid[:-2]
        s = np.maximum(s, 1.4826 * np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0) / math.sqrt(6.0))
    rms = np.sqrt(np.mean(data.tau ** 2, axis=0))
    floor = 1e-3 * rms + 1e-4 * float(rms.max()) + 1e-12
    return np.maximum(s, floor)


def _ftest(y, X):
    """p-value that the columns of X explain y beyond noise (AR(1)-corrected F-test), and rank."""
    N = y.size
    X = np.column_stack([np.ones(N), X]) if X.size else np.ones((N, 1))
    U, s, _ = np.linalg.svd(X, full_matrices=False)
    r = int(np.sum(s > 1e-9 * s[0]))
    U = U[:, :r]
    # directions of the span that are mostly noise (small differences of near-collinear regressors
    # carry q's noise, which the residual carries too) are no test of an effect
    U = U[:, ~noise_dominated(U)][:, :max(1, N // 5)]
    r = U.shape[1]
    fit = U @ (U.T @ y)
    e = y - fit
    sse1 = float(e @ e)
    ss_model = float(fit @ fit)
    rho = float(np.clip((e[1:] @ e[:-1]) / max(1e-300, e @ e), 0.0, 0.95))
    neff = N * (1 - rho) / (1 + rho)
    dfd = max(5.0, neff - r)
    F = (ss_model / r) / max(1e-300, sse1 / (N - r)) * (neff / N)
    return float(stats.f.sf(F, r, dfd)), r


def noise_dominated(X, ratio: float | None = None) -> np.ndarray:
    """Columns of X (N, k) whose RMS is under ``ratio`` x their own sample-to-sample noise (robust
    spread of second differences / sqrt 6): such a regressor carries the noise of q that the
    residual carries too, and a test or fit on it measures that noise against itself (errors in
    variables: correlation ~ noise/RMS).  Default ratio max(5, sqrt(N) / 1.5), which keeps that
    correlation under about 1.5 standard errors of a correlation over N samples."""
    if X.shape[0] < 5 or X.shape[1] == 0:
        return np.zeros(X.shape[1], bool)
    if ratio is None:
        ratio = max(5.0, math.sqrt(X.shape[0]) / 1.5)
    d2 = X[2:] - 2 * X[1:-1] + X[:-2]
    noise = 1.4826 * np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0) / math.sqrt(6.0)
    rms = np.sqrt(np.mean(X ** 2, axis=0))
    return rms < ratio * noise


def detect(resid_w, columns, alpha: float = ALPHA):
    """resid_w (Nd, n) whitened residual; columns: list of (Nd, n, k) regressors.  Returns
    (mismatch: bool, p (n,), threshold) -- see module doc."""
    n = resid_w.shape[1]
    p = np.ones(n)
    for j in range(n):
        X = np.concatenate([c[:, j, :] for c in columns], axis=1) if columns else np.zeros((resid_w.shape[0], 0))
        keep = np.any(np.abs(X) > 0, axis=0) & ~noise_dominated(X)
        X = X[:, keep]
        if X.size:
            X = X / np.maximum(1e-300, np.linalg.norm(X, axis=0))
        p[j], _ = _ftest(resid_w[:, j], X)
    thr = alpha / n
    return bool(np.any(p < thr)), p, thr


def locate(data: Conditioned, resid_w, p, thr, smoothing: float) -> dict:
    """Where the whitened residual sits: per joint, phases and frequencies (module doc)."""
    qd, qdd = data.at("qd"), data.at("qdd")
    n = resid_w.shape[1]
    fs_d = data.fs / data.window
    moving = np.sqrt(np.mean(qd ** 2, axis=0))
    j_main = int(np.argmax(moving))
    f0 = _dominant(data.q[:, j_main] - data.q[:, j_main].mean(), data.fs, 1)[0] if moving.max() > 0 else 0.0
    per = []
    for j in range(n):
        r = resid_w[:, j]
        vth = max(2 * smoothing, 0.05 * float(np.max(np.abs(qd[:, j]))))
        phases = {}
        masks = {"moving_positive": qd[:, j] > vth, "moving_negative": qd[:, j] < -vth,
                 "reversal_or_rest": np.abs(qd[:, j]) <= vth,
                 "acceleration_peaks": np.abs(qdd[:, j]) >= np.quantile(np.abs(qdd[:, j]), 0.9)}
        for name, m in masks.items():
            if m.sum() >= 5:
                phases[name] = {"mean_whitened": float(r[m].mean()), "rms_whitened": float(np.sqrt(np.mean(r[m] ** 2))),
                                "fraction": float(m.mean())}
        freqs = _dominant(r - r.mean(), fs_d, 3)
        per.append({"joint": j + 1, "whitened_rms": float(np.sqrt(np.mean(r ** 2))), "p_value": float(p[j]),
                    "flagged": bool(p[j] < thr), "moving": bool(moving[j] > 1e-3), "phases": phases,
                    "dominant_frequencies_hz": [float(f) for f in freqs],
                    "harmonics_of_motion": [float(f / f0) if f0 > 0 else None for f in freqs]})
    flagged = [d["joint"] for d in per if d["flagged"]]
    words = []
    for d in per:
        if not d["flagged"]:
            continue
        ph = d["phases"]
        where = max(ph, key=lambda k: ph[k]["rms_whitened"]) if ph else "everywhere"
        pos, neg = ph.get("moving_positive"), ph.get("moving_negative")
        sign_flip = pos and neg and pos["mean_whitened"] * neg["mean_whitened"] < 0 and \
            min(abs(pos["mean_whitened"]), abs(neg["mean_whitened"])) > 1.0
        txt = f"J{d['joint']}: whitened RMS {d['whitened_rms']:.2f}, largest in {where.replace('_', ' ')}"
        if sign_flip:
            txt += ", changes sign with the velocity"
        if d["dominant_frequencies_hz"] and f0 > 0:
            txt += f", at {d['harmonics_of_motion'][0]:.2g} x the motion's fundamental {f0:.3g} Hz"
        words.append(txt)
    return {"joints": flagged, "motion_fundamental_hz": float(f0), "per_joint": per,
            "words": "; ".join(words) if words else "no joint differs beyond noise"}


def _dominant(x, fs, k):
    """The k largest peaks of the periodogram of x (Hz), DC excluded."""
    if x.size < 8:
        return [0.0] * k
    f, P = signal.periodogram(x, fs, window="hann")
    P[0] = 0.0
    order = np.argsort(P)[::-1]
    out = []
    for i in order:
        if all(abs(f[i] - g) > 2 * (f[1] - f[0]) for g in out):
            out.append(float(f[i]))
        if len(out) == k:
            break
    return out
