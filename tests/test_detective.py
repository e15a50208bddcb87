"""The mismatch detective on robot recordings: concealed effects found blind (two generators: this
package's robot/ and Pinocchio with effects written apart, tests/detective_gen.py), nulls left alone,
the robot simulator's new effects, the CLI's errors, and every verdict valid against its schema."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import detective_gen as G  # noqa: E402

from robomould.master.detective import diagnose  # noqa: E402
from robomould.master.detective.recording import Recording, write_recording  # noqa: E402
from robomould.master.detective.show import validate  # noqa: E402
from robomould.scenario.build import make_model  # noqa: E402
from robomould.scenario.schema import Scenario  # noqa: E402

MODEL = make_model(Scenario(), warn=False)
FAST = dict(duration=24.0, rate=125.0)


def truth_counted(v, truth):
    """Top-1 correct, or an indistinguishable set of at most two effects holding the truth."""
    top = v.top
    if top == truth:
        return True
    for g in v.data["indistinguishable"]:
        if len(g) <= 2 and top in g and truth in g:
            return True
    return False


def check_parameters(v, effect, params):
    """Every identifiable fitted parameter of the truth lies within 15 % of its true value."""
    f = next(f for f in v.data["findings"] if f["effect"] == effect)
    if effect == "link_inertials":   # the identifiable base combinations against the true bodies'
        b = v.ctx.cache["link_base"]
        truth_b = b["beta"][b["ex"]] @ G.link_truth_parameters(MODEL, params).ravel()
        checked = 0
        for bp, tv in zip(f["base_parameters"], truth_b):
            if bp["identifiable"]:
                assert abs(bp["value"] - tv) <= 0.15 * abs(tv), (bp, tv)
                checked += 1
        assert f["physically_consistent"], f["inconsistent_links"]
        return checked
    truth = {"joint_friction": {"robot.coulomb_Nm": params.get("coulomb"), "robot.viscous_Nm_s_rad": params.get("viscous")},
             "gravity_balancer": {"robot.balancer_preload_N": params.get("preload"),
                                  "robot.balancer_stiffness_N_m": params.get("stiffness")},
             "rotor_inertia": {"robot.rotor_inertia_kgm2": params.get("rotor")},
             "drive_gain": {"robot.drive_gain": params.get("gain")},
             "sensor_delay": {"robot.sensor_delay_s": params.get("delay")},
             "payload": {"robot.payload_extra_mass_kg": params.get("mass"), "robot.payload_extra_com_m": params.get("com")},
             "joint_elasticity": {"robot.gear_stiffness_Nm_rad": params.get("stiffness"),
                                  "robot.rotor_inertia_kgm2": params.get("rotor")},
             }[effect]
    checked = 0
    for key, tv in truth.items():
        val, ident = f["parameters"][key], f["identifiable"][key]
        if isinstance(val, list):
            for j, (x, ok) in enumerate(zip(val, ident)):
                if ok:
                    assert abs(x - tv[j]) <= 0.15 * abs(tv[j]), (key, j, x, tv[j])
                    checked += 1
        elif ident:
            assert abs(val - tv) <= 0.15 * abs(tv), (key, val, tv)
            checked += 1
    return checked


@pytest.mark.parametrize("generator", ["robomould", "pinocchio"])
@pytest.mark.parametrize("effect", G.EFFECTS)
def test_concealed_effect_is_named_fitted_and_improves_the_holdout(effect, generator, tmp_path):
    if generator == "pinocchio":
        pytest.importorskip("pinocchio")
    seed = G.EFFECTS.index(effect) + (0 if generator == "robomould" else 50)
    rng = np.random.default_rng(seed)
    params = G.random_params(effect, rng, MODEL, "excitation")
    t, q, tau, _ = G.make_case({effect: params}, generator, "excitation", snr=2.0, seed=seed, **FAST)
    v = diagnose(Recording(t, q, tau), out=tmp_path, figures=False)
    validate(json.loads((tmp_path / "verdict.json").read_text()))
    assert v.mismatch
    assert truth_counted(v, effect), (v.top, v.data["indistinguishable"])
    if any(f["effect"] == effect for f in v.data["findings"]):
        check_parameters(v, effect, params)
    else:   # counted through an indistinguishable pair (the rule): the rival explains it with fewer parameters
        assert any(effect in g and v.top in g and len(g) == 2 for g in v.data["indistinguishable"])
    f = v.data["findings"][0]
    assert f["holdout_rms_after"] <= 0.8 * f["holdout_rms_before"]
    # the improved scenario reproduces the fit when re-read and re-evaluated from scratch
    sc = Scenario.load(tmp_path / "improved.toml")
    in_model = ("payload", "link_inertials")
    assert sc.robot.extra_physics == [] or effect in in_model or effect in sc.robot.extra_physics
    if effect == "joint_friction":   # plain friction: no Stribeck term invented
        assert "extension" not in f
    assert v.data["improved"]["holdout_rms_reevaluated"] == pytest.approx(v.data["holdout_rms_final"], rel=0.02)


def test_null_recordings_rarely_claim_a_mismatch(tmp_path):
    """Ten recordings of the nominal model (both generators, both motions): a 5 % false-alarm rate
    claims three or more of ten with probability 1.2 %; the bench measures the rate on 200."""
    claims = 0
    for i, seed in enumerate(range(101, 111)):
        traj = "rockroll" if i % 4 == 3 else "excitation"
        t, q, tau, _ = G.make_case({}, "pinocchio" if seed % 2 else "robomould", traj, seed=seed, **FAST)
        v = diagnose(Recording(t, q, tau), out=tmp_path / str(seed), figures=False)
        validate(json.loads((tmp_path / str(seed) / "verdict.json").read_text()))
        claims += v.mismatch
        assert v.mismatch or v.data["findings"] == []
    assert claims <= 2


def test_two_effects_at_once_both_kept(tmp_path):
    rng = np.random.default_rng(7)
    eff = {"joint_friction": G.random_params("joint_friction", rng, MODEL, ""),
           "payload": G.random_params("payload", rng, MODEL, "")}
    t, q, tau, _ = G.make_case(eff, "pinocchio", "excitation", snr=5.0, seed=7, **FAST)
    v = diagnose(Recording(t, q, tau), out=tmp_path)
    validate(v.data)
    assert {f["effect"] for f in v.data["findings"]} >= {"joint_friction", "payload"}
    assert (tmp_path / "residual_vs_time.png").is_file() and (tmp_path / "report.md").read_text().count("payload")


# --------------------------------------------------------------------------- robot/ simulates every effect
def _sim(extra, **keys):
    from robomould.scenario.build import make_robot
    sc = Scenario().with_values({"robot.extra_physics": list(extra), "motion.periods": 0.5, **keys})
    sim = make_robot(sc, warn=False)
    rows = []
    for k in range(400):
        o = sim.outputs()
        rows.append((o["q"], o["qd"], o["qdd"], o["tau"], o["q_sensor"]))
        sim.do_step(k * 0.01, 0.01, np.zeros(6))
    return sim, [np.array([r[i] for r in rows]) for i in range(5)]


def test_robot_sim_rotor_inertia_and_drive_gain():
    from robomould.robot.dynamics import inverse_dynamics
    sim, (q, qd, qdd, tau, _) = _sim(["rotor_inertia"])
    Jm = sim.model.motor_inertia
    rigid = np.array([inverse_dynamics(sim.model, q[k], qd[k], qdd[k]) for k in range(len(q))])
    assert np.allclose(tau - rigid, Jm * qdd, atol=1e-6 * np.abs(tau).max())
    assert np.abs(Jm * qdd).max() > 1.0   # the rotor is seen
    gain = [1.1, 0.9, 1.05, 0.95, 1.2, 0.8]
    _, (q2, _, _, tau2, _) = _sim(["drive_gain"], **{"robot.drive_gain": gain})
    _, (q1, _, _, tau1, _) = _sim([])
    assert np.allclose(q2, q1) and np.allclose(tau2, tau1 * np.array(gain))


def test_forward_simulated_recording_with_friction_is_diagnosed(tmp_path):
    """A recording of the servo-driven simulator itself (q_sensor and tau), not of an inverse model."""
    from robomould.scenario.build import make_robot
    sc = Scenario().with_values({"robot.extra_physics": ["joint_friction"], "motion.periods": 1.0})
    sim = make_robot(sc, warn=False)
    dt, n = 0.008, 3000
    t, qs, taus = [], [], []
    for k in range(n):
        o = sim.outputs()
        t.append(k * dt)
        qs.append(o["q_sensor"])
        taus.append(o["tau"])
        sim.do_step(k * dt, dt, np.zeros(6))
    tau = np.array(taus)
    rng = np.random.default_rng(0)
    tau = tau + rng.normal(0, 1, tau.shape) * (0.002 * np.sqrt(np.mean(tau ** 2, axis=0)) + 0.2)
    v = diagnose(Recording(np.array(t), np.array(qs), tau), out=tmp_path, figures=False)
    validate(v.data)
    assert v.top == "joint_friction"
    f = v.data["findings"][0]
    assert set(f["joints"]) == {5, 6}
    assert check_parameters(v, "joint_friction", {"coulomb": MODEL.coulomb, "viscous": MODEL.viscous}) >= 1


# --------------------------------------------------------------------------- CLI
def _cli(*args):
    return subprocess.run([sys.executable, "-m", "robomould.master.cli.main", "diagnose", *args],
                          capture_output=True, text=True)


def _csv(path, t, q, tau, header=None):
    write_recording(path, t, q, tau)
    if header:
        lines = Path(path).read_text().splitlines()
        lines[0] = header
        Path(path).write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def good_case():
    return G.make_case({}, "robomould", "excitation", duration=8.0, rate=100.0, seed=1)


@pytest.mark.parametrize("case, message", [
    ("unknown", "unknown column 'torque1'"),
    ("nonmono", "not strictly increasing"),
    ("short", "too short"),
    ("joints", "5 joints recorded"),
    ("urdf", "prismatic"),
    ("kind", "KIND 'sandpile'"),
])
def test_cli_bad_input_one_line_exit_2(case, message, tmp_path, good_case):
    t, q, tau, _ = good_case
    rec = tmp_path / "rec.csv"
    args = ["robot", str(rec), "--out", str(tmp_path / "o")]
    if case == "unknown":
        _csv(rec, t, q, tau, "time_s," + ",".join(f"q{i}_rad" for i in range(1, 7)) + ",torque1,"
             + ",".join(f"tau{i}_Nm" for i in range(2, 7)))
    elif case == "nonmono":
        t2 = t.copy()
        t2[50] = t2[48]
        _csv(rec, t2, q, tau)
    elif case == "short":
        _csv(rec, t[:100], q[:100], tau[:100])
    elif case == "joints":
        _csv(rec, t, q[:, :5], tau[:, :5])
    elif case == "urdf":
        _csv(rec, t, q, tau)
        u = tmp_path / "bad.urdf"
        u.write_text('<robot name="r"><link name="a"/><link name="b"/><joint name="slide" type="prismatic">'
                     '<parent link="a"/><child link="b"/></joint></robot>')
        args += ["--urdf", str(u)]
    elif case == "kind":
        _csv(rec, t, q, tau)
        args[0] = "sandpile"
    r = _cli(*args)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert message in r.stderr


def test_cli_writes_valid_verdict_and_urdf_kind(tmp_path):
    from importlib import metadata
    pytest.importorskip("pinocchio")
    from robomould.robot.chain import load_urdf
    dist = metadata.distribution("example-robot-data")
    path = str(dist.locate_file(next(f for f in dist.files if str(f).endswith("/ur5_robot.urdf"))))
    chain = load_urdf(path)
    rate, T = 125.0, 24.0
    t = np.arange(int(T * rate)) / rate
    q, qd, qdd = G.excitation(t, 5)
    tau = chain.inverse_dynamics(q, qd, qdd)
    fc = np.array([8.0, 10.0, 6.0, 2.0, 2.0, 1.0])
    tau = tau + fc * np.tanh(qd / 0.05)
    rng = np.random.default_rng(5)
    tau = tau + rng.normal(0, 0.3, tau.shape)
    rec = tmp_path / "ur5.csv"
    write_recording(rec, t + 123.4, q, tau)
    r = _cli("robot", str(rec), "--urdf", path, "--out", str(tmp_path / "o"), "--no-figures")
    assert r.returncode == 0, r.stderr
    d = json.loads((tmp_path / "o" / "verdict.json").read_text())
    validate(d)
    assert d["findings"][0]["effect"] == "joint_friction"
    got = np.array(d["findings"][0]["parameters"]["coulomb_Nm"])
    assert np.allclose(got, fc, rtol=0.15)
    assert (tmp_path / "o" / "improved_parameters.toml").is_file()


# --------------------------------------------------------------------------- Stribeck only if the data ask
@pytest.mark.parametrize("generator", ["robomould", "pinocchio"])
def test_stribeck_friction_is_kept_as_an_extension_of_joint_friction(generator, tmp_path):
    if generator == "pinocchio":
        pytest.importorskip("pinocchio")
    rng = np.random.default_rng(3)
    p = G.random_params("stribeck", rng, MODEL, "excitation")
    t, q, tau, _ = G.make_case({"joint_friction": p}, generator, "excitation", snr=2.0, seed=3, **FAST)
    v = diagnose(Recording(t, q, tau), out=tmp_path, figures=False)
    validate(json.loads((tmp_path / "verdict.json").read_text()))
    f = v.data["findings"][0]
    assert f["effect"] == "joint_friction" and f["extension"]["name"] == "stribeck"
    assert f["extension"]["criterion_gain"] > 10
    assert any(x > 0 for x in f["parameters"]["robot.stribeck_Nm"])
    sc = Scenario.load(tmp_path / "improved.toml")
    assert sc.robot.stribeck_Nm == pytest.approx(f["parameters"]["robot.stribeck_Nm"])
    assert v.data["improved"]["holdout_rms_reevaluated"] == pytest.approx(v.data["holdout_rms_final"], rel=0.02)


def test_robot_sim_honours_the_stribeck_keys():
    """The simulator's friction with the Stribeck keys: its q'' obeys M q'' = tau - c - g - tau_f(q')."""
    from robomould.robot.dynamics import inverse_dynamics
    st = [200.0, 200.0, 100.0, 40.0, 40.0, 20.0]
    keys = {"robot.stribeck_Nm": st, "robot.stribeck_velocity_rad_s": [0.3] * 6}
    sim, (q, qd, qdd, tau, _) = _sim(["joint_friction"], **keys)
    m = sim.model
    fr = np.asarray(m.coulomb) * np.tanh(qd / m.coulomb_smoothing) + np.asarray(m.viscous) * qd \
        + np.array(st) * np.exp(-(qd / 0.3) ** 2) * np.tanh(qd / m.coulomb_smoothing)
    rigid = np.array([inverse_dynamics(m, q[k], qd[k], qdd[k]) for k in range(len(q))])
    assert np.allclose(tau - fr, rigid, atol=1e-6 * np.abs(tau).max())
    assert np.abs(np.array(st) * np.exp(-(qd / 0.3) ** 2) * np.tanh(qd / m.coulomb_smoothing)).max() > 1.0


# --------------------------------------------------------------------------- link inertials
def test_rough_urdf_inertials_are_named_not_blamed_on_friction(tmp_path):
    """A UR5 whose URDF inertials are rough (the recording made with the true ones): link_inertials,
    the identifiable base combinations right, a consistent improved parameter file."""
    from importlib import metadata
    pin = pytest.importorskip("pinocchio")
    dist = metadata.distribution("example-robot-data")
    path = str(dist.locate_file(next(f for f in dist.files if str(f).endswith("/ur5_robot.urdf"))))
    pm = pin.buildModelFromUrdf(path)
    pd = pm.createData()
    rng = np.random.default_rng(11)
    for i in range(1, 7):    # the truth: masses, centres and inertias off the URDF's
        I = pm.inertias[i]
        pm.inertias[i] = pin.Inertia(I.mass * rng.uniform(0.7, 1.4), I.lever + rng.uniform(-0.03, 0.03, 3),
                                     I.inertia * rng.uniform(0.6, 1.6))
    rate, T = 125.0, 24.0
    t = np.arange(int(T * rate)) / rate
    q, qd, qdd = G.excitation(t, 5)
    tau = np.array([pin.rnea(pm, pd, q[k], qd[k], qdd[k]) for k in range(t.size)])
    tau = tau + rng.normal(0, 0.05, tau.shape)
    v = diagnose(Recording(t, q, tau), urdf=path, out=tmp_path, figures=False)
    validate(json.loads((tmp_path / "verdict.json").read_text()))
    assert v.top == "link_inertials", [f["effect"] for f in v.data["findings"]]
    f = v.data["findings"][0]
    assert f["physically_consistent"]
    b = v.ctx.cache["link_base"]
    from robomould.robot.chain import inertial_vector
    truth = b["beta"][b["ex"]] @ np.concatenate(
        [inertial_vector(pm.inertias[i].mass, pm.inertias[i].lever, pm.inertias[i].inertia) for i in range(1, 7)])
    ok = [abs(bp["value"] - tv) <= 0.15 * abs(tv) for bp, tv in zip(f["base_parameters"], truth) if bp["identifiable"]]
    assert len(ok) >= 5 and all(ok)
    assert f["holdout_rms_after"] <= 0.8 * f["holdout_rms_before"]
    assert "link_mass_delta_kg" in (tmp_path / "improved_parameters.toml").read_text()


def test_link_corrections_move_the_model_the_urdf_and_pinocchio_alike():
    """robot.link_*_delta and payload_extra: the DH dynamics and Pinocchio on the exported URDF agree,
    and the chain's parameters moved by exactly the corrections (link frames)."""
    pin = pytest.importorskip("pinocchio")
    from robomould.robot.chain import chain_parameters, load_urdf
    from robomould.robot.dynamics import inverse_dynamics
    from robomould.robot.urdf import urdf_text
    dm = [0.0, 5.0, -3.0, 1.0, 0.0, -4.0]
    dh = [0.0] * 3 + [0.5, 0.0, 0.0] + [0.0] * 9 + [0.0, 0.02, 0.05]
    dI = [0.0] * 6 + [1.0, 0.0, 0.0, 2.0, 0.0, 0.5] + [0.0] * 24
    base = Scenario().with_values({"robot.payload_extra_mass_kg": -12.0, "robot.payload_extra_com_m": [0.05, 0.0, 0.3]})
    keys = {"robot.link_mass_delta_kg": dm, "robot.link_first_moment_delta_kg_m": dh, "robot.link_inertia_delta_kgm2": dI}
    m0, m1 = make_model(base, warn=False), make_model(base.with_values(keys), warn=False)
    d = chain_parameters(load_urdf(urdf_text(m1))) - chain_parameters(load_urdf(urdf_text(m0)))
    want = np.column_stack([np.reshape(dm, (6, 1)), np.reshape(dh, (6, 3)), np.reshape(dI, (6, 6))])
    assert np.allclose(d, want, atol=1e-9)
    pm = pin.buildModelFromXML(urdf_text(m1))
    pm.gravity.linear = np.asarray(m1.gravity)
    pd = pm.createData()
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, qd, qdd = rng.normal(size=(3, 6))
        assert np.allclose(pin.rnea(pm, pd, q, qd, qdd), inverse_dynamics(m1, q, qd, qdd), atol=1e-8)


