"""Saved states are data: a checkpoint or an FMU state that carries code is refused and runs
nothing; corrupt, foreign or mismatched files are refused with one line naming what differs;
a refused --resume leaves the run folder exactly as it was; real states round-trip bit for bit."""
from __future__ import annotations

import io
import json
import math
import os
import pickle
import zipfile

import numpy as np
import pytest

from robomould.scenario import statefile
from robomould.scenario.errors import UserError
from robomould.scenario.schema import Scenario

TINY = {"powder.mass_kg": 1.0, "motion.rocking_angle_deg": 4.0, "cosim.end_time_s": 0.06, "cosim.settle_time_s": 0.2,
        "cosim.checkpoint_interval_s": 0.03, "cosim.output_interval_s": 0.01}


class _Payload:
    """Unpickling this creates ``path`` (a harmless stand-in for arbitrary code)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _pickle_payload(marker) -> bytes:
    return pickle.dumps({"scenario": "", "master": _Payload(marker)})


def test_the_payload_is_live(tmp_path):
    """The stand-in really runs when unpickled (so the refusals below mean something)."""
    pickle.loads(_pickle_payload(tmp_path / "probe"))
    assert (tmp_path / "probe").exists()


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


def _snapshot(folder):
    files, dirs = {}, set()
    for root, ds, fs in os.walk(folder):
        dirs.update(os.path.join(root, d) for d in ds)
        for f in fs:
            p = os.path.join(root, f)
            files[p] = (open(p, "rb").read(), os.stat(p).st_mtime_ns)
    return files, dirs


def _run_folder(tmp_path, checkpoint_name, data):
    out = tmp_path / "run"
    out.mkdir()
    (out / "scenario.toml").write_text(Scenario.load(overrides=TINY).to_toml())
    (out / "results.h5").write_bytes(b"results of the earlier run")
    (out / checkpoint_name).write_bytes(data)
    return out


def _valid_checkpoint(sc, tick=30_000_000, **fmu_meta) -> bytes:
    from robomould.master.job.run import checkpoint_meta
    from robomould.scenario.provenance import robomould_version
    v = robomould_version()
    slaves = {name: statefile.dumps({"class": model}, kind="fmu-state",
                                    meta={"model": fmu_meta.get(name, model), "version": v})
              for name, model in (("robot", "RobotArm"), ("powder", "PowderDEM"))}
    return statefile.dumps({"master": {"tick": tick, "slaves": slaves, "coupling": {}, "controller": None}},
                           kind="checkpoint", meta=checkpoint_meta(sc))


def _refused_resume(out, match, capsys=None):
    """--resume through the CLI: exit status 2, one line naming ``match``, nothing changed."""
    from robomould.master.cli.main import main
    before = _snapshot(out)
    code = main(["run", str(out / "scenario.toml"), "--out", str(out), "--resume"])
    err = capsys.readouterr().err if capsys else ""
    assert code == 2
    if capsys:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and "Traceback" not in err, err
        assert match in lines[0], lines[0]
    assert _snapshot(out) == before          # bytes, mtimes and folders unchanged
    return err


# ------------------------------------------------------------------ code-carrying checkpoints
def test_old_pickle_checkpoint_is_never_loaded(tmp_path, capsys):
    marker = tmp_path / "pwned"
    out = _run_folder(tmp_path, "checkpoint.pkl", _pickle_payload(marker))
    _refused_resume(out, "checkpoint.pkl", capsys)
    assert not marker.exists()


def test_pickle_in_the_new_checkpoints_place_is_refused(tmp_path, capsys):
    marker = tmp_path / "pwned"
    out = _run_folder(tmp_path, "checkpoint.rmstate", _pickle_payload(marker))
    _refused_resume(out, "not a robomould state file", capsys)
    assert not marker.exists()


@pytest.mark.parametrize("tree", [
    '{"master": {"$reduce": ["builtins.open", ["MARKER", "w"]]}}',
    '{"master": {"py/object": "os.system", "$class": "builtins.open"}}',
    '{"$dict": [["x", {"$call": "os.system"}]]}',
])
def test_well_formed_checkpoint_naming_a_callable_is_refused(tmp_path, capsys, tree):
    marker = tmp_path / "pwned"
    sc = Scenario.load(overrides=TINY)
    from robomould.master.job.run import checkpoint_meta
    data = _state_zip(tree.replace("MARKER", str(marker)), kind="checkpoint", meta=checkpoint_meta(sc))
    out = _run_folder(tmp_path, "checkpoint.rmstate", data)
    _refused_resume(out, "unknown entry", capsys)
    assert not marker.exists()


def test_object_array_member_is_refused_without_unpickling(tmp_path, capsys):
    marker = tmp_path / "pwned"
    from robomould.master.job.run import checkpoint_meta
    data = _state_zip('{"master": {"$array": "arrays/0.npy"}}', kind="checkpoint",
                      meta=checkpoint_meta(Scenario.load(overrides=TINY)),
                      members={"arrays/0.npy": _object_npy(marker)})
    out = _run_folder(tmp_path, "checkpoint.rmstate", data)
    _refused_resume(out, "not a plain .npy array", capsys)
    assert not marker.exists()


# ------------------------------------------------------------------ corrupt and foreign checkpoints
@pytest.mark.parametrize("damage, match", [
    (lambda d: b"", "empty"),
    (lambda d: os.urandom(4096), "not a robomould state file"),
    (lambda d: d[: len(d) // 2], "not a robomould state file"),
    (lambda d: d[:-30], "not a robomould state file"),
])
def test_corrupt_checkpoint_is_one_line(tmp_path, capsys, damage, match):
    good = _valid_checkpoint(Scenario.load(overrides=TINY))
    out = _run_folder(tmp_path, "checkpoint.rmstate", damage(good))
    _refused_resume(out, match, capsys)


def test_checksum_and_format_version_are_checked(tmp_path):
    from robomould.master.job.run import load_checkpoint
    sc = Scenario.load(overrides=TINY)
    good = _valid_checkpoint(sc)
    with zipfile.ZipFile(io.BytesIO(good)) as z:
        members = {n: z.read(n) for n in z.namelist()}
    header = json.loads(members.pop("header.json"))
    tree = json.loads(members["tree.json"])
    tree["master"]["tick"] = 1  # edited, the header's checksum kept
    edited = dict(members, **{"tree.json": json.dumps(tree).encode()})
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        z.writestr("header.json", json.dumps(header))
        for k, v in edited.items():
            z.writestr(k, v)
    (tmp_path / "checkpoint.rmstate").write_bytes(out.getvalue())
    with pytest.raises(statefile.StateFileError, match="checksum mismatch"):
        load_checkpoint(tmp_path / "checkpoint.rmstate", sc)
    future = _state_zip(members["tree.json"].decode(), kind="checkpoint", meta=header["meta"], version=99,
                        members={k: v for k, v in members.items() if k != "tree.json"})
    (tmp_path / "checkpoint.rmstate").write_bytes(future)
    with pytest.raises(statefile.StateFileError, match="format version 99 but this robomould reads version 1"):
        load_checkpoint(tmp_path / "checkpoint.rmstate", sc)
    (tmp_path / "checkpoint.rmstate").write_bytes(statefile.dumps({}, kind="fmu-state"))
    with pytest.raises(statefile.StateFileError, match="expected a 'checkpoint'"):
        load_checkpoint(tmp_path / "checkpoint.rmstate", sc)


def test_scenario_mismatch_names_the_first_differing_key_and_changes_nothing(tmp_path):
    from robomould.master.job.run import run_scenario
    out = _run_folder(tmp_path, "checkpoint.rmstate", _valid_checkpoint(Scenario.load(overrides=TINY)))
    before = _snapshot(out)
    other = Scenario.load(overrides=dict(TINY, **{"powder.mass_kg": 2.0}))
    with pytest.raises(UserError, match=r"first differing key powder\.mass_kg"):
        run_scenario(other, out, resume=True, progress=False)
    assert _snapshot(out) == before


def test_foreign_fmu_state_inside_a_checkpoint_is_refused(tmp_path):
    from robomould.master.job.run import run_scenario
    sc = Scenario.load(overrides=TINY)
    out = _run_folder(tmp_path, "checkpoint.rmstate", _valid_checkpoint(sc, powder="LumpedLoad"))
    before = _snapshot(out)
    with pytest.raises(UserError, match="powder's FMU state is of LumpedLoad"):
        run_scenario(sc, out, resume=True, progress=False)
    assert _snapshot(out) == before


def test_missing_checkpoint_creates_no_folder(tmp_path):
    from robomould.master.job.run import run_scenario
    target = tmp_path / "never"
    with pytest.raises(UserError, match="no checkpoint"):
        run_scenario(Scenario.load(overrides=TINY), target, resume=True, progress=False)
    assert not target.exists()


# ------------------------------------------------------------------ FMU states
@pytest.fixture(scope="module")
def mass1_fmu(tmp_path_factory):
    from robomould.fmus.build import build_fmu
    return build_fmu("robomould.fmus.oscillator:Mass1", tmp_path_factory.mktemp("hostile_fmu"))


def _fmu_payloads(marker):
    from robomould.scenario.provenance import robomould_version
    meta = {"model": "Mass1", "version": robomould_version()}
    return [pickle.dumps(_Payload(marker)),
            _state_zip('{"$reduce": ["builtins.open", ["%s", "w"]]}' % marker, kind="fmu-state", meta=meta),
            _state_zip('{"class": "Mass1", "model": {"$array": "arrays/0.npy"}}', kind="fmu-state", meta=meta,
                       members={"arrays/0.npy": _object_npy(marker)})]


def test_code_carrying_fmu_state_is_refused_through_fmi(mass1_fmu, tmp_path):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi1 import FMICallException
    marker = tmp_path / "pwned"
    md = read_model_description(str(mass1_fmu))
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(mass1_fmu)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="hostile")
    f.instantiate(loggingOn=False)
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    for payload in _fmu_payloads(marker):
        st = f.deSerializeFMUstate(payload)
        with pytest.raises(FMICallException):
            f.setFMUstate(st)
    assert not marker.exists()
    f.doStep(0.0, 0.01)  # the instance still works
    f.terminate()
    f.fmi2FreeInstance(f.component)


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


# ------------------------------------------------------------------ round trips
def test_state_tree_round_trips_bit_for_bit():
    """Everything the states hold: arrays of every dtype, numpy scalars, Python ints of any
    size, floats with NaN/-0.0/inf bit patterns, tuples, bytes, None, dicts with int keys,
    and a numpy Generator's state (the DEM filling's rng_state)."""
    rng = np.random.default_rng(12345)
    rng.random(7)
    tree = {"dem": {"x": rng.random((5, 3)), "pj": np.arange(4, dtype=np.int64), "t": 0.1 + 0.2, "step": 3,
                    "forces_valid": True, "seed": 1, "rng_state": rng.bit_generator.state,
                    "flags": np.array([True, False]), "f32": np.float32(1.5), "n": np.int64(-2)},
            "specials": [math.nan, -0.0, math.inf, -math.inf, 5e-324, 2 ** 130],
            "lumped": (np.ones(3), np.zeros(3), True), "blob": bytes(range(256)), "none": None,
            "keys": {1: "a", (2, 3): "b", "$x": 1}}
    _, back = statefile.loads(statefile.dumps(tree, kind="t"), kind="t")

    def same(a, b):
        assert type(a) is type(b), (a, b)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
        elif isinstance(a, np.generic):
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
        elif isinstance(a, float):
            assert np.float64(a).tobytes() == np.float64(b).tobytes()
        elif isinstance(a, (list, tuple)):
            assert len(a) == len(b)
            for x, y in zip(a, b):
                same(x, y)
        elif isinstance(a, dict):
            assert list(a) == list(b)
            for k in a:
                same(a[k], b[k])
        else:
            assert a == b
    same(tree, back)
    g = np.random.default_rng()
    g.bit_generator.state = back["dem"]["rng_state"]
    assert g.random() == rng.random()
    with pytest.raises(TypeError, match="cannot store"):
        statefile.dumps({"x": object()}, kind="t")
    with pytest.raises(TypeError, match="objects cannot be stored"):
        statefile.dumps({"x": np.array([None], dtype=object)}, kind="t")
