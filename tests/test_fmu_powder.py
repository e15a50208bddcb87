"""PowderDEM.fmu on a tiny bed (10 spheres of 30 mm in a short, coarse liner): valid FMI, weight
at rest, prescribed motion under fmpy.simulate_fmu, equality with the DEM called directly,
bit-identical state round trips including the results file, wall motion without jumps,
clean refusal of bad input."""
from __future__ import annotations

import math

import h5py
import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")

from robomould.dem.motion import WallTrajectory, quat_mul  # noqa: E402
from robomould.master.cli.build_fmus_cmd import build_fmus  # noqa: E402
from robomould.master.cosim.slave import FMUError, FMUSlave, StepDiscarded  # noqa: E402

R_P, RHO, G = 0.03, 916.0, 9.81
H = 5e-3
OMEGA = 3.0                           # rad/s roll about the mould axis (world x)
P0 = np.array([1.2, 0.1, 1.0])        # M's origin, world
# M rotated +90 deg about world y: z_M (mould axis) along world x, x_M pointing DOWN
Q0 = np.array([math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0])
TINY = {"powder.particle_radius": R_P, "powder.mass": 1.0, "powder.restitution": 0.3,
        "powder.rolling_model": "epsd2", "powder.rolling_friction": 0.1, "powder.settle_time": 0.1,
        "mould.liner_length": 0.2, "mould.mesh_segments": 12, "results.map_interval": 0.0}
POSE_IN = ([f"mould.position.{c}" for c in "xyz"] + [f"mould.quaternion.{c}" for c in "wxyz"]
           + [f"mould.velocity.{c}" for c in "xyz"] + [f"mould.angular_velocity.{c}" for c in "xyz"]
           + [f"mould.acceleration.{c}" for c in "xyz"] + [f"mould.angular_acceleration.{c}" for c in "xyz"])
WRENCH = [f"wrench.{c}" for c in ("force.x", "force.y", "force.z", "torque.x", "torque.y", "torque.z")]
WRENCH_END = [w.replace("wrench.", "wrench_end.") for w in WRENCH]
RING = [f"ring.contact_{a:03d}" for a in range(0, 360, 10)]
OUT = WRENCH + WRENCH_END + ["kinetic_energy", "interface_work"] + RING


def rolling(t):
    """Prescribed mould state at t: rotation about world x at OMEGA, M's origin fixed."""
    qr = np.array([math.cos(0.5 * OMEGA * t), math.sin(0.5 * OMEGA * t), 0.0, 0.0])
    return np.concatenate([P0, quat_mul(qr, Q0), np.zeros(3), [OMEGA, 0.0, 0.0], np.zeros(6)])


def at_rest(t=0.0):
    return np.concatenate([P0, Q0, np.zeros(12)])


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return build_fmus(tmp_path_factory.mktemp("fmu"), ["PowderDEM"])["PowderDEM"]


def start(state, **extra):
    sv = dict(TINY, **dict(zip(POSE_IN, map(float, state))))
    sv.update(extra)
    return sv


def particle_weight(n):
    return n * RHO * 4.0 / 3.0 * math.pi * R_P ** 3 * G


def test_valid_fmi(fmu):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    v = {x.name: x for x in md.modelVariables}
    assert all(v[n].causality == "input" for n in POSE_IN)
    assert all(v[n].causality == "output" for n in OUT)
    assert v["wrench.torque.z"].unit == "N.m" and v["mould.angular_acceleration.x"].unit == "rad/s2"
    assert v["powder.cohesion_energy_density"].unit == "J/m3" and v["powder.particle_radius"].unit == "m"
    assert "angle 350 deg" in v["ring.contact_350"].description


@pytest.fixture(scope="module")
def rest_run(fmu):
    """40 steps of the settled bed with the mould at rest (one FMU, reused below)."""
    s = FMUSlave(fmu, "dem")
    s.setup(0.0, start(at_rest()))
    rows = []
    for k in range(40):
        s.do_step(k * H, H)
        rows.append(s.get(OUT))
    yield s, np.array(rows)
    s.terminate()


