"""Bad DEM inputs raise DemInputError naming the field, the value and the allowed range."""
import numpy as np
import pytest
import trimesh

from robomould.dem.errors import DemInputError
from robomould.dem.geometry import box_mesh
from robomould.dem.params import DemParams
from robomould.dem.simulate import DemSim
from robomould.dem.state import DemState
from robomould.dem.walls import MeshWall


def test_negative_radius():
    with pytest.raises(DemInputError, match=r"radius = -0.01 m: out of range"):
        DemParams.from_material(radius=-0.01)
    p = DemParams.from_material()
    st = DemState.from_particles([[0, 0, 0]], -0.01, p.density)
    with pytest.raises(DemInputError, match="radius"):
        DemSim(p, [MeshWall(box_mesh([1, 1, 1]))], st)


def test_negative_friction():
    with pytest.raises(DemInputError, match=r"mu_pp = -0.1: out of range, allowed \[0.0, inf\]"):
        DemParams.from_material(mu_pp=-0.1)
    with pytest.raises(DemInputError, match="mu = -0.2"):
        MeshWall(box_mesh([1, 1, 1]), mu=-0.2)


def test_unstable_time_step_names_the_limit():
    p = DemParams.from_material()
    lim = p.stable_time_step()
    with pytest.raises(DemInputError, match=f"above the stable limit {lim:.6g} s"):
        DemParams.from_material(dt=2 * lim)
    assert DemParams.from_material(dt=lim).time_step() == lim


def test_open_and_outward_meshes_are_refused():
    box = box_mesh([1, 1, 1])
    open_mesh = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)
    with pytest.raises(DemInputError, match="not watertight"):
        MeshWall(open_mesh)
    with pytest.raises(DemInputError, match="outward"):
        MeshWall(trimesh.creation.box(extents=[1, 1, 1]))


def test_particles_that_cannot_fit():
    sim = DemSim(DemParams.from_material(), [MeshWall(box_mesh([0.1, 0.1, 0.1]))])
    with pytest.raises(DemInputError, match="cannot fit"):
        sim.fill(mass=5.0)


def test_snapshots_hdf5_and_vtk(tmp_path):
    import h5py
    from robomould.dem.output import write_hdf5_snapshot, write_vtk
    p = DemParams.from_material()
    st = DemState.from_particles([[0, 0, 0], [0.03, 0, 0]], p.radius, p.density)
    sim = DemSim(p, [MeshWall(box_mesh([0.2, 0.2, 0.2]))], st)
    with h5py.File(tmp_path / "s.h5", "w") as f:
        write_hdf5_snapshot(f, "snap_000000", sim)
    with h5py.File(tmp_path / "s.h5") as f:
        assert np.array_equal(f["snap_000000/x"][...], st.x) and f["snap_000000/x"].attrs["unit"] == "m"
    text = write_vtk(tmp_path / "s.vtk", sim).read_text()
    assert "POINTS 2 double" in text and "VECTORS velocity double" in text
