"""Hostile but realistic input (issue 17, parts 3 to 7): every bad input is refused before any
work, as ONE line on stderr naming the field, exit status 2, no traceback, and no file changed.

One table per class: 3 units not caught, 4 validation after the work, 5 silently accepted,
6 tracebacks, 7 unclear messages.  Each row is (argv with {d} the test folder, words the
message must contain).  "No work" is enforced by replacing the expensive entry points (the
main job, the drum study, the Dask runner) with functions that fail the test when called.
Then property-based fuzzing (hypothesis) of the scenario, CSV and mesh readers: random bytes
and random mutations of valid files raise nothing but the project's own error types.
"""
from __future__ import annotations

import os
import random
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robomould.dem.errors import DemInputError
from robomould.dem.geometry import box_mesh, liner_mesh, load_mesh
from robomould.master.analysis.thickness import read_points_csv, write_points_csv
from robomould.master.cli.main import main
from robomould.master.studies.calibrate import read_measured
from robomould.robot.errors import RobotInputError
from robomould.scenario.errors import UserError
from robomould.scenario.schema import Scenario, ScenarioError
from robomould.scenario.thickness import grid_points, ring_points

OWN_ERRORS = (ScenarioError, UserError, DemInputError, RobotInputError)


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
    (d / "binary.toml").write_bytes(bytes(range(256)) * 4)
    (d / "latin1.toml").write_bytes("[motion]\n# r\xf6ckt\nperiods = 1\n".encode("latin-1"))
    (d / "a_file").write_text("not a folder\n")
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


def _snapshot(d: Path) -> dict:
    """Every file and folder under ``d`` with its bytes (None for a folder)."""
    return {str(p.relative_to(d)): (None if p.is_dir() else p.read_bytes()) for p in sorted(d.rglob("*"))}


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile")
    _inputs(d)
    return d


@pytest.fixture()
def no_work(monkeypatch):
    """Any simulation started fails the test: the refusal must come before the work."""
    def work(*a, **k):
        raise AssertionError("work started before the input was refused")
    monkeypatch.setattr("robomould.master.job.run.run_scenario", work)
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


MESH = ["--set", "mould.geometry=mesh", "--set"]

# ---------------------------------------------------------------- 3: units not caught
UNITS = [
    (["robot", "--out", "{d}/o", *MESH, "mould.mesh_path={d}/liner_mm.stl"], ["mould.mesh_path", "millimetres"]),
    (["run", "--out", "{d}/o", *MESH, "mould.mesh_path={d}/liner_mm.stl"], ["mould.mesh_path", "millimetres"]),
    (["converge", "--out", "{d}/o", *MESH, "mould.mesh_path={d}/liner_mm.stl"], ["mould.mesh_path", "millimetres"]),
    (["robot", "--out", "{d}/o", *MESH, "mould.mesh_path={d}/liner_cm.stl"], ["mould.mesh_path", "centimetres"]),
    (["sweep", "--out", "{d}/o", "--vary", "mould.mass_kg=40,80", *MESH, "mould.mesh_path={d}/liner_mm.stl"],
     ["mould.mesh_path", "millimetres"]),
    (["robot", "--out", "{d}/o", "--set", "mould.inertia_kgm2=[3.5e6,3.5e6,3.5e6]"], ["mould.inertia_kgm2"]),
    (["robot", "--out", "{d}/o", "--set", "mould.mass_kg=80000"], ["mould.mass_kg", "allowed"]),
    (["robot", "--out", "{d}/o", "--set", "powder.particle_radius_m=10"], ["powder.particle_radius_m"]),
    (["robot", "--out", "{d}/o", "--wrench", "1e12", "0", "0", "0", "0", "0"], ["--wrench FX", "1e+06"]),
]


@pytest.mark.parametrize("argv, words", UNITS)
def test_units_not_caught(folder, capsys, no_work, argv, words):
    refused(folder, capsys, argv, words)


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
    (["calibrate", "{d}/sub", "--out", "{d}/o"], ["is a folder"]),
    (["compare", "{d}/run", "{d}/binary.toml", "--out", "{d}/o"], ["binary"]),
    (["run", "--out", "{d}/o", "--set", "powder.seed=1" + "0" * 400], ["powder.seed", "out of range"]),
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
