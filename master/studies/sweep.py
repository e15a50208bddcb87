"""Parameter sweeps on Dask distributed: the product of scenario values, one run per worker process.

Each run is one call ``run_fn(scenario, run_dir) -> Path`` (default
``master.job.run.run_scenario``, the full co-simulation) inside a Dask worker process, through
:class:`master.studies.runner.Runner` with one numba thread per run, so N single-threaded workers
use N cores: a ``LocalCluster`` (one worker per core) or, with ``scheduler="tcp://HOST:PORT"``, an
existing cluster.  The swept values come from ``--vary KEY=V1,V2,...`` (:func:`parse_vary`).

Identity and resume: a run is keyed by sha256(scenario.digest() + robomould version)[:16]
and lives in ``OUT/runs/run-<key>/``; its ``done.json`` (written last, atomically) marks it
complete, so re-running a sweep skips finished runs and an interrupted sweep resumes (a run
cut off mid-way continues from its checkpoint when the run function takes ``resume``).
A failed run is reported with its parameters and error, retried once, and the others go
on.  ``OUT/sweep.csv`` is rewritten (atomically) after every finished run, so nothing
computed is lost when the sweep stops.

Metrics of a run (:func:`run_thickness_metrics`, ``master.analysis.thickness.thickness_metrics``): coefficient of variation and
min/max ratio of relative thickness over the 240-point grid, and the thickest / thinnest
angle and thick side of the mid-section ring.  With measurements, the comparison metrics of
``master.compare`` are added with the prefix ``cmp_``.
"""
from __future__ import annotations

import csv
import hashlib
import importlib.util
import itertools
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from robomould.scenario.errors import UserError
from robomould.scenario.schema import Scenario, ScenarioError, parse_value
from robomould.master.studies.runner import THREAD_ENV, Runner, call_in_worker, resolve  # noqa: F401 (THREAD_ENV)

__all__ = ["DEFAULT_RUN_FN", "split_values", "parse_vary", "RunSpec", "plan_sweep", "run_key", "execute_run",
           "run_thickness_metrics", "RunOutcome", "SweepResult", "run_sweep", "summarise", "make_figures",
           "MeasuredSet", "load_measured_dir"]

DEFAULT_RUN_FN = "robomould.master.job.run:run_scenario"
SEED_KEY = "powder.seed"
RUN_CHECKPOINT = "checkpoint.rmstate"  # master.job.run.CHECKPOINT_FILE, written by run_scenario; resumed with resume=True
ANGLE_METRICS = ("thickest_angle_deg", "thinnest_angle_deg", "thick_side_deg", "cmp_best_offset_deg",
                 "cmp_measured_thick_side_deg", "cmp_simulated_thick_side_deg")
CMP_FIELDS = ("rms_diff", "correlation", "swapped", "side_offset_deg", "measured_thick_side_deg",
              "simulated_thick_side_deg", "best_offset_deg", "best_mirror", "best_correlation")


# --- planning -----------------------------------------------------------------------------

def split_values(text: str) -> list[str]:
    """Split on commas outside brackets and quotes (so list values like [1, 2] survive)."""
    out, depth, quote, cur = [], 0, None, []
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur))
    return [t.strip() for t in out]


def parse_vary(text: str) -> tuple[str, list[Any]]:
    """``KEY=V1,V2,...`` (the ``--vary`` option) -> (key, validated values).  Unknown keys and bad
    values raise :class:`ScenarioError` naming them."""
    key, sep, vals = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise UserError(f"--vary {text!r}: expected KEY=V1,V2,... (e.g. motion.rocking_angle_deg=40,50,70,80)")
    tokens = split_values(vals)
    if any(t == "" for t in tokens):
        raise UserError(f"--vary {text!r}: empty value in the list")
    values = [parse_value(key, t) for t in tokens]
    return key, values


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its swept values, full scenario and resume key."""

    index: int
    params: dict
    scenario_toml: str
    key: str

    @property
    def dir_name(self) -> str:
        return f"run-{self.key}"

    def label(self) -> str:
        return ", ".join(f"{k}={_fmt(v)}" for k, v in self.params.items())


def _hashable(v):
    return tuple(v) if isinstance(v, list) else v


def _fmt(v) -> str:
    return json.dumps(v) if isinstance(v, (list, bool)) else str(v)


def run_key(scenario: Scenario, version: str | None = None) -> str:
    """Resume key of a run: hash of the scenario's digest and the robomould version."""
    if version is None:
        from robomould.scenario.provenance import robomould_version
        version = robomould_version()
    return hashlib.sha256(f"{scenario.digest()}|{version}".encode()).hexdigest()[:16]


