"""Build an FMI 2.0 co-simulation FMU from a robomould slave class (pythonfmu 0.7).

``build_fmu("robomould.fmus.oscillator:Mass1", out_dir)`` writes ``out_dir/Mass1.fmu``:

1. a one-class module ``robomould_fmu_<name>.py`` is generated — a distinct module name per
   FMU, since pythonfmu imports every FMU's module into the one host interpreter — that
   subclasses the slave class; the FMU ships only this thin module, the model code comes
   from the robomould installed in the host's Python;
2. pythonfmu's :class:`FmuBuilder` builds it with state support switched on
   (``canGetAndSetFMUstate``, ``canSerializeFMUstate``);
3. ``modelDescription.xml`` inside the zip is patched: ``UnitDefinitions`` and a ``unit``
   on every Real that declares one (pythonfmu writes none), output ``dependencies`` (the
   feedthrough the slave declares; empty = none, so masters need no consistency pass),
   the model ``version`` = the robomould version;
4. ``resources/robomould_build.json`` records the robomould version, git revision and
   build time; the slave refuses to instantiate against another installed version.
"""
from __future__ import annotations

import importlib
import json
import re
import shutil
import sys
import tempfile
import zipfile
from datetime import datetime, timezone
from pathlib import Path
from xml.etree import ElementTree as ET

from robomould.scenario.errors import UserError

__all__ = ["build_fmu", "unit_base", "BASE_UNITS"]

# SI exponents of the symbols a robomould unit string may use ("N.m", "N.s/m", "m/s2", "kg.m2").
BASE_UNITS: dict[str, dict[str, int]] = {
    "m": {"m": 1}, "kg": {"kg": 1}, "s": {"s": 1}, "A": {"A": 1}, "K": {"K": 1},
    "mol": {"mol": 1}, "cd": {"cd": 1}, "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3}, "Pa": {"kg": 1, "m": -1, "s": -2}, "Hz": {"s": -1},
}
_TOKEN = re.compile(r"^([A-Za-z]+)(-?\d+)?$")


def unit_base(unit: str) -> dict[str, int]:
    """SI base exponents of a unit string: tokens joined by '.', at most one '/', integer powers."""
    if unit in ("1", "-", ""):
        return {}
    num, _, den = unit.partition("/")
    out: dict[str, int] = {}
    for part, sign in ((num, 1), (den, -1)):
        if not part or part == "1":
            continue
        for tok in part.split("."):
            m = _TOKEN.match(tok)
            if not m or m.group(1) not in BASE_UNITS:
                raise UserError(f"unit {unit!r}: unknown symbol {tok!r}; known: {', '.join(BASE_UNITS)} "
                                "joined by '.', one '/', integer powers (m/s2)")
            p = int(m.group(2) or 1) * sign
            for base, e in BASE_UNITS[m.group(1)].items():
                out[base] = out.get(base, 0) + e * p
    return {k: v for k, v in out.items() if v != 0}


def _load_class(spec: str):
    mod_name, sep, cls_name = spec.partition(":")
    if not sep:
        mod_name, _, cls_name = spec.rpartition(".")
    try:
        mod = importlib.import_module(mod_name)
        cls = getattr(mod, cls_name)
    except (ImportError, AttributeError) as e:
        raise UserError(f"slave class {spec!r} not found ({e}); expected 'package.module:ClassName'") from None
    from robomould.fmus.base import RobomouldSlave
    if not (isinstance(cls, type) and issubclass(cls, RobomouldSlave)):
        raise UserError(f"slave class {spec!r} is not a fmus.base.RobomouldSlave subclass")
    return mod_name, cls_name, cls