def test_weight_at_rest_and_ring_contact_where_the_bed_lies(rest_run):
    s, rows = rest_run
    n = s.get_value("particles")
    weight = particle_weight(n)
    fz = rows[:, 2].mean()
    assert abs(-fz - weight) / weight < 0.005           # the bed's whole weight rests on the mould
    assert np.max(np.abs(rows[:, :2].mean(axis=0))) < 0.005 * weight
    assert np.all(rows[:, 13] == 0.0)                   # no wall motion, no work
    ring = rows[-1, 14:]
    assert abs(ring.mean() - 1.0) < 1e-12               # normalised by the ring mean
    # x_M points down: the powder touches the ring around angle 0, nothing at the top (180)
    ang = np.arange(0, 360, 10)
    bottom = (ang <= 60) | (ang >= 300)
    top = (ang >= 120) & (ang <= 240)
    assert ring[bottom].sum() > 0.9 * ring.sum() and np.all(ring[top] == 0.0)


def test_nan_and_non_unit_quaternion_are_refused_with_readable_log(rest_run):
    s, rows = rest_run
    t = 40 * H
    s.set(["mould.velocity.y"], [math.nan])
    with pytest.raises(StepDiscarded) as e:
        s.do_step(t, H)
    assert "mould.velocity.y" in str(e.value) and "not finite" in str(e.value)
    s.set(["mould.velocity.y", "mould.quaternion.w"], [0.0, 0.5])
    with pytest.raises(StepDiscarded) as e:
        s.do_step(t, H)
    assert "unit quaternion" in str(e.value)
    s.set(["mould.quaternion.w"], [Q0[0]])
    s.do_step(t, H)                                     # good inputs: accepted again
    assert np.array_equal(s.get(["interface_work"]), [0.0])


def test_bad_parameters_are_errors_naming_them(fmu):
    s = FMUSlave(fmu, "dem")
    with pytest.raises(FMUError) as e:
        s.setup(0.0, start(at_rest(), interpolation="linear"))
    assert "interpolation" in str(e.value) and "linear" in str(e.value)
    s.terminate()
    s = FMUSlave(fmu, "dem")
    with pytest.raises(FMUError) as e:
        s.setup(0.0, start(at_rest(), **{"powder.poisson_ratio": 0.5}))
    assert "powder.poisson_ratio" in str(e.value)
    s.terminate()


def test_simulate_fmu_with_prescribed_rolling_motion(fmu, tmp_path):
    """fmpy.simulate_fmu drives the mould from an input table (a roll about its axis): the FMU's
    constant-acceleration extrapolation lands on the next tabled pose (frames and signs of the
    quaternion and world-axes angular velocity agree), and the work the rolling mould does on
    the powder is positive and at least its kinetic energy gain."""
    n = 60
    times = H * np.arange(n + 1)
    table = np.array([tuple([t] + list(rolling(t))) for t in times],
                     dtype=[("time", float)] + [(name, float) for name in POSE_IN])
    res = fmpy.simulate_fmu(str(fmu), stop_time=n * H, output_interval=H, input=table,
                            start_values=dict(TINY, **{"results.file": str(tmp_path / "roll.h5")}),
                            output=OUT + ["interpolation.position_offset", "interpolation.angle_offset"])
    assert len(res) == n + 1
    assert np.max(res["interpolation.position_offset"]) < 1e-12
    assert 0 < np.max(res["interpolation.angle_offset"]) < 1e-12 or np.max(res["interpolation.angle_offset"]) == 0
    w = res["interface_work"]
    tx = res["wrench.torque.x"]
    # W_k = W_{k-1} - h T_mean . omega (the mould's origin does not move)
    assert np.allclose(w[1:], -np.cumsum(H * OMEGA * tx[1:]), rtol=1e-9, atol=1e-12)
    ke = res["kinetic_energy"]
    assert w[-1] > 0 and w[-1] >= ke[-1] - ke[0]
    with h5py.File(tmp_path / "roll.h5") as f:
        assert f["steps/time"].shape == (n,)
        assert np.allclose(f["steps/time"][:], times[1:], rtol=0, atol=1e-12)
        pose = f["steps/mould_pose"][:]
        ref = np.array([rolling(t)[:7] for t in times[1:]])
        assert np.max(np.abs(pose - ref)) < 1e-12
        assert f["wall_contact/face_impulse"].shape[0] == n
        assert f["wall_contact/face_impulse"].attrs["unit"] == "N s"
        assert np.all(np.diff(f["wall_contact/face_impulse"][:].sum(axis=1)) >= 0)  # accumulated


