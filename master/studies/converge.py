"""Convergence of the co-simulation in the coupling interval (``robomould converge``).

For a scenario, run the co-simulation at a sequence of halving intervals (e.g. 8, 4, 2,
1 ms), each sampled at the same fixed output rate (the largest interval, so the samples do
not depend on the interval), and compare:

- mean and RMS of the powder wrench over the run (force and torque, world axes);
- RMS of the joint-5 and joint-6 torques;
- the mid-section ring profile (relative thickness at the 36 points).

Successive differences |m(h) - m(h/2)| should shrink until they reach the statistical
noise floor of the granular flow, measured by repeating the run at the reference
(default) interval with other seeds (the spread of each metric over seeds).  A metric has
converged at interval h when its successive difference is below ``noise_factor`` times the
noise floor of a difference (sqrt(2) x the seed spread: both runs carry their own noise).
The observed order between three intervals is log2(d1/d2).

The runs are independent: ``robomould converge`` runs them one after the other in its own process,
or with ``--workers N`` / ``--scheduler ADDRESS`` side by side on Dask workers
(``master.studies.runner.Runner``), one numba thread each as the scenario says.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from robomould.scenario.errors import UserError
from robomould.scenario.schema import Scenario
from robomould.scenario.ticks import exact_ticks

METRICS = ("force_mean_N", "force_rms_N", "torque_mean_Nm", "torque_rms_Nm", "tau5_rms_Nm", "tau6_rms_Nm",
           "ring_profile")


def sampling_interval(intervals: Sequence[float]) -> float:
    """The common sampling interval: the largest interval, which every other must divide."""
    big = max(intervals)
    kb = exact_ticks(big, "interval")
    for h in intervals:
        if kb % exact_ticks(h, "interval"):
            raise UserError(f"converge intervals: {h} s does not divide {big} s; use halving intervals "
                            "(e.g. 0.008 0.004 0.002 0.001)")
    return big


def wrench_and_ring_metrics(run_dir: Path, skip_s: float = 0.0) -> dict[str, np.ndarray | float]:
    """Convergence metrics of one run (METRICS): mean and RMS of the powder wrench, RMS of the J5/J6
    torques from its results.h5, and the ring profile from ring.csv (samples at t >= skip_s)."""
    import h5py

    from robomould.master.analysis.thickness import read_points_csv
    with h5py.File(run_dir / "results.h5", "r") as f:
        t = f["time"][()]
        w = f["powder/wrench"][()]
        tau = f["robot/tau"][()]
    sel = t >= skip_s
    w, tau = w[sel], tau[sel]
    fnorm, tnorm = np.linalg.norm(w[:, :3], axis=1), np.linalg.norm(w[:, 3:], axis=1)
    out: dict[str, np.ndarray | float] = {
        "force_mean_N": float(np.linalg.norm(w[:, :3].mean(axis=0))),
        "force_rms_N": float(np.sqrt(np.mean(fnorm ** 2))),
        "torque_mean_Nm": float(np.linalg.norm(w[:, 3:].mean(axis=0))),
        "torque_rms_Nm": float(np.sqrt(np.mean(tnorm ** 2))),
        "tau5_rms_Nm": float(np.sqrt(np.mean(tau[:, 4] ** 2))),
        "tau6_rms_Nm": float(np.sqrt(np.mean(tau[:, 5] ** 2))),
    }
    ring = run_dir / "ring.csv"
    if ring.is_file():
        _, values = read_points_csv(ring, "relative_thickness", positive=False)
        out["ring_profile"] = np.asarray(values, dtype=float)
    return out


def distance(a, b) -> float:
    """|a - b| for scalars, RMS difference for profiles."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.sqrt(np.mean((a - b) ** 2)))


@dataclass
class ConvergenceStudy:
    intervals: list[float]
    metrics: list[dict]                       # per interval, finest last
    noise: dict[str, float] = field(default_factory=dict)   # seed spread at the reference interval
    one_way: dict | None = None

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


def _one_run(run, scenario_toml: str, run_dir: str, one_way: bool) -> str:
    """One run of the study in a Dask worker (no progress bar: a worker has no terminal)."""
    kw = {"one_way": True} if one_way else {}
    run(Scenario.from_toml_text(scenario_toml, f"converge run {run_dir}"), Path(run_dir), progress=False, **kw)
    return run_dir


def _plan(scenario: Scenario, intervals: Sequence[float], reference: float | None, seeds: int, one_way: bool,
          out_dir: Path):
    """Every run of the study as (folder, scenario, one-way), all scenarios built (so validated)
    here, before the first run: a bad interval is refused before minutes of work, not after."""
    intervals = [float(h) for h in intervals]
    from robomould.scenario.schema import SCHEMA
    for h in intervals:  # the schema's range first: 0 or a negative interval, named
        SCHEMA["cosim"]["coupling_interval_s"].validate("converge interval (cosim.coupling_interval_s)", h)
    intervals = sorted(intervals, reverse=True)
    if len(set(intervals)) != len(intervals):
        raise UserError(f"converge intervals {intervals}: an interval is given twice")
    if len(intervals) < 3:
        raise UserError(f"converge: {len(intervals)} intervals given; at least 3 are needed for an order")
    sample = sampling_interval(intervals)
    reference = scenario.cosim.coupling_interval_s if reference is None else reference
    if reference not in intervals:
        raise UserError(f"converge: reference interval {reference} s is not among the intervals {intervals}")
    base = scenario.with_values({"cosim.output_interval_s": sample}, explicit=False)
    # (folder, scenario, one-way) of every run: the intervals, the other seeds, the one-way run
    jobs = [(out_dir / f"interval_{h * 1e3:g}ms", base.with_values({"cosim.coupling_interval_s": h}), False)
            for h in intervals]
    jobs += [(out_dir / f"seed_{s}", base.with_values({"cosim.coupling_interval_s": reference,
                                                       "powder.seed": scenario.powder.seed + s}), False)
             for s in range(1, seeds)]
    if one_way:
        jobs.append((out_dir / "one_way", base.with_values({"cosim.coupling_interval_s": reference}), True))
    return jobs, intervals, reference


