"""A seed gives the same run: in a process that compiles the DEM kernels, in one that loads them
from numba's cache, and on one or two threads.

Found 2026-12-15: the force pass is compiled with fastmath licences (FMA contraction among them),
and numba's freshly compiled kernels and the same kernels loaded from its cache round differently
(numba issue #10617 reports the same split for parallel=True code), so the first run after an
install left this very sequence at step 143 and every later run differed from it.  Since then
``DemSim`` fills the cache from a child process first (dem/kernel_cache.py) and only ever runs
cache-loaded kernels.  With the warm-up switched off (ROBOMOULD_DEM_WARMUP=1 in the environment,
the child's own flag) this test fails; without the "contract" licence it passes either way, at
about 13 % of the force pass's speed.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# the default liner's bed: fill with the scenario's seed, then single steps (the sequence that diverged)
SCRIPT = r"""
import hashlib, sys, numpy as np
if "ahead" in sys.argv:  # as the main job: the warm-up child started before anything else is set up
    from robomould.dem.kernel_cache import start_warmup
    assert start_warmup() == ("cold" in sys.argv)
from robomould.scenario.schema import Scenario
from robomould.scenario.build import make_dem
sc = Scenario.load(None, {})
sim = make_dem(sc)
sim.place_walls(np.array([1.6, 0.0, 1.2]), np.array([1.0, 0, 0, 0]))
sim.fill(mass=sc.powder.mass_kg, seed=7)
for k in range(400):
    sim.advance(n_steps=1, trajectory=None)
h = hashlib.sha256()
for a in (sim.state.x, sim.state.v, sim.state.omega, sim.state.force, sim.face_maps()["mould"]["impulse"]):
    h.update(np.ascontiguousarray(a).tobytes())
print("HASH", h.hexdigest(), sim.n_rebuilds)
"""


def _run(cache: Path, threads: int, *flags: str) -> str:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), NUMBA_NUM_THREADS=str(threads),
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", SCRIPT, *flags], capture_output=True, text=True, env=env, cwd=ROOT,
                         timeout=900)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("HASH")]
    assert out.returncode == 0 and lines, out.stderr[-3000:]
    return lines[0]


def test_compiled_and_cached_kernels_give_the_same_run(tmp_path):
    """One cold compile serves every check (each costs ~50 s on 2 cores): the main job's early start
    (start_warmup compiles in a child while the robot and FMUs are set up; ensure_cached waits for
    it) on an empty cache; then a process that loads the kernels, on one and two threads, and the
    early start on the warm cache (it starts nothing).  The cold path without the early start is
    the slow test below."""
    cache = tmp_path / "numba_cache"
    compiled = _run(cache, 1, "ahead", "cold")     # empty cache: the warm-up child compiles
    assert any(cache.rglob("*.nbi")), "the kernels were not cached"
    cached = _run(cache, 1)                         # the same kernels loaded from the cache
    two_threads = _run(cache, 2)
    ahead_warm = _run(cache, 1, "ahead")            # warm: start_warmup starts nothing
    assert compiled == cached, "a process that compiles the kernels and one that loads them disagree"
    assert cached == two_threads, "the run depends on the number of threads"
    assert ahead_warm == cached
    assert int(compiled.split()[2]) > 0  # the sequence crossed neighbour-list rebuilds


@pytest.mark.slow
def test_a_cold_cache_without_the_early_start_gives_the_same_run(tmp_path):
    """DemSim's own ensure_cached on an empty cache (no start_warmup before it): the same run."""
    compiled = _run(tmp_path / "numba_cache", 1)
    cached = _run(tmp_path / "numba_cache", 1)
    assert compiled == cached
