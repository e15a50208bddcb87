"""Hostile but realistic input (issue 17): every bad input is refused before any work, as ONE
line on stderr naming the field, exit status 2, no traceback, and no file changed.

One table per class of the issue: 1 code execution (crafted checkpoints and FMU states),
2 FMI statuses that lie (every FMU, raw FMI calls through fmpy: the exact status returned and
the log line naming the cause), 3 units not caught, 4 validation after the work, 5 silently
accepted, 6 tracebacks, 7 unclear messages.  A CLI row is (argv with {d} the test folder, words
the message must contain).  "No work" is enforced by replacing the expensive entry points (the
main job, its FMU build, the drum study, calibration) with functions that fail the test when
called; a --resume row may enter the main job only as far as reading its checkpoint.  Then
property-based fuzzing (hypothesis) of the scenario, --set, CSV, mesh and state-file readers:
random bytes and random mutations of valid files raise nothing but the project's own error types.

The FMI state machine and the doStep time rule as whole call sequences, and libcosim, are in
tests/test_fmu_conformance.py; the state-file format itself in tests/test_hostile_state.py.
"""
from __future__ import annotations

import io
import json
import os
import pickle
import random
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robomould.dem.errors import DemInputError
from robomould.dem.geometry import box_mesh, liner_mesh, load_mesh
from robomould.master.analysis.thickness import read_points_csv, write_points_csv
from robomould.master.cli.main import main
from robomould.master.studies.calibrate import read_measured
from robomould.robot.errors import RobotInputError
from robomould.scenario import statefile
from robomould.scenario.errors import UserError
from robomould.scenario.schema import Scenario, ScenarioError
from robomould.scenario.thickness import grid_points, ring_points

from tests.test_fmu_conformance import DISCARD, FATAL, FMUS, H, OK, Raw, _powder_start, built  # noqa: F401 (built)

OWN_ERRORS = (ScenarioError, UserError, DemInputError, RobotInputError)


# ------------------------------------------------------------------ crafted saved states (class 1)
#: a scenario small enough to checkpoint (the rows never run it)
TINY = {"powder.mass_kg": 1.0, "motion.rocking_angle_deg": 4.0, "cosim.end_time_s": 0.06, "cosim.settle_time_s": 0.2,
        "cosim.checkpoint_interval_s": 0.03, "cosim.output_interval_s": 0.01}