def plan_sweep(base: Scenario, sets: Sequence[tuple[str, list]], seeds: int | None = None) -> list[RunSpec]:
    """The product of the given values (first key varies slowest); with ``seeds`` = N each
    setting is repeated with powder.seed = base seed + 0..N-1."""
    keys = [k for k, _ in sets]
    dup = {k for k in keys if keys.count(k) > 1}
    if dup:
        raise UserError(f"--vary given twice for {', '.join(sorted(dup))}; give all values in one --vary KEY=V1,V2")
    if seeds is not None:
        if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
            raise UserError(f"--seeds = {seeds!r}: expected an integer >= 1")
        if SEED_KEY in keys:
            raise UserError(f"--seeds and --vary {SEED_KEY}=... both choose the seeds; use one of them")
    axes = [vals for _, vals in sets]
    seed_vals = [base.powder.seed + k for k in range(seeds)] if seeds else [None]
    specs, seen = [], {}
    for combo in itertools.product(*axes):
        for seed in seed_vals:
            params = dict(zip(keys, combo))
            if seed is not None:
                params[SEED_KEY] = seed
            sc = base.with_values(params)
            key = run_key(sc)
            if key in seen:
                raise UserError(f"sweep settings {seen[key]} and {params} give the same scenario")
            seen[key] = params
            specs.append(RunSpec(len(specs), params, sc.to_toml(), key))
    return specs


# --- one run, in a worker -------------------------------------------------------------------

def _parameters(fn) -> set:
    import inspect
    try:
        return set(inspect.signature(fn).parameters)
    except (TypeError, ValueError):
        return set()


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    tmp.replace(path)


def _read_relative(run_dir: Path) -> tuple:
    """(grid points, grid values, ring points, ring values) of RUN_DIR's relative thickness.  A wall
    zone the powder never touched has relative thickness 0 (a hole in the part): valid."""
    from robomould.master.analysis.thickness import read_points_csv
    d = Path(run_dir)
    for name in ("thickness.csv", "ring.csv"):
        if not (d / name).is_file():
            raise UserError(f"run folder {d} has no {name}: the run function did not write it")
    gp, g = read_points_csv(d / "thickness.csv", "relative_thickness", positive="zero")
    rp, r = read_points_csv(d / "ring.csv", "relative_thickness", positive="zero")
    return gp, g, rp, r


def run_thickness_metrics(run_dir: str | Path) -> dict[str, float]:
    """Wall-thickness uniformity of one run from RUN_DIR/thickness.csv and ring.csv
    (``master.analysis.thickness.thickness_metrics``)."""
    from robomould.master.analysis.thickness import thickness_metrics
    _, g, rp, r = _read_relative(Path(run_dir))
    return thickness_metrics(g, rp, r)


# metrics key of a finished run that has no thickness tables: its value says why (status
# "no_thickness" in sweep.csv, recorded as a result and not retried)
NOTE = "note"


def no_thickness_note(sc: Scenario) -> str:
    if sc.mould.geometry != "liner":
        return "no thickness tables: the measurement grid is defined on the built-in liner only (mould.geometry = 'mesh')"
    return ("no thickness tables: in this run the powder never touched the measured zone (the liner's cylindrical "
            "part); a longer run (cosim.end_time_s, motion.periods) or more powder reaches it")


