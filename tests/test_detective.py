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
    check_parameters(v, effect, params)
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
    ("kind", "KIND 'drum'"),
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
        args[0] = "drum"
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
