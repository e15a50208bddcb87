"""Robot physics: energy conservation order, static gravity torques, servo tracking under a powder-size
sloshing wrench, joint elasticity (static lag, ringing frequency), state round trip, payload properties."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from robomould.dem.geometry import liner_mesh
from robomould.scenario.build import make_model, make_robot
from robomould.scenario.schema import Scenario
from robomould.robot import dynamics as D
from robomould.robot import kinematics as K
from robomould.robot.drives import Drive
from robomould.robot.model import load_model
from robomould.robot.motion import HoldMotion, RockRoll
from robomould.robot.payload import RobotPayloadWarning, direct_payload, shell_payload, wrist_loads
from robomould.robot.simulate import RobotSim, SimOptions

G = 9.81


@pytest.fixture(scope="module")
def model():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return make_model(Scenario())


# --- energy ------------------------------------------------------------------------------

def _fall_energy_error(model, h, t_end=0.4):
    """Max |E(t) - E(0)| of the passive, frictionless arm released with some velocity."""
    pose = np.array([0.3, 0.4, -0.6, 0.5, 0.8, 0.2])
    sim = RobotSim(model, HoldMotion(tuple(pose)), Drive("none"), SimOptions(internal_step_s=h))
    st = sim.get_state()
    st["x"][6:12] = [0.5, -0.4, 0.6, 1.5, -1.0, 2.0]
    sim.set_state(st)
    e0 = D.energy(model, sim.x[0:6], sim.x[6:12])
    err = 0.0
    n = int(round(t_end / 0.02))
    for k in range(n):
        sim.do_step(k * 0.02, 0.02, np.zeros(6))
        err = max(err, abs(D.energy(model, sim.x[0:6], sim.x[6:12]) - e0))
    return err, e0, float(np.max(np.abs(sim.x[6:12])))


def test_passive_arm_energy_error_shrinks_at_fourth_order(model):
    # steps large enough that the error stays well above round-off (1e-15 of E0)
    e1, e0, vmax = _fall_energy_error(model, 4e-3)
    e2, _, _ = _fall_energy_error(model, 2e-3)
    e3, _, _ = _fall_energy_error(model, 1e-3)
    assert vmax > 1.0            # it really moved (fell and swung)
    order1, order2 = math.log2(e1 / e2), math.log2(e2 / e3)
    print(f"energy error {e1:.3e} {e2:.3e} {e3:.3e} J (E0 = {e0:.1f} J), observed orders {order1:.2f} {order2:.2f}")
    assert 3.5 < order1 < 4.6 and 3.5 < order2 < 4.6, (order1, order2)   # classical RK4
    assert e3 < 1e-10 * abs(e0)


# --- static torques ------------------------------------------------------------------------

def _held_torque(model, pose, t=0.5):
    sim = RobotSim(model, HoldMotion(tuple(pose)), Drive("cascade"), SimOptions())
    for k in range(int(t / 0.01)):
        sim.do_step(k * 0.01, 0.01, np.zeros(6))
    return sim.outputs()["tau"]


@pytest.mark.parametrize("pose", [np.zeros(6), np.array([0.7, 0.3, -0.5, 0.0, 0.4, 1.0])])
def test_static_torques_equal_analytic_gravity_torques_of_payload(pose):
    """Holding torque with the mould minus without = the payload's weight times its lever arms
    (all joints in the vertical arm plane when J4 = 0)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bare = load_model(None)
        m_p, off = 80.0, 0.75
        loaded = load_model(direct_payload(m_p, [6.0, 6.0, 1.8], off))
    dtau = _held_torque(loaded, pose) - _held_torque(bare, pose)
    d1, a1, a2, a3, d4, d6 = 0.670, 0.312, 1.075, 0.225, 1.280, 0.215
    q2, q3, q5 = pose[1], pose[2], pose[4]
    phi3 = q2 + q3           # forearm angle below the horizontal
    phi5 = phi3 + q5         # tool axis angle below the horizontal
    r_j3 = a3 * math.sin(phi3) + d4 * math.cos(phi3) + (d6 + off) * math.cos(phi5)   # lever from J3
    r_j2 = a2 * math.sin(q2) + r_j3
    r_j5 = (d6 + off) * math.cos(phi5)
    expected = -m_p * G * np.array([0.0, r_j2, r_j3, 0.0, r_j5, 0.0])
    assert np.allclose(dtau, expected, rtol=1e-9, atol=1e-7 * m_p * G), (dtau, expected)


# --- tracking ------------------------------------------------------------------------------

def _slosh(t, omega):
    """A powder-size wrench: 5 kg of powder (49 N) with a sloshing part at the roll frequency."""
    return np.array([20.0 * math.sin(omega * t), 5.0 * math.cos(omega * t), -49.0 + 10.0 * math.cos(omega * t),
                     3.0 * math.cos(omega * t), 4.0 * math.sin(omega * t), 1.0])


