"""Scenario -> engine objects: the robot simulation and the DEM powder model of a scenario.

Unit conversion (deg/rpm -> SI) happens here and nowhere else.  ``make_robot`` gives the
RobotSim of the scenario's robot, mould and motion; ``make_dem`` the DemSim of its powder in
the (empty) mould: wall = the scenario's [mould] geometry (built-in liner or mould.mesh_path,
frame M) with particle-wall friction powder.mu_pw, material and options from [powder], fill
seed powder.seed.  The caller places the wall and fills and settles (DemSim.place_walls,
DemSim.fill_and_settle; fmus/powder_dem.py).
"""
from __future__ import annotations

import math
import threading
from contextlib import contextmanager

import numpy as np

from robomould.dem.params import DemParams
from robomould.dem.simulate import DemSim
from robomould.dem.walls import MeshWall
from robomould.robot.drives import Drive
from robomould.robot.model import RobotModel, load_model, with_drivetrain
from robomould.robot.motion import RockRoll
from robomould.robot.payload import Payload, RobotPayloadWarning, direct_payload, shell_payload
from robomould.robot.simulate import RobotSim, SimOptions

from robomould.scenario.schema import SCHEMA, Scenario, ScenarioError

__all__ = ["make_robot", "make_model", "make_payload", "make_motion", "make_options", "mould_mesh", "make_dem",
           "dem_params", "home_q", "check_wrist_inertia", "WRIST_INERTIA_REFUSAL_FACTOR", "usable_cores",
           "dem_threads"]


def max_mould_extent_m() -> float:
    """The largest plausible mould: the largest built-in liner the schema allows (2 radii + the
    cylinder).  A mesh beyond it is a unit mistake (a file in mm is 1000x too large)."""
    return 2.0 * SCHEMA["mould"]["liner_radius_m"].hi + SCHEMA["mould"]["liner_length_m"].hi


def max_payload_inertia_kgm2() -> float:
    """Largest principal payload inertia accepted: the bound of mould.inertia_kgm2 (1e4 kg m^2, some 100x the
    wrist rating of the largest industrial robots); beyond it the mould's size or mass is in wrong units."""
    return SCHEMA["mould"]["inertia_kgm2"].hi


def mould_mesh(scenario: Scenario):
    """The mould mesh in frame M: the built-in liner or mould.mesh_path (refused when its size is
    off by orders of magnitude: a DemInputError naming the likely unit)."""
    from robomould.dem.errors import DemInputError
    from robomould.dem.geometry import liner_mesh, load_mesh
    m = scenario.mould
    if m.geometry == "mesh":
        try:
            return load_mesh(m.mesh_path, max_extent_m=max_mould_extent_m())
        except DemInputError as e:
            raise ScenarioError(f"mould.mesh_path: {e}") from None
    return liner_mesh(m.liner_radius_m, m.liner_length_m, m.mesh_segments)


def make_payload(scenario: Scenario) -> Payload:
    """The mould payload; a principal inertia beyond :func:`max_payload_inertia_kgm2` is refused."""
    m = scenario.mould
    if m.inertia_kgm2:
        p = direct_payload(m.mass_kg, m.inertia_kgm2, m.flange_offset_m)
        what = "mould.inertia_kgm2"
    else:
        p = shell_payload(mould_mesh(scenario), m.mass_kg, m.flange_offset_m)
        what = f"the shell inertia of mould.mass_kg = {m.mass_kg:g} kg over the mould"
    big = float(np.max(np.linalg.eigvalsh(p.inertia_com_M))) + m.mass_kg * float(np.dot(p.com_M, p.com_M))
    lim = max_payload_inertia_kgm2()
    if not big <= lim:
        raise ScenarioError(f"{what}: principal inertia {big:.3g} kg m^2 exceeds {lim:g} kg m^2, beyond any robot's "
                            "wrist rating; check the units of the mould's size (metres, not millimetres) and mass (kg)")
    return p


#: a payload inertia about a wrist axis beyond this multiple of the robot's datasheet allowance is
#: refused; up to it the run goes on with a RobotPayloadWarning (see :func:`check_wrist_inertia`)
WRIST_INERTIA_REFUSAL_FACTOR = 10.0


