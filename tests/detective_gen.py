"""Recordings with concealed effects for the detective's tests and bench/detective.py.

Two generators of the true joint torques along a known link trajectory:
- ``robomould``: this package's DH dynamics (robot/dynamics.py) with the effects of robot/drives.py
  and robot/model.py (with_drivetrain);
- ``pinocchio``: Pinocchio's RNEA on the exported URDF, with every effect written here, apart from
  robot/ and from the detective.
Joint elasticity (both generators, written here): the link follows the trajectory, the motor leads it by
the gear deflection d solving K d + D d' = tau_s (to first order in D: d = tau_s/K - D tau_s'/K^2, D the
data file's gear damping), the recorded position is the motor's q + d and the recorded torque
tau_s + J_m (q + d)''; tau_s's time derivatives by central differences of the generator at t +- 1 ms.
Link inertials: each moving body's mass, centre (shifted in its URDF link frame) and inertia (scaled)
perturbed -- robomould on the DH bodies, Pinocchio on its joint inertias.
Then concealment: a sensor delay of the positions (effect ``sensor_delay``), a per-joint gain of the
torques (``drive_gain``), irregular resampling, a clock shift, white noise of a given SNR (effect RMS
on the most affected joint over sigma) with a floor, and a small encoder noise on q.
Trajectories: the scenario's rock-and-roll (only J5, J6 move) and ``excitation`` (a five-harmonic
Fourier series on every joint, base period 10 s, the usual identification trajectory).
"""
from __future__ import annotations

import math

import numpy as np

from robomould.robot.dynamics import inverse_dynamics
from robomould.robot.model import with_drivetrain
from robomould.scenario.build import make_model, make_motion
from robomould.scenario.schema import Scenario

EFFECTS = ("joint_friction", "gravity_balancer", "rotor_inertia", "joint_elasticity", "drive_gain", "sensor_delay",
           "payload", "link_inertials")
EXC_AMP = np.array([0.5, 0.35, 0.3, 1.0, 0.8, 1.5])
EXC_HOME = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])


def excitation(t, seed=0):
    """Fourier excitation (q, qd, qdd) at times t: per joint sum_l a_l sin(l w t + phi_l) / l,
    normalised to EXC_AMP (rad), w = 2 pi / 10 s."""
    rng = np.random.default_rng(1000 + seed)
    w = 2 * math.pi / 10.0
    t = np.asarray(t, float)[:, None]
    q = np.zeros((t.shape[0], 6))
    qd, qdd = np.zeros_like(q), np.zeros_like(q)
    for j in range(6):
        a = rng.uniform(0.3, 1.0, 5)
        ph = rng.uniform(0, 2 * math.pi, 5)
        norm = EXC_AMP[j] / np.sum(a / np.arange(1, 6))
        for l in range(1, 6):
            arg = l * w * t[:, 0] + ph[l - 1]
            c = norm * a[l - 1] / l
            q[:, j] += c * np.sin(arg)
            qd[:, j] += c * l * w * np.cos(arg)
            qdd[:, j] -= c * (l * w) ** 2 * np.sin(arg)
    return q + EXC_HOME, qd, qdd


def rockroll(t, scenario):
    m = make_motion(scenario)
    out = [m.reference(float(x)) for x in t]
    return tuple(np.array([o[k] for o in out]) for k in range(3))


def trajectory(kind, t, scenario, seed=0):
    return excitation(t, seed) if kind == "excitation" else rockroll(t, scenario)


