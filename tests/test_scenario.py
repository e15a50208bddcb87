"""Scenario files: every key has a default, a unit and a range; bad input names the key."""
import math

import pytest

from robomould.scenario.schema import SCHEMA, Scenario, ScenarioError, parse_value


def write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_defaults_reproduce_the_papers_setup():
    sc = Scenario.load()
    assert sc.motion.rocking_angle_deg == 50.0
    assert sc.motion.rotations_per_half_rock == 2.0
    assert sc.motion.roll_speed_rpm == 8.0
    assert sc.motion.alternate is True
    assert sc.mould.mass_kg == 80.0
    assert sc.powder.mu_pp == 0.8 and sc.powder.mu_pw == 0.3
    assert sc.powder.density_kg_m3 == 916.0
    # one period = two half-rocks of 2 turns at 8 rpm = 30 s
    assert math.isclose(sc.end_time_s(), 30.0)


def test_every_key_has_unit_doc_and_valid_default():
    for sec, fields in SCHEMA.items():
        for name, f in fields.items():
            assert f.unit and f.doc, f"{sec}.{name} lacks a unit or a doc"
            assert f.validate(f"{sec}.{name}", f.default) == f.default


def test_stable_public_names_exist():
    for key in ["robot.home_pose_deg", "motion.rocking_angle_deg", "motion.rotations_per_half_rock",
                "motion.roll_speed_rpm", "motion.alternate", "motion.periods", "mould.mass_kg",
                "mould.flange_offset_m", "powder.mass_kg", "powder.particle_radius_m", "powder.mu_pp",
                "powder.mu_pw", "powder.rolling_friction", "powder.cohesion_energy_density",
                "powder.time_step_s", "powder.seed", "cosim.coupling_interval_s", "cosim.end_time_s",
                "cosim.algorithm", "cosim.extrapolation"]:
        Scenario.load()[key]


def test_file_values_are_read(tmp_path):
    p = write(tmp_path, "[motion]\nrocking_angle_deg = 80\nalternate = false\n[cosim]\nend_time_s = 2.5\n")
    sc = Scenario.load(p)
    assert sc.motion.rocking_angle_deg == 80.0 and sc.motion.alternate is False
    assert sc.end_time_s() == 2.5


@pytest.mark.parametrize("text, words", [
    ("[motion]\nrocking_angel_deg = 40\n", ["motion.rocking_angel_deg", "unknown"]),
    ("[moton]\nrocking_angle_deg = 40\n", ["moton", "unknown"]),
    ("[motion]\nrocking_angle_deg = -5\n", ["motion.rocking_angle_deg", "-5", "out of range"]),
    ("[motion]\nroll_speed_rpm = 'fast'\n", ["motion.roll_speed_rpm", "fast", "number"]),
    ("[robot]\nhome_pose_deg = [0, 0, 0]\n", ["robot.home_pose_deg", "6 values"]),
    ("[cosim]\nalgorithm = 'magic'\n", ["cosim.algorithm", "magic", "jacobi"]),
    ("[powder]\nmu_pp = -0.1\n", ["powder.mu_pp", "-0.1"]),
    ("[motion]\nalternate = 1\n", ["motion.alternate", "true or false"]),
    ("[motion\nrocking_angle_deg = 40\n", ["not valid TOML"]),
])
def test_malformed_files_name_the_key(tmp_path, text, words):
    with pytest.raises(ScenarioError) as e:
        Scenario.load(write(tmp_path, text))
    for w in words:
        assert w in str(e.value)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ScenarioError, match="does not exist"):
        Scenario.load(tmp_path / "nope.toml")


def test_overrides_are_parsed_and_validated():
    sc = Scenario.load(overrides={"motion.rocking_angle_deg": "70", "cosim.algorithm": "iterative"})
    assert sc.motion.rocking_angle_deg == 70.0 and sc.cosim.algorithm == "iterative"
    assert parse_value("robot.home_pose_deg", "[0, 10, 0, 0, 0, 0]")[1] == 10.0
    with pytest.raises(ScenarioError, match="unknown scenario key"):
        Scenario.load(overrides={"motion.speed": "3"})


def test_digest_changes_with_values_and_round_trips():
    a = Scenario.load()
    b = a.with_values({"powder.seed": 2})
    assert a.digest() != b.digest()
    assert Scenario.from_toml_text(b.to_toml()) == b


def test_scenarios_are_immutable():
    sc = Scenario.load()
    with pytest.raises(AttributeError):
        sc.motion.rocking_angle_deg = 3


def test_docs_list_every_key_as_the_schema_does():
    from pathlib import Path

    from robomould.scenario.schema import schema_markdown
    doc = Path(__file__).resolve().parent.parent / "docs" / "scenario.md"
    assert doc.read_text().strip() == schema_markdown().strip(), \
        "docs/scenario.md is stale: python -m robomould.scenario.schema > docs/scenario.md"


def test_a_long_quoted_value_keeps_its_end_a_path_its_file_name(tmp_path):
    """Messages quote at most SHORT characters of a value: a long path must still name its file
    (a path cut after 60 characters lost 'binary.toml' from the message about that file)."""
    from robomould.scenario.schema import SHORT, short
    path = "/home/someone/projects/moulding/very/deep/folder/of/scenarios/2026/binary.toml"
    text = short(path)
    assert "binary.toml" in text and text.startswith("'/home/") and f"({len(repr(path))} characters)" in text
    assert len(text.split(" (")[0]) == SHORT + 3                       # the two parts and the '...'
    assert short("x" * 10) == repr("x" * 10)                           # short values are quoted whole
    big = short(list(range(100000)))                                   # a huge value is not echoed
    assert len(big) < 100 and big.endswith(f"({len(repr(list(range(100000))))} characters)")