def check_wrist_inertia(scenario: Scenario, model: RobotModel) -> None:
    """Refuse a payload whose inertia about J4, J5 or J6 (robot.payload.wrist_loads: about the
    axis through the wrist centre, parallel-axis term m d^2 included) exceeds
    WRIST_INERTIA_REFUSAL_FACTOR x the robot's datasheet allowance.

    Why a factor and not the allowance itself: the allowance is the datasheet's full-speed
    rating, which real rotomoulding payloads (and the default 80 kg liner, 1.07x about J4/J5) do
    exceed at low speed -- a warning there.  A unit slip is far larger: inertia scales with
    length^2, so a size in cm or mm instead of m gives 1e4 or 1e6 x, a mass in g 1e3 x; 10 x
    (an order of magnitude) sits between the two."""
    from robomould.robot.payload import wrist_loads
    _, inertia = wrist_loads(model.payload, float(model.dh[5, 0]))
    ratio = inertia / np.asarray(model.wrist_inertia_allow, dtype=float)
    k = int(np.argmax(ratio))
    if not ratio[k] <= WRIST_INERTIA_REFUSAL_FACTOR:
        m = scenario.mould
        shape = "mould.mesh_path mesh" if m.geometry == "mesh" else "liner"
        what = "mould.inertia_kgm2" if m.inertia_kgm2 else f"mould.mass_kg = {m.mass_kg:g} kg over the {shape}"
        raise ScenarioError(
            f"{what}: payload inertia about J{4 + k} = {inertia[k]:.3g} kg m^2 is {ratio[k]:.3g}x the {model.name}'s "
            f"allowable {model.wrist_inertia_allow[k]:g} kg m^2 (refused beyond {WRIST_INERTIA_REFUSAL_FACTOR:g}x); "
            "likely a unit mistake: inertia in kg m^2, mould size in metres (cm or mm give 1e4 or 1e6 x), mass in kg "
            "(g gives 1e3 x); or check mould.flange_offset_m")


def make_model(scenario: Scenario, warn: bool = True) -> RobotModel:
    """The robot data file's model with the scenario's mould and its [robot] drive-train keys;
    a payload far beyond the wrist's rating is refused (:func:`check_wrist_inertia`)."""
    r = scenario.robot
    model = load_model(make_payload(scenario), j6_unlimited=r.j6_unlimited, warn=False)
    check_wrist_inertia(scenario, model)  # refused before any warning about the same payload
    if warn:
        import warnings
        for msg in model.payload_warnings:
            warnings.warn(msg, RobotPayloadWarning, stacklevel=2)
    auto = lambda v: None if v == "auto" else v  # noqa: E731
    from robomould.robot.urdf import with_link_corrections
    model = with_link_corrections(model, r.link_mass_delta_kg, r.link_first_moment_delta_kg_m, r.link_inertia_delta_kgm2)
    return with_drivetrain(model, coulomb=r.coulomb_Nm or None, viscous=r.viscous_Nm_s_rad or None,
                           gear_stiffness=r.gear_stiffness_Nm_rad or None, rotor_inertia=r.rotor_inertia_kgm2 or None,
                           balancer_preload=auto(r.balancer_preload_N), balancer_stiffness=auto(r.balancer_stiffness_N_m),
                           drive_gain=r.drive_gain or None, extra_mass=r.payload_extra_mass_kg,
                           extra_com=r.payload_extra_com_m)


def make_motion(scenario: Scenario) -> RockRoll:
    mo = scenario.motion
    return RockRoll(home=tuple(math.radians(v) for v in scenario.robot.home_pose_deg),
                    rocking_angle=math.radians(mo.rocking_angle_deg),
                    rotations_per_half_rock=float(mo.rotations_per_half_rock),
                    roll_speed=mo.roll_speed_rpm * 2.0 * math.pi / 60.0,
                    alternate=bool(mo.alternate), periods=float(mo.periods), blend_time=float(mo.blend_time_s))


def make_drive(scenario: Scenario) -> Drive:
    r = scenario.robot
    return Drive(r.drive, r.drive_bandwidth_hz, r.drive_damping_ratio)


def make_options(scenario: Scenario) -> SimOptions:
    r = scenario.robot
    return SimOptions(internal_step_s=r.internal_step_s, extra_physics=tuple(r.extra_physics),
                      sensor_delay_s=r.sensor_delay_s, stribeck_Nm=tuple(r.stribeck_Nm),
                      stribeck_velocity_rad_s=tuple(r.stribeck_velocity_rad_s))