@pytest.mark.filterwarnings("ignore::robomould.scenario.thickness.ThicknessResolutionWarning")
def test_outputs_equal_dem_called_directly(fmu):
    """Hermite mode under a rolling mould: wrench, energy, contacts and ring values equal those of
    DemSim built and stepped directly (same fill, settle, trajectories), to the last bit."""
    from robomould.dem.geometry import liner_mesh
    from robomould.dem.params import DemParams
    from robomould.dem.simulate import DemSim
    from robomould.dem.walls import MeshWall
    from robomould.scenario.thickness import relative_thickness, ring_points

    s = FMUSlave(fmu, "dem")
    s.setup(0.0, start(rolling(0.0), interpolation="hermite"))
    params = DemParams.from_material(radius=R_P, density=RHO, youngs_modulus=5e6, poisson_ratio=0.3,
                                     restitution=0.3, mu_pp=0.8, mu_pw=0.3, rolling_model="epsd2",
                                     rolling_friction=0.1)
    mesh = liner_mesh(0.16, 0.2, 12)
    sim = DemSim(params, [MeshWall(mesh, mu=0.3, name="mould")])
    sim.place_walls(P0, Q0)
    sim.fill(mass=1.0, seed=1)
    sim.settle(max_time=10.1, min_time=0.1)
    a0 = rolling(0.0)
    sim.place_walls(a0[:3], a0[3:7], a0[7:10], a0[10:13])  # as the FMU: the wall takes the input twist
    sim.state.t = 0.0
    sim.reset_face_maps()
    work = 0.0
    for k in range(12):
        t = k * H
        a, b = rolling(t), rolling((k + 1) * H)
        s.set(POSE_IN, b)
        s.do_step(t, H)
        got = s.get(OUT)
        tr = WallTrajectory.hermite(t, H, a[:3], a[3:7], a[7:10], a[10:13], b[:3], b[3:7], b[7:10], b[10:13])
        sim.state.t = t
        sim.advance(H, tr)
        wm = sim.wrench_mean
        work -= sim.wall_work
        ring = relative_thickness((mesh.vertices, mesh.faces), sim.state.face_impulse, ring_points(), 0.16)
        want = np.concatenate([wm, sim.wrench_end, [sim.kinetic_energy, work], ring])
        assert np.array_equal(got[:-36], want[:-36]), k
        assert np.allclose(got[-36:], want[-36:], rtol=1e-12, atol=1e-12), k
        assert s.get_value("contacts.particle_wall") == sim.n_contacts[1]
        assert s.get_value("kinetic_energy_mean") == sim.kinetic_energy_mean
        assert s.get_value("contacts_mean.particle_particle") == sim.n_contacts_mean[0]
        assert s.get_value("contacts_mean.particle_wall") == sim.n_contacts_mean[1]
    assert 0.0 < sim.n_contacts_mean[1]  # the rolling bed touches the wall: the comparison is not 0 == 0
    s.terminate()


def _file_data(path):
    out = {}
    with h5py.File(path) as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return out


