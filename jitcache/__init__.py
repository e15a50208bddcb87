"""numba's on-disk kernel cache, keyed on a whole package's source (the one mechanism for every
package of ours that compiles kernels with ``cache=True``).

Why: numba validates a cached kernel against the source of the file that defines it only.  A
kernel in dem/kernels.py that inlines a contact law of dem/contact.py keeps its old machine code
after the law is edited, so the old physics runs on (shown on purpose: three wrong contact laws
passed every DEM test over a warm cache).  :func:`install` registers a package folder; every
kernel defined under it is then cached with a stamp that is the pair (numba's own stamp of the
file, SHA-256 of every ``.py`` file of the package), so an edit anywhere in the package, or an
upgrade over an old cache, makes numba recompile and overwrite the entry.  The cache's location
stays numba's own choice (next to the source, or the user-wide cache where the install is
read-only, or ``NUMBA_CACHE_DIR``): only the stamp changes, so nothing accumulates.

This package imports nothing of ours; the engines call :func:`install` from their ``__init__``
(before any kernel module is imported: numba picks a function's cache locator when it is
decorated).  A user's ``NUMBA_CACHE_LOCATOR_CLASSES`` override is left alone.
"""
from __future__ import annotations

import hashlib
import logging
from pathlib import Path

__all__ = ["install", "package_digest", "registered"]

log = logging.getLogger("robomould.jitcache")

#: registered package folder (resolved, str) -> hex digest of its sources
_PACKAGES: dict[str, str] = {}


def package_digest(folder: Path) -> str:
    """SHA-256 over the relative names and contents of every ``.py`` file under ``folder``
    (sorted, ``__pycache__`` excluded)."""
    h = hashlib.sha256()
    for src in sorted(p for p in folder.rglob("*.py") if "__pycache__" not in p.parts):
        h.update(src.relative_to(folder).as_posix().encode())
        h.update(b"\0")
        h.update(src.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def registered() -> dict[str, str]:
    """A copy of the registered folders and their digests."""
    return dict(_PACKAGES)


def _owner(py_file: str) -> str | None:
    try:
        path = str(Path(py_file).resolve())
    except OSError:
        return None
    for folder in _PACKAGES:
        if path.startswith(folder + "/") or path.startswith(folder + "\\"):
            return folder
    return None


def _impl_class():
    """numba's cache implementation base (``CacheImpl`` from 0.61, ``_CacheImpl`` before)."""
    from numba.core import caching
    return getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl")


def _locator_class():
    """The locator class wrapping numba's own (built once; None where numba's layout differs)."""
    try:
        from numba.core import caching
        impl, base = _impl_class(), caching._CacheLocator
        impl._locator_classes  # noqa: B018 -- present in every numba this project supports
    except (ImportError, AttributeError):
        return None

    class PackageStampedLocator(base):
        """numba's own locator for the file, with the package's digest added to the stamp."""

        def __init__(self, inner, digest: str):
            self._inner, self._digest = inner, digest

        def ensure_cache_path(self):
            return self._inner.ensure_cache_path()

        def get_cache_path(self):
            return self._inner.get_cache_path()

        def get_source_stamp(self):
            return (self._inner.get_source_stamp(), self._digest)

        def get_disambiguator(self):
            return self._inner.get_disambiguator()

        @classmethod
        def from_function(cls, py_func, py_file):
            folder = _owner(py_file)
            if folder is None:
                return None
            for other in impl._locator_classes:
                if other is cls:
                    continue
                inner = other.from_function(py_func, py_file)
                if inner is not None:
                    return cls(inner, _PACKAGES[folder])
            return None

    return PackageStampedLocator


_LOCATOR = None


def install(package_init: str) -> None:
    """Key the numba cache of every kernel under the folder of ``package_init`` (a package's
    ``__file__``) on that folder's sources.  Idempotent; a no-op where numba's cache layout is
    not the one known here (it is logged: caching then behaves as numba's default)."""
    global _LOCATOR
    folder = Path(package_init).resolve().parent
    try:
        _PACKAGES[str(folder)] = package_digest(folder)
    except OSError as e:  # unreadable source: numba's own stamp is all there is
        log.warning("cannot hash the sources of %s (%s): numba's per-file cache check only", folder, e)
        return
    if _LOCATOR is None:
        _LOCATOR = _locator_class()
        if _LOCATOR is None:
            log.warning("numba's cache layout is not the one robomould knows: kernels are cached per file")
            return
        impl = _impl_class()
        impl._locator_classes = [_LOCATOR] + list(impl._locator_classes)