@pytest.mark.parametrize("key, value, message", [
    ("robot.link_mass_delta_kg", [1.0] * 5, "expected 6"),
    ("robot.link_first_moment_delta_kg_m", [0.0] * 17 + [-500.0], "no rigid body"),
    ("robot.link_mass_delta_kg", [0.0, -500.0, 0, 0, 0, 0], "no rigid body"),
    ("robot.stribeck_Nm", [1.0, 2.0], "expected 6"),
])
def test_bad_new_keys_are_one_line_errors(key, value, message, tmp_path):
    from robomould.scenario.build import make_robot
    bad = tmp_path / "bad.toml"
    sec, name = key.split(".")
    extra = '\nextra_physics = ["joint_friction"]' if "stribeck" in key else ""
    bad.write_text(f"[{sec}]\n{name} = {value!r}{extra}\n")
    with pytest.raises(Exception) as e:
        make_robot(Scenario.load(bad), warn=False)
    assert message in str(e.value) and key.split(".")[1].split("_delta")[0] in str(e.value) and "\n" not in str(e.value)


# --------------------------------------------------------------------------- --run: the powder wrench
def _run_folder(path, sc, T=40.0, dt=0.01):
    """A run folder in results.h5's format: the rock-and-roll motion and a powder wrench (a 5 kg bed low in
    the mould, sloshing), written by the project's series writer."""
    from robomould.scenario.h5series import SeriesWriter
    t = np.arange(int(T / dt)) * dt
    q = G.rockroll(t, sc)[0]
    F = np.column_stack([3.0 * np.sin(2 * np.pi * t / 3.0), 2.0 * np.cos(2 * np.pi * t / 5.0), -5.0 * 9.81 + 0 * t])
    r = np.column_stack([0.08 * np.sin(2 * np.pi * t / 4.0), 0.05 * np.cos(2 * np.pi * t / 7.0), -0.1 + 0 * t])
    w = np.hstack([F, np.cross(r, F)])
    path.mkdir(parents=True, exist_ok=True)
    with SeriesWriter(path / "results.h5", ["robot/q", "powder/wrench"], scenario_toml=sc.to_toml()) as sw:
        for k in range(t.size):
            sw.append(float(t[k]), robot__q=q[k], powder__wrench=w[k])
    return t, w