def test_state_round_trips_are_bit_identical_and_the_file_holds_each_step_once(fmu, tmp_path):
    def run(slave, k0, k1):
        rows = []
        for k in range(k0, k1):
            slave.set(POSE_IN, rolling(k * H))
            slave.do_step(k * H, H)
            rows.append(np.concatenate([slave.get(OUT), [slave.get_value("contacts.particle_particle")]]))
        return np.array(rows)

    extra = {"results.snapshot_interval": 2 * H}
    ref_file, file = tmp_path / "ref.h5", tmp_path / "run.h5"
    ref = FMUSlave(fmu, "ref")
    ref.setup(0.0, start(rolling(0.0), **extra, **{"results.file": str(ref_file)}))
    want = run(ref, 0, 8)
    ref.terminate()

    s = FMUSlave(fmu, "dem")
    s.setup(0.0, start(rolling(0.0), **extra, **{"results.file": str(file)}))
    run(s, 0, 4)
    saved = s.get_state()
    blob = s.serialize_state(saved)
    a = run(s, 4, 8)
    s.set_state(saved)
    b = run(s, 4, 8)
    s.set_state(s.deserialize_state(blob))
    c = run(s, 4, 8)
    s.terminate()
    assert np.array_equal(a, want[4:]) and np.array_equal(b, a) and np.array_equal(c, a)
    got, exp = _file_data(file), _file_data(ref_file)
    assert got.keys() == exp.keys()
    assert got["steps/time"].shape == (8,) and got["snapshots/time"].shape == (4,)
    for name in exp:
        assert np.array_equal(got[name], exp[name]), name

    # a fresh instance (a resumed run) continues from the serialised state and the same file
    r = FMUSlave(fmu, "resumed")
    r.setup(0.0, start(rolling(0.0), **extra, **{"results.file": str(file)}))
    r.set_state(r.deserialize_state(blob))
    d = run(r, 4, 8)
    r.terminate()
    assert np.array_equal(d, a)
    got = _file_data(file)
    for name in exp:
        assert np.array_equal(got[name], exp[name]), name


def test_wall_path_is_continuous_whatever_the_inputs():
    """No jump reaches the particles: the path starts on the wall's own pose and twist; with
    constant acceleration it ends on the extrapolated inputs and is the constant-acceleration
    path itself when there is no offset; with Hermite it ends on the inputs."""
    from robomould.fmus.powder_dem import PowderDEM
    slave = PowderDEM(instance_name="traj")
    t, h = 0.3, 0.004
    st = rolling(t)
    acc = np.array([0.5, -0.2, 0.1, 0.3, 1.0, -2.0])
    inputs = (st[:3], st[3:7], st[7:10] + [0.01, 0, 0], st[10:13], acc[:3], acc[3:])
    ca = WallTrajectory.constant_acceleration(t, h, *inputs)
    s_in = np.array([t, t + 0.5 * h, t + h])

    slave._wall = np.concatenate(inputs[:4])          # no offset: exactly the constant-acceleration path
    for x, y in zip(slave.trajectory(t, h, inputs).sample(s_in), ca.sample(s_in)):
        assert np.allclose(x, y, rtol=0, atol=1e-15)

    wall = np.concatenate([st[:3] + [1e-4, -2e-4, 0], rolling(t - 0.001)[3:7], st[7:10], st[10:13]])
    slave._wall = wall                                # offset: starts on the wall, ends on the extrapolation
    tr = slave.trajectory(t, h, inputs)
    assert slave["interpolation.position_offset"] == pytest.approx(math.sqrt(5) * 1e-4)
    assert slave["interpolation.angle_offset"] == pytest.approx(OMEGA * 0.001, rel=1e-9)
    p, q, v, w = tr.sample(np.array([t]))
    assert np.allclose(np.concatenate([p[0], q[0], v[0], w[0]]), wall, atol=1e-14)
    for x, y in zip(tr.sample(np.array([t + h])), ca.sample(np.array([t + h]))):
        assert np.allclose(x, y, atol=1e-14)

    slave["interpolation"] = "hermite"
    tr = slave.trajectory(t, h, inputs)
    p, q, v, w = tr.sample(np.array([t, t + h]))
    assert np.allclose(np.concatenate([p[0], q[0], v[0], w[0]]), wall, atol=1e-14)
    assert np.allclose(np.concatenate([p[1], q[1], v[1], w[1]]), np.concatenate(inputs[:4]), atol=1e-14)