def complete_run(run_fn, scenario_toml: str, run_dir: str, key: str) -> dict:
    """One sweep run into ``run_dir``: call the run function, compute the metrics and write
    ``done.json`` last (it marks the run complete).  Returns the metrics; raises on failure."""
    import os
    import platform

    import numba
    t0 = time.perf_counter()
    d = Path(run_dir)
    d.mkdir(parents=True, exist_ok=True)
    (d / "done.json").unlink(missing_ok=True)
    sc = Scenario.from_toml_text(scenario_toml, f"sweep run {key}")
    (d / "scenario.toml").write_text(scenario_toml)
    fn = resolve(run_fn)
    # a worker has no terminal: silence the run's own progress bar where it has one
    params = _parameters(fn)
    kwargs = {"progress": False} if "progress" in params else {}
    # an interrupted run continues from its checkpoint where the run function can
    if "resume" in params and (d / RUN_CHECKPOINT).is_file():
        kwargs["resume"] = True
    fn(sc, d, **kwargs)
    if (d / "results.h5").is_file() and not (d / "thickness.csv").is_file():
        # the run finished but left no thickness tables: a result of the setting, not a crash
        metrics = {NOTE: no_thickness_note(sc)}
    else:
        metrics = run_thickness_metrics(d)
    from robomould.scenario.provenance import robomould_version
    _write_json(d / "done.json", {"key": key, "robomould_version": robomould_version(), "metrics": metrics,
                                  "wall_s": time.perf_counter() - t0, "host": platform.node(), "pid": os.getpid(),
                                  "numba_threads": numba.get_num_threads()})
    return metrics


def execute_run(run_fn, scenario_toml: str, run_dir: str, key: str, threads: int = 1) -> dict:
    """:func:`complete_run` in this process with ``threads`` numba threads, as a worker runs it:
    {"ok": True, "metrics": ..., "wall_s", "host", ...} or {"ok": False, "error": ..., "traceback": ...}."""
    res = call_in_worker(complete_run, (run_fn, scenario_toml, run_dir, key), threads=threads)
    if res["ok"]:
        res["metrics"] = res.pop("value")
    return res


# --- measurements ---------------------------------------------------------------------------

@dataclass(frozen=True)
class MeasuredSet:
    """Measured files of a sweep: setting (swept values without the seed) -> (file, offset, mirror)."""

    keys: tuple
    files: dict

    def lookup(self, spec: RunSpec):
        return self.files.get(tuple((k, _hashable(spec.params[k])) for k in self.keys))


def load_measured_dir(folder: str | Path, specs: Sequence[RunSpec], base: Scenario, seeded: bool,
                      angle_offset_deg: float = 0.0, mirror: bool = False) -> MeasuredSet:
    """Match one measured CSV to each setting and validate every file before any run starts.

    ``folder/index.csv`` (columns: the swept keys, ``file``, optional ``angle_offset_deg`` and
    ``mirror``) maps settings to files; without it, a one-key sweep matches files whose stem
    (or the part after its last '=') parses to a swept value, e.g. ``40.csv`` or
    ``rocking_angle_deg=40.csv``."""
    from robomould.master.analysis.compare import load_measured
    d = Path(folder)
    if not d.is_dir():
        raise UserError(f"--measured {str(d)!r}: not a folder")
    keys = [k for k in specs[0].params if not (seeded and k == SEED_KEY)]
    settings = {}
    for s in specs:
        settings.setdefault(tuple((k, _hashable(s.params[k])) for k in keys), s)
    files: dict = {}
    index = d / "index.csv"
    if index.is_file():
        with open(index, newline="") as fh:
            rows = list(csv.DictReader(fh))
        cols = set(rows[0]) if rows else set()
        missing = [c for c in keys + ["file"] if c not in cols]
        if missing:
            raise UserError(f"{index}: lacks column(s) {', '.join(missing)}; expected the swept keys and 'file'")
        for n, row in enumerate(rows, start=2):
            try:
                setting = tuple((k, _hashable(parse_value(k, row[k]))) for k in keys)
            except ScenarioError as e:
                raise UserError(f"{index}: line {n}: {e}") from None
            off = float(row.get("angle_offset_deg") or angle_offset_deg)
            mir = str(row.get("mirror") or mirror).strip().lower() in ("1", "true", "yes")
            files[setting] = (d / row["file"].strip(), off, mir)
    else:
        if len(keys) != 1:
            raise UserError(f"--measured {str(d)!r}: a sweep over {len(keys)} keys needs {d}/index.csv "
                            f"(columns {', '.join(keys)}, file)")
        k = keys[0]
        for p in sorted(d.glob("*.csv")):
            token = p.stem.rpartition("=")[2]
            try:
                v = parse_value(k, token)
            except ScenarioError:
                continue
            files[((k, _hashable(v)),)] = (p, angle_offset_deg, mirror)
    matched = {s: f for s, f in files.items() if s in settings}
    if not matched:
        raise UserError(f"--measured {str(d)!r}: no file matches any setting of the sweep "
                        f"({', '.join(settings[s].label() for s in list(settings)[:4])} ...)")
    for s, (p, _, _) in matched.items():
        sc = Scenario.from_toml_text(settings[s].scenario_toml)
        load_measured(p, sc.mould.liner_length_m)  # validate now: errors name the file and line
    return MeasuredSet(tuple(keys), matched)