def make_robot(scenario: Scenario, warn: bool = True) -> RobotSim:
    """RobotSim for the scenario's robot, mould and motion, reset to its reference at t = 0.
    Raises RobotInputError (infeasible motion: joint, limit, value named)."""
    model = make_model(scenario, warn=warn)
    return RobotSim(model, make_motion(scenario), make_drive(scenario), make_options(scenario))


def home_q(scenario: Scenario) -> np.ndarray:
    return np.radians(np.asarray(scenario.robot.home_pose_deg, dtype=float))


def dem_params(scenario) -> DemParams:
    pw = scenario.powder
    dt = None if pw.time_step_s == "auto" else float(pw.time_step_s)
    return DemParams.from_material(
        radius=pw.particle_radius_m, density=pw.density_kg_m3, youngs_modulus=pw.youngs_modulus_pa,
        poisson_ratio=pw.poisson_ratio, restitution=pw.restitution, mu_pp=pw.mu_pp, mu_pw=pw.mu_pw,
        radius_spread=pw.radius_spread, rolling_model=pw.rolling_model, rolling_friction=pw.rolling_friction,
        cohesion_model=pw.cohesion_model, cohesion_energy_density=pw.cohesion_energy_density,
        wall_cohesion_energy_density=pw.wall_cohesion_energy_density,
        limit_force=pw.limit_force, dt=dt)


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS tells it, else the count)."""
    import os
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


#: the thread budget of the study task running in this thread (master.studies.runner.call_in_worker
#: sets it for the task's duration): "auto" stays within it.  Per thread, not an environment
#: variable: an in-process cluster runs several tasks at once in one process
_TASK = threading.local()


@contextmanager
def task_threads(n: int):
    """Within the block, this thread's runs keep powder.threads = "auto" to at most ``n`` threads."""
    prev = getattr(_TASK, "threads", None)
    _TASK.threads = max(1, int(n))
    try:
        yield
    finally:
        _TASK.threads = prev


def dem_threads(scenario) -> int:
    """numba threads for the scenario's DEM kernels: ``powder.threads``, or for "auto" the cores this
    process may use, capped at numba's thread ceiling NUMBA_NUM_THREADS -- which a study's Dask
    worker starts with cores / workers (master.studies.runner), so concurrent runs share the cores --
    and at the budget of the study task running in this thread (:func:`task_threads`; a worker of a
    given cluster has the machine's ceiling: its task's 1 thread would else become the tuner's 2)."""
    import numba
    n = scenario.powder.threads
    if n == "auto":
        n = usable_cores()
        budget = getattr(_TASK, "threads", None)
        if budget is not None:
            n = min(n, budget)
    return max(1, min(int(n), numba.config.NUMBA_NUM_THREADS))


def make_dem(scenario) -> DemSim:
    params = dem_params(scenario)
    sim = DemSim(params, [MeshWall(mould_mesh(scenario), mu=scenario.powder.mu_pw, name="mould")])
    sim.seed = scenario.powder.seed
    return sim


def preflight(scenario: Scenario) -> None:
    """Build the cheap parts of the scenario's engines (mould mesh and payload, robot model and
    motion, DEM material) so an implausible or inconsistent scenario is refused before any FMU is
    built or any step is taken; raises ScenarioError / RobotInputError / DemInputError naming it."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the run itself reports the payload warnings
        model = make_model(scenario, warn=False)
    # the motion against this robot's joint position and speed limits (the robot FMU checks it again,
    # but only inside its initialisation, where a refusal surfaces as an FMU error)
    make_motion(scenario).check(model)
    dem_params(scenario)
    from robomould.scenario.thermal import thermal_preflight
    thermal_preflight(scenario, mould_mesh(scenario))  # heater zones against the mesh, the lumped wall
    from robomould.scenario.ticks import exact_ticks
    c = scenario.cosim
    if not c.adaptive and exact_ticks(c.output_interval_s) % exact_ticks(c.coupling_interval_s):
        raise ScenarioError(f"cosim.output_interval_s = {c.output_interval_s!r} s is not a whole multiple of "
                            f"cosim.coupling_interval_s = {c.coupling_interval_s!r} s (the main job samples its "
                            "results at communication points)")