@pytest.mark.parametrize("drive", ["pd_feedforward", "cascade"])
def test_tracking_error_under_sloshing_powder_wrench_below_bound(drive):
    """Stated bound: each joint error <= 1.5 x (peak disturbance torque / servo stiffness J w^2) -- the
    quasi-static compliance of a loop whose bandwidth (8 Hz) is far above the slosh (0.13 Hz) -- and the
    mould within 1 mm and 0.1 deg of its reference pose (and within what the joint bounds imply)."""
    sc = Scenario().with_values({"robot.drive": drive})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = make_robot(sc)
    omega = sc.motion.roll_speed_rpm * 2 * math.pi / 60
    wn = 2 * math.pi * sc.robot.drive_bandwidth_hz
    stiff = np.diag(D.mass_matrix(sim.model, np.zeros(6))) * wn ** 2
    dt = 2e-3
    err = np.zeros(6)
    pos_err = 0.0
    ang_err = 0.0
    tdist = np.zeros(6)
    for k in range(int(6.0 / dt)):
        t = k * dt
        w = _slosh(t, omega)
        tdist = np.maximum(tdist, np.abs(K.jacobian(sim.model, sim.x[0:6]).T @ w))
        sim.do_step(t, dt, w)
        if k % 10 == 9:
            o = sim.outputs()
            qr = sim.motion.reference(t + dt)[0]
            err = np.maximum(err, np.abs(o["q"] - qr))
            p_ref, quat_ref = K.mould_pose(sim.model, qr)
            pos_err = max(pos_err, float(np.linalg.norm(o["mould_position"] - p_ref)))
            ang_err = max(ang_err, 2 * math.degrees(math.acos(min(1.0, abs(float(quat_ref @ o["mould_quaternion"]))))))
    bound = 1.5 * tdist / stiff
    print(f"{drive}: joint errors {err} rad, bound {bound}; mould {1e3 * pos_err:.3f} mm, {ang_err:.4f} deg")
    assert np.all(err <= bound + 1e-9), (err, bound)
    assert pos_err < 1e-3 and ang_err < 0.1
    assert ang_err <= math.degrees(bound.sum())      # small rotations add at most linearly
    assert err[4] > 0.2 * bound[4]     # the wrench really acts (not a trivially small error)


# --- elasticity ------------------------------------------------------------------------------

def _elastic_sim(model, pose, dt=None):
    opts = SimOptions(internal_step_s=dt or 5e-4, extra_physics=("joint_elasticity",))
    return RobotSim(model, HoldMotion(tuple(pose)), Drive(), opts)


def test_elastic_joints_lag_by_static_gear_deflection(model):
    """Holding still: the gear carries the link's weight, K (th - q) = g(q) (static equilibrium), the servo
    keeps the motor near the reference (the PD's residual is (g(q) - g(q_ref)) / Kp, a hundred times smaller),
    so the link -- and the mould -- lag (sag) behind the reference by K^-1 g."""
    pose = np.zeros(6)
    sim = _elastic_sim(model, pose)
    for k in range(200):
        sim.do_step(k * 5e-3, 5e-3, np.zeros(6))
    qm, _ = sim.motor_state()
    q = sim.x[0:6]
    g = D.gravity_torque(model, q)
    assert np.allclose(qm - q, g / model.gear_stiffness, rtol=1e-6, atol=1e-12)
    assert np.all(np.abs(qm - pose) <= 0.01 * np.abs(q - pose) + 1e-15)
    z_rigid = K.mould_pose(model, pose)[0][2]
    sag = z_rigid - sim.outputs()["mould_position"][2]
    print(f"mould sag with elastic joints {1e3 * sag:.3f} mm")
    assert sag > 1e-4


def _linear_elastic_modes(model, pose, gains):
    """Eigenvalues/vectors of the elastic arm + PD servo linearised at a held pose:
    M q'' = K (th - q) + D (th' - q') - G (q - q0);  Jm th'' = -Kp th - Kd th' - K (th - q) - D (th' - q')."""
    M = D.mass_matrix(model, pose)
    eps = 1e-6
    Gs = np.zeros((6, 6))
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = eps
        ts = D.gravity_torque(model, pose + dq) - D.gravity_torque(model, pose - dq)
        Gs[:, j] = ts / (2 * eps)
    Kg, Dg, Jm = np.diag(model.gear_stiffness), np.diag(model.gear_damping), np.diag(model.motor_inertia)
    Kp, Kd = np.diag(gains[0]), np.diag(gains[1])
    Mi, Jmi = np.linalg.inv(M), np.linalg.inv(Jm)
    A = np.zeros((24, 24))
    A[0:12, 12:24] = np.eye(12)
    A[12:18, 0:6] = -Mi @ (Kg + Gs)
    A[12:18, 6:12] = Mi @ Kg
    A[12:18, 12:18] = -Mi @ Dg
    A[12:18, 18:24] = Mi @ Dg
    A[18:24, 0:6] = Jmi @ Kg
    A[18:24, 6:12] = -Jmi @ (Kp + Kg)
    A[18:24, 12:18] = Jmi @ Dg
    A[18:24, 18:24] = -Jmi @ (Kd + Dg)
    return A


