"""The dependency direction (tests/import_layers.py): engines import nothing of ours, the FMU
adapters never import the master, master's rooms point one way -- and the check itself catches
an import planted against the direction."""
import shutil
from pathlib import Path

import pytest

from import_layers import FOLDERS, violations

ROOT = Path(__file__).resolve().parents[1]


def test_the_tree_imports_in_one_direction():
    assert violations(ROOT) == []


@pytest.fixture(scope="module")
def clean_copy(tmp_path_factory):
    """One copy of the tree for the module and its violations (none; a scan of it takes ~1 s)."""
    root = tmp_path_factory.mktemp("tree")
    for folder in FOLDERS:
        shutil.copytree(ROOT / folder, root / folder, ignore=shutil.ignore_patterns("__pycache__"))
    return root, violations(root)


@pytest.fixture
def tree_copy(clean_copy):
    """The module's copy, every file a test plants into restored afterwards."""
    root, before = clean_copy
    saved: dict[Path, str] = {}
    yield root, before, saved
    for p, text in saved.items():
        p.write_text(text)


def _plant(tree, rel: str, line: str) -> None:
    root, _, saved = tree
    p = root / rel
    saved.setdefault(p, p.read_text())
    p.write_text(p.read_text() + "\n\ndef _planted():\n    " + line + "\n")


@pytest.mark.parametrize("rel, line, rule", [
    ("jitcache/__init__.py", "from robomould.dem import kernels", "robomould.jitcache may import nothing of ours"),
    ("dem/contact.py", "from robomould.master.job.run import run_scenario", "robomould.dem may import robomould.jitcache"),
    ("dem/walls.py", "import robomould.robot.kinematics", "robomould.dem may import robomould.jitcache"),
    ("robot/model.py", "from robomould.scenario.schema import Scenario", "robomould.robot may import robomould.jitcache"),
    ("thermal/wall.py", "from robomould.dem.geometry import liner_mesh", "robomould.thermal may import robomould.jitcache"),
    ("scenario/build.py", "from robomould.fmus.params import start_values", "robomould.scenario may import"),
    ("fmus/robot_arm.py", "from robomould.master.analysis import thickness", "robomould.fmus may import"),
    ("fmus/base.py", "from ..master.cosim import slave", "robomould.fmus may import"),
    ("master/cosim/slave.py", "from robomould.master.job.run import run_scenario", "master/cosim may not"),
    ("master/analysis/plots.py", "from ..studies import sweep", "master/analysis may not"),
    ("master/job/run.py", "import dem.simulate", "old global name"),
])
def test_a_planted_upward_import_is_caught(tree_copy, rel, line, rule):
    root, before, _ = tree_copy
    _plant(tree_copy, rel, line)
    new = [v for v in violations(root) if v not in before]
    assert len(new) == 1 and new[0].startswith(rel + ":") and rule in new[0], new


def test_allowed_imports_are_not_flagged(tree_copy):
    root, before, _ = tree_copy
    _plant(tree_copy, "fmus/robot_arm.py", "from robomould.scenario.build import make_robot")
    _plant(tree_copy, "master/cli/main.py", "from robomould.master.studies import sweep")
    _plant(tree_copy, "dem/walls.py", "from . import geometry")
    assert violations(root) == before


def test_every_package_of_the_tree_is_installed():
    """A package folder missing from pyproject's explicit list works in an editable install and
    is absent from a real one (robomould.master.detective was, found by a fresh-clone run)."""
    import tomllib
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    mapped = {v: k for k, v in cfg["package-dir"].items()}
    found = set()
    for folder, pkg in mapped.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join((pkg,) + rel))
    assert found - listed == set(), f"not in pyproject's packages: {sorted(found - listed)}"
    assert listed - found == set()