def build_fmu(slave_class_module_path: str, out_dir: str | Path, *, model_name: str | None = None,
              robomould_version: str | None = None, documentation_dir: str | Path | None = None) -> Path:
    """Build ``<out_dir>/<model_name>.fmu`` from ``'package.module:ClassName'``; returns its path.

    model_name defaults to the class name (it is also the FMI modelIdentifier, the binary's
    name and, lower-cased, part of the generated module's name).  robomould_version
    overrides the recorded version (tests of the mismatch refusal only).
    """
    from pythonfmu import FmuBuilder

    from robomould.fmus.base import BUILD_INFO_FILE, building
    from robomould.scenario.provenance import git_revision
    from robomould.scenario.provenance import robomould_version as installed_version

    import pythonfmu.builder
    binaries = Path(pythonfmu.builder.__file__).parent / "resources" / "binaries"
    if not binaries.is_dir():
        raise UserError(f"pythonfmu was imported from {Path(pythonfmu.__file__).parent}, which has no "
                        f"resources/binaries: that is the copy bundled inside an FMU's resources folder (on "
                        f"sys.path because an FMU was loaded in this process or its parent). Build FMUs in a "
                        f"process whose sys.path has the installed pythonfmu first")
    mod_name, cls_name, cls = _load_class(slave_class_module_path)
    model_name = model_name or cls_name
    if not re.fullmatch(r"[A-Za-z_]\w*", model_name):
        raise UserError(f"model_name = {model_name!r}: must be a Python/C identifier")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    module = f"robomould_fmu_{model_name.lower()}"
    info = {"robomould_version": robomould_version or installed_version(), "git_revision": git_revision(),
            "built_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "slave_class": f"{mod_name}:{cls_name}", "python": sys.version.split()[0]}

    with tempfile.TemporaryDirectory(prefix="robomould_fmu_") as tmp:
        tmp = Path(tmp)
        script = tmp / f"{module}.py"
        script.write_text(
            f'"""{model_name}: FMU module generated by robomould fmus/build.py (do not edit).\n\n'
            f'The model is {mod_name}.{cls_name} from the robomould installed in the host\'s Python."""\n'
            f"from {mod_name} import {cls_name} as _Model\n\n"
            "# pythonfmu 0.7's findClass releases one reference to this module's dict per\n"
            "# instantiation it does not own; these keep it alive and fmus.base gives each back\n"
            "_PYTHONFMU_DICT_BIAS = [globals()] * 4\n\n\n"
            f"class {model_name}(_Model):\n"
            f"    __doc__ = _Model.__doc__\n")
        info_file = tmp / BUILD_INFO_FILE
        info_file.write_text(json.dumps(info, indent=1))
        # a throw-away instance (no resources) tells us units, ranges and feedthrough
        meta = cls(instance_name="robomould-build").variable_meta()
        saved_path = list(sys.path)
        try:
            with building():
                fmu = FmuBuilder.build_FMU(script, dest=out_dir / f"{model_name}.fmu", project_files=[info_file],
                                           documentation_folder=documentation_dir,
                                           canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        finally:
            sys.path[:] = saved_path
            sys.modules.pop(module, None)
    _patch_model_description(Path(fmu), meta, info)
    return Path(fmu)


def _patch_model_description(fmu: Path, meta: dict, info: dict) -> None:
    with zipfile.ZipFile(fmu) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    root = ET.fromstring(entries["modelDescription.xml"])
    root.set("version", info["robomould_version"])
    root.set("generationTool", f"{root.get('generationTool')} + robomould {info['robomould_version']}")

    variables = root.find("ModelVariables")
    index: dict[str, int] = {}
    units: dict[str, dict[str, int]] = {}
    for i, sv in enumerate(variables.findall("ScalarVariable"), start=1):
        name = sv.get("name")
        index[name] = i
        m = meta.get(name)
        if m is None:
            continue
        real = sv.find("Real")
        if m.unit and real is not None and m.unit not in ("1", "-"):
            try:
                units[m.unit] = unit_base(m.unit)
            except UserError as e:
                raise UserError(f"variable {name}: {e}") from None
            real.set("unit", m.unit)
    if units:
        ud = ET.Element("UnitDefinitions")
        for u in sorted(units):
            el = ET.SubElement(ud, "Unit", {"name": u})
            ET.SubElement(el, "BaseUnit", {k: str(v) for k, v in units[u].items()})
        # schema order: CoSimulation, UnitDefinitions, TypeDefinitions, LogCategories, ...
        pos = list(root).index(root.find("CoSimulation")) + 1
        root.insert(pos, ud)

    outputs = root.find("ModelStructure/Outputs")
    if outputs is not None:
        names = {i: n for n, i in index.items()}
        for unk in outputs.findall("Unknown"):
            name = names[int(unk.get("index"))]
            m = meta.get(name)
            deps = m.depends_on if m else ()
            for d in deps:
                if d not in index or meta[d].causality != "input":
                    raise UserError(f"output {name} depends_on {d!r}, which is not an input of the model")
            unk.set("dependencies", " ".join(str(index[d]) for d in deps))
            if deps:
                unk.set("dependenciesKind", " ".join("dependent" for _ in deps))
        # outputs computed at initialisation are initial unknowns (depending on everything)
        init = ET.Element("InitialUnknowns")
        for unk in outputs.findall("Unknown"):
            sv = variables.findall("ScalarVariable")[int(unk.get("index")) - 1]
            if sv.get("initial") in (None, "calculated", "approx"):
                ET.SubElement(init, "Unknown", {"index": unk.get("index")})
        if len(init):
            structure = root.find("ModelStructure")
            structure.insert(list(structure).index(outputs) + 1, init)
    ET.indent(root)
    entries["modelDescription.xml"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    tmp = fmu.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for n, data in entries.items():
            z.writestr(n, data)
    shutil.move(tmp, fmu)
