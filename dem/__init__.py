"""Discrete-element powder model: Hertz-Mindlin spheres in triangle-mesh walls (no FMI imports here).

numba's cache of the DEM kernels is keyed on all of dem/'s sources (robomould.jitcache): the kernels
of kernels.py inline the contact laws of contact.py, and an edit there must recompile them.
"""
from robomould.jitcache import install as _install_kernel_cache

_install_kernel_cache(__file__)


def _prefer_omp_threads() -> None:
    """Prefer OpenMP over TBB for numba's parallel kernels (unless the user chose a layer):
    TBB's worker threads spin in tbb::finalize at interpreter exit, which kept loaded 2-core
    machines busy for seconds to minutes after every test process, CLI call and FMU host."""
    import os
    if "NUMBA_THREADING_LAYER" in os.environ or "NUMBA_THREADING_LAYER_PRIORITY" in os.environ:
        return
    import numba
    numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]


_prefer_omp_threads()

#: spin iterations an idle OpenMP thread waits before it sleeps (libgomp's GOMP_SPINCOUNT, unless the
#: user set it or OMP_WAIT_POLICY).  libgomp's default spins ~300 000 times: with another program on
#: the other core of a 2-core machine, two threads then stepped the default bed 45x slower than one
#: (DEM 72 s against 1.6 s for 1 s simulated), since each of the ~28 000 parallel regions per
#: simulated second waited for a spinning thread the OS had descheduled; with short spinning two
#: threads there were 1.5x slower than one (dem/threads.py then picks one).
OMP_SPINCOUNT = 10000


def _short_omp_spin() -> None:
    import os
    if "OMP_WAIT_POLICY" not in os.environ:
        os.environ.setdefault("GOMP_SPINCOUNT", str(OMP_SPINCOUNT))


_short_omp_spin()
