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
