"""Robot kinematics and dynamics against Pinocchio (independent library) on the exported URDF."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from robomould.master.cli.main import main as cli_main
from robomould.scenario.h5series import read_series
from robomould.scenario.build import make_model
from robomould.scenario.schema import Scenario
from robomould.robot import dynamics as D
from robomould.robot import kinematics as K


@pytest.fixture(scope="module")
def model():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return make_model(Scenario())


@pytest.fixture(scope="module")
def pin_model(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "robomould.robot.urdf"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert cli_main(["export-urdf", str(path)]) == 0
    pm = pin.buildModelFromUrdf(str(path))
    return pm, pm.createData()


def rel(a, b):
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / max(np.linalg.norm(b), 1e-300))


def test_urdf_structure(pin_model):
    pm, _ = pin_model
    assert pm.nq == 6 and pm.nv == 6
    assert pm.existFrame("mould") and pm.existFrame("flange")
    assert np.allclose(pm.gravity.linear, [0, 0, -9.81])


def test_kinematics_dynamics_match_pinocchio_on_random_states(model, pin_model):
    pm, pd = pin_model
    rng = np.random.default_rng(12345)
    fid = pm.getFrameId("mould")
    dh_frames = [pm.getFrameId(n) for n in ("dh1", "dh2", "dh3", "dh4", "dh5", "flange")]
    worst = dict(fk=0.0, jac=0.0, mass=0.0, id=0.0, jdqd=0.0, fd=0.0)
    for _ in range(120):
        q = rng.uniform(model.q_lo, model.q_hi)
        qd = rng.normal(0.0, 1.0, 6)
        qdd = rng.normal(0.0, 2.0, 6)
        w = np.concatenate([rng.normal(0, 50, 3), rng.normal(0, 10, 3)])
        pin.forwardKinematics(pm, pd, q)
        pin.updateFramePlacements(pm, pd)
        T = K.fk_frames(model, q)
        for i, f in enumerate(dh_frames):
            worst["fk"] = max(worst["fk"], rel(T[i + 1], pd.oMf[f].homogeneous))
        worst["fk"] = max(worst["fk"], rel(T[7], pd.oMf[fid].homogeneous))
        pin.computeJointJacobians(pm, pd, q)
        Jp = pin.getFrameJacobian(pm, pd, fid, pin.LOCAL_WORLD_ALIGNED)
        worst["jac"] = max(worst["jac"], rel(K.jacobian(model, q), Jp))
        Mp = pin.crba(pm, pd, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        worst["mass"] = max(worst["mass"], rel(D.mass_matrix(model, q), Mp))
        tau_p = pin.rnea(pm, pd, q, qd, qdd) - Jp.T @ w
        worst["id"] = max(worst["id"], rel(D.inverse_dynamics(model, q, qd, qdd, w), tau_p))
        pin.forwardKinematics(pm, pd, q, qd, np.zeros(6))
        pin.updateFramePlacements(pm, pd)
        a_p = pin.getFrameClassicalAcceleration(pm, pd, fid, pin.LOCAL_WORLD_ALIGNED).vector
        worst["jdqd"] = max(worst["jdqd"], rel(K.jdot_qdot(model, q, qd), a_p))
        # forward dynamics: Pinocchio's ABA and ours invert the same torques
        qdd_p = pin.aba(pm, pd, q, qd, tau_p + Jp.T @ w)
        worst["fd"] = max(worst["fd"], rel(D.forward_dynamics(model, q, qd, tau_p, w), qdd_p))
    for k, v in worst.items():
        assert v < 1e-9, f"{k}: worst relative error {v:.3e} vs Pinocchio"


def test_recorded_run_torques_satisfy_rigid_body_eom(tmp_path, pin_model):
    """The CLI run's recorded tau = M(q) q'' + c + g - J^T w with a nonzero wrench (Pinocchio)."""
    pm, pd = pin_model
    wrench = [30.0, -20.0, -49.0, 4.0, -3.0, 2.0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = cli_main(["robot", "--out", str(tmp_path), "--end-time-s", "2.0", "--output-interval-s", "0.02",
                       "--wrench", *map(str, wrench)])
    assert rc == 0
    r = read_series(tmp_path / "results.h5")
    n = len(r["time"])
    assert n == 101 and r["robot/tau"].shape == (n, 6) and r["mould/quaternion"].shape == (n, 4)
    assert np.allclose(r["powder/wrench"], wrench)
    fid = pm.getFrameId("mould")
    worst = 0.0
    for k in range(n):
        q, qd, qdd, tau, w = (r[name][k] for name in ("robot/q", "robot/qd", "robot/qdd", "robot/tau",
                                                       "powder/wrench"))
        pin.computeJointJacobians(pm, pd, q)
        pin.updateFramePlacements(pm, pd)
        J = pin.getFrameJacobian(pm, pd, fid, pin.LOCAL_WORLD_ALIGNED)
        tau_p = pin.rnea(pm, pd, q, qd, qdd) - J.T @ w
        worst = max(worst, rel(tau, tau_p))
        # recorded pose and twist are those of M for the recorded q, q'
        assert rel(r["mould/position"][k], pd.oMf[fid].translation) < 1e-9
        assert rel(r["mould/twist"][k], J @ qd) < 1e-9 + 1e-12 / max(np.linalg.norm(J @ qd), 1e-12)
    assert worst < 1e-6, f"recorded torques violate the EoM: worst relative residual {worst:.2e}"
    # the wrench really entered: without J^T w the residual is large
    q, qd, qdd, tau = (r[name][n // 2] for name in ("robot/q", "robot/qd", "robot/qdd", "robot/tau"))
    assert rel(tau, pin.rnea(pm, pd, q, qd, qdd)) > 1e-3