def random_params(effect, rng, model, traj_kind):
    """Effect parameters drawn in physical ranges (the truth of a concealed case)."""
    if effect == "joint_friction":
        return {"coulomb": np.asarray(model.coulomb) * rng.uniform(0.5, 2.0, 6),
                "viscous": np.asarray(model.viscous) * rng.uniform(0.5, 2.0, 6)}
    if effect == "gravity_balancer":
        return {"preload": rng.uniform(1500, 6000), "stiffness": rng.uniform(1e4, 4e4)}
    if effect == "rotor_inertia":
        return {"rotor": np.asarray(model.motor_inertia) / np.asarray(model.gear_ratio) ** 2 * rng.uniform(0.5, 2.0, 6)}
    if effect == "drive_gain":
        return {"gain": 1.0 + rng.choice([-1, 1], 6) * rng.uniform(0.03, 0.15, 6)}
    if effect == "sensor_delay":
        return {"delay": rng.uniform(0.004, 0.03)}
    if effect == "payload":
        return {"mass": rng.choice([-1, 1]) * rng.uniform(5.0, 30.0),
                "com": np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.1, 0.8)])}
    if effect == "joint_elasticity":
        # a soft drive train (belts, long shafts, harmonic drives): 5 % .. 40 % of the data file's stiffness
        return {"stiffness": np.asarray(model.gear_stiffness) * rng.uniform(0.05, 0.4, 6),
                "rotor": np.asarray(model.motor_inertia) / np.asarray(model.gear_ratio) ** 2}
    if effect == "link_inertials":
        # a rough URDF: masses off by up to 40 %, centres by up to 8 cm, inertias by a factor up to 2
        return {"mass_scale": rng.uniform(0.7, 1.4, 6), "com_shift": rng.uniform(-0.08, 0.08, (6, 3)),
                "inertia_scale": np.exp(rng.uniform(-0.7, 0.7, 6))}
    if effect == "stribeck":
        f = random_params("joint_friction", rng, model, traj_kind)
        return {**f, "stribeck": f["coulomb"] * rng.uniform(0.5, 1.5, 6), "v_st": rng.uniform(0.1, 0.4, 6)}
    raise KeyError(effect)


def perturbed_bodies(model, p):
    """robomould's model with the link_inertials perturbation p (random_params) on its six bodies
    (the shift is given in the URDF link frame: DH frame i-1 rotated by q_i, robot/urdf.py)."""
    from dataclasses import replace
    from robomould.robot.urdf import _const
    mass, com, inertia = np.array(model.mass), np.array(model.com), np.array(model.inertia)
    for i in range(6):
        Rc, _ = _const(model.dh[i])
        mass[i] *= p["mass_scale"][i]
        com[i] += Rc.T @ p["com_shift"][i]
        inertia[i] *= p["inertia_scale"][i]
    return replace(model, mass=mass, com=com, inertia=inertia)


def link_truth_parameters(model, p):
    """(6, 10) true inertial parameters of the perturbed bodies in the URDF link frames."""
    from robomould.robot.chain import inertial_vector, transform_inertial
    from robomould.robot.urdf import _const
    m = perturbed_bodies(model, p)
    out = []
    for i in range(6):
        Rc, tc = _const(model.dh[i])
        out.append(transform_inertial(inertial_vector(m.mass[i], m.com[i], m.inertia[i]), Rc, tc))
    return np.array(out)


def _pin_model(model):
    import pinocchio as pin
    from robomould.robot.urdf import urdf_text
    pm = pin.buildModelFromXML(urdf_text(model))
    pm.gravity.linear = np.asarray(model.gravity, float)
    return pm, pm.createData()


