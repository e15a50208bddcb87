"""Fill numba's cache of the DEM kernels from a separate process, so that every simulation runs
cache-loaded code.

Why: the force pass is compiled with fastmath licences, FMA contraction among them (about 13 %
of its speed on this project's machine).  numba's freshly compiled code and the same functions
loaded from its cache then round differently (numba issue #10617 reports the same split for
parallel code), so a process that compiled the kernels did not make the run that every later
process, loading them, makes: a seed did not give one run.  Runs that load the kernels agree
bit for bit whichever program filled the cache (checked with the bench drum filling it for the
default liner's sequence).

:func:`ensure_cached` (called by ``DemSim`` once per process, before any kernel runs) looks up
numba's cache index of the fastmath kernels; when it is empty or stale (the source changed) it
runs dem/warmup.py in two child processes side by side -- small drums that call every kernel with
the argument types ``DemSim`` uses, the step kernels in one, the motion, list and fill kernels in
the other -- and waits for them; this process then loads the kernels from the cache.  Where no
Python executable can run it (an FMU inside a host program that embeds Python) or the cache is
not writable, the process compiles as before (tests/test_dem_reproducible.py checks the path).
"""
from __future__ import annotations

import logging
import os
import subprocess
import sys
import time
from pathlib import Path

log = logging.getLogger("robomould.dem")
_ENV_FLAG = "ROBOMOULD_DEM_WARMUP"
_checked = False
#: wall time [s] this process spent waiting for the warm-up child to compile the kernels (0 when cached)
compile_s = 0.0
_booked_s = 0.0


def take_compile_s() -> float:
    """The compile wait not yet booked by a DemSim (each second is booked once per process)."""
    global _booked_s
    t, _booked_s = compile_s - _booked_s, compile_s
    return t


def _fastmath_kernels():
    from robomould.dem import kernels
    return [kernels.compute_forces, kernels.run_steps]


def _in_cache(dispatcher) -> bool:
    """True when numba's cache index of ``dispatcher`` holds an entry for the current source (True
    too where numba offers no cache index to look at: nothing then can be done about it)."""
    try:
        cache_file = dispatcher._cache._cache_file
    except AttributeError:  # caching off (NullCache) or a numba without this layout
        return True
    try:
        return bool(cache_file._load_index())
    except Exception:  # unreadable index: numba itself will recompile
        return False


#: the warm-up children started ahead by :func:`start_warmup` ([Popen], start time), or None
_ahead = None


def _child_command(part: str):
    exe = sys.executable
    if not exe or not Path(exe).name.lower().startswith(("python", "pypy")):
        return None, None
    # the child imports this very source tree as robomould.dem, not another installed copy: the
    # namespace robomould is pointed at the folder that holds dem/ (a tree or site-packages)
    root = str(Path(__file__).resolve().parents[1])
    child = ("import sys, types; ns = types.ModuleType('robomould'); ns.__path__ = [sys.argv[1]]; "
             "sys.modules['robomould'] = ns; from robomould.dem import warmup; "
             f"warmup.exercise_{part}()")
    return [exe, "-c", child, root], root


def _spawn():
    """The warm-up children, one per part of dem/warmup.py, side by side (None: cannot run one)."""
    from robomould.dem.warmup import PARTS
    # never silent: a cold cache costs tens of seconds before the first step
    log.info("compiling the DEM kernels (first use of this install or of changed sources; cached afterwards)...")
    procs = []
    for part in PARTS:
        cmd, root = _child_command(part)
        if cmd is None:
            return None
        try:
            procs.append(subprocess.Popen(cmd, env=dict(os.environ, **{_ENV_FLAG: "1"}), cwd=root,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        except OSError as e:
            log.info("DEM kernel warm-up process failed to start: %s", e)
            for p in procs:
                p.kill()
            return None
    return procs


def _wait(procs, timeout_s: float):
    """(ok, error text) once every child has ended (killed at the timeout)."""
    deadline = time.perf_counter() + timeout_s
    errors = []
    for p in procs:
        try:
            _, err = p.communicate(timeout=max(1.0, deadline - time.perf_counter()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()
            errors.append(f"timed out after {timeout_s:.0f} s")
            continue
        if p.returncode != 0:
            errors.append(f"rc {p.returncode}: {(err or '')[-2000:]}")
    return not errors, "; ".join(errors)


def start_warmup() -> bool:
    """Start the warm-up children now, without waiting, if the fastmath kernels are not cached: a
    program that will build a DemSim later (the main job) calls this first, so the kernels compile
    on the other core(s) while it sets up the rest (the robot's kernels, the FMUs).
    :func:`ensure_cached` then waits for them instead of starting its own.  Returns True when
    children were started."""
    global _ahead
    if _ahead is not None or _checked or os.environ.get(_ENV_FLAG):
        return False
    if all(_in_cache(k) for k in _fastmath_kernels()):
        return False
    procs = _spawn()
    if procs is None:
        return False
    _ahead = (procs, time.perf_counter())
    return True


def ensure_cached(timeout_s: float = 1800.0) -> bool:
    """Fill numba's cache from child processes if the fastmath kernels are not in it yet (once per
    process; waits for the children :func:`start_warmup` started).  Returns True when the kernels
    are (now) in the cache.  ``compile_s`` books the wait: the compile time this process lost."""
    global _checked, compile_s
    if _checked or os.environ.get(_ENV_FLAG):
        return True
    _checked = True
    kernels = _fastmath_kernels()
    if _ahead is None and all(_in_cache(k) for k in kernels):
        return True
    t0 = time.perf_counter()
    try:
        if _ahead is not None:
            procs, started = _ahead
        else:
            procs, started = _spawn(), t0
            if procs is None:
                log.info("DEM kernels not cached and no Python executable to compile them apart (%r)", sys.executable)
                return False
        ok, err = _wait(procs, timeout_s)
        log.info("compiled the DEM kernels in %.1f s (%.1f s of it waited for)", time.perf_counter() - started,
                 time.perf_counter() - t0)
    finally:
        compile_s += time.perf_counter() - t0
    if not ok:
        log.info("DEM kernel warm-up process failed: %s", err)
        return False
    return all(_in_cache(k) for k in kernels)