# --- the sweep ------------------------------------------------------------------------------

@dataclass
class RunOutcome:
    spec: RunSpec
    status: str = "pending"  # done | skipped | failed | pending | no_thickness (finished, no tables: error says why)
    metrics: dict = field(default_factory=dict)
    error: str = ""
    attempts: int = 0
    wall_s: float = float("nan")
    host: str = ""


@dataclass
class SweepResult:
    out_dir: Path
    outcomes: list
    csv_path: Path
    summary_path: Path | None
    figures: list

    @property
    def failed(self) -> list:
        return [o for o in self.outcomes if o.status == "failed"]


class _Progress:
    """A one-line progress bar over runs on stderr (one line per update when not a terminal)."""

    def __init__(self, total: int, enabled: bool = True, stream=None):
        self.total, self.enabled = total, enabled
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.tty = getattr(self.stream, "isatty", lambda: False)()

    def update(self, done: int, skipped: int, failed: int, note: str = "") -> None:
        if not self.enabled:
            return
        n = done + skipped + failed
        el = time.perf_counter() - self.t0
        computed = done + failed
        rate = el / computed if computed else float("nan")
        eta = rate * (self.total - n) if computed else float("nan")
        w = 30
        fill = int(w * n / max(self.total, 1))
        eta_txt = f"{eta:.0f} s" if math.isfinite(eta) else "?"
        line = (f"[{'#' * fill}{'.' * (w - fill)}] {n}/{self.total} runs ({done} done, {skipped} skipped, "
                f"{failed} failed) elapsed {el:.0f} s, ETA {eta_txt}")
        if note:
            self.stream.write(("\r\033[K" if self.tty else "") + note + "\n")
        self.stream.write(("\r\033[K" + line) if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")


def _row(o: RunOutcome, keys: list[str], metric_cols: list[str], out_dir: Path) -> dict:
    r = {"run": o.spec.index, "status": o.status}
    for k in keys:
        r[k] = _fmt(o.spec.params.get(k, ""))
    for m in metric_cols:
        v = o.metrics.get(m, "")
        r[m] = f"{v:.6g}" if isinstance(v, float) else ("undefined" if v is None else v)
    r.update({"attempts": o.attempts, "wall_s": f"{o.wall_s:.3f}" if math.isfinite(o.wall_s) else "",
              "host": o.host, "run_dir": str(Path("runs") / o.spec.dir_name), "error": o.error})
    return r


def _write_csv(path: Path, rows: list[dict]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]) if rows else ["run"])
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def _metric_cols(outcomes) -> list[str]:
    cols = []
    for o in outcomes:
        for m in o.metrics:
            if m not in cols:
                cols.append(m)
    return cols


