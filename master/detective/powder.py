"""``--run RUN_DIR``: the powder wrench of a co-simulation run acting on the mould in the nominal model.

The run's results.h5 (master/job/run.py, scenario/h5series.py) holds ``time`` [s from the start of
the motion], ``powder/wrench`` (n, 6) [N, N m] -- the force and the torque about M's origin the
powder exerts on the mould, world axes -- and ``robot/q`` (n, 6) [rad], the joint angles of the run.
With it the nominal drive torque is that of robot/simulate.py's plant,

    tau = ID(q, q', q'') - J_M(q)^T w(t_run),

J_M the geometric Jacobian of M's origin (world axes, linear rows first, robot/kinematics.py) and w
the wrench linearly interpolated in the run's time (zero outside it).

Time alignment: the recording's clock has an unknown origin.  The rule is that the recording and the
run perform the same motion, so the run time of the recording's first sample is the shift t0 that
best matches the recorded positions to the run's (least squares over the overlap, a coarse grid over
the run's span at the run's output interval, then a parabola through the best three); without
``robot/q`` in the run (or when its motion does not match: RMS misfit over 1e-3 rad) it is a
one-line error rather than a silent guess.  Only scenario models (the run's FANUC) take a run.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from robomould.scenario.errors import UserError

__all__ = ["RunWrench", "load_run_wrench", "align", "MAX_MISFIT_RAD"]

MAX_MISFIT_RAD = 1e-3


class RunWrench:
    """t (m,) [s run time], wrench (m, 6) [N, N m] on M (world), q (m, 6) [rad]; ``offset`` [s]: run
    time of the recording's first sample once aligned; ``source``."""

    def __init__(self, t, wrench, q, source):
        self.t, self.wrench, self.q, self.source = t, wrench, q, source
        self.offset: float | None = None
        self.misfit_rad: float | None = None

    def at(self, t_run) -> np.ndarray:
        """The wrench (k, 6) at run times t_run (linear interpolation, zero outside the run)."""
        return np.stack([np.interp(t_run, self.t, self.wrench[:, c], left=0.0, right=0.0) for c in range(6)], axis=1)

    def torque(self, model, t_rec, q) -> np.ndarray:
        """-J_M(q)^T w (k, 6) [N m] at recording times t_rec [s from its first sample] and positions q."""
        from robomould.robot.kinematics import jacobian
        w = self.at(np.asarray(t_rec, float) + self.offset)
        return np.array([-jacobian(model, q[k]).T @ w[k] for k in range(q.shape[0])])


def load_run_wrench(run_dir) -> RunWrench:
    """Read RUN_DIR/results.h5's time, powder/wrench and robot/q (module doc); one-line errors."""
    from robomould.scenario.h5series import read_series
    d = Path(run_dir)
    h5 = d / "results.h5"
    if not d.is_dir():
        raise UserError(f"--run {str(d)!r}: no such folder")
    if not h5.is_file():
        raise UserError(f"--run {str(d)!r}: no results.h5 (is it a run folder of 'robomould run'?)")
    try:
        s = read_series(h5)
    except OSError as e:
        raise UserError(f"--run {str(h5)!r}: cannot be read as HDF5 ({e})") from None
    for key, shape in (("time", 1), ("powder/wrench", 2), ("robot/q", 2)):
        if key not in s or np.ndim(s[key]) != shape:
            raise UserError(f"--run {str(h5)!r}: no {key} series (the run's wrench and motion are needed)")
    t, w, q = (np.asarray(s[k], float) for k in ("time", "powder/wrench", "robot/q"))
    if t.size < 2 or w.shape != (t.size, 6) or q.shape != (t.size, 6) or np.any(np.diff(t) <= 0):
        raise UserError(f"--run {str(h5)!r}: time, powder/wrench (n, 6) and robot/q (n, 6) must have one "
                        "increasing time axis")
    return RunWrench(t, w, q, str(h5))


def align(run: RunWrench, t_rec, q_rec) -> float:
    """Run time of the recording's first sample (module doc); sets run.offset and run.misfit_rad."""
    t_rec = np.asarray(t_rec, float) - float(t_rec[0])
    dur = float(t_rec[-1])
    span = float(run.t[-1] - run.t[0])
    if span < dur:
        raise UserError(f"--run {run.source}: the run covers {span:g} s, the recording {dur:g} s; the run must "
                        "cover the whole recording")
    step = float(np.median(np.diff(run.t)))
    sub = np.linspace(0, t_rec.size - 1, min(t_rec.size, 400)).astype(int)

    def misfit(t0):
        qs = np.stack([np.interp(t_rec[sub] + t0, run.t, run.q[:, j]) for j in range(6)], axis=1)
        return float(np.mean((qs - q_rec[sub]) ** 2))
    grid = np.arange(run.t[0], run.t[-1] - dur + 0.5 * step, step)
    m = np.array([misfit(g) for g in grid])
    k = int(np.argmin(m))
    t0 = float(grid[k])
    if 0 < k < grid.size - 1:
        a, b, c = m[k - 1], m[k], m[k + 1]
        den = a - 2 * b + c
        if den > 0:
            t0 += 0.5 * step * (a - c) / den
    run.offset = t0
    run.misfit_rad = float(np.sqrt(min(misfit(t0), m[k])))
    if run.misfit_rad > MAX_MISFIT_RAD:
        raise UserError(f"--run {run.source}: the recorded motion matches the run's nowhere (best RMS misfit "
                        f"{run.misfit_rad:.3g} rad at run time {t0:.4g} s; allowed {MAX_MISFIT_RAD:g} rad): "
                        "not a recording of this run's motion")
    return t0
