"""Robot recordings: a CSV of joint positions and torques (and optionally rates), read and checked.

Format: a header row, then one row per sample; columns ``time_s``, ``q1_rad`` .. ``qN_rad``,
``tau1_Nm`` .. ``tauN_Nm`` and optionally ``qd1_rad_s`` .. ``qdN_rad_s``, in any order.  Time
must increase strictly (any origin; irregular sampling is fine); the sample rate must be 50 Hz or
more (median interval).  Every error is a one-line UserError naming the column or row.
"""
from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robomould.scenario.errors import UserError

__all__ = ["Recording", "read_recording", "write_recording", "MIN_RATE_HZ", "MIN_DURATION_S"]

MIN_RATE_HZ = 50.0
MIN_DURATION_S = 4.0      # a blocked hold-out of 8 blocks needs several motion features per block
MIN_SAMPLES = 200
_COL = re.compile(r"^(q|tau|qd)(\d+)_(rad|Nm|rad_s)$")
_UNIT = {"q": "rad", "tau": "Nm", "qd": "rad_s"}


@dataclass(frozen=True)
class Recording:
    """t (T,) [s], q (T, n) [rad], tau (T, n) [N m], qd (T, n) [rad/s] or None; source: file name."""

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    qd: np.ndarray | None = None
    source: str = "<recording>"

    @property
    def n(self) -> int:
        return self.q.shape[1]

    @property
    def rate_hz(self) -> float:
        return 1.0 / float(np.median(np.diff(self.t)))

    def check(self) -> None:
        """Raise UserError for non-finite values, non-monotonic time, too low a rate or too short."""
        t = self.t
        if t.shape[0] < 2:
            raise UserError(f"{self.source}: only {t.shape[0]} sample(s); a recording needs at least "
                            f"{MIN_SAMPLES} samples over {MIN_DURATION_S:g} s")
        for name, a in (("time_s", t), ("q", self.q), ("tau", self.tau), ("qd", self.qd)):
            if a is not None and not np.all(np.isfinite(a)):
                row = int(np.argwhere(~np.isfinite(a))[0][0]) + 2
                raise UserError(f"{self.source}: {name} has a value that is not a finite number (row {row})")
        d = np.diff(t)
        if np.any(d <= 0):
            k = int(np.argmax(d <= 0))
            what = "repeats the time of the row before (a duplicated sample? remove it)" if d[k] == 0 else \
                "goes back in time"
            raise UserError(f"{self.source}: time_s is not strictly increasing: row {k + 3} ({float(t[k + 1]):.9g} s) "
                            f"{what}; row {k + 2} has {float(t[k]):.9g} s")
        dur = float(t[-1] - t[0])
        if t.shape[0] < MIN_SAMPLES or dur < MIN_DURATION_S:
            raise UserError(f"{self.source}: too short: {t.shape[0]} samples over {dur:g} s; the detective needs at "
                            f"least {MIN_SAMPLES} samples and {MIN_DURATION_S:g} s (a blocked hold-out in time)")
        if self.rate_hz < MIN_RATE_HZ:
            raise UserError(f"{self.source}: sample rate {self.rate_hz:.3g} Hz (median interval); allowed >= "
                            f"{MIN_RATE_HZ:g} Hz")


def read_recording(path: str | Path) -> Recording:
    """Read and check a recording CSV (see module doc)."""
    p = Path(path)
    src = str(p)
    try:
        with p.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f"recording {src!r}: cannot read it ({e})") from None
    if not rows:
        raise UserError(f"recording {src!r}: empty file")
    header = [h.strip() for h in rows[0]]
    cols: dict[str, dict[int, int]] = {"q": {}, "tau": {}, "qd": {}}
    t_col = None
    for k, h in enumerate(header):
        if h == "time_s":
            t_col = k
            continue
        m = _COL.match(h)
        if not m or _UNIT[m.group(1)] != m.group(3) or int(m.group(2)) < 1:
            raise UserError(f"recording {src!r}: unknown column {h!r}; allowed: time_s, q<i>_rad, tau<i>_Nm, "
                            "qd<i>_rad_s (i = 1..N)")
        idx = int(m.group(2))
        if idx in cols[m.group(1)]:
            raise UserError(f"recording {src!r}: column {h!r} appears twice")
        cols[m.group(1)][idx] = k
    if t_col is None:
        raise UserError(f"recording {src!r}: no time_s column")
    n = len(cols["q"])
    if n == 0:
        raise UserError(f"recording {src!r}: no q<i>_rad column")
    for kind in ("q", "tau") + (("qd",) if cols["qd"] else ()):
        got = sorted(cols[kind])
        if got != list(range(1, n + 1)):
            unit = _UNIT[kind]
            raise UserError(f"recording {src!r}: {kind} columns {', '.join(f'{kind}{i}_{unit}' for i in got)} do not "
                            f"match q1_rad..q{n}_rad (one per joint)")
    try:
        data = np.array([[float(x) for x in r] for r in rows[1:] if r], dtype=float)
    except ValueError as e:
        raise UserError(f"recording {src!r}: a cell is not a number ({e})") from None
    if data.ndim != 2 or data.shape[1] != len(header):
        raise UserError(f"recording {src!r}: every row must have {len(header)} cells")
    pick = lambda kind: data[:, [cols[kind][i] for i in range(1, n + 1)]]  # noqa: E731
    rec = Recording(data[:, t_col], pick("q"), pick("tau"), pick("qd") if cols["qd"] else None, src)
    rec.check()
    return rec


def write_recording(path: str | Path, t, q, tau, qd=None) -> None:
    """Write a recording CSV (the format read_recording reads)."""
    t, q, tau = np.asarray(t, float), np.atleast_2d(q), np.atleast_2d(tau)
    n = q.shape[1]
    head = ["time_s"] + [f"q{i}_rad" for i in range(1, n + 1)] + [f"tau{i}_Nm" for i in range(1, n + 1)]
    parts = [t[:, None], q, tau]
    if qd is not None:
        head += [f"qd{i}_rad_s" for i in range(1, n + 1)]
        parts.append(np.atleast_2d(qd))
    np.savetxt(path, np.hstack(parts), delimiter=",", header=",".join(head), comments="", fmt="%.10g")