def run_sweep(base: Scenario, sets: Sequence[tuple[str, list]], out_dir: str | Path, *,
              seeds: int | None = None, scheduler: str | None = None, client=None, n_workers: int | None = None,
              run_fn: Callable | str = DEFAULT_RUN_FN, measured_dir: str | Path | None = None,
              angle_offset_deg: float = 0.0, mirror: bool = False, retries: int = 1, progress: bool = True,
              connect_timeout_s: float = 5.0, worker_wait_s: float = 60.0, figures: bool = True,
              threads: int | None = None) -> SweepResult:
    """Run the sweep (see the module docstring) and write OUT/sweep.csv, OUT/sweep_summary.csv
    (mean and spread per setting when seeded) and the figures.  ``threads``: numba threads per run
    (None: the cores divided among the workers, master.studies.runner.Runner).  ``client``: an existing
    ``distributed.Client`` to use instead of ``scheduler`` / a LocalCluster."""
    out = Path(out_dir)
    specs = plan_sweep(base, sets, seeds)
    from robomould.scenario.build import preflight
    for sp in specs:  # every point's engines refuse a bad value now, not after the first runs
        preflight(Scenario.from_toml_text(sp.scenario_toml, f"sweep run {sp.index}"))
    seeded = seeds is not None
    measured = (load_measured_dir(measured_dir, specs, base, seeded, angle_offset_deg, mirror)
                if measured_dir is not None else None)
    if isinstance(run_fn, str):
        mod = run_fn.partition(":")[0]
        if importlib.util.find_spec(mod) is None:
            raise UserError(f"run function {run_fn!r}: module {mod!r} is not available in this installation")
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    (out / "sweep.toml").write_text(base.to_toml())
    keys = list(specs[0].params)
    from robomould.scenario.provenance import robomould_version
    version = robomould_version()

    outcomes = [RunOutcome(s) for s in specs]
    todo = []
    for o in outcomes:
        done = out / "runs" / o.spec.dir_name / "done.json"
        if done.is_file():
            try:
                info = json.loads(done.read_text())
                if info.get("key") == o.spec.key and info.get("robomould_version") == version:
                    o.status, o.metrics = "skipped", dict(info["metrics"])
                    if NOTE in o.metrics:
                        o.status, o.error = "no_thickness", str(o.metrics.pop(NOTE))
                    o.wall_s, o.host = float(info.get("wall_s", math.nan)), str(info.get("host", ""))
                    continue
            except (ValueError, KeyError):
                pass  # a damaged marker: run again
        todo.append(o)

    bar = _Progress(len(outcomes), progress)

    def add_compare(o: RunOutcome) -> None:
        if measured is None or o.status not in ("done", "skipped"):
            return
        hit = measured.lookup(o.spec)
        if hit is None:
            return
        from robomould.master.analysis.compare import compare_run
        p, off, mir = hit
        try:
            c, _ = compare_run(out / "runs" / o.spec.dir_name, p, out / "runs" / o.spec.dir_name / "compare", off, mir)
        except UserError as e:
            o.error = f"compare with {p.name}: {e}"
            return
        cd = c.as_dict()
        o.metrics.update({f"cmp_{k}": cd[k] for k in CMP_FIELDS})
        o.metrics["cmp_file"] = p.name

    def flush() -> None:
        cols = _metric_cols(outcomes)
        _write_csv(out / "sweep.csv", [_row(o, keys, cols, out) for o in outcomes])

    def counts():
        return (sum(o.status == "done" for o in outcomes), sum(o.status == "skipped" for o in outcomes),
                sum(o.status == "failed" for o in outcomes))

    for o in outcomes:
        if o.status == "skipped":
            add_compare(o)
    flush()
    bar.update(*counts(), note=f"{len(outcomes) - len(todo)} of {len(outcomes)} runs already complete in {out}"
               if len(todo) < len(outcomes) else "")

    if todo:
        try:
            with Runner(client=client, scheduler=scheduler, n_workers=n_workers, threads=threads,
                        connect_timeout_s=connect_timeout_s, worker_wait_s=worker_wait_s) as runner:
                for o in todo:
                    o.attempts = 1
                    _submit(runner, run_fn, o, out)
                for o, res in runner.completed():
                    if res.get("ok"):
                        o.status, o.metrics, o.wall_s, o.host, o.error = "done", res["value"], res["wall_s"], \
                            res["host"], ""
                        note = ""
                        if NOTE in o.metrics:
                            o.status, o.error = "no_thickness", str(o.metrics.pop(NOTE))
                            note = f"run {o.spec.index} ({o.spec.label()}): {o.error}"
                        add_compare(o)
                    else:
                        o.error = res["error"]
                        if o.attempts <= retries:
                            note = f"run {o.spec.index} ({o.spec.label()}) failed: {o.error}; retrying"
                            o.attempts += 1
                            _submit(runner, run_fn, o, out)
                            bar.update(*counts(), note=note)
                            continue
                        o.status, o.wall_s, o.host = "failed", res.get("wall_s", math.nan), res.get("host", "")
                        note = f"run {o.spec.index} ({o.spec.label()}) FAILED after {o.attempts} attempts: {o.error}"
                    flush()
                    bar.update(*counts(), note=note)
        finally:
            flush()
            bar.close()
    else:
        bar.close()

    summary = summarise(outcomes, keys, seeded, out / "sweep_summary.csv") if seeded else None
    figs = make_figures(outcomes, keys, seeded, out) if figures else []
    return SweepResult(out, outcomes, out / "sweep.csv", summary, figs)