def test_elastic_mould_rings_at_predicted_gear_frequency(model):
    """A small torque step about the mould axis: the J6 gear deflection rings at the frequency the
    linearised model (gear stiffness, link and motor inertias, servo) predicts."""
    pose = np.zeros(6)
    h = 1e-4
    sim = _elastic_sim(model, pose, dt=h)
    for k in range(100):                     # settle the static sag
        sim.do_step(k * 0.01, 0.01, np.zeros(6))
    t0 = 1.0
    x0 = np.concatenate([sim.x[0:6], sim.x[12:18]])
    T = np.array([20.0, 0.0, 0.0])           # about world x = the mould axis at home
    w = np.concatenate([np.zeros(3), T])
    n = 4000
    delta = np.empty(n)
    states = np.empty((n, 12))
    for k in range(n):
        sim.do_step(t0 + k * h, h, w)
        qm, _ = sim.motor_state()
        delta[k] = qm[5] - sim.x[5]
        states[k] = np.concatenate([sim.x[0:6], qm])
    # prediction: linear response of the same input from the same equilibrium
    A = _linear_elastic_modes(model, pose, sim._gains)
    b = np.zeros(24)
    b[12:18] = np.linalg.solve(D.mass_matrix(model, pose), K.jacobian(model, pose).T @ w)
    lam, V = np.linalg.eig(A)
    x_eq = -np.linalg.solve(A, b)
    coef = np.linalg.solve(V, -x_eq)                     # x(t) - x_eq = V exp(lam t) coef
    amp = np.abs(V[11, :] * coef - V[5, :] * coef)       # modal amplitudes in delta_6 = th6 - q6
    osc = np.abs(lam.imag) > 1.0
    k_dom = np.argmax(np.where(osc, amp, 0.0))
    f_pred = abs(lam[k_dom].imag) / (2 * math.pi)
    # measured: spectral peak of the deflection (Hann window, zero padding, parabolic refinement)
    sig = (delta - delta.mean()) * np.hanning(n)
    nfft = 16 * n
    spec = np.abs(np.fft.rfft(sig, nfft))
    i = int(np.argmax(spec[1:])) + 1
    a_, b_, c_ = np.log(spec[i - 1:i + 2])
    f_meas = (i + 0.5 * (a_ - c_) / (a_ - 2 * b_ + c_)) / (nfft * h)
    t = (np.arange(n) + 1) * h
    lin = (x_eq[None, :] + (V[None, :, :] * np.exp(lam[None, :] * t[:, None])[:, None, :] @ coef[:, None])[..., 0]).real
    d_lin = lin[:, 11] - lin[:, 5]
    misfit = np.linalg.norm(delta - d_lin) / np.linalg.norm(d_lin - d_lin[-1])
    f_motor_locked = math.sqrt(model.gear_stiffness[5] / D.mass_matrix(model, pose)[5, 5]) / (2 * math.pi)
    print(f"ringing {f_meas:.2f} Hz, predicted {f_pred:.2f} Hz (motor-locked estimate {f_motor_locked:.2f} Hz), "
          f"time-history misfit {misfit:.3%}")
    assert abs(f_meas / f_pred - 1) < 0.01
    assert misfit < 0.03
    assert np.ptp(delta[: n // 4]) > 0.5 * abs(delta[-1] - delta[0])   # it rings, visibly


# --- state, payload ------------------------------------------------------------------------------

def test_state_round_trip_is_bit_identical():
    sc = Scenario().with_values({"robot.extra_physics": ["joint_elasticity", "sensor_delay", "joint_friction",
                                                         "gravity_balancer"], "robot.drive": "cascade"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = make_robot(sc)
    w = np.array([5.0, -3.0, -40.0, 1.0, 2.0, -1.0])
    for k in range(50):
        sim.do_step(k * 2e-3, 2e-3, w)
    st = sim.get_state()
    runs = []
    for _ in range(2):
        sim.set_state(st)
        for k in range(50, 120):
            sim.do_step(k * 2e-3, 2e-3, w * (1 + 0.01 * k))
        runs.append((sim.get_state(), sim.outputs()))
    (s1, o1), (s2, o2) = runs
    for key in s1:
        assert np.array_equal(np.asarray(s1[key]), np.asarray(s2[key])), key
    for key in o1:
        assert np.array_equal(np.asarray(o1[key]), np.asarray(o2[key])), key
    st["x"][0] += 1.0                       # the copy handed out is not the live state
    assert sim.get_state()["x"][0] != st["x"][0]


def test_extra_physics_each_changes_the_recorded_torque():
    base = None
    results = {}
    for extra in ([], ["joint_friction"], ["gravity_balancer"], ["sensor_delay"], ["joint_elasticity"]):
        sc = Scenario().with_values({"robot.extra_physics": extra})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sim = make_robot(sc)
        for k in range(250):
            sim.do_step(k * 2e-3, 2e-3, np.zeros(6))
        results[tuple(extra)] = sim.outputs()["tau"]
    base = results[()]
    # friction opposes J6's roll; the balancer unloads J2 (here the arm leans slightly, so its
    # torque is small but present); delay and elasticity change the loop's torque history
    m = sim.model
    assert results[("joint_friction",)][5] - base[5] > 0.5 * m.coulomb[5] * math.tanh(0.5 / m.coulomb_smoothing)
    for extra, tau in results.items():
        if extra:
            assert not np.allclose(tau, base, rtol=1e-9, atol=1e-9), extra


def test_shell_payload_matches_closed_form_sphere_and_capsule():
    r = 0.2
    sphere = liner_mesh(r, 0.0)
    p = shell_payload(sphere, 10.0, 0.5)
    assert np.allclose(np.diag(p.inertia_com_M), 2 / 3 * 10.0 * r ** 2, rtol=2e-2)   # faceted sphere
    assert np.allclose(p.com_M, 0.0, atol=1e-12)
    # capsule: cylinder (R, L) + two hemispherical shells, same areal density
    R, L, m = 0.16, 0.80, 80.0
    cap = shell_payload(liner_mesh(R, L, 128), m, 0.75)
    a_cyl, a_sph = 2 * math.pi * R * L, 4 * math.pi * R ** 2
    mc, ms = m * a_cyl / (a_cyl + a_sph), m * a_sph / (a_cyl + a_sph)
    izz = mc * R ** 2 + 2 / 3 * ms * R ** 2
    # hemisphere shell: COM R/2 from its base, inertia about a base diameter 2/3 m R^2
    ixx = mc * (R ** 2 / 2 + L ** 2 / 12) + ms * (2 / 3 * R ** 2 + L ** 2 / 4 + L * R / 2)
    got = np.diag(cap.inertia_com_M)
    print(f"capsule shell inertia {got}, closed form {ixx:.4f} {ixx:.4f} {izz:.4f}")
    assert abs(got[2] / izz - 1) < 2e-3 and abs(got[0] / ixx - 1) < 2e-3 and abs(got[1] / ixx - 1) < 2e-3


def test_default_mould_exceeds_wrist_inertia_allowance_with_named_joint_and_margin():
    pl = shell_payload(liner_mesh(), 80.0, 0.75)
    with pytest.warns(RobotPayloadWarning, match=r"J5 = 83\.\d kg m\^2 exceeds the allowable 78\.4 kg m\^2 by"):
        load_model(pl)
    moments, inertias = wrist_loads(pl, 0.215)
    assert moments[1] == pytest.approx(80.0 * G * 0.965)
    assert moments[2] == pytest.approx(0.0, abs=1e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("error")      # a light mould passes silently
        load_model(shell_payload(liner_mesh(), 30.0, 0.5))


def test_gravity_balancer_unloads_j2_by_the_spring_torque(model):
    """Held still by the cascade (integral action: no steady error), switching the J2 balancer on changes
    the drive torque by minus the spring's torque -F(l) b r sin(q2) / l, and only on J2."""
    pose = np.array([0.0, 0.5, -0.3, 0.0, -0.2, 0.0])
    taus = []
    for extra in ((), ("gravity_balancer",)):
        sim = RobotSim(model, HoldMotion(tuple(pose)), Drive("cascade"), SimOptions(extra_physics=extra))
        for k in range(300):
            sim.do_step(k * 0.01, 0.01, np.zeros(6))
        taus.append(sim.outputs()["tau"])
        assert np.allclose(sim.x[0:6], pose, atol=1e-9)
    b, r, f0, k = model.balancer
    q2 = pose[1]
    l = math.sqrt(b * b + r * r - 2 * b * r * math.cos(q2))
    spring = -(f0 + k * (l - abs(b - r))) * b * r * math.sin(q2) / l
    expected = np.zeros(6)
    expected[1] = -spring
    print(f"balancer torque on J2 at q2 = {math.degrees(q2):.1f} deg: {spring:.1f} N m")
    assert np.allclose(taus[1] - taus[0], expected, rtol=1e-6, atol=1e-4)   # 1e-4 N m: integrator residue