def true_torque(generator, model, q, qd, qdd, effects: dict):
    """Recorded-side torques (before gain and noise) of ``model`` along (q, qd, qdd) with the
    effects (name -> params) of the truth; generator 'robomould' or 'pinocchio'."""
    extra = effects.get("payload")
    fric = effects.get("joint_friction") or effects.get("stribeck")
    if generator == "robomould":
        m = perturbed_bodies(model, effects["link_inertials"]) if "link_inertials" in effects else model
        m = with_drivetrain(m, extra_mass=extra["mass"], extra_com=extra["com"]) if extra else m
        tau = np.array([inverse_dynamics(m, q[k], qd[k], qdd[k]) for k in range(q.shape[0])])
        if fric:
            from robomould.robot.drives import friction_torque
            from robomould.robot.simulate import _stribeck
            p = fric
            ep = np.zeros((9, 6))
            ep[5, 0] = model.coulomb_smoothing
            if "stribeck" in p:
                ep[7], ep[8] = p["stribeck"], p["v_st"]
            out = np.empty(6)
            for k in range(q.shape[0]):
                friction_torque(p["coulomb"], p["viscous"], model.coulomb_smoothing, qd[k], out)
                _stribeck(ep, qd[k], out)
                tau[k] += out
        if "gravity_balancer" in effects:
            from robomould.robot.drives import balancer_torque
            p = effects["gravity_balancer"]
            bal = np.array([model.balancer[0], model.balancer[1], p["preload"], p["stiffness"]])
            tau[:, 1] -= np.array([balancer_torque(bal, x) for x in q[:, 1]])
        if "rotor_inertia" in effects:
            tau += effects["rotor_inertia"]["rotor"] * np.asarray(model.gear_ratio) ** 2 * qdd
        return tau
    import pinocchio as pin
    pm, pd = _pin_model(model)
    if "link_inertials" in effects:
        p = effects["link_inertials"]
        for i in range(6):   # Pinocchio's joint i+1 body, in its joint frame (= the URDF link frame)
            I = pm.inertias[i + 1]
            pm.inertias[i + 1] = pin.Inertia(I.mass * p["mass_scale"][i], I.lever + p["com_shift"][i],
                                             I.inertia * p["inertia_scale"][i])
    nq = pm.nq
    tau = np.zeros((q.shape[0], 6))
    for k in range(q.shape[0]):
        tau[k] = pin.rnea(pm, pd, q[k, :nq], qd[k, :nq], qdd[k, :nq])
    if extra:
        # a point mass on the flange, written out: Newton-Euler of a particle carried by the flange
        for k in range(q.shape[0]):
            pin.forwardKinematics(pm, pd, q[k], qd[k], qdd[k])
            pin.updateFramePlacements(pm, pd)
            fid = pm.getFrameId("flange")
            Tf = pd.oMf[fid]
            p_w = Tf.translation + Tf.rotation @ extra["com"]
            pin.computeJointJacobians(pm, pd, q[k])
            Jf = pin.getFrameJacobian(pm, pd, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            r = p_w - Tf.translation
            Jv = Jf[:3] + np.cross(Jf[3:].T, r).T          # v_p = v_f + w x r
            a_f = pin.getFrameClassicalAcceleration(pm, pd, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            v_f = pin.getFrameVelocity(pm, pd, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            w, al = v_f.angular, a_f.angular
            acc = a_f.linear + np.cross(al, r) + np.cross(w, np.cross(w, r))
            tau[k] += Jv.T @ (extra["mass"] * (acc - np.asarray(model.gravity)))
    if fric:
        p = fric
        tau += p["coulomb"] * np.tanh(qd / model.coulomb_smoothing) + p["viscous"] * qd
        if "stribeck" in p:
            tau += p["stribeck"] * np.exp(-(qd / p["v_st"]) ** 2) * np.tanh(qd / model.coulomb_smoothing)
    if "gravity_balancer" in effects:
        p = effects["gravity_balancer"]
        b, r = model.balancer[0], model.balancer[1]
        l = np.sqrt(b * b + r * r - 2 * b * r * np.cos(q[:, 1]))
        force = p["preload"] + p["stiffness"] * (l - abs(b - r))
        tau[:, 1] += force * b * r * np.sin(q[:, 1]) / l
    if "rotor_inertia" in effects:
        tau += effects["rotor_inertia"]["rotor"] * np.asarray(model.gear_ratio) ** 2 * qdd
    return tau


def motor_side(generator, model, traj, t, scenario, seed, effects):
    """(theta, theta', theta'') of the motors with joint_elasticity (module doc) at times t."""
    p = effects["joint_elasticity"]
    rest = {k: v for k, v in effects.items() if k not in ("joint_elasticity", "sensor_delay", "drive_gain")}
    h = 1e-3
    taus = [true_torque(generator, model, *trajectory(traj, t + k * h, scenario, seed), rest) for k in (-1, 0, 1)]
    K, D = np.asarray(p["stiffness"]), np.asarray(model.gear_damping) * np.sqrt(np.asarray(p["stiffness"])
                                                                              / np.asarray(model.gear_stiffness))
    d1 = (taus[2] - taus[0]) / (2 * h)
    d2 = (taus[2] - 2 * taus[1] + taus[0]) / h ** 2
    q, qd, qdd = trajectory(traj, t, scenario, seed)
    return q + taus[1] / K - D * d1 / K ** 2, qd + d1 / K, qdd + d2 / K


def make_case(effects, generator="robomould", traj="excitation", duration=30.0, rate=250.0, snr=5.0,
              seed=0, scenario=None, main=None, irregular=True, clock_shift=True):
    """A concealed recording: (t, q_rec, tau_rec) and the SNR's sigma per joint.  ``effects``:
    name -> params (random_params); ``main`` the effect whose RMS sets the SNR (default: first)."""
    sc = scenario or Scenario()
    model = make_model(sc, warn=False)
    rng = np.random.default_rng(seed)
    n = int(duration * rate)
    t = np.arange(n) / rate
    if irregular:
        t = t + rng.uniform(-0.3, 0.3, n) / rate
    delay = effects.get("sensor_delay", {}).get("delay", 0.0)
    q, qd, qdd = trajectory(traj, t, sc, seed)
    tau = true_torque(generator, model, q, qd, qdd, effects)
    if "joint_elasticity" in effects:
        th = motor_side(generator, model, traj, t, sc, seed, effects)
        tau = tau + effects["joint_elasticity"]["rotor"] * np.asarray(model.gear_ratio) ** 2 * th[2]
    if "drive_gain" in effects:
        tau = tau * effects["drive_gain"]["gain"]
    qrec = trajectory(traj, t - delay, sc, seed)[0] if delay else q
    if "joint_elasticity" in effects:   # the controller records the motor side
        qrec = motor_side(generator, model, traj, t - delay, sc, seed, effects)[0]
    # SNR: the main effect's RMS on its most affected joint over sigma
    main = main or next(iter(effects), None)
    floor = 0.002 * np.sqrt(np.mean(tau ** 2, axis=0)) + 0.2
    if main is not None:
        rest = {k: v for k, v in effects.items() if k != main}
        tau0 = true_torque(generator, model, q, qd, qdd, rest)
        if "drive_gain" in rest:
            tau0 = tau0 * rest["drive_gain"]["gain"]
        if main == "sensor_delay":   # what a model without the delay sees at the recorded positions
            eff = tau - true_torque(generator, model, qrec, *trajectory(traj, t - delay, sc, seed)[1:], rest)
        elif main == "joint_elasticity":   # ... and without the spring at the recorded (motor) positions
            eff = tau - true_torque(generator, model, *motor_side(generator, model, traj, t - delay, sc, seed,
                                                                    effects), rest)
        else:
            eff = tau - tau0
        amp = float(np.max(np.sqrt(np.mean((eff - eff.mean(axis=0)) ** 2 + eff.mean(axis=0) ** 2, axis=0))))
        sigma = np.maximum(floor, amp / snr)
    else:
        sigma = floor
    tau_rec = tau + rng.normal(0.0, 1.0, tau.shape) * sigma
    qrec = qrec + rng.normal(0.0, 2e-7, qrec.shape)   # encoder noise: ~22 bit per link turn
    t0 = rng.uniform(-1e3, 1e3) if clock_shift else 0.0
    return t + t0, qrec, tau_rec, sigma


def effect_rms(effect, params, traj, generator, model, duration=20.0, rate=100.0):
    """RMS torque of one effect on its most affected joint along ``traj`` (what sets its size)."""
    from robomould.scenario.schema import Scenario
    sc = Scenario()
    t = np.arange(int(duration * rate)) / rate
    q, qd, qdd = trajectory(traj, t, sc, 0)
    base = true_torque(generator, model, q, qd, qdd, {})
    if effect == "drive_gain":
        eff = base * (np.asarray(params["gain"]) - 1.0)
    elif effect == "sensor_delay":
        qs = trajectory(traj, t - params["delay"], sc, 0)
        eff = base - true_torque(generator, model, *qs, {})
    elif effect == "joint_elasticity":
        th = motor_side(generator, model, traj, t, sc, 0, {effect: params})
        eff = base + params["rotor"] * np.asarray(model.gear_ratio) ** 2 * th[2] - true_torque(generator, model, *th, {})
    else:
        eff = true_torque(generator, model, q, qd, qdd, {effect: params}) - base
    return float(np.max(np.sqrt(np.mean(eff ** 2, axis=0))))


def scaled(effect, params, s):
    """The effect's parameters with its size scaled by s (about linearly in its torque)."""
    if effect == "drive_gain":
        return {"gain": 1.0 + s * (np.asarray(params["gain"]) - 1.0)}
    if effect == "payload":
        return {"mass": s * params["mass"], "com": params["com"]}
    if effect == "joint_elasticity":
        return {"stiffness": np.asarray(params["stiffness"]) / s, "rotor": params["rotor"]}
    if effect == "link_inertials":
        return {"mass_scale": 1 + s * (params["mass_scale"] - 1), "com_shift": s * params["com_shift"],
                "inertia_scale": 1 + s * (params["inertia_scale"] - 1)}
    return {k: s * np.asarray(v) for k, v in params.items()}
