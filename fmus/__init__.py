"""Thin pythonfmu adapters over robot/ and dem/, and the FMU build."""


def _finalize_pythonfmu_binaries() -> None:
    """Let every loaded pythonfmu FMU binary drop its interpreter state while Python is alive.

    A pythonfmu 0.7 binary resets its global interpreter state in a C ``destructor`` that runs at
    process exit, after Python has finalized; the suite crashed there once (SIGSEGV in
    ``finalizePythonInterpreter`` of an oscillator FMU's binary, after all tests had passed).
    Calling that exported function from a Python ``atexit`` hook does the reset while the
    interpreter still runs; the destructor's own reset then finds nothing left to do.  Any host
    that runs one of our FMUs imports this package, so the hook is in place for fmpy, libcosim
    or another importer alike.  Linux only (the loaded libraries are read from /proc/self/maps;
    Windows binaries do the same reset in DllMain, while Python is alive)."""
    import ctypes
    try:
        with open("/proc/self/maps") as f:
            maps = f.read()
    except OSError:
        return
    paths = sorted({ln.split()[-1] for ln in maps.splitlines()
                    if ln.endswith(".so") and "/binaries/" in ln})
    for path in paths:
        try:
            fn = getattr(ctypes.CDLL(path), "finalizePythonInterpreter", None)  # the loaded library
        except OSError:
            continue
        if fn is not None:
            fn()


def _register() -> None:
    import atexit
    atexit.register(_finalize_pythonfmu_binaries)


_register()
