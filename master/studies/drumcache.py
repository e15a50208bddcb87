"""Single-speed drum simulations kept in a content-addressed cache, the missing ones computed on
Dask workers (``master.studies.runner.Runner``).

One entry is one run of ``dem.drum.run_drum`` at one speed from a fresh fill: its key is the
SHA-256 of the effective powder (the DemParams the drum runs, after the candidate's values are
applied to the base powder), the cell, the protocol, the rpm, the seed and the source digest of
the DEM engine (``jitcache.package_digest`` of dem/, so an edited engine never serves old runs).
Runs are kept per speed, not per speed list, so a table at other speeds, a resumed diagnosis or
another table against the same nominal powder re-uses every run it shares; a file
``DIR/<key>.json`` holds {daor_deg, daor_std_deg, images, cohesive_index, steady, wall_s, key
inputs}, or {ok: false, error} for a run that failed (deterministic too: not repeated).  Nothing computed is lost: each entry is written (atomically) as its task finishes.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import asdict
from pathlib import Path

__all__ = ["DrumRuns", "run_one_speed"]

_DEM_DIGEST: str | None = None


def _dem_digest() -> str:
    global _DEM_DIGEST
    if _DEM_DIGEST is None:
        from robomould import dem
        from robomould.jitcache import package_digest
        _DEM_DIGEST = package_digest(Path(dem.__file__).parent)
    return _DEM_DIGEST


def run_one_speed(values: dict, powder_toml_text: str, radius_m: float, cell: dict, protocol: dict, rpm: float,
                  seed: int) -> dict:
    """One speed of the drum for one candidate (master.studies.drum.candidate_daor, no files)."""
    from robomould.master.studies.drum import candidate_daor
    r = candidate_daor(values, powder_toml_text, radius_m, cell, protocol, [float(rpm)], int(seed))
    return {"daor_deg": float(r["daor"][0]), "daor_std_deg": float(r["std"][0]), "images": int(r["n"][0]),
            "cohesive_index": float(r["ci"][0]), "steady": bool(r["steady"][0])}


class DrumRuns:
    """The cache folder and the runner for one base powder, radius, cell and protocol.

    ``get(requests)`` with requests ``(values, rpm, seed)`` returns one result dict per request (in
    the order given), computing only the missing ones, in parallel; ``ran`` / ``reused`` count the
    runs computed / taken from the cache, ``wall_s`` the workers' seconds of the computed ones,
    ``cpu_s`` their CPU seconds.
    """

    def __init__(self, cache_dir, base_toml: str, radius_m: float, cell, protocol, *, runner=None,
                 runner_kw: dict | None = None, progress=None):
        self.dir = Path(cache_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.base_toml, self.radius_m = base_toml, float(radius_m)
        self.cell = cell if isinstance(cell, dict) else asdict(cell)
        self.protocol = protocol if isinstance(protocol, dict) else asdict(protocol)
        self._runner, self._runner_kw = runner, dict(runner_kw or {})
        self._own_runner = runner is None
        self.say = progress or (lambda msg: None)
        self.ran = self.reused = 0
        self.wall_s = 0.0
        self.cpu_s = 0.0     # the computed runs' CPU seconds (their wall_s grows with the machine's load)
        self.failed: list[str] = []

    # ------------------------------------------------------------------ keys
    def key(self, values: dict, rpm: float, seed: int) -> str:
        """Content address of one run (module doc)."""
        from robomould.master.studies.drum import drum_powder, material_overrides
        from robomould.scenario.schema import Scenario
        sc = Scenario.from_toml_text(self.base_toml, "drum base powder")
        sc = sc.with_values(material_overrides({f"powder.{k}": float(v) for k, v in values.items() if k != "mu_pw"}))
        cell = dict(self.cell)
        if "mu_pw" in values:
            cell["mu_wall"] = float(values["mu_pw"])
        params = asdict(drum_powder(sc, self.radius_m))
        blob = json.dumps({"powder": params, "cell": cell, "protocol": self.protocol, "rpm": float(rpm),
                           "seed": int(seed), "dem": _dem_digest()}, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:24]

    def _path(self, k: str) -> Path:
        return self.dir / f"{k}.json"

    def _load(self, k: str):
        p = self._path(k)
        if p.is_file():
            try:
                return json.loads(p.read_text())
            except (OSError, ValueError):
                return None     # a damaged entry is recomputed
        return None

    def _store(self, k: str, res: dict) -> None:
        tmp = self._path(k).with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(json.dumps(res, sort_keys=True))
        tmp.replace(self._path(k))

    # ------------------------------------------------------------------ runs
    def runner(self):
        """The runner (started on first use); another cell's DrumRuns may share it (runner=...)."""
        return self._get_runner()

    def _get_runner(self):
        if self._runner is None:
            from robomould.master.studies.runner import Runner
            self._runner = Runner(**self._runner_kw)
        return self._runner

    def get(self, requests) -> list[dict | None]:
        """Results of ``(values, rpm, seed)`` requests (module doc); None for a failed run."""
        reqs = [(dict(v), float(r), int(s)) for v, r, s in requests]
        keys = [self.key(*q) for q in reqs]
        out: dict[str, dict | None] = {}
        todo = []
        for k, q in zip(keys, reqs):
            if k in out:
                continue
            hit = self._load(k)
            if hit is not None:
                out[k] = hit if hit.get("ok", True) else None
                self.reused += 1
            else:
                out[k] = None
                todo.append((k, q))
        if todo:
            run = self._get_runner()
            t0 = time.perf_counter()
            for k, (v, r, s) in todo:
                run.submit(k, run_one_speed, v, self.base_toml, self.radius_m, self.cell, self.protocol, r, s,
                           key=f"robomould-drumrun-{k}-{time.time_ns()}")
            for k, res in run.completed():
                if res.get("ok"):
                    val = dict(res["value"], wall_s=float(res["wall_s"]), cpu_s=float(res.get("cpu_s", "nan")))
                    q = next(q for kk, q in todo if kk == k)
                    val.update(values=q[0], rpm=q[1], seed=q[2])
                    self._store(k, val)
                    out[k] = val
                    self.ran += 1
                    self.wall_s += float(res["wall_s"])
                    self.cpu_s += float(res.get("cpu_s", 0.0))
                    self.say(f"  drum run {', '.join(f'{a}={b:.4g}' for a, b in q[0].items()) or 'nominal'} "
                             f"{q[1]:g} rpm seed {q[2]}: DAOR {val['daor_deg']:.2f} +- {val['daor_std_deg']:.2f} deg "
                             f"({val['wall_s']:.1f} s)")
                else:
                    # a failed run (e.g. no interface to fit in a clumped bed) is as reproducible as a
                    # good one: kept too, so it is not repeated; get() returns None for it
                    err = str(res.get("error"))
                    self.failed.append(err)
                    self._store(k, {"ok": False, "error": err})
                    self.ran += 1
                    self.wall_s += float(res.get("wall_s") or 0.0)
            self.elapsed_s = time.perf_counter() - t0
        return [out[k] for k in keys]

    def close(self) -> None:
        if self._own_runner and self._runner is not None:
            self._runner.close()
            self._runner = None
