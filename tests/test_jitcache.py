"""Compiled kernels are never stale: numba's cache is keyed on a whole package's source.

numba validates a cached kernel against its own file only, so a kernel that inlines a law from
another file kept the old law after an edit (three deliberate contact-law errors passed every DEM
test over a warm cache).  robomould.jitcache adds the package's digest to the stamp.  The tests
edit an inlined law in a copy of the tree and see the result change; the control (the same copy
with the mechanism switched off) shows that numba alone keeps the old law, so the test can fail.
"""
from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# the copy of the tree is made the robomould namespace; one point above the interior of one
# triangle: the distance is computed by dem/fill.py's kernel, which inlines dem/contact.py's
# closest_point_triangle
CHILD = r"""
import sys, types
ns = types.ModuleType("robomould"); ns.__path__ = [sys.argv[1]]; sys.modules["robomould"] = ns
import numpy as np
from robomould.dem.fill import _winding_and_distance as k
verts = np.array([[0.0, 0, 0], [1.0, 0, 0], [0.0, 1, 0]]); tri = np.array([[0, 1, 2]])
_, d = k(np.array([[0.2, 0.2, 0.5]]), verts, tri)
print("DIST", repr(float(d[0])), "HITS", sum(k.stats.cache_hits.values()))
"""

INTERIOR = "return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w, 0"
SHIFTED = "return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w - 0.25, 0"


def _copy_tree(dst: Path, mechanism: bool) -> Path:
    for pkg in ("jitcache", "dem"):
        shutil.copytree(ROOT / pkg, dst / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    if not mechanism:
        init = dst / "dem" / "__init__.py"
        init.write_text(init.read_text().replace("_install_kernel_cache(__file__)", "pass"))
    return dst


def _distance(tree: Path) -> tuple[float, int]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CACHE")}
    out = subprocess.run([sys.executable, "-c", CHILD, str(tree)], capture_output=True, text=True, env=env,
                         cwd=tree, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    line = next(s for s in out.stdout.splitlines() if s.startswith("DIST"))
    parts = line.split()
    return float(parts[1]), int(parts[3])


def _edit_law(tree: Path) -> None:
    law = tree / "dem" / "contact.py"
    src = law.read_text()
    assert src.count(INTERIOR) == 1
    law.write_text(src.replace(INTERIOR, SHIFTED))


def test_an_edit_of_an_inlined_law_recompiles_the_kernel_that_inlines_it(tmp_path):
    tree = _copy_tree(tmp_path / "tree", mechanism=True)
    d0, _ = _distance(tree)
    assert d0 == pytest.approx(0.5, abs=1e-12)
    d1, hits = _distance(tree)
    assert (d1, hits) == (d0, 1)  # the second process loads the kernel from the cache
    _edit_law(tree)
    d2, hits = _distance(tree)
    assert d2 == pytest.approx(0.75, abs=1e-12) and hits == 0  # the law moved the point 0.25 down


def test_control_numba_alone_keeps_the_old_law(tmp_path):
    tree = _copy_tree(tmp_path / "tree", mechanism=False)
    d0, _ = _distance(tree)
    _edit_law(tree)
    d1, hits = _distance(tree)
    assert (d1, hits) == (d0, 1)  # stale: fill.py's own source did not change


def test_every_package_that_caches_kernels_installs_the_mechanism():
    """Any folder of ours with a cache=True kernel calls jitcache.install in its __init__."""
    for init in sorted(ROOT.glob("*/__init__.py")):
        folder = init.parent
        if folder.name in {"tests", "bench", "jitcache"}:
            continue
        caches = any("cache=True" in p.read_text() for p in folder.rglob("*.py"))
        calls = any(isinstance(n, ast.Call) and getattr(n.func, "id", "") == "_install_kernel_cache"
                    for n in ast.walk(ast.parse(init.read_text())))
        assert calls or not caches, f"{folder.name}/: cache=True kernels without jitcache.install"


def test_the_digest_covers_every_source_file_of_the_package(tmp_path):
    from robomould.jitcache import package_digest
    tree = _copy_tree(tmp_path / "tree", mechanism=True)
    d0 = package_digest(tree / "dem")
    (tree / "dem" / "__pycache__").mkdir(exist_ok=True)
    (tree / "dem" / "__pycache__" / "x.py").write_text("# caches are not sources\n")
    assert package_digest(tree / "dem") == d0
    _edit_law(tree)
    assert package_digest(tree / "dem") != d0