def check_plan(scenario: Scenario, intervals: Sequence[float], reference: float | None = None, seeds: int = 2) -> None:
    """Refuse a study whose intervals, reference or seeds are invalid, without running anything."""
    _plan(scenario, intervals, reference, seeds, True, Path("."))


def study(scenario: Scenario, intervals: Sequence[float], out_dir: Path, *, seeds: int = 2,
          reference: float | None = None, one_way: bool = True, skip_s: float = 0.0,
          run: Callable | None = None, progress: bool = False, runner=None) -> ConvergenceStudy:
    """Run the study (each run in out_dir/<label>, the FMUs built once into out_dir/fmus);
    returns the table.  ``run(scenario, dir, progress=, one_way=)`` defaults to the main job.
    The runs are independent: one after the other in this process, or side by side on the Dask
    workers of ``runner`` (a :class:`master.studies.runner.Runner`; ``run`` importable there)."""
    out_dir = Path(out_dir)
    if run is None:
        import functools

        from robomould.master.job.run import ensure_fmus, run_scenario
        if runner is not None:
            ensure_fmus(out_dir / "fmus")  # once, here: workers building them side by side would race
        run = functools.partial(run_scenario, fmu_dir=out_dir / "fmus")
    jobs, intervals, reference = _plan(scenario, intervals, reference, seeds, one_way, out_dir)
    if runner is None:
        for d, sc, ow in jobs:
            run(sc, d, progress=progress, **({"one_way": True} if ow else {}))
    else:
        for d, sc, ow in jobs:
            runner.submit(d, _one_run, run, sc.to_toml(), str(d), ow)
        failed = [f"{d.name}: {res['error']}" for d, res in runner.completed() if not res["ok"]]
        if failed:
            raise UserError("converge: run(s) failed: " + "; ".join(failed))
    metrics = [wrench_and_ring_metrics(d, skip_s) for d, _, _ in jobs[:len(intervals)]]
    res = ConvergenceStudy(intervals, metrics)
    ref_metrics = [metrics[intervals.index(reference)]]
    ref_metrics += [wrench_and_ring_metrics(d, skip_s) for d, _, _ in jobs[len(intervals):len(intervals) + seeds - 1]]
    if len(ref_metrics) > 1:
        for k in METRICS:
            if all(k in m for m in ref_metrics):
                # spread of a single run: RMS distance of each seed's value from the seeds' mean
                vals = [np.asarray(m[k], float) for m in ref_metrics]
                mean = np.mean(vals, axis=0)
                res.noise[k] = float(np.sqrt(np.mean([distance(v, mean) ** 2 for v in vals])
                                             * len(vals) / (len(vals) - 1)))
    if one_way:
        res.one_way = wrench_and_ring_metrics(jobs[-1][0], skip_s)
    return res


def write_table(res: ConvergenceStudy, path: Path) -> Path:
    diffs = res.differences()
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["interval_s"] + [k for k in METRICS if k != "ring_profile"]
                   + [f"diff_{k}" for k in diffs])
        for i, h in enumerate(res.intervals):
            row = [h] + [res.metrics[i].get(k, "") for k in METRICS if k != "ring_profile"]
            row += [diffs[k][i - 1] if i > 0 else "" for k in diffs]
            w.writerow(row)
        w.writerow(["noise_floor"] + [res.noise.get(k, "") for k in METRICS if k != "ring_profile"]
                   + [res.noise.get(k, "") for k in diffs])
        if res.one_way is not None:
            w.writerow(["one_way"] + [res.one_way.get(k, "") for k in METRICS if k != "ring_profile"]
                       + [distance(res.one_way[k], res.metrics[-1][k]) if k in res.one_way else ""
                          for k in diffs])
    return path


def plot(res: ConvergenceStudy, path: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robomould.master.analysis import plots
    diffs = res.differences()
    fig, ax = plt.subplots(figsize=(7, 5))
    h = np.array(res.intervals[1:]) * 1e3
    for k, d in diffs.items():
        line, = ax.loglog(h, np.maximum(d, 1e-30), "o-", label=k)
        if k in res.noise:
            ax.axhline(res.noise[k], color=line.get_color(), ls=":", lw=0.8)
    ax.set_xlabel("finer interval of the pair [ms]")
    ax.set_ylabel("successive difference (dotted: seed noise floor)")
    ax.set_title("convergence in the coupling interval")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return plots.save(fig, path)