def _submit(runner: Runner, run_fn, o: RunOutcome, out: Path) -> None:
    runner.submit(o, complete_run, run_fn, o.spec.scenario_toml, str((out / "runs" / o.spec.dir_name).resolve()),
                  o.spec.key, key=f"robomould-run-{o.spec.key}-try{o.attempts}")


# --- summaries and figures ------------------------------------------------------------------

def _circ_stats(deg: np.ndarray) -> tuple[float, float]:
    z = np.exp(1j * np.radians(deg))
    m = z.mean()
    r = min(abs(m), 1.0)
    std = math.degrees(math.sqrt(-2.0 * math.log(r))) if r > 0 else float("inf")
    return float(np.mod(np.degrees(np.angle(m)), 360.0)), std


def _groups(outcomes, keys, seeded):
    groups: dict = {}
    for o in outcomes:
        if o.status not in ("done", "skipped"):
            continue
        g = tuple((k, _hashable(o.spec.params[k])) for k in keys if not (seeded and k == SEED_KEY))
        groups.setdefault(g, []).append(o)
    return groups


def summarise(outcomes, keys, seeded: bool, path: Path) -> Path:
    """Per setting: number of finished seeds and mean / std (circular for angles, in deg) of
    every numeric metric, to OUT/sweep_summary.csv."""
    rows = []
    for g, os_ in _groups(outcomes, keys, seeded).items():
        row = {k: _fmt(v) for k, v in g}
        row["n_seeds"] = len(os_)
        for m in _metric_cols(os_):
            vals = [o.metrics.get(m) for o in os_]
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
                continue
            x = np.asarray(vals, float)
            if m in ANGLE_METRICS:
                mean, std = _circ_stats(x)
            else:
                mean, std = float(x.mean()), float(x.std(ddof=1)) if x.size > 1 else float("nan")
            row[f"{m}_mean"] = f"{mean:.6g}"
            row[f"{m}_std"] = f"{std:.6g}"
        rows.append(row)
    _write_csv(path, rows)
    return path


def make_figures(outcomes, keys, seeded: bool, out: Path) -> list[Path]:
    """sweep_heatmaps.png (unwrapped heatmaps per setting, seeds averaged; the paper's Figure 7)
    and sweep_rings.png (mid-section profiles overlaid, +- std over seeds; its Figure 8)."""
    from robomould.master.analysis import plots
    panels, curves = [], []
    for g, os_ in _groups(outcomes, keys, seeded).items():
        title = ", ".join(f"{k.rpartition('.')[2]}={_fmt(v)}" for k, v in g) or "base"
        grids, rings = [], []
        for o in os_:
            # the tables the metrics were computed from, read by the same rule (zeros are holes)
            gp, gv, rp, rv = _read_relative(out / "runs" / o.spec.dir_name)
            grids.append(gv)
            rings.append(rv)
        n = f" ({len(os_)} seeds)" if seeded else ""
        panels.append((title + n, gp, np.mean(grids, axis=0)))
        curves.append((rp.angle_deg, np.mean(rings, axis=0), title,
                       np.std(rings, axis=0, ddof=1) if len(rings) > 1 else None))
    if not panels:
        return []
    return [plots.heatmap_grid_figure(panels, out / "sweep_heatmaps.png", suptitle="relative wall thickness"),
            plots.profiles_figure(curves, out / "sweep_rings.png", title="mid-section circumference profile")]
