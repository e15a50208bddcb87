"""Heater zones given as face groups of a user mesh (thermal.zone<k>_mesh_group: a 'g'/'o' group of
the OBJ file mould.mesh_path): the zone covers exactly the group's faces, drives the wall there,
and bad groups are refused by key before any step."""
from __future__ import annotations

import numpy as np
import pytest

from robomould.scenario.schema import Scenario, ScenarioError
from robomould.scenario.thermal import CellHeating, ScaledContact, build_shell, run_cycle

R, L, SEG = 0.08, 0.10, 16


@pytest.fixture(scope="module")
def obj(tmp_path_factory):
    """The small liner as an OBJ file in two groups, split at z = 0 (the 'head' end and the 'tail'
    end), faces written in a shuffled order so the group cannot follow the loader's numbering."""
    from robomould.dem.geometry import liner_mesh
    m = liner_mesh(R, L, SEG)
    f = np.asarray(m.faces)
    z = m.triangles_center[:, 2]
    order = np.random.default_rng(3).permutation(len(f))
    lines = [f"v {x:.17g} {y:.17g} {w:.17g}" for x, y, w in m.vertices]
    for name, sel in (("head", z > 0), ("tail", z <= 0)):
        lines.append(f"g {name}")
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f[order][sel[order]]]
    lines.append("g empty")
    p = tmp_path_factory.mktemp("obj") / "liner.obj"
    p.write_text("\n".join(lines) + "\n")
    return p


def scenario(obj, **over):
    base = {"mould.geometry": "mesh", "mould.mesh_path": str(obj), "powder.mass_kg": 0.16,
            "thermal.zone_control": "power", "thermal.zone1_mesh_group": "head", "thermal.zone1_power_W": [300.0],
            "thermal.zone2_mesh_group": "tail", "thermal.zone2_power_W": [150.0], "thermal.time_step_s": 5.0,
            "thermal.cycle_end_s": 900.0}
    return Scenario.load(overrides={**base, **over})


def built(sc):
    from robomould.scenario.build import mould_mesh
    m = mould_mesh(sc)
    return m, build_shell(sc, m.vertices, m.faces)


def test_a_face_group_zone_covers_its_faces_and_heats_them(obj):
    sc = scenario(obj)
    m, sh = built(sc)
    heat = CellHeating(sc, sh)
    head = sh.centroid[:, 2] > 0
    assert heat.names == ["thermal.zone1", "thermal.zone2"]
    assert np.array_equal(heat.masks[0], head) and np.array_equal(heat.masks[1], ~head)
    # the zone given twice the power grows the thicker wall (same contact on both ends)
    phi = np.where(sh.centroid[:, 1] < 0, 0.3, 0.0)
    r = run_cycle(sc, sh, ScaledContact(phi, sc.thermal.pool_contact_exponent))
    th = r.thickness_m()
    inner = np.abs(sh.centroid[:, 2]) > 0.03
    assert th[head & inner & (phi > 0)].mean() > 1.2 * th[~head & inner & (phi > 0)].mean()


@pytest.mark.parametrize("over, words", [
    ({"thermal.zone2_mesh_group": "nose"}, ["thermal.zone2_mesh_group = 'nose'", "no such face group",
                                            "'head', 'tail'"]),
    ({"thermal.zone2_mesh_group": "head"}, ["'thermal.zone1' and 'thermal.zone2' overlap"]),
    ({"thermal.zone2_mesh_group": "empty"}, ["thermal.zone2_mesh_group = 'empty'", "no such face group"]),
])
def test_bad_face_groups_are_refused_against_the_mesh(obj, over, words):
    from robomould.scenario.build import preflight
    sc = scenario(obj, **over)
    with pytest.raises(ScenarioError) as e:
        preflight(sc)
    msg = str(e.value)
    assert "\n" not in msg and all(w in msg for w in words), msg


@pytest.mark.parametrize("over, words", [
    ({"thermal.zone2_axial_m": [0.0, 0.1]}, ["thermal.zone2_mesh_group = 'tail'", "either a face group or ranges"]),
    ({"thermal.zone3_mesh_group": "head"}, ["thermal.zone3_mesh_group = 'head'", "no effect", "no schedule"]),
])
def test_face_group_keys_are_checked_with_the_scenario(obj, over, words):
    with pytest.raises(ScenarioError) as e:
        scenario(obj, **over)
    assert all(w in str(e.value) for w in words), str(e.value)


def test_a_face_group_needs_a_user_mesh_and_an_obj_file(obj, tmp_path):
    with pytest.raises(ScenarioError) as e:
        Scenario.load(overrides={"thermal.zone1_mesh_group": "head"})
    assert "thermal.zone1_mesh_group" in str(e.value) and "mould.geometry" in str(e.value), str(e.value)
    from robomould.dem.geometry import load_mesh
    from robomould.scenario.build import preflight
    stl = tmp_path / "liner.stl"
    load_mesh(obj).export(stl)
    with pytest.raises(ScenarioError) as e:
        preflight(scenario(stl))
    assert "thermal.zone1_mesh_group = 'head'" in str(e.value) and "not one" in str(e.value), str(e.value)
