"""PowderDEM's derived outputs are the project's one definitions: the ring outputs are
scenario.thickness's thickness tables of the FMU's own wall-contact map, the interface work the
engine's sub-step work sum, and the results file documents every array it stores."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

pytest.importorskip("fmpy")

from robomould.master.cli.build_fmus_cmd import build_fmus  # noqa: E402
from robomould.master.cosim.slave import FMUSlave  # noqa: E402
from robomould.scenario.thickness import ThicknessResolutionWarning, thickness_tables  # noqa: E402
from tests.test_fmu_powder import H, POSE_IN, RING, rolling, start  # noqa: E402


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return build_fmus(tmp_path_factory.mktemp("fmu"), ["PowderDEM"])["PowderDEM"]


@pytest.fixture(scope="module")
def rolled(fmu, tmp_path_factory):
    """12 steps of the tiny bed in the rolling mould, results file on (a map every step)."""
    path = tmp_path_factory.mktemp("roll") / "powder.h5"
    s = FMUSlave(fmu, "dem")
    s.setup(0.0, start(rolling(0.0), **{"results.file": str(path), "results.snapshot_interval": 2 * H}))
    rows = []
    for k in range(12):
        s.set(POSE_IN, rolling(k * H))
        s.do_step(k * H, H)
        rows.append(s.get(RING + ["interface_work", "wrench.torque.x"]))
    s.terminate()
    return path, np.array(rows)


def test_ring_outputs_are_the_thickness_tables_ring_of_the_same_map(rolled):
    """The ring outputs after each step equal thickness_tables(...)["ring"] of the wall-contact map
    the FMU wrote for that step (the 240-point grid normalised apart, default kernel), 1e-12 rel."""
    path, rows = rolled
    with h5py.File(path, "r") as f:
        mesh = (f["mesh/vertices"][()], f["mesh/faces"][()])
        maps = f["wall_contact/face_impulse"][()]
    assert len(maps) == len(rows)
    checked = 0
    for ring, imp in zip(rows[:, :len(RING)], maps):
        if not np.any(imp > 0):
            assert np.all(ring == 0.0)
            continue
        with pytest.warns(ThicknessResolutionWarning):  # the tiny test liner is coarse
            want = thickness_tables(mesh, face_impulse=imp, radius_m=0.16, length_m=0.2)["ring"][1]
        assert np.allclose(ring, want, rtol=1e-12, atol=1e-12 * np.max(want))
        checked += 1
    assert checked >= 10 and np.ptp(rows[-1, :len(RING)]) > 0.5  # a map with contrast, not a constant


def test_results_file_documents_every_array(rolled):
    """Every dataset of the powder stream carries unit, shape (its row count symbol first) and frame."""
    path, _ = rolled
    seen = []
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                a = obj.attrs
                assert {"unit", "shape", "frame", "description"} <= set(a), name
                if obj.maxshape[0] is None:  # a series: "(n,)" or "(n, ...)" with the per-row shape
                    assert a["shape"] == ("(n,)" if obj.ndim == 1 else "(n, " + ", ".join(map(str, obj.shape[1:]))
                                          + ")"), name
                seen.append(name)
        f.visititems(visit)
        assert f["steps/time"].shape == (12,) and f["snapshots/time"].shape == (6,)
    assert {"steps/interface_work", "wall_contact/face_impulse", "snapshots/x", "mesh/faces"} <= set(seen)
