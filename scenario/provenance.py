"""What made a result: robomould and library versions, git revision, scenario text."""
from __future__ import annotations

import platform
import subprocess
from functools import lru_cache
from importlib import metadata
from pathlib import Path

_LIBS = ("numpy", "numba", "scipy", "trimesh", "h5py", "fmpy", "pythonfmu")


def robomould_version() -> str:
    try:
        return metadata.version("robomould")
    except metadata.PackageNotFoundError:  # running from a source tree that was never installed
        return "0+unknown"


@lru_cache(maxsize=1)
def git_revision() -> str:
    """Revision of the source tree the code runs from ('unknown' outside a git checkout)."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                             timeout=5)
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return rev.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def versions() -> dict[str, str]:
    out = {"robomould": robomould_version(), "python": platform.python_version()}
    for lib in _LIBS:
        try:
            out[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            out[lib] = "missing"
    return out


def provenance_attrs(scenario_toml: str | None = None) -> dict[str, str]:
    """Flat string attributes for an HDF5 root group."""
    attrs = {f"version.{k}": v for k, v in versions().items()}
    attrs["git_revision"] = git_revision()
    attrs["host"] = platform.node()
    if scenario_toml is not None:
        attrs["scenario"] = scenario_toml
    return attrs
