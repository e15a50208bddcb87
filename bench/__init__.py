"""Benchmarks (not installed). Run them from a source tree installed with ``pip install -e .``:
``require_tree()`` refuses to time another installed copy of robomould."""
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def require_tree() -> None:
    """Exit with a message unless ``import robomould`` resolves to this source tree."""
    import robomould.dem
    here = Path(robomould.dem.__file__).resolve().parents[1]
    if here != ROOT:
        raise SystemExit(f"bench: robomould is imported from {here}, not from this tree {ROOT}; "
                         f"install the tree with: pip install -e {ROOT}")
