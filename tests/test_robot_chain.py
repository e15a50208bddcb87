"""N-joint serial chains from URDF (robot/chain.py) against Pinocchio on robots that are not
ours (example-robot-data: fixed joints, meshes, a gripper beyond the tip), on a non-identity
base, and against this package's own DH dynamics of the FANUC; bad URDFs refused by name."""
from __future__ import annotations

import warnings
from importlib import metadata

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from robomould.robot.chain import load_urdf, rpy_matrix  # noqa: E402
from robomould.robot.errors import RobotInputError  # noqa: E402


def robot_urdf(name: str) -> str:
    """Path of a URDF shipped by example-robot-data (a test dependency)."""
    dist = metadata.distribution("example-robot-data")
    hits = [f for f in dist.files if str(f).endswith("/" + name)]
    assert hits, f"example-robot-data has no {name}"
    return str(dist.locate_file(hits[0]))


# (URDF, tip link, joints pinocchio must lock to match: beyond the tip, held at 0)
ROBOTS = [("ur5_robot.urdf", None, []),
          ("panda.urdf", "panda_hand", ["panda_finger_joint1", "panda_finger_joint2"]),
          ("z1.urdf", None, []),
          ("xarm7.urdf", None, [])]


def pinocchio_model(path, lock, base=None):
    model = pin.buildModelFromUrdf(path)
    if lock:
        model = pin.buildReducedModel(model, [model.getJointId(n) for n in lock], pin.neutral(model))
    if base is not None:
        model.jointPlacements[1] = pin.SE3(base[:3, :3], base[:3, 3]) * model.jointPlacements[1]
    return model, model.createData()


def random_base(rng) -> np.ndarray:
    B = np.eye(4)
    B[:3, :3] = rpy_matrix(rng.uniform(-np.pi, np.pi, 3))
    B[:3, 3] = rng.uniform(-1.0, 1.0, 3)
    return B


@pytest.mark.parametrize("urdf, tip, lock", ROBOTS)
@pytest.mark.parametrize("mounted", [False, True])
def test_inverse_dynamics_and_mass_matrix_match_pinocchio(urdf, tip, lock, mounted):
    path = robot_urdf(urdf)
    rng = np.random.default_rng(7)
    base = random_base(rng) if mounted else None
    chain = load_urdf(path, tip_link=tip, base=base)
    model, data = pinocchio_model(path, lock, base)
    assert chain.n == model.nv
    assert list(chain.joints) == [model.names[i] for i in range(1, model.njoints)]
    Q = rng.uniform(-2.5, 2.5, (40, chain.n))
    QD = rng.normal(0.0, 1.5, (40, chain.n))
    QDD = rng.normal(0.0, 3.0, (40, chain.n))
    tau = chain.inverse_dynamics(Q, QD, QDD)
    ref = np.array([pin.rnea(model, data, q, v, a) for q, v, a in zip(Q, QD, QDD)])
    scale = np.abs(ref).max()
    assert scale > 1.0  # a test of something: the torques are not all ~0
    assert np.abs(tau - ref).max() < 1e-10 * scale
    M = chain.mass_matrix(Q[0])
    Mp = pin.crba(model, data, Q[0])
    Mp = np.triu(Mp) + np.triu(Mp, 1).T
    assert np.abs(M - Mp).max() < 1e-10 * np.abs(Mp).max()


def test_gravity_alone_is_the_static_torque_and_a_single_sample_keeps_its_shape():
    chain = load_urdf(robot_urdf("ur5_robot.urdf"))
    model, data = pinocchio_model(robot_urdf("ur5_robot.urdf"), [])
    q = np.array([0.3, -1.0, 1.2, -0.4, 0.8, 0.1])
    tau = chain.inverse_dynamics(q, np.zeros(6), np.zeros(6))
    assert tau.shape == (6,)
    np.testing.assert_allclose(tau, pin.computeGeneralizedGravity(model, data, q), atol=1e-12)
    # no gravity, no motion: no torque
    assert np.all(chain.inverse_dynamics(q, np.zeros(6), np.zeros(6), gravity=(0, 0, 0)) == 0.0)


def test_the_fanuc_from_its_exported_urdf_matches_the_dh_dynamics(tmp_path):
    from robomould.robot import dynamics as D
    from robomould.robot.urdf import urdf_text
    from robomould.scenario.build import make_model
    from robomould.scenario.schema import Scenario
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = make_model(Scenario())
    chain = load_urdf(urdf_text(model))
    assert chain.n == 6
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = rng.uniform(model.q_lo, model.q_hi)
        qd, qdd = rng.normal(0, 1, 6), rng.normal(0, 2, 6)
        ref = D.inverse_dynamics(model, q, qd, qdd)
        np.testing.assert_allclose(chain.inverse_dynamics(q, qd, qdd), ref, rtol=0, atol=1e-9 * np.abs(ref).max())


LINK = '<link name="{0}"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1"/></inertial></link>'


def urdf(joints, links=("a", "b", "c", "d")) -> str:
    body = "".join(LINK.format(n) for n in links)
    for name, kind, parent, child in joints:
        body += (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
                 f'<origin xyz="0 0 0.5"/><axis xyz="0 0 1"/></joint>')
    return f'<robot name="t">{body}</robot>'


@pytest.mark.parametrize("text, match", [
    (urdf([("j1", "revolute", "a", "b"), ("s", "prismatic", "b", "c"), ("j3", "revolute", "c", "d")]),
     "joint 's' is prismatic"),
    (urdf([("j1", "revolute", "a", "b"), ("j2", "revolute", "b", "c"), ("j3", "revolute", "b", "d")]),
     "not a serial chain: link 'b' carries two moving branches"),
    (urdf([("f1", "fixed", "a", "b"), ("f2", "fixed", "b", "c"), ("f3", "fixed", "c", "d")]),
     "no revolute or continuous joint"),
    (urdf([("j1", "revolute", "a", "b"), ("j2", "revolute", "b", "zz")]), "names link 'zz'"),
    (urdf([("j1", "revolute", "a", "b"), ("j2", "revolute", "c", "d")]), "expected one root link"),
    (urdf([("j1", "hinge", "a", "b")], links=("a", "b")), "unknown type 'hinge'"),
    ("<robot><link name='a'>", "not valid XML"),
    ("<model/>", "expected <robot>"),
])
def test_a_urdf_that_is_not_a_serial_revolute_chain_is_refused_by_name(text, match):
    with pytest.raises(RobotInputError, match=match):
        load_urdf(text)


def test_fixed_joints_merge_and_a_tip_ends_the_chain():
    text = urdf([("j1", "revolute", "a", "b"), ("f", "fixed", "b", "c"), ("j3", "continuous", "c", "d")])
    full = load_urdf(text)
    assert full.joints == ("j1", "j3") and full.mass.tolist() == [2.0, 1.0]  # c lumped into b
    cut = load_urdf(text, tip_link="c")
    assert cut.joints == ("j1",) and cut.mass.tolist() == [3.0]  # d held rigidly beyond the tip
    with pytest.raises(RobotInputError, match="tip_link 'x'"):
        load_urdf(text, tip_link="x")
    with pytest.raises(RobotInputError, match="chain has 2 joints"):
        full.inverse_dynamics(np.zeros(3), np.zeros(3), np.zeros(3))
