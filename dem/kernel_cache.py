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
runs dem/warmup.py in a child process -- a small drum that calls every kernel with the argument
types ``DemSim`` uses -- and waits for it; this process then loads the kernels from the cache.  Where no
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


#: the warm-up child started ahead by :func:`start_warmup` (Popen, start time), or None
_ahead = None


def _child_command():
    exe = sys.executable
    if not exe or not Path(exe).name.lower().startswith(("python", "pypy")):
        return None, None
    # the child imports this very source tree as robomould.dem, not another installed copy: the
    # namespace robomould is pointed at the folder that holds dem/ (a tree or site-packages)
    root = str(Path(__file__).resolve().parents[1])
    child = ("import sys, types; ns = types.ModuleType('robomould'); ns.__path__ = [sys.argv[1]]; "
             "sys.modules['robomould'] = ns; from robomould.dem.warmup import exercise; exercise()")
    return [exe, "-c", child, root], root


def start_warmup() -> bool:
    """Start the warm-up child now, without waiting, if the fastmath kernels are not cached: a
    program that will build a DemSim later (the main job) calls this first, so the kernels compile
    on another core while it sets up the rest (the robot's kernels, the FMUs).  :func:`ensure_cached`
    then waits for this child instead of starting one.  Returns True when a child was started."""
    global _ahead
    if _ahead is not None or _checked or os.environ.get(_ENV_FLAG):
        return False
    if all(_in_cache(k) for k in _fastmath_kernels()):
        return False
    cmd, root = _child_command()
    if cmd is None:
        return False
    log.info("compiling the DEM kernels (first use of this install or of changed sources; cached afterwards)...")
    try:
        proc = subprocess.Popen(cmd, env=dict(os.environ, **{_ENV_FLAG: "1"}), cwd=root, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
    except OSError as e:
        log.info("DEM kernel warm-up process failed to start: %s", e)
        return False
    _ahead = (proc, time.perf_counter())
    return True


def ensure_cached(timeout_s: float = 1800.0) -> bool:
    """Fill numba's cache from a child process if the fastmath kernels are not in it yet (once per
    process; waits for a child :func:`start_warmup` started).  Returns True when the kernels are
    (now) in the cache.  ``compile_s`` books the wait: the compile time this process lost."""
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
            proc, started = _ahead
            try:
                _, err = proc.communicate(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                log.info("DEM kernel warm-up process timed out after %.0f s", timeout_s)
                return False
            rc = proc.returncode
            log.info("compiled the DEM kernels in %.1f s (%.1f s of it waited for)", time.perf_counter() - started,
                     time.perf_counter() - t0)
        else:
            cmd, root = _child_command()
            if cmd is None:
                log.info("DEM kernels not cached and no Python executable to compile them apart (%r)", sys.executable)
                return False
            # never silent: a cold cache costs tens of seconds before the first step
            log.info("compiling the DEM kernels (first use of this install or of changed sources; cached "
                     "afterwards)...")
            try:
                out = subprocess.run(cmd, env=dict(os.environ, **{_ENV_FLAG: "1"}), cwd=root, capture_output=True,
                                     text=True, timeout=timeout_s)
            except (OSError, subprocess.SubprocessError) as e:
                log.info("DEM kernel warm-up process failed to run: %s", e)
                return False
            rc, err = out.returncode, out.stderr
            log.info("compiled the DEM kernels in %.1f s", time.perf_counter() - t0)
    finally:
        compile_s += time.perf_counter() - t0
    if rc != 0:
        log.info("DEM kernel warm-up process failed (rc %s): %s", rc, (err or "")[-2000:])
        return False
    return all(_in_cache(k) for k in kernels)