def test_run_wrench_explains_a_powder_recording(tmp_path):
    """A recording made with a run's powder wrench (tau = ID - J_M^T w): --run claims no mismatch (its
    clock offset found from the motion), without --run the mismatch is claimed and found unexplained
    or at least not fully explained as robot physics."""
    from robomould.robot.kinematics import jacobian
    from robomould.robot.dynamics import inverse_dynamics
    sc = Scenario().with_values({"motion.periods": 3.0})
    tr, w = _run_folder(tmp_path / "run", sc)
    rate, start, T = 125.0, 3.3, 24.0
    t_run = start + np.arange(int(T * rate)) / rate
    q, qd, qdd = G.rockroll(t_run, sc)
    model = make_model(sc, warn=False)
    wk = np.stack([np.interp(t_run, tr, w[:, c]) for c in range(6)], axis=1)
    tau = np.array([inverse_dynamics(model, q[k], qd[k], qdd[k]) - jacobian(model, q[k]).T @ wk[k]
                    for k in range(t_run.size)])
    # the wrench's sign convention is robot/'s: the same torque as its RNEA with the wrench on M
    assert np.allclose(tau[7], inverse_dynamics(model, q[7], qd[7], qdd[7], wk[7]), atol=1e-6)
    rng = np.random.default_rng(3)   # (seed 2 draws a 1-in-20 noise false alarm at J3: p 0.0075 < 0.05 / 6)
    tau = tau + rng.normal(0, 1, tau.shape) * (0.002 * np.sqrt(np.mean(tau ** 2, axis=0)) + 0.2)
    rec = Recording(t_run + 500.0, q, tau)
    v_run = diagnose(rec, run=tmp_path / "run", out=tmp_path / "with", figures=False)
    validate(json.loads((tmp_path / "with" / "verdict.json").read_text()))
    assert v_run.data["model"]["powder_run"]["offset_s"] == pytest.approx(start, abs=0.02)
    assert not v_run.mismatch and v_run.data["holdout_rms_nominal"] < 1.3
    v_no = diagnose(rec, scenario=sc, out=tmp_path / "without", figures=False)
    validate(json.loads((tmp_path / "without" / "verdict.json").read_text()))
    assert v_no.mismatch and v_no.data["holdout_rms_nominal"] > 3.0


def test_run_errors_are_one_line(tmp_path, good_case):
    t, q, tau, _ = good_case
    rec = tmp_path / "rec.csv"
    _csv(rec, t, q, tau)
    (tmp_path / "empty").mkdir()
    for args, msg in ((["--run", str(tmp_path / "nope")], "no such folder"),
                      (["--run", str(tmp_path / "empty")], "no results.h5")):
        r = _cli("robot", str(rec), "--out", str(tmp_path / "o"), *args)
        assert r.returncode == 2 and msg in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    _run_folder(tmp_path / "run", Scenario().with_values({"motion.periods": 3.0}), T=20.0)
    r = _cli("robot", str(rec), "--out", str(tmp_path / "o"), "--run", str(tmp_path / "run"))
    assert r.returncode == 2 and "matches the run's nowhere" in r.stderr, r.stderr
