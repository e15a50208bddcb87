"""Checkpoint and resume: a run killed after a checkpoint and resumed from it ends exactly
where the uninterrupted run ends, and its results file holds every sample once."""
import pickle

import h5py
import numpy as np
import pytest

from robomould.fmus import oscillator
from robomould.fmus.oscillator import DEFAULT
from robomould.master.cosim.system import Adaptive, Jacobi, System
from robomould.master.cosim.observers import HDF5Writer, MemoryObserver


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return oscillator.build(tmp_path_factory.mktemp("ckpt_fmus"))


def system(fmus):
    p1, p2 = oscillator.parameters(DEFAULT)
    s = System()
    s.add_fmu("m1", fmus[0], p1)
    s.add_fmu("m2", fmus[1], p2)
    s.connect("m1.x1", "m2.x1")
    s.connect("m1.v1", "m2.v1")
    s.connect("m2.Fc", "m1.Fc")
    s.power_bond("m1.v1", "m1.Fc", "m2.Fc", "m2.v1", work=("m1.W1", "m2.W2"))
    return s


class Killed(Exception):
    pass


VARS = {"x": ["m1.x1", "m2.x2"], "F": ["m2.Fc"], "res": ["master.energy_residual"]}


@pytest.mark.parametrize("interval", [1 / 200, "adaptive"])
def test_resume_reproduces_the_uninterrupted_run(fmus, tmp_path, interval):
    ival = Adaptive(initial=1e-3, tolerance=1e-4, h_min=1e-4, h_max=2e-2) if interval == "adaptive" else interval
    full = HDF5Writer(tmp_path / "full.h5", VARS, interval=0.01)
    system(fmus).run(Jacobi(extrapolation="linear"), ival, 1.0, observers=[full])

    saved = []

    def ckpt(state):
        saved.append(pickle.dumps(state))

    def kill(t, t_end):
        if t > 0.63:
            raise Killed

    path = tmp_path / "run.h5"
    with pytest.raises(Killed):
        system(fmus).run(Jacobi(extrapolation="linear"), ival, 1.0,
                         observers=[HDF5Writer(path, VARS, interval=0.01)], progress=kill,
                         checkpoint=ckpt, checkpoint_interval=0.25)
    assert len(saved) == 2  # at 0.25 and 0.5 s
    state = pickle.loads(saved[-1])
    assert state["tick"] == 500_000_000
    with h5py.File(path, "r") as f:  # the killed run's file is readable, past the checkpoint
        assert f["time"][-1] > 0.5
    system(fmus).run(Jacobi(extrapolation="linear"), ival, 1.0,
                     observers=[HDF5Writer(path, VARS, interval=0.01)], resume_state=state)
    with h5py.File(tmp_path / "full.h5", "r") as a, h5py.File(path, "r") as b:
        np.testing.assert_array_equal(a["time_ticks"][()], b["time_ticks"][()])
        for k in VARS:
            np.testing.assert_array_equal(a[k][()], b[k][()])
        assert b.attrs["resumed_at_s"] == 0.5


def test_resume_refuses_a_foreign_state(fmus):
    from robomould.scenario.errors import UserError
    bad = {"tick": 0, "slaves": {"other": b""}, "coupling": {}, "controller": None}
    with pytest.raises(UserError, match="resume state holds slaves"):
        system(fmus).run("jacobi", 0.01, 0.1, observers=[MemoryObserver(["m1.x1"])], resume_state=bad)
