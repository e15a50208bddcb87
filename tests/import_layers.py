"""The dependency direction of robomould, checked on the source (no import is executed).

Packages, bottom to top (each may import those below it and itself, never one above):

    robomould.jitcache                 numba's kernel cache keyed on a package's sources: imports nothing
    robomould.robot, .dem, .thermal    engines: import nothing of ours but jitcache (and not each other)
    robomould.scenario                 schema, scenario -> engine builders, shared results format
    robomould.fmus                     FMU adapters over the engines
    robomould.master                   the master: imports all

Inside master the rooms point one way too: cosim (generic co-simulation) < analysis (results)
< job (the main job) < studies (many runs) < detective (mismatch diagnosis) < cli.

``violations(root)`` walks every ``.py`` file of the five top-level folders under ``root`` with
Python's ``ast`` module, resolves relative imports, and returns one line per import against
the direction (file, line, what it imports, the rule).  Imports inside functions count the same
as top-level ones: a lazy import is still a dependency.  The old global names (``import dem``,
``from master.x import y``) are refused too: they no longer exist.
"""
from __future__ import annotations

import ast
from pathlib import Path

FOLDERS = {"jitcache": "robomould.jitcache", "robot": "robomould.robot", "dem": "robomould.dem", "thermal": "robomould.thermal",
           "scenario": "robomould.scenario",
           "fmus": "robomould.fmus", "master": "robomould.master"}

#: package -> the packages of ours it may import (itself always)
_J = "robomould.jitcache"
ALLOWED: dict[str, set[str]] = {
    _J: set(),
    "robomould.robot": {_J},
    "robomould.dem": {_J},
    "robomould.thermal": {_J},
    "robomould.scenario": {_J, "robomould.robot", "robomould.dem", "robomould.thermal"},
    "robomould.fmus": {_J, "robomould.robot", "robomould.dem", "robomould.thermal", "robomould.scenario"},
    "robomould.master": {_J, "robomould.robot", "robomould.dem", "robomould.thermal", "robomould.scenario",
                         "robomould.fmus"},
}
MASTER_ROOMS = ["cosim", "analysis", "job", "studies", "detective", "cli"]  # bottom to top
OLD_ROOTS = ("jitcache", "robot", "dem", "thermal", "scenario", "fmus", "master")


def _module_of(path: Path, root: Path) -> tuple[str, bool]:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    is_pkg = parts[-1] == "__init__"
    if is_pkg:
        parts = parts[:-1]
    parts[0] = FOLDERS[parts[0]]
    return ".".join(parts), is_pkg


def _imports(tree: ast.AST, module: str, is_pkg: bool):
    """(line, absolute module name) of every import in ``tree``."""
    pkg = module if is_pkg else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                if node.level > 1:
                    base = base[: len(base) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
                if node.module is None:  # from . import a, b: each a submodule (or a name)
                    for a in node.names:
                        yield node.lineno, f"{name}.{a.name}"
                    continue
                yield node.lineno, name
            elif node.module:
                yield node.lineno, node.module


def _top(name: str) -> str | None:
    for pkg in ALLOWED:
        if name == pkg or name.startswith(pkg + "."):
            return pkg
    return None


def _room(name: str) -> int | None:
    parts = name.split(".")
    if len(parts) >= 3 and parts[:2] == ["robomould", "master"] and parts[2] in MASTER_ROOMS:
        return MASTER_ROOMS.index(parts[2])
    return None


def violations(root: str | Path) -> list[str]:
    root = Path(root)
    out: list[str] = []
    for folder in FOLDERS:
        for path in sorted((root / folder).rglob("*.py")):
            module, is_pkg = _module_of(path, root)
            src = _top(module)
            try:
                tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
            except SyntaxError as e:
                out.append(f"{path.relative_to(root)}: does not parse ({e.msg}, line {e.lineno})")
                continue
            for line, name in _imports(tree, module, is_pkg):
                where = f"{path.relative_to(root)}:{line}"
                if name.split(".")[0] in OLD_ROOTS:
                    out.append(f"{where}: imports {name!r}, an old global name; use robomould.{name}")
                    continue
                dst = _top(name)
                if dst is None or dst == src:
                    r_src, r_dst = _room(module), _room(name)
                    if dst == src == "robomould.master" and r_src is not None and r_dst is not None \
                            and r_dst > r_src:
                        out.append(f"{where}: {module} imports {name}: master/{MASTER_ROOMS[r_src]} may not "
                                   f"import master/{MASTER_ROOMS[r_dst]} (rooms: {' < '.join(MASTER_ROOMS)})")
                    continue
                if dst not in ALLOWED[src]:
                    allowed = ", ".join(sorted(ALLOWED[src])) or "nothing of ours"
                    out.append(f"{where}: {module} imports {name}: {src} may import {allowed}")
    return out