class _Payload:
    """Unpickling this creates ``path`` (a harmless stand-in for arbitrary code)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _pickle_payload(marker, protocol=pickle.HIGHEST_PROTOCOL) -> bytes:
    return pickle.dumps({"scenario": "", "master": _Payload(marker)}, protocol=protocol)


def test_the_payload_is_live(tmp_path):
    """The stand-in really runs when unpickled (so the refusals below mean something)."""
    pickle.loads(_pickle_payload(tmp_path / "probe"))
    assert (tmp_path / "probe").exists()
    np.load(io.BytesIO(_object_npy(tmp_path / "probe2")), allow_pickle=True)
    assert (tmp_path / "probe2").exists()


def _state_zip(tree_json: str, *, kind: str, meta: dict, members: dict | None = None, version=None) -> bytes:
    """A well-formed state file (valid zip, header, checksum) holding an arbitrary tree."""
    members = dict(members or {})
    members["tree.json"] = tree_json.encode()
    header = {"format": statefile.FORMAT, "version": statefile.FORMAT_VERSION if version is None else version,
              "kind": kind, "meta": meta, "sha256": statefile._digest(members)}
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        z.writestr("header.json", json.dumps(header))
        for k, v in members.items():
            z.writestr(k, v)
    return out.getvalue()


def _object_npy(marker) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.array([_Payload(marker)], dtype=object), allow_pickle=True)
    return buf.getvalue()


def _valid_checkpoint(sc, tick=30_000_000, slave_states=None, **fmu_meta) -> bytes:
    """A checkpoint of ``sc`` as the main job writes it (FMU states of the named models)."""
    from robomould.master.job.run import checkpoint_meta
    from robomould.scenario.provenance import robomould_version
    v = robomould_version()
    slaves = {name: statefile.dumps({"class": model}, kind="fmu-state",
                                    meta={"model": fmu_meta.get(name, model), "version": v})
              for name, model in (("robot", "RobotArm"), ("powder", "PowderDEM"))}
    slaves.update(slave_states or {})
    return statefile.dumps({"master": {"tick": tick, "slaves": slaves, "coupling": {}, "controller": None}},
                           kind="checkpoint", meta=checkpoint_meta(sc))


def _resume_folders(d: Path) -> None:
    """Run folders ``d/resume_<name>`` (scenario.toml, results.h5, a checkpoint) for the --resume rows;
    every code-carrying payload would create ``d/pwned``."""
    from robomould.master.job.run import checkpoint_meta
    sc = Scenario.load(overrides=TINY)
    meta = checkpoint_meta(sc)
    marker = d / "pwned"
    good = _valid_checkpoint(sc)
    with zipfile.ZipFile(io.BytesIO(good)) as z:
        members = {n: z.read(n) for n in z.namelist()}
    header = json.loads(members.pop("header.json"))
    tree = json.loads(members["tree.json"])
    tree["master"]["tick"] = 1  # edited after the checksum was taken
    edited = io.BytesIO()
    with zipfile.ZipFile(edited, "w") as z:
        z.writestr("header.json", json.dumps(header))
        for k, v in dict(members, **{"tree.json": json.dumps(tree).encode()}).items():
            z.writestr(k, v)
    npz = io.BytesIO()
    np.savez(npz, master=np.array([_Payload(marker)], dtype=object))
    checkpoints = {
        # 1: code execution
        "pkl": ("checkpoint.pkl", _pickle_payload(marker)),
        "pickle": ("checkpoint.rmstate", _pickle_payload(marker)),
        "pickle0": ("checkpoint.rmstate", _pickle_payload(marker, protocol=0)),
        "reduce": ("checkpoint.rmstate", _state_zip('{"master": {"$reduce": ["builtins.open", ["%s", "w"]]}}' % marker,
                                                    kind="checkpoint", meta=meta)),
        "pyobject": ("checkpoint.rmstate", _state_zip(
            '{"master": {"py/object": "os.system", "$class": "builtins.open"}}', kind="checkpoint", meta=meta)),
        "call": ("checkpoint.rmstate", _state_zip('{"$dict": [["x", {"$call": "os.system"}]]}', kind="checkpoint",
                                                  meta=meta)),
        "object_npy": ("checkpoint.rmstate", _state_zip('{"master": {"$array": "arrays/0.npy"}}', kind="checkpoint",
                                                        meta=meta, members={"arrays/0.npy": _object_npy(marker)})),
        "npz": ("checkpoint.rmstate", npz.getvalue()),
        "fmu_pickle": ("checkpoint.rmstate", _valid_checkpoint(sc, slave_states={"powder": _pickle_payload(marker)})),
        "fmu_object_npy": ("checkpoint.rmstate", _valid_checkpoint(sc, slave_states={"robot": _state_zip(
            '{"class": "RobotArm", "model": {"$array": "arrays/0.npy"}}', kind="fmu-state", meta={"model": "RobotArm"},
            members={"arrays/0.npy": _object_npy(marker)})})),
        # 6: corrupt
        "empty": ("checkpoint.rmstate", b""),
        "random": ("checkpoint.rmstate", bytes(random.Random(2).randrange(256) for _ in range(4096))),
        "half": ("checkpoint.rmstate", good[: len(good) // 2]),
        "cut": ("checkpoint.rmstate", good[:-30]),
        # 7: what differs is named
        "ok": ("checkpoint.rmstate", good),
        "foreign": ("checkpoint.rmstate", _valid_checkpoint(sc, powder="LumpedLoad")),
        "checksum": ("checkpoint.rmstate", edited.getvalue()),
        "future": ("checkpoint.rmstate", _state_zip(members["tree.json"].decode(), kind="checkpoint", meta=meta,
                                                    version=99, members={k: v for k, v in members.items()
                                                                         if k != "tree.json"})),
        "fmu_kind": ("checkpoint.rmstate", statefile.dumps({}, kind="fmu-state")),
    }
    for name, (file, data) in checkpoints.items():
        run = d / f"resume_{name}"
        run.mkdir()
        (run / "scenario.toml").write_text(sc.to_toml())
        (run / "results.h5").write_bytes(b"results of the earlier run")
        (run / file).write_bytes(data)


def resume(name: str, *more: str) -> list[str]:
    return ["run", f"{{d}}/resume_{name}/scenario.toml", "--out", f"{{d}}/resume_{name}", "--resume", *more]


# ------------------------------------------------------------------ fixtures: inputs on disk
def _inputs(d: Path) -> None:
    """The files the tables refer to, all inside ``d``."""
    mm = liner_mesh()
    mm.apply_scale(1000.0)  # a liner exported in millimetres
    mm.export(d / "liner_mm.stl")
    cm = liner_mesh()
    cm.apply_scale(100.0)
    cm.export(d / "liner_cm.stl")
    a = box_mesh([0.2, 0.2, 0.2])
    b = a.copy()
    b.apply_translation([0.2, 0.2, 0.0])  # two closed boxes sharing one edge: four faces on it
    import trimesh
    trimesh.util.concatenate([a, b]).export(d / "nonmanifold.stl")
    (d / "garbage.stl").write_bytes(bytes(random.Random(1).randrange(256) for _ in range(4000)))
    (d / "a_folder.stl").mkdir()
    # a closed box whose first vertex is NaN (was reported as "not watertight (3 boundary edges)")
    (d / "nan_vertex.obj").write_text("v nan 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    (d / "binary.toml").write_bytes(bytes(range(256)) * 4)
    (d / "latin1.toml").write_bytes("[motion]\n# r\xf6ckt\nperiods = 1\n".encode("latin-1"))
    (d / "a_file").write_text("not a folder\n")
    (d / "light.toml").write_text("[mould]\nmass_kg = 70.0\n")  # within the wrist rating: no payload warning
    (d / "sub").mkdir()
    run = d / "run"
    run.mkdir()
    for pts, name in ((grid_points(0.8), "thickness.csv"), (ring_points(), "ring.csv")):
        v = 1.0 + 0.2 * np.cos(np.radians(pts.angle_deg - 30.0))
        write_points_csv(run / name, pts, v / v.mean())
    pts = grid_points(0.8)
    good = ["axial_m,angle_deg,thickness_mm"] + [f"{z:.4f},{t:.2f},{4 + np.cos(np.radians(t)):.4f}"
                                                 for z, t in zip(pts.axial_m, pts.angle_deg)]
    (d / "scan.csv").write_text("\n".join(good) + "\n")
    (d / "scan_bom.csv").write_bytes(b"\xef\xbb\xbf" + (d / "scan.csv").read_bytes())
    (d / "scan_semicolon.csv").write_text("\n".join(l.replace(",", ";") for l in good) + "\n")
    (d / "scan_const.csv").write_text("\n".join([good[0]] + [f"{z:.4f},{t:.2f},4.0" for z, t in
                                                              zip(pts.axial_m, pts.angle_deg)]) + "\n")
    (d / "daor.csv").write_text("rpm,daor_deg\n4,30\n15,33\n35,38\n")
    (d / "daor_extra.csv").write_text("rpm,daor_deg\n4,30,7\n15,33\n")
    (d / "daor_close.csv").write_text("rpm,daor_deg\n4,30\n4.05,31\n")
    (d / "daor_semicolon.csv").write_text("rpm;daor_deg\n4;30\n15;33\n")
    (d / "daor_bom.csv").write_bytes(b"\xef\xbb\xbfrpm,daor_deg\n4,30\n15,33\n")
    _resume_folders(d)


def _snapshot(d: Path) -> dict:
    """Every file and folder under ``d`` with its bytes and modification time (None for a folder)."""
    return {str(p.relative_to(d)): (None if p.is_dir() else (p.read_bytes(), p.stat().st_mtime_ns))
            for p in sorted(d.rglob("*"))}


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile")
    _inputs(d)
    return d


@pytest.fixture()
def no_work(monkeypatch):
    """Any simulation started fails the test: the refusal must come before the work.  A resumed
    main job may read its checkpoint (that is where a bad one is refused), nothing beyond."""
    import robomould.master.job.run as job

    def work(*a, **k):
        raise AssertionError("work started before the input was refused")

    real = job.run_scenario

    def run_scenario(sc, out, *, resume=False, **kw):
        if not resume:
            work()
        return real(sc, out, resume=True, **kw)
    monkeypatch.setattr("robomould.master.job.run.run_scenario", run_scenario)
    monkeypatch.setattr("robomould.master.job.run.ensure_fmus", work)
    monkeypatch.setattr("robomould.master.studies.drum.run_study", work)
    monkeypatch.setattr("robomould.master.studies.calibrate.calibrate", work)


def refused(folder: Path, capsys, argv: list[str], words: list[str]) -> str:
    """Run the CLI; assert status 2, one line naming ``words``, no traceback, nothing changed."""
    argv = [a.format(d=folder) for a in argv]
    before = _snapshot(folder)
    capsys.readouterr()
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2, f"{argv}: status {rc}, stderr {err!r}"
    line = err.strip()
    assert line.count("\n") == 0, f"{argv}: more than one line: {err!r}"
    assert "error:" in line and "Traceback" not in line, line
    for w in words:
        assert w in line, f"{argv}: {w!r} not in {line!r}"
    assert len(line) < 1100, f"{argv}: a {len(line)}-character message"
    assert _snapshot(folder) == before, f"{argv}: files changed"
    return line


# ---------------------------------------------------------------- 1: code execution
CODE = [
    (resume("pkl"), ["checkpoint.pkl", "never loaded"]),
    (resume("pickle"), ["checkpoint.rmstate", "not a robomould state file"]),
    (resume("pickle0"), ["not a robomould state file"]),
    (resume("reduce"), ["unknown entry '$reduce'"]),
    (resume("pyobject"), ["unknown entry '$class'"]),
    (resume("call"), ["unknown entry '$call'"]),
    (resume("object_npy"), ["not a plain .npy array"]),
    (resume("npz"), ["not a robomould state file"]),
    (resume("fmu_pickle"), ["powder's FMU state", "not a robomould state file"]),
    (resume("fmu_object_npy"), ["robot's FMU state", "not a plain .npy array"]),
]


@pytest.mark.parametrize("argv, words", CODE)
def test_saved_state_never_runs_code(folder, capsys, no_work, argv, words):
    refused(folder, capsys, argv, words)
    assert not (folder / "pwned").exists()


def _fmu_payloads(marker):
    from robomould.scenario.provenance import robomould_version
    meta = {"model": "Mass1", "version": robomould_version()}
    return [pickle.dumps(_Payload(marker)), pickle.dumps(_Payload(marker), protocol=0),
            _state_zip('{"$reduce": ["builtins.open", ["%s", "w"]]}' % marker, kind="fmu-state", meta=meta),
            _state_zip('{"class": "Mass1", "model": {"$array": "arrays/0.npy"}}', kind="fmu-state", meta=meta,
                       members={"arrays/0.npy": _object_npy(marker)})]


def test_code_carrying_fmu_state_is_refused_through_fmi(built, tmp_path):
    """fmi2DeSerializeFMUstate reads the bytes as data; fmi2SetFMUstate refuses them (fmi2Fatal,
    see docs/fmus.md), says why, and the instance goes on."""
    marker = tmp_path / "pwned"
    r = Raw(built["Mass1"][0], "hostile", logging=True)
    assert r.initialise({}) == OK
    for payload in _fmu_payloads(marker):
        st = r.fmu.deSerializeFMUstate(payload)
        assert r.call(r.fmu.setFMUstate, st) == FATAL
    assert not marker.exists()
    refusals = [ln for ln in r.log if ln.startswith("[ERROR] hostile: fmi2SetFMUstate: FMU state:")]
    assert len(refusals) == len(_fmu_payloads(marker)), r.log
    assert r.step(0.0) == OK  # the instance still works
    assert r.call(r.fmu.terminate) == OK
    r.close()


def test_code_carrying_fmu_state_is_refused_in_process(tmp_path):
    from robomould.fmus.oscillator import Mass1
    from robomould.master.cosim.slave import FMUError, PythonSlave
    marker = tmp_path / "pwned"
    s = PythonSlave(Mass1, "m1")
    s.setup(0.0)
    for payload in _fmu_payloads(marker):
        with pytest.raises(FMUError, match="fmi2SetFMUstate"):
            s.set_state(s.deserialize_state(payload))
    other = statefile.dumps({"class": "Mass2"}, kind="fmu-state", meta={"model": "Mass2", "version": "x"})
    with pytest.raises(FMUError, match="state of model 'Mass2'"):
        s.set_state(s.deserialize_state(other))
    older = statefile.dumps({"class": "Mass1", "version": "0.0.0-old"}, kind="fmu-state",
                            meta={"model": "Mass1", "version": "0.0.0-old"})
    with pytest.raises(FMUError, match="a state of Mass1 0.0.0-old, this FMU is version"):
        s.set_state(s.deserialize_state(older))
    good = s.serialize_state(s.get_state())
    s.set_state(s.deserialize_state(good))   # its own state is accepted
    s.do_step(0.0, 0.01)
    assert not marker.exists()


# ---------------------------------------------------------------- 2: FMI statuses that lie
# Every FMU the project builds, driven by raw FMI calls.  A row does the call sequence,
# asserts the EXACT status of each call (pythonfmu 0.7 answers a refusal with fmi2Fatal, never
# fmi2Error -- docs/fmus.md says why -- and a refused step input with fmi2Discard), that the
# instance goes on where FMI allows it, and returns the words the FMU's [ERROR]/[DISCARD] log line
# must contain.  Arguments: the Raw instance, the start values, (key, bad value), a scratch folder.
def _bad_parameter(r, start, bad, tmp):
    """fmi2ExitInitializationMode after a bad parameter fails there, and every later call says so."""
    key, value = bad
    assert r.call(r.fmu.setupExperiment, None, 0.0) == OK
    for k, v in start.items():
        assert r.set(k, v) == OK
    assert r.set(key, value) == OK                   # checked at initialisation, where it is used
    assert r.call(r.fmu.enterInitializationMode) == OK
    assert r.call(r.fmu.exitInitializationMode) == FATAL
    assert r.step(0.0) == FATAL
    assert r.call(r.fmu.getReal, [r.vars[r.output()].valueReference]) == FATAL
    assert r.call(r.fmu.getFMUstate) == FATAL
    assert r.call(r.fmu.terminate) == OK
    return ["initialisation", key]


def _unwritable_results(r, start, bad, tmp):
    (tmp / "a_file").write_text("")
    assert r.initialise(dict(start, **{"results.file": str(tmp / "a_file" / "powder.h5")})) == FATAL
    assert r.step(0.0) == FATAL
    return ["results.file", "a_file"]


def _fixed_after_init(r, start, bad, tmp):
    """FMI 2.0 section 2.2.7: a fixed parameter may only be set before initialisation ends."""
    assert r.initialise(start) == OK
    p = r.fixed_real_parameter()
    before = r.get_real(p.name)
    assert r.set(p.name, before + 1.0) == FATAL
    assert r.get_real(p.name) == before
    assert r.step(0.0) == OK                        # a refused set is not a failure of the model
    return [p.name, "is fixed"]


def _constant_set(r, start, bad, tmp):
    assert r.initialise(start) == OK
    assert r.set("robomould_version", "9.9.9") == FATAL
    assert r.fmu.getString([r.vars["robomould_version"].valueReference])[0].decode() != "9.9.9"
    assert r.step(0.0) == OK
    return ["robomould_version is a constant"]


def _unknown_reference(r, start, bad, tmp):
    assert r.initialise(start) == OK
    vr = max(v.valueReference for v in r.md.modelVariables) + 1000
    assert r.call(r.fmu.getReal, [vr]) == FATAL
    assert r.call(r.fmu.setReal, [vr], [1.0]) == FATAL
    assert r.step(0.0) == OK
    return [f"unknown value reference {vr}"]


def _wrong_type_reference(r, start, bad, tmp):
    assert r.initialise(start) == OK
    vr = r.vars["robomould_version"].valueReference
    assert r.call(r.fmu.getReal, [vr]) == FATAL     # a String read as a Real
    assert r.step(0.0) == OK
    return [f"value reference {vr} (robomould_version) is a String, not a Real"]


def _garbage_state(r, start, bad, tmp):
    assert r.initialise(start) == OK
    assert r.step(0.0) == OK
    good = r.fmu.serializeFMUstate(r.fmu.getFMUstate())
    y1 = [r.step(H), r.get_real(r.output())]
    for garbage in (b"", os.urandom(257), good[:len(good) // 2], b"PK\x03\x04" + os.urandom(64)):
        st = r.fmu.deSerializeFMUstate(garbage)
        assert r.call(r.fmu.setFMUstate, st) == FATAL
    assert r.call(r.fmu.setFMUstate, r.fmu.deSerializeFMUstate(good)) == OK
    assert [r.step(H), r.get_real(r.output())] == y1                # back at H, the same step again
    return ["fmi2SetFMUstate", "not a robomould state file"]


def _step_backwards(r, start, bad, tmp):
    assert r.initialise(start) == OK
    assert r.step(0.0) == OK
    assert r.step(0.0) == FATAL
    assert r.step(H) == OK
    return ["backwards by 0.005 s"]


def _step_jump(r, start, bad, tmp):
    assert r.initialise(start) == OK
    assert r.step(2 * H) == FATAL
    assert r.step(0.0) == OK
    return ["not the FMU's time 0 s", "a jump forwards by 0.01 s"]


def _step_after_terminate(r, start, bad, tmp):
    assert r.initialise(start) == OK
    assert r.step(0.0) == OK
    assert r.call(r.fmu.terminate) == OK
    assert r.step(H) == FATAL
    return ["called after fmi2Terminate"]


def _nan_input(r, start, bad, tmp):
    """A NaN input refuses the step with fmi2Discard: the master may retry with other inputs."""
    assert r.initialise(start) == OK
    name = next(v.name for v in r.md.modelVariables if v.causality == "input" and v.type == "Real")
    assert r.set(name, float("nan")) == OK           # stored; checked before the step that uses it
    assert r.step(0.0) == DISCARD
    return [f"bad input: {name} = nan is not finite"]


def _simulate_fmu_bad_start(r, start, bad, tmp):
    """fmpy's simulate_fmu ends in an exception at fmi2ExitInitializationMode (it used to return
    two rows).  The instance is ours, so that it is freed after the exception (fmpy does not free
    what it instantiated when initialisation raises)."""
    key, value = bad
    with pytest.raises(FMICallException, match="fmi2ExitInitializationMode failed with status 4") as e:
        simulate_fmu(str(r.path), start_values=dict(start, **{key: value}), stop_time=4 * H, output_interval=H,
                     fmu_instance=r.fmu, model_description=r.md)
    assert e.value.status == FATAL
    return [key]


LIES = [(_bad_parameter, None), (_unwritable_results, ("PowderDEM",)), (_fixed_after_init, None),
        (_constant_set, None), (_unknown_reference, None), (_wrong_type_reference, None), (_garbage_state, None),
        (_step_backwards, None), (_step_jump, None), (_step_after_terminate, None), (_nan_input, None),
        (_simulate_fmu_bad_start, None)]


@pytest.mark.parametrize("row, model", [(row, m) for row, only in LIES for m in (only or FMUS)],
                         ids=lambda x: x if isinstance(x, str) else x.__name__.strip("_"))
def test_fmi_status_tells_the_truth(built, tmp_path, row, model):
    path, start, bad = built[model]
    start = _powder_start(tmp_path) if start is None else start
    r = Raw(path, f"{model}_hostile", logging=True)
    try:
        words = row(r, start, bad, tmp_path)
    finally:
        r.close()
    log = [ln for ln in r.log if ln.startswith(("[ERROR]", "[DISCARD]"))]
    assert any(all(w in ln for w in words) for ln in log), (words, log)
    assert all(ln.count("(FMU parameter ") <= 1 for ln in log), log   # the FMU names are added once


MESH = ["--set", "mould.geometry=mesh", "--set"]
#: Linux devices: /dev/null is empty, /dev/full refuses every write
DEVICES = all(os.path.exists(f"/dev/{n}") for n in ("null", "full"))

# ---------------------------------------------------------------- 3: units not caught
UNITS = [
    (["robot", "--out", "{d}/o", *MESH, "mould.mesh_path={d}/liner_mm.stl"], ["mould.mesh_path", "millimetres"]),
    (["run", "--out", "{d}/o", *MESH, "mould.mesh_path={d}/liner_mm.stl"], ["mould.mesh_path", "millimetres"]),
    (["converge", "--out", "{d}/o", *MESH, "mould.mesh_path={d}/liner_mm.stl"], ["mould.mesh_path", "millimetres"]),
    (["robot", "--out", "{d}/o", *MESH, "mould.mesh_path={d}/liner_cm.stl"], ["mould.mesh_path", "centimetres"]),
    (["sweep", "--out", "{d}/o", "--vary", "mould.mass_kg=40,80", *MESH, "mould.mesh_path={d}/liner_mm.stl"],
     ["mould.mesh_path", "millimetres"]),
    (["robot", "--out", "{d}/o", "--set", "mould.inertia_kgm2=[3.5e6,3.5e6,3.5e6]"], ["mould.inertia_kgm2"]),
    (["robot", "--out", "{d}/o", "--set", "mould.inertia_kgm2=[900,900,900]"],
     ["mould.inertia_kgm2", "about J6", "allowable 40.2 kg m^2", "unit mistake"]),
    (["run", "--out", "{d}/o", "--set", "mould.inertia_kgm2=[8000,8000,20]"], ["mould.inertia_kgm2", "about J4"]),
    (["robot", "--out", "{d}/o", "--set", "mould.mass_kg=900"], ["mould.mass_kg = 900 kg", "about J4", "unit mistake"]),
    (["converge", "--out", "{d}/o", "--set", "mould.mass_kg=1000"], ["mould.mass_kg", "allowable 78.4 kg m^2"]),
    (["robot", "--out", "{d}/o", "--set", "mould.liner_radius_m=1.6", "--set", "mould.liner_length_m=8"],
     ["mould.mass_kg = 80 kg over the liner", "unit mistake"]),
    (["robot", "--out", "{d}/o", "--set", "mould.mass_kg=80000"], ["mould.mass_kg", "allowed"]),
    (["robot", "--out", "{d}/o", "--set", "powder.particle_radius_m=10"], ["powder.particle_radius_m"]),
    (["robot", "--out", "{d}/o", "--wrench", "1e12", "0", "0", "0", "0", "0"], ["--wrench FX", "1e+06"]),
]


@pytest.mark.parametrize("argv, words", UNITS)
def test_units_not_caught(folder, capsys, no_work, argv, words):
    refused(folder, capsys, argv, words)


def test_wrist_inertia_rule():
    """A payload inertia about a wrist axis up to WRIST_INERTIA_REFUSAL_FACTOR (10) x the datasheet
    allowance only warns (real moulds exceed the full-speed rating); beyond it, refused naming the key."""
    import warnings
    from robomould.robot.payload import RobotPayloadWarning, direct_payload, wrist_loads
    from robomould.scenario.build import WRIST_INERTIA_REFUSAL_FACTOR, make_model
    assert WRIST_INERTIA_REFUSAL_FACTOR == 10.0
    base = Scenario()
    d6 = float(make_model(base, warn=False).dh[5, 0])
    m, f = base.mould.mass_kg, base.mould.flange_offset_m

    def about_j4(ixx):  # a rod along the J6 axis: nothing about J6, the J4/J5 inertia is ixx + m (f + d6)^2
        return wrist_loads(direct_payload(m, [ixx, ixx, 0.0], f), d6)[1][0]
    parallel = about_j4(0.0)
    assert parallel == pytest.approx(m * (f + d6) ** 2, rel=1e-12)
    for ratio, refused_ in ((9.9, False), (10.1, True)):
        ixx = ratio * 78.4 - parallel
        assert about_j4(ixx) / 78.4 == pytest.approx(ratio, rel=1e-12)
        sc = base.with_values({"mould.inertia_kgm2": [ixx, ixx, 0.0]})
        if refused_:
            with pytest.raises(ScenarioError, match=r"mould.inertia_kgm2: payload inertia about J4 = .* is 10.1x"):
                make_model(sc)
        else:
            with pytest.warns(RobotPayloadWarning) as rec:
                make_model(sc)
            assert any("payload inertia about J4 = 776.2 kg m^2" in str(w.message) for w in rec)
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # the default mould, 1.07x about J4/J5, only warns
        with pytest.raises(RobotPayloadWarning, match="J4"):
            make_model(base)


# ---------------------------------------------------------------- 4: validation after the work
BEFORE_WORK = [
    (["converge", "--out", "{d}/o", "--intervals", "0.004", "0.002", "-0.001"], ["--intervals", "value 3", "-0.001"]),
    (["converge", "--out", "{d}/o", "--intervals", "0.004", "0.002", "0"], ["--intervals", "value 3"]),
    (["converge", "--out", "{d}/o", "--intervals", "0.004", "0.002", "1e-12"], ["--intervals", "1e-12"]),
    (["converge", "--out", "{d}/o", "--intervals", "0.004", "0.003", "0.001"], ["does not divide"]),
    (["converge", "--out", "{d}/o", "--intervals", "0.004", "0.002", "0.002"], ["given twice"]),
    (["converge", "--out", "{d}/o", "--intervals", "0.004", "0.002", "0.001", "--reference", "-1"], ["--reference"]),
    (["converge", "--out", "{d}/o", "--intervals", "0.004", "0.002", "0.001", "--set", "cosim.adaptive=true",
      "--set", "cosim.max_interval_s=0.003"], ["cosim.coupling_interval_s", "cosim.max_interval_s"]),
    (["drum", "--out", "{d}/o", "--rpm", "4", "15", "-35"], ["--rpm value 3", "-35"]),
    (["drum", "--out", "{d}/o", "--rpm", "4", "0"], ["--rpm value 2"]),
    (["drum", "--out", "{d}/o", "--rpm", "4", "500"], ["--rpm", "(0, 200]"]),
    (["drum", "--out", "{d}/o", "--rpm", "4", "4"], ["--rpm", "twice"]),
    (["sweep", "--out", "{d}/o", "--vary", "motion.rocking_angle_deg=40,50,-5"], ["motion.rocking_angle_deg", "-5"]),
    (["sweep", "--out", "{d}/o", "--vary", "powder.rolling_friction=0,0.1"],
     ["powder.rolling_friction", "powder.rolling_model"]),
    (["sweep", "--out", "{d}/o", "--vary", "cosim.coupling_interval_s=0.002,0.003"], ["cosim.output_interval_s"]),
    (["calibrate", "{d}/daor_extra.csv", "--out", "{d}/o"], ["line 2", "3 cells"]),
    (["calibrate", "{d}/daor_close.csv", "--out", "{d}/o", "--fit", "mu_pp"], ["4.05", "closer than"]),
]


@pytest.mark.parametrize("argv, words", BEFORE_WORK)
def test_validated_before_the_work(folder, capsys, no_work, argv, words):
    refused(folder, capsys, argv, words)


# ---------------------------------------------------------------- 5: silently accepted
SILENT = [
    (["run", "--out", "{d}/o", "--set", "powder.rolling_friction=0.2"],
     ["powder.rolling_friction", "powder.rolling_model = 'epsd2'"]),
    (["run", "--out", "{d}/o", "--set", "powder.cohesion_energy_density=1e4"],
     ["powder.cohesion_energy_density", "powder.cohesion_model"]),
    (["run", "--out", "{d}/o", "--set", "robot.sensor_delay_s=0.01"], ["robot.sensor_delay_s", "robot.extra_physics"]),
    (["run", "--out", "{d}/o", "--set", "cosim.min_interval_s=0.001"], ["cosim.min_interval_s", "cosim.adaptive"]),
    (["run", "--out", "{d}/o", "--set", "cosim.max_iterations=5"], ["cosim.max_iterations", "cosim.algorithm"]),
    (["run", "--out", "{d}/o", "--set", "mould.mesh_path={d}/liner_mm.stl"], ["mould.mesh_path", "mould.geometry"]),
    (["run", "--out", "{d}/o", "--set", "cosim.adaptive=true", "--set", "cosim.coupling_interval_s=0.5"],
     ["cosim.coupling_interval_s", "outside", "cosim.min_interval_s"]),
    (["run", "--out", "{d}/o", "--set", "cosim.adaptive=true", "--set", "cosim.coupling_interval_s=1e-5"],
     ["cosim.coupling_interval_s", "outside"]),
    (["robot", "--out", "{d}/o", "--output-interval-s", "1e-12"], ["cosim.output_interval_s", "1e-12"]),
    (["robot", "--out", "{d}/o", "--output-interval-s", "1.0000005e-3"], ["cosim.output_interval_s", "ticks"]),
    (["run", "--out", ""], ["--out", "empty"]),
    (["robot", "--out", " "], ["--out", "empty"]),
    (["sweep", "--out", "", "--vary", "motion.periods=1,2"], ["--out", "empty"]),
    (["compare", "{d}/run", "{d}/scan.csv", "--out", ""], ["--out", "empty"]),
    (["calibrate", "{d}/daor_extra.csv", "--out", "{d}/o"], ["extra cells"]),
    (["run", "--out", "{d}/o", "--set", "motion.periods=1\nrobot.drive='cascade'"], ["motion.periods", "one line"]),
    (["run", "--out", "{d}/never", "--resume"], ["--resume", "no checkpoint"]),   # and no folder created
    (["run", "--out", "{d}/sub/never", "--resume"], ["--resume", "no checkpoint"]),
    *([(["run", "/dev/null", "--out", "{d}/o"], ["'/dev/null'", "not a regular file"])]   # ran the defaults
      if DEVICES else []),
]


@pytest.mark.parametrize("argv, words", SILENT)
def test_not_silently_accepted(folder, capsys, no_work, argv, words):
    refused(folder, capsys, argv, words)


def test_explicit_keys_are_known():
    """Scenario tells keys the user gave from defaulted ones; a default never trips a switch rule."""
    sc = Scenario.from_toml_text("[powder]\nmu_pp = 0.4\n").with_values({"motion.periods": 2.0})
    assert sc.is_explicit("powder.mu_pp") and sc.is_explicit("motion.periods")
    assert not sc.is_explicit("powder.rolling_friction")
    derived = sc.with_values({"cosim.output_interval_s": 0.02}, explicit=False)
    assert not derived.is_explicit("cosim.output_interval_s")
    # the adaptive default initial interval is brought into [min, max]; an explicit one is not moved
    ad = Scenario().with_values({"cosim.adaptive": True, "cosim.min_interval_s": 0.004})
    assert ad.cosim.coupling_interval_s == 0.004
    assert Scenario.from_toml_text(ad.to_toml()) == ad  # the written scenario reads back the same
    with pytest.raises(ScenarioError, match="cosim.coupling_interval_s"):
        ad.with_values({"cosim.coupling_interval_s": 0.002})
    # set explicitly to its default, an option without its switch is harmless
    Scenario.from_toml_text("[powder]\nrolling_model = 'off'\nrolling_friction = 0.0\n")


def test_compare_without_spread_is_undefined(folder, capsys):
    """A constant measured thickness: correlation and zones undefined, the RMS kept, status 0."""
    out = folder / "cmp_const"
    rc = main(["compare", str(folder / "run"), str(folder / "scan_const.csv"), "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "correlation undefined (measured thickness has no spread)" in text
    assert "zones match" not in text and "nan" not in text and "inf" not in text
    import json
    js = json.loads((out / "compare.json").read_text())
    assert js["correlation"] is None and js["swapped"] is None
    assert js["rms_diff"] > 0.05  # the simulated wall varies by +-20 %: the absolute RMS is kept
    import shutil
    shutil.rmtree(out)


def test_run_success_line_lists_only_written_files(tmp_path, monkeypatch, capsys):
    def fake_run(sc, out, **kw):
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.h5").write_bytes(b"")
        return out
    monkeypatch.setattr("robomould.master.job.run.run_scenario", fake_run)
    assert main(["run", "--out", str(tmp_path / "r")]) == 0
    line = capsys.readouterr().out
    assert "results.h5" in line and "thickness.csv," not in line and "no thickness.csv or ring.csv" in line


def no_tables_run(sc, out, **kw):
    """A run function whose short run never reached the measured zone: results, no tables."""
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / "results.h5").write_bytes(b"")


def test_sweep_point_without_thickness_is_a_result(tmp_path):
    from robomould.master.studies.sweep import NOTE, complete_run
    sc = Scenario()
    m = complete_run(no_tables_run, sc.to_toml(), str(tmp_path / "p"), "k")
    assert set(m) == {NOTE} and "never touched the measured zone" in m[NOTE]
    assert (tmp_path / "p" / "done.json").is_file()  # recorded as finished, so not retried


# ---------------------------------------------------------------- 6: tracebacks
TRACEBACKS = [
    (["run", "--out", "{d}/a_file"], ["--out", "is a file"]),
    (["robot", "--out", "{d}/a_file"], ["--out", "is a file"]),
    (["robot", "--out", "{d}/a_file/deeper"], ["--out", "is a file"]),
    (["converge", "--out", "{d}/a_file"], ["--out", "is a file"]),
    (["drum", "--out", "{d}/a_file"], ["--out", "is a file"]),
    (["calibrate", "{d}/daor.csv", "--out", "{d}/a_file"], ["--out", "is a file"]),
    (["sweep", "--out", "{d}/a_file", "--vary", "motion.periods=1,2"], ["--out", "is a file"]),
    (["compare", "{d}/run", "{d}/scan.csv", "--out", "{d}/a_file"], ["--out", "is a file"]),
    (["export-urdf", "{d}/sub"], ["FILE", "is a folder"]),
    (["export-urdf", "{d}/a_file/robot.urdf"], ["a_file", "is a file"]),
    (["run", "{d}/binary.toml", "--out", "{d}/o"], ["binary.toml", "binary"]),
    (["run", "{d}/latin1.toml", "--out", "{d}/o"], ["latin1.toml", "UTF-8"]),
    (["robot", "{d}/binary.toml", "--out", "{d}/o"], ["binary.toml"]),
    (["robot", "--out", "{d}/o", "--wrench", "0", "0", "0", "0", "0", "1e12"], ["--wrench TZ"]),
    (["robot", "--out", "{d}/o", *MESH, "mould.mesh_path={d}/a_folder.stl"], ["mould.mesh_path", "is a folder"]),
    (["robot", "--out", "{d}/o", *MESH, "mould.mesh_path={d}/nan_vertex.obj"], ["nan_vertex.obj", "not finite"]),
    (["calibrate", "{d}/sub", "--out", "{d}/o"], ["is a folder"]),
    (["compare", "{d}/run", "{d}/binary.toml", "--out", "{d}/o"], ["binary"]),
    (["run", "--out", "{d}/o", "--set", "powder.seed=1" + "0" * 400], ["powder.seed", "out of range"]),
    (resume("empty"), ["checkpoint", "empty"]),
    (resume("random"), ["not a robomould state file"]),
    (resume("half"), ["not a robomould state file"]),
    (resume("cut"), ["not a robomould state file"]),
    # /dev/zero was read forever; /dev/null stands for it here (a broken check then fails, not eats memory)
    *([(["run", "/dev/null", "--set", "motion.periods=2", "--out", "{d}/o"], ["'/dev/null'", "not a regular file"]),
       (["compare", "{d}/run", "/dev/null", "--out", "{d}/o"], ["thickness file '/dev/null'", "not a regular file"]),
       (["calibrate", "/dev/null", "--out", "{d}/o"], ["'/dev/null'", "not a regular file"]),
       (["robot", "--out", "{d}/o", *MESH, "mould.mesh_path=/dev/null"], ["'/dev/null'", "not a regular file"]),
       (["export-urdf", "/dev/full", "--scenario", "{d}/light.toml"], ["FILE '/dev/full'", "cannot be written",
                                                                      "No space left"])] if DEVICES else []),
]


@pytest.mark.parametrize("argv, words", TRACEBACKS)
def test_no_tracebacks(folder, capsys, no_work, argv, words):
    refused(folder, capsys, argv, words)


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root may write into a read-only folder")
def test_read_only_out_folder(folder, capsys, no_work):
    ro = folder / "read_only"
    ro.mkdir(exist_ok=True)
    ro.chmod(0o555)
    try:
        refused(folder, capsys, ["robot", "--out", "{d}/read_only/o"], ["not writable"])
    finally:
        ro.chmod(0o755)


def test_read_only_out_folder_as_root(folder, capsys, no_work, monkeypatch):
    """The same refusal where the permission bits do not bind (root): the check asks os.access."""
    ro = str(folder / "sub")
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if str(p) == ro else real(p, mode))
    refused(folder, capsys, ["robot", "--out", "{d}/sub/o"], ["--out", "not writable"])


def test_robot_end_time_auto_works(tmp_path, capsys):
    """'auto', offered by --help, is accepted: motion.periods periods."""
    rc = main(["robot", "--out", str(tmp_path / "r"), "--end-time-s", "auto", "--output-interval-s", "0.05",
               "--set", "motion.periods=0.01"])
    out = capsys.readouterr().out
    assert rc == 0 and "6 steps to t = 0.3 s" in out


# ---------------------------------------------------------------- 7: unclear messages
UNCLEAR = [
    (["compare", "{d}/run", "{d}/scan_bom.csv", "--out", "{d}/o"], ["scan_bom.csv", "byte-order mark"]),
    (["compare", "{d}/run", "{d}/scan_semicolon.csv", "--out", "{d}/o"], ["scan_semicolon.csv", "';'"]),
    (["calibrate", "{d}/daor_semicolon.csv", "--out", "{d}/o"], ["daor_semicolon.csv", "';'"]),
    (["calibrate", "{d}/daor_bom.csv", "--out", "{d}/o"], ["daor_bom.csv", "byte-order mark"]),
    (["robot", "--out", "{d}/o", *MESH, "mould.mesh_path={d}/nonmanifold.stl"], ["not manifold"]),
    (["robot", "--out", "{d}/o", *MESH, "mould.mesh_path={d}/garbage.stl"], ["garbage.stl", "damaged"]),
    (["run", "{d}", "--out", "{d}/o"], ["is a folder", "scenario.toml"]),
    (["run", "{d}/missing.toml", "--out", "{d}/o"], ["does not exist"]),
    (["run", "--out", "{d}/o", "--set", "mould.mesh_path=" + "x" * 1_000_000], ["mould.mesh_path", "characters"]),
    (["run", "--out", "{d}/o", "--set", "motion.rocking_angle_deg=" + "9" * 100_000], ["motion.rocking_angle_deg"]),
    (["run", "--out", "{d}/o", "--set", "cosim.coupling_interval_s=0.003"],
     ["cosim.output_interval_s", "cosim.coupling_interval_s"]),
    (resume("ok", "--set", "powder.mass_kg=2"), ["scenario differs", "first differing key powder.mass_kg"]),
    (resume("ok", "--set", "motion.rocking_angle_deg=5"), ["first differing key motion.rocking_angle_deg"]),
    (resume("foreign"), ["powder's FMU state is of LumpedLoad"]),
    (resume("checksum"), ["checksum mismatch"]),
    (resume("future"), ["format version 99 but this robomould reads version 1"]),
    (resume("fmu_kind"), ["expected a 'checkpoint'"]),
    (["compare", "{d}/a_file", "{d}/scan.csv", "--out", "{d}/o"], ["run folder", "is a file, not a folder"]),
    (["compare", "{d}/missing", "{d}/scan.csv", "--out", "{d}/o"], ["run folder", "does not exist"]),
]


def test_argparse_does_not_echo_a_huge_value(capsys):
    with pytest.raises(SystemExit) as e:
        main(["converge", "--intervals", "0.004", "x" * 1_000_000])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--intervals" in err and len(err) < 2000


@pytest.mark.parametrize("argv, words", UNCLEAR)
def test_clear_messages(folder, capsys, no_work, argv, words):
    line = refused(folder, capsys, argv, words)
    assert "charset" not in line and "boundary edges" not in line


# ---------------------------------------------------------------- property-based fuzzing
FUZZ = settings(max_examples=50, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

VALID_TOML = ("[robot]\ndrive = 'cascade'\nhome_pose_deg = [0, 10, 0, 0, 0, 0]\n[motion]\nrocking_angle_deg = 60\n"
              "periods = 2.5\n[powder]\nmass_kg = 3.0\nrolling_model = 'epsd2'\nrolling_friction = 0.1\n"
              "[cosim]\nend_time_s = 'auto'\ncoupling_interval_s = 0.002\n")


def _mutate(data: bytes, edits: list[tuple[int, int, int]]) -> bytes:
    """Apply (kind, position, byte) edits: 0 replace, 1 insert, 2 delete."""
    b = bytearray(data)
    for kind, pos, val in edits:
        if not b:
            b.append(val)
            continue
        i = pos % len(b)
        if kind == 0:
            b[i] = val
        elif kind == 1:
            b.insert(i, val)
        else:
            del b[i]
    return bytes(b)


EDITS = st.lists(st.tuples(st.integers(0, 2), st.integers(0, 10 ** 6), st.integers(0, 255)), min_size=1, max_size=8)
# printable mutations hit the parsers' logic more often than arbitrary bytes
TEXT_EDITS = st.lists(st.tuples(st.integers(0, 2), st.integers(0, 10 ** 6),
                                st.sampled_from(b"0123456789.,;-+eE'\"[]=#\n \tabcxyz_")),
                      min_size=1, max_size=8)


def _only_own_errors(fn):
    try:
        fn()
    except OWN_ERRORS:
        pass


def test_valid_fuzz_seeds(tmp_path):
    """The files the mutations start from are valid (so the mutations probe real parsing)."""
    Scenario.from_toml_text(VALID_TOML)
    p = tmp_path / "s.csv"
    write_points_csv(p, grid_points(0.8), np.ones(len(grid_points(0.8))))
    read_points_csv(p, "relative_thickness", positive="zero")
    (tmp_path / "d.csv").write_text("rpm,daor_deg,daor_std_deg\n4,30,1\n15,33,1.2\n")
    read_measured(tmp_path / "d.csv")
    box_mesh([0.3, 0.3, 0.3]).export(tmp_path / "m.stl", file_type="stl_ascii")
    load_mesh(tmp_path / "m.stl")


@FUZZ
@given(data=st.binary(max_size=2000))
def test_fuzz_scenario_random_bytes(tmp_path, data):
    p = tmp_path / "fuzz.toml"
    p.write_bytes(data)
    _only_own_errors(lambda: Scenario.load(p))


@FUZZ
@given(edits=st.one_of(EDITS, TEXT_EDITS))
def test_fuzz_scenario_mutations(tmp_path, edits):
    p = tmp_path / "fuzz.toml"
    p.write_bytes(_mutate(VALID_TOML.encode(), edits))
    _only_own_errors(lambda: Scenario.load(p))


@FUZZ
@given(text=st.text(max_size=300))
def test_fuzz_set_values(text):
    from robomould.master.cli.options import parse_sets
    _only_own_errors(lambda: parse_sets([f"motion.rocking_angle_deg={text}", f"robot.home_pose_deg={text}"]))


def _thickness_csv() -> bytes:
    pts = ring_points()
    lines = ["axial_m,angle_deg,thickness_mm"] + [f"{z:.4f},{t:.2f},{4.0 + 0.1 * np.cos(np.radians(t)):.4f}"
                                                 for z, t in zip(pts.axial_m, pts.angle_deg)]
    return ("\n".join(lines) + "\n").encode()


@FUZZ
@given(data=st.one_of(st.binary(max_size=2000), EDITS.map(lambda e: _mutate(_thickness_csv(), e)),
                      TEXT_EDITS.map(lambda e: _mutate(_thickness_csv(), e))))
def test_fuzz_thickness_csv(tmp_path, data):
    p = tmp_path / "fuzz.csv"
    p.write_bytes(data)
    _only_own_errors(lambda: read_points_csv(p, "thickness_mm", positive=True, axial_range=(-0.4, 0.4)))


DAOR = b"# GranuDrum\nrpm,daor_deg,daor_std_deg,cohesive_index\n4,30.5,1.2,0.01\n15,33,0.8,0.02\n35,38,1.0,0.03\n"


@FUZZ
@given(data=st.one_of(st.binary(max_size=1000), EDITS.map(lambda e: _mutate(DAOR, e)),
                      TEXT_EDITS.map(lambda e: _mutate(DAOR, e))))
def test_fuzz_daor_table(tmp_path, data):
    p = tmp_path / "fuzz.csv"
    p.write_bytes(data)
    _only_own_errors(lambda: read_measured(p))


def _ascii_stl() -> bytes:
    import io
    buf = io.BytesIO()
    box_mesh([0.3, 0.3, 0.3]).export(buf, file_type="stl_ascii")
    return buf.getvalue()


def _obj() -> bytes:
    m = box_mesh([0.3, 0.3, 0.3])
    return ("".join(f"v {x} {y} {z}\n" for x, y, z in m.vertices)
            + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in m.faces)).encode()


@FUZZ
@given(suffix=st.sampled_from([".stl", ".obj", ".ply"]),
       data=st.one_of(st.binary(max_size=1500), EDITS.map(lambda e: _mutate(_ascii_stl(), e)),
                      TEXT_EDITS.map(lambda e: _mutate(_ascii_stl(), e)), TEXT_EDITS.map(lambda e: _mutate(_obj(), e))))
def test_fuzz_mesh_reader(tmp_path, suffix, data):
    p = tmp_path / f"fuzz{suffix}"
    p.write_bytes(data)
    _only_own_errors(lambda: load_mesh(p, max_extent_m=14.0))


def _checkpoint_bytes() -> bytes:
    return _valid_checkpoint(Scenario.load(overrides=TINY))


@FUZZ
@given(data=st.one_of(st.binary(max_size=3000), EDITS.map(lambda e: _mutate(_checkpoint_bytes(), e))))
def test_fuzz_state_file_reader(data):
    """The checkpoint/FMU-state reader: StateFileError or data, never anything else; the FMU's
    reader never raises at all (pythonfmu calls it where an exception could not be answered)."""
    from robomould.fmus.oscillator import Mass1
    _only_own_errors(lambda: statefile.loads(data, kind="checkpoint"))
    state = Mass1._fmu_state_from_bytes(data)
    assert isinstance(state, dict)

