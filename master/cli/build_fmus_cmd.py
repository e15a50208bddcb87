"""robomould build-fmus: build RobotArm.fmu and PowderDEM.fmu (FMI 2.0 co-simulation, pythonfmu).

Library use: ``build_fmus(out_dir)`` -> {"RobotArm": path, "PowderDEM": path};
``variables_markdown(fmu_path)`` -> the variable table of an FMU, read from its
modelDescription.xml (how docs/using_fmus.md is generated).
"""
from __future__ import annotations

import argparse
import re
from pathlib import Path

HELP = "build RobotArm.fmu and PowderDEM.fmu (FMI 2.0 co-simulation) for this robomould"
DESCRIPTION = ("Build the robot and the powder FMUs (FMI 2.0 co-simulation, pythonfmu) into DIR. The FMUs run "
               "the robomould installed in the host's Python and refuse to run against another version. "
               "Variables are SI with units in the model description; see docs/using_fmus.md.")

FMU_CLASSES = {"RobotArm": "robomould.fmus.robot_arm:RobotArm", "PowderDEM": "robomould.fmus.powder_dem:PowderDEM",
               # the deterministic stand-in for the powder (same coupling interface): convergence studies
               "LumpedLoad": "robomould.fmus.lumped_load:LumpedLoad",
               # the mould wall and polymer layer, heater powers in: closes a zone controller loop
               "MouldThermal": "robomould.fmus.mould_thermal:MouldThermal"}
DOC_BEGIN = "<!-- BEGIN GENERATED VARIABLES (robomould build-fmus --doc) -->"
DOC_END = "<!-- END GENERATED VARIABLES -->"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="fmus_build", metavar="DIR", help="directory to write the .fmu files to")
    p.add_argument("--only", choices=sorted(FMU_CLASSES), action="append", default=None,
                   help="build only this FMU (repeatable)")
    p.add_argument("--doc", default=None, metavar="MD",
                   help="also rewrite the generated variable tables in this markdown file (docs/using_fmus.md)")


def build_fmus(out_dir: str | Path, names=None) -> dict[str, Path]:
    """Build the named FMUs (default all) into ``out_dir``; returns {name: path}."""
    from robomould.fmus.build import build_fmu
    out = {}
    for name in names or FMU_CLASSES:
        out[name] = build_fmu(FMU_CLASSES[name], out_dir, model_name=name)
    return out


def variables_markdown(fmu_path: str | Path) -> str:
    """Markdown table of an FMU's variables (name, causality, variability, type, unit, start, description)."""
    from fmpy import read_model_description
    md = read_model_description(str(fmu_path))
    order = {"parameter": 0, "input": 1, "output": 2, "local": 3}
    rows = sorted(md.modelVariables, key=lambda v: (order.get(v.causality, 9), v.valueReference))
    lines = [f"### {md.modelName} ({Path(fmu_path).name}, {len(rows)} variables, model version {md.version})", "",
             "| name | causality | variability | type | unit | start | description |",
             "|---|---|---|---|---|---|---|"]
    for v in rows:
        start = "" if v.start is None else str(v.start)
        desc = (v.description or "").replace("|", "\\|")
        lines.append(f"| `{v.name}` | {v.causality} | {v.variability} | {v.type} | {v.unit or ''} | "
                     f"{start.replace('|', '/')} | {desc} |")
    return "\n".join(lines) + "\n"


def write_doc(doc: str | Path, fmu_paths: dict[str, Path]) -> None:
    """Replace the generated block of ``doc`` (between DOC_BEGIN and DOC_END) by the variable tables."""
    p = Path(doc)
    text = p.read_text() if p.is_file() else f"# Using the robomould FMUs\n\n{DOC_BEGIN}\n{DOC_END}\n"
    block = DOC_BEGIN + "\n\n" + "\n".join(variables_markdown(f) for f in fmu_paths.values()) + "\n" + DOC_END
    if DOC_BEGIN in text and DOC_END in text:
        text = re.sub(re.escape(DOC_BEGIN) + r".*?" + re.escape(DOC_END), lambda m: block, text, flags=re.S)
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    p.write_text(text)


def run(args) -> int:
    paths = build_fmus(args.out, args.only)
    for name, path in paths.items():
        print(f"robomould build-fmus: {path} ({name})")
    if args.doc:
        write_doc(args.doc, paths)
        print(f"robomould build-fmus: variable tables written to {args.doc}")
    return 0
