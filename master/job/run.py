"""The main job: run the robomould co-simulation of a scenario and write its results.

``run_scenario(scenario, out_dir)`` builds the two FMUs (if needed), couples RobotArm and
PowderDEM through fmpy with the scenario's scheme and interval, records the time series
through an HDF5 observer (flushed as it goes), checkpoints the FMU states, and finally turns
the powder's wall-contact map into relative wall thickness (``thickness.csv`` on the
240-point grid, ``ring.csv`` on the mid-section ring) and pictures.

Files in ``out_dir`` (see docs/master.md):
  results.h5     time series (names shared with ``robomould robot``), interface works and
                 their residual, the final wall-contact map with the mould mesh, a link to
                 the DEM stream, the scenario, versions and git revision as attributes
  powder.h5      the PowderDEM FMU's own stream (per-step wrench, wall-contact maps)
  checkpoint.rmstate  the FMU states and the master's state at the last checkpoint, with
                 the scenario (for ``--resume``): a state file (scenario/statefile.py),
                 data only, loaded without pickle
  thickness.csv, ring.csv, *.png, timing.json
With thermal.enabled (default) the heating cycle follows the DEM period (master/job/thermal.py,
docs/thermal.md): thickness_mm in the CSVs, results.h5 thermal/, its pictures, timing.json's
``thermal`` entry.
"""
from __future__ import annotations

import json
import os
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robomould.scenario.errors import UserError
from robomould.scenario.schema import Scenario

XYZ = ("x", "y", "z")
WXYZ = ("w", "x", "y", "z")
FMU_NAMES = ("RobotArm", "PowderDEM")

#: mould kinematics RobotArm -> PowderDEM (same names on both sides)
MOULD_SIGNALS = ([f"mould.position.{c}" for c in XYZ] + [f"mould.quaternion.{c}" for c in WXYZ]
                 + [f"mould.velocity.{c}" for c in XYZ] + [f"mould.angular_velocity.{c}" for c in XYZ]
                 + [f"mould.acceleration.{c}" for c in XYZ] + [f"mould.angular_acceleration.{c}" for c in XYZ])
#: wrench PowderDEM -> RobotArm (the step mean: the impulse the powder really gave)
WRENCH_SIGNALS = [f"wrench.force.{c}" for c in XYZ] + [f"wrench.torque.{c}" for c in XYZ]
TWIST_SIGNALS = [f"mould.velocity.{c}" for c in XYZ] + [f"mould.angular_velocity.{c}" for c in XYZ]

def series_layout() -> tuple[dict[str, list[str]], dict[str, str]]:
    """results.h5 dataset -> the variables it stacks, and dataset -> frame."""
    j = range(1, 7)
    layout = {
        "robot/q": [f"robot.joint.q{i}" for i in j],
        "robot/qd": [f"robot.joint.qd{i}" for i in j],
        "robot/qdd": [f"robot.joint.qdd{i}" for i in j],
        "robot/tau": [f"robot.joint.tau{i}" for i in j],
        "robot/q_ref": [f"robot.motion.reference.q{i}" for i in j],
        "mould/position": [f"robot.mould.position.{c}" for c in XYZ],
        "mould/quaternion": [f"robot.mould.quaternion.{c}" for c in WXYZ],
        "mould/twist": [f"robot.{s}" for s in TWIST_SIGNALS],
        "mould/acceleration": [f"robot.mould.acceleration.{c}" for c in XYZ]
                              + [f"robot.mould.angular_acceleration.{c}" for c in XYZ],
        "powder/wrench": [f"powder.{s}" for s in WRENCH_SIGNALS],
        "powder/wrench_end": [f"powder.wrench_end.force.{c}" for c in XYZ]
                             + [f"powder.wrench_end.torque.{c}" for c in XYZ],
        "powder/kinetic_energy": ["powder.kinetic_energy"],
        "powder/contacts": ["powder.contacts.particle_particle", "powder.contacts.particle_wall"],
        "powder/kinetic_energy_mean": ["powder.kinetic_energy_mean"],
        "powder/contacts_mean": ["powder.contacts_mean.particle_particle", "powder.contacts_mean.particle_wall"],
        "interface/work_robot": ["robot.interface_work"],
        "interface/work_powder": ["powder.interface_work"],
        "interface/energy_residual_step": ["master.energy_residual"],
        "master/interval": ["master.interval"],
    }
    frames = {k: "world" for k in ("mould/position", "mould/quaternion", "mould/twist", "mould/acceleration",
                                   "powder/wrench", "powder/wrench_end")}
    frames.update({k: "joint" for k in layout if k.startswith("robot/")})
    return layout, frames


# ------------------------------------------------------------------------------ FMUs
def ensure_fmus(fmu_dir: str | Path) -> dict[str, Path]:
    """RobotArm.fmu and PowderDEM.fmu in ``fmu_dir``, built when missing or built by another version."""
    import robomould.fmus as fmus
    from fmpy import read_model_description

    from robomould.fmus.build import build_fmu
    from robomould.scenario.provenance import robomould_version
    fmu_dir = Path(fmu_dir)
    # the adapters' variable lists live in the modelDescription: rebuild when they may have changed
    newest_source = max(p.stat().st_mtime for p in Path(fmus.__file__).parent.glob("*.py"))
    out = {}
    specs = {"RobotArm": "robomould.fmus.robot_arm:RobotArm", "PowderDEM": "robomould.fmus.powder_dem:PowderDEM"}
    for name, spec in specs.items():
        path = fmu_dir / f"{name}.fmu"
        stale = (not path.is_file() or path.stat().st_mtime < newest_source
                 or read_model_description(str(path)).version != robomould_version())
        if stale:
            path = build_fmu(spec, fmu_dir)
        out[name] = Path(path)
    return out


def powder_interpolation(scheme, robot: str = "robot", powder: str = "powder") -> str:
    """PowderDEM's wall interpolation that matches ``scheme``: "hermite" where the powder's
    inputs are the robot's end-of-step values (the end pose and twist are known: Gauss-Seidel
    robot first, iterative), "constant_acceleration" where they are extrapolated from the step
    start (Jacobi, Gauss-Seidel powder first)."""
    return "hermite" if scheme.inputs_at_step_end(powder, [robot]) else "constant_acceleration"


def build_system(sc: Scenario, fmus: dict[str, Path], powder_file: str | Path, *, one_way: bool = False):
    """The robomould System, its coupling scheme and interval (the scenario's, through
    ``scheme_from_scenario``): both FMUs with the scenario's parameters, all connections and
    the power bond.  ``one_way``: the robot ignores the wrench (for comparison studies)."""
    from robomould.fmus.params import start_values
    from robomould.master.cosim import System, scheme_from_scenario
    scheme, interval = scheme_from_scenario(sc.cosim, robot="robot", powder="powder")
    system = System()
    rp = start_values(sc, "RobotArm")
    pp = start_values(sc, "PowderDEM")
    pp["interpolation"] = powder_interpolation(scheme)
    pp["results.file"] = str(powder_file)
    # cumulative wall-contact maps about every second, the last one exactly at the end time
    end = sc.end_time_s()
    pp["results.map_interval"] = end / max(1, round(end / 1.0))
    system.add_fmu("robot", fmus["RobotArm"], parameters=rp)
    system.add_fmu("powder", fmus["PowderDEM"], parameters=pp)
    connect_robomould(system, one_way=one_way)
    return system, scheme, interval


def connect_robomould(system, robot: str = "robot", powder: str = "powder", *, one_way: bool = False) -> None:
    """Wire a RobotArm and a PowderDEM slave of ``system``: the mould's pose, twist and
    acceleration to the powder, the powder's step-mean wrench back to the robot (unless
    ``one_way``), and the power bond with both interface works (the energy residual)."""
    for s in MOULD_SIGNALS:
        system.connect(f"{robot}.{s}", f"{powder}.{s}")
    if not one_way:
        for s in WRENCH_SIGNALS:   # the step mean (the impulse the powder gave): extrapolated as such
            system.connect(f"{powder}.{s}", f"{robot}.{s}", mean=True)
    system.power_bond(flow_out=[f"{robot}.{s}" for s in TWIST_SIGNALS],
                      effort_in=[f"{robot}.{s}" for s in WRENCH_SIGNALS],
                      effort_out=[f"{powder}.{s}" for s in WRENCH_SIGNALS],
                      flow_in=[f"{powder}.{s}" for s in TWIST_SIGNALS],
                      work=(f"{robot}.interface_work", f"{powder}.interface_work"))


# ------------------------------------------------------------------------------ progress
class Progress:
    """One status line on stderr: simulated time, wall time, ETA (at most 2 updates a second).

    The ETA is the stepping rate's: wall time per simulated second measured from the first
    reported step on (initialisation, compile included, is not a rate of anything)."""

    def __init__(self, enabled: bool = True, stream=None):
        # None: the sys.stderr of the moment (a default argument would bind the stream of the import)
        self.enabled, self._stream = enabled, stream
        self.t_wall0 = time.perf_counter()
        self._last = 0.0
        self._first = None  # (simulated time, wall time) of the first call

    @property
    def stream(self):
        return sys.stderr if self._stream is None else self._stream

    def __call__(self, t: float, t_end: float) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if self._first is None:
            self._first = (t, now)
            return
        if now - self._last < 0.5 and t < t_end:
            return
        self._last = now
        wall = now - self.t_wall0
        t1, w1 = self._first
        rate = (now - w1) / (t - t1) if t > t1 else float("nan")  # wall s per simulated s
        eta = rate * (t_end - t)
        done = t / t_end if t_end > 0 else 1.0
        bar = "#" * int(30 * done) + "-" * (30 - int(30 * done))
        self.stream.write(f"\r[{bar}] sim {t:8.3f}/{t_end:.3f} s  wall {wall:7.1f} s  ETA {eta:7.1f} s")
        if t >= t_end:
            self.stream.write("\n")
        self.stream.flush()


# ------------------------------------------------------------------------------ the run
@dataclass
class RunSummary:
    out_dir: Path
    wall_s: float
    timing: dict
    steps: int


def run_scenario(scenario: Scenario, out_dir: str | Path, *, resume: bool = False, progress: bool = True,
                 fmu_dir: str | Path | None = None, one_way: bool = False, figures: bool = True) -> Path:
    """Run the co-simulation of ``scenario`` into ``out_dir``; returns ``out_dir``.

    ``figures`` False: no PNG pictures (a study's runs: drawing them took ~7 of a tiny run's 11 s);
    every data file is written as with them.

    ``resume``: continue a killed run from ``out_dir/checkpoint.rmstate`` (same scenario
    required) to the same result as an uninterrupted run.  A refused resume (no checkpoint,
    a corrupt one, another scenario or robomould version) changes nothing in ``out_dir``."""
    from robomould.dem.kernel_cache import start_warmup
    from robomould.master.cosim.observers import HDF5Writer
    from robomould.scenario.provenance import provenance_attrs
    start_warmup()  # (no-op with a warm cache) a cold one compiles on another core while the rest is set up

    from robomould.scenario.thermal import thermal_preflight
    thermal_preflight(scenario)  # heater zones against the mesh before minutes of DEM (the CLI's preflight does too)
    out = Path(out_dir)
    ckpt_path = out / CHECKPOINT_FILE
    resume_state = load_checkpoint(ckpt_path, scenario)["master"] if resume else None
    out.mkdir(parents=True, exist_ok=True)
    toml_path = out / "scenario.toml"
    if not (toml_path.is_file() and toml_path.read_text() == scenario.to_toml()):  # no needless rewrite
        toml_path.write_text(scenario.to_toml())
    fmus = ensure_fmus(fmu_dir or out / "fmus")
    system, scheme, interval = build_system(scenario, fmus, (out / "powder.h5").resolve(), one_way=one_way)
    layout, frames = series_layout()
    writer = HDF5Writer(out / "results.h5", layout, interval=scenario.cosim.output_interval_s, frames=frames,
                        scenario_toml=scenario.to_toml())
    ckpt = Checkpointer(ckpt_path, scenario, writer)
    end = scenario.end_time_s()
    if progress:
        print("initialising: instantiating the FMUs, filling and settling the bed ...", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    result = system.run(scheme, interval, end, observers=[writer],
                        progress=Progress(progress), checkpoint=ckpt, checkpoint_interval=
                        scenario.cosim.checkpoint_interval_s, resume_state=resume_state)
    wall = time.perf_counter() - t0
    timing = time_breakdown(result, wall)
    (out / "timing.json").write_text(json.dumps(timing, indent=2))
    finish_results(scenario, out, figures=figures)
    if progress:
        print(format_timing(timing), file=sys.stderr)
    return out


#: the checkpoint's file name in a run folder (a state file, scenario/statefile.py)
CHECKPOINT_FILE = "checkpoint.rmstate"
#: what older versions wrote (a pickle): never loaded, only named in the refusal
_OLD_CHECKPOINT = "checkpoint.pkl"


class Checkpointer:
    """Writes the master's checkpoint (FMU states + master state, with the scenario) as a
    state file, atomically (temporary file, then rename) after flushing the results."""

    def __init__(self, path: Path, scenario: Scenario, writer):
        self.path, self.scenario, self.writer = path, scenario, writer
        self._meta = checkpoint_meta(scenario)

    def __call__(self, master_state: dict) -> None:
        from robomould.scenario import statefile
        self.writer.flush()
        data = statefile.dumps({"master": master_state}, kind="checkpoint", meta=self._meta)
        tmp = self.path.with_suffix(".tmp")
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)


def checkpoint_meta(scenario: Scenario) -> dict:
    """What a checkpoint belongs to: the scenario (TOML) and the robomould version."""
    from robomould.scenario.provenance import robomould_version
    return {"scenario_toml": scenario.to_toml(), "robomould_version": robomould_version()}


def load_checkpoint(path: Path, scenario: Scenario) -> dict:
    """The checkpoint at ``path`` as data, checked before anything is written: it must be a
    state file of this format version with a matching checksum, of ``scenario`` (else the
    first differing key is named) and of this robomould version, and hold a master state
    whose FMU states are this version's RobotArm and PowderDEM states."""
    from robomould.scenario import statefile
    from robomould.scenario.provenance import robomould_version
    where = f"--resume: checkpoint {str(path)!r}"
    if not path.is_file():
        if (path.parent / _OLD_CHECKPOINT).is_file():
            raise UserError(f"--resume: {str(path.parent)!r} holds {_OLD_CHECKPOINT}, a checkpoint of an older "
                            f"robomould stored as a pickle, which is never loaded (it could run code); run "
                            "without --resume to start afresh")
        raise UserError(f"--resume: no checkpoint in {str(path.parent)!r} (expected {path.name}); run without "
                        "--resume to start afresh")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise UserError(f"{where}: cannot be read ({e.strerror or e})") from None
    meta, tree = statefile.loads(data, kind="checkpoint", what=where)
    theirs = meta.get("scenario_toml")
    if not isinstance(theirs, str):
        raise statefile.StateFileError(f"{where}: holds no scenario")
    mine = scenario.to_toml()
    if theirs != mine:
        try:
            key = statefile.first_difference(tomllib.loads(mine), tomllib.loads(theirs))
        except tomllib.TOMLDecodeError:
            key = None
        raise UserError(f"--resume: the scenario differs from the checkpoint's in {str(path.parent)!r}"
                        + (f": first differing key {key}" if key else "")
                        + "; resume with the scenario.toml of that folder, or run without --resume")
    if meta.get("robomould_version") != robomould_version():
        raise UserError(f"{where}: written by robomould {str(meta.get('robomould_version'))[:40]}, this is "
                        f"{robomould_version()}; resume with that version, or run without --resume")
    master = tree.get("master") if isinstance(tree, dict) else None
    slaves = master.get("slaves") if isinstance(master, dict) else None
    if not isinstance(slaves, dict) or not isinstance(master.get("tick"), int):
        raise statefile.StateFileError(f"{where}: holds no master state")
    models = {"robot": "RobotArm", "powder": "PowderDEM"}
    if set(slaves) != set(models):
        raise statefile.StateFileError(f"{where}: holds states of {sorted(slaves)}, expected {sorted(models)}")
    for name, model in models.items():
        fmu_meta, _ = statefile.loads(slaves[name], kind="fmu-state", what=f"{where}: {name}'s FMU state")
        if fmu_meta.get("model") != model or fmu_meta.get("version") != robomould_version():
            raise statefile.StateFileError(
                f"{where}: {name}'s FMU state is of {str(fmu_meta.get('model'))[:40]} "
                f"{str(fmu_meta.get('version'))[:40]}, expected {model} {robomould_version()}")
    if master["tick"] >= scenario_end_ticks(scenario):
        raise UserError(f"{where}: is at the end time already; nothing to resume")
    return tree


def scenario_end_ticks(scenario: Scenario) -> int:
    from robomould.scenario.ticks import to_ticks
    return to_ticks(scenario.end_time_s(), "end time")


def time_breakdown(result, wall_s: float) -> dict:
    """Where the run's time went, each cost booked where it is spent [s of wall time].

    Initialisation ``init_s`` (FMU instantiation and initialisation) = ``compile_s`` (waiting for
    the DEM kernels to compile, ``compile_dem_wait_s``, and compiling the robot's, ``compile_robot_s``:
    both 0 with a warm cache) + ``fill_s`` + ``settle_s`` + ``init_other_s``.
    The stepping loop ``loop_s`` = the models' own stepping -- ``robot_s`` (the robot FMU's
    model_step), ``dem_s`` (the DEM sub-steps inside the powder FMU's step) -- plus
    ``dem_threads_mean``: the DEM kernels' mean numba thread count.  ``powder_step_fixed_s`` (the rest
    of the powder FMU's own step: wall trajectory, outputs,
    results rows), ``fmi_layer_s`` (pythonfmu and the FMU base around every model step: the time the
    master measures around fmi2DoStep minus the model's own) and ``master_s`` (get/set, coupling,
    observers, checkpoints).  ``overhead_fraction`` = (loop - robot_s - dem_s) / loop: everything
    outside the models' own stepping.  ``setup_finish_s``: results file at the start, final flush
    and FMU termination at the end."""
    st = result.stats
    measured = st.slave_time_s                     # around fmi2DoStep, by the master
    timing = getattr(st, "slave_timing", {}) or {}  # inside the FMUs, by the FMUs
    rt, pt = timing.get("robot", {}), timing.get("powder", {})
    robot_fmu, powder_fmu = measured.get("robot", 0.0), measured.get("powder", 0.0)
    robot = rt.get("model_step_s", robot_fmu)
    powder_model = pt.get("model_step_s", powder_fmu)
    dem = pt.get("dem_substeps_s", powder_model)
    init = st.init_s
    loop = st.loop_s or max(wall_s - init, 1e-12)
    compile_dem, fill, settle = pt.get("compile_s", 0.0), pt.get("fill_s", 0.0), pt.get("settle_s", 0.0)
    compile_robot = rt.get("compile_s", 0.0)
    compile_s = compile_dem + compile_robot
    fmi_layer = max(robot_fmu - robot, 0.0) + max(powder_fmu - powder_model, 0.0)
    return {"wall_s": wall_s, "init_s": init, "compile_s": compile_s, "compile_dem_wait_s": compile_dem,
            "compile_robot_s": compile_robot, "fill_s": fill, "settle_s": settle,
            "init_other_s": max(init - compile_s - fill - settle, 0.0), "loop_s": loop,
            "setup_finish_s": max(wall_s - init - loop, 0.0),
            "robot_s": robot, "dem_s": dem, "powder_step_fixed_s": max(powder_model - dem, 0.0),
            "fmi_layer_s": fmi_layer, "master_s": max(loop - robot_fmu - powder_fmu, 0.0),
            "fmi_master_overhead_s": max(loop - robot - dem, 0.0),
            "overhead_fraction": max(loop - robot - dem, 0.0) / max(loop, 1e-12), "steps": st.steps,
            "powder_step_fixed_us_per_step": 1e6 * max(powder_model - dem, 0.0) / max(st.steps, 1),
            "dem_threads_mean": pt.get("dem_threads_mean", 0.0)}


def format_timing(t: dict) -> str:
    w = t["wall_s"] or 1.0
    split = (f" = DEM wait {t['compile_dem_wait_s']:.1f} + robot {t['compile_robot_s']:.1f}"
             if t.get("compile_robot_s", 0.0) > 0.05 else "")
    return (f"time: {t['wall_s']:.1f} s wall: initialisation {t['init_s']:.1f} s (compile {t['compile_s']:.1f} s{split}, "
            f"fill {t['fill_s']:.1f} s, settle {t['settle_s']:.1f} s, other {t['init_other_s']:.1f} s), "
            f"then {t['steps']} steps -- robot {t['robot_s']:.1f} s ({100 * t['robot_s'] / w:.0f} %), "
            f"DEM {t['dem_s']:.1f} s ({100 * t['dem_s'] / w:.0f} %, {_threads(t.get('dem_threads_mean', 0.0))}), outside the models' stepping "
            f"{t['fmi_master_overhead_s']:.1f} s ({100 * t['overhead_fraction']:.1f} % of the stepping: powder FMU "
            f"fixed {t['powder_step_fixed_s']:.1f} s, FMI layer {t['fmi_layer_s']:.1f} s, master "
            f"{t['master_s']:.1f} s); results file set-up and finish {t.get('setup_finish_s', 0.0):.2f} s")


def _threads(mean: float) -> str:
    """'1 thread', '2 threads', '1.5 threads' (the mean over the run's sub-steps)."""
    return f"{mean:.2g} thread" + ("" if mean == 1.0 else "s")


# ------------------------------------------------------------------------------ post-processing
def finish_results(sc: Scenario, out: Path, figures: bool = True) -> None:
    """Wall-contact map into results.h5, thickness tables and (``figures``) pictures."""
    import h5py

    from robomould.master.analysis.thickness import write_points_csv
    from robomould.scenario.h5series import write_const
    from robomould.scenario.thickness import thickness_tables
    with h5py.File(out / "powder.h5", "r") as p:
        verts = p["mesh/vertices"][()]
        faces = p["mesh/faces"][()]
        area = p["mesh/face_area"][()]
        if p["wall_contact/time"].shape[0] == 0:
            raise UserError("the run recorded no wall-contact map (end time shorter than the map interval?)")
        imp = p["wall_contact/face_impulse"][-1]
        ctime = p["wall_contact/face_contact_time"][-1]
        duration = float(p["wall_contact/time"][-1])  # the maps accumulate from the start time, 0
    with h5py.File(out / "results.h5", "r+") as f:
        if "wall_contact" in f:
            del f["wall_contact"]
        g = f.create_group("wall_contact")
        for name, data, unit, shape, frame, doc in (
                ("vertices", verts, "m", "(nv, 3)", "M", "mould mesh vertices"),
                ("faces", faces, "-", "(nf, 3)", "-", "vertex indices per face (normals into the powder)"),
                ("face_area", area, "m^2", "(nf,)", "-", "face areas"),
                ("face_impulse", imp, "N s", "(nf,)", "M (mesh faces)", "compressive normal impulse per face"),
                ("face_contact_time", ctime, "s", "(nf,)", "M (mesh faces)", "compressive contact time per face")):
            write_const(g, name, data, unit, shape, frame, doc)
        if "powder_stream" not in f:
            f["powder_stream"] = h5py.ExternalLink("powder.h5", "/")
    from robomould.master.job import thermal
    cycle = thermal.thermal_outputs(sc, out, (verts, faces), ctime, duration)  # None with thermal.enabled off
    if cycle is not None:
        print(thermal.summary_line(cycle), file=sys.stderr)
    if sc.mould.geometry != "liner":
        if cycle is not None and figures:
            thermal.thermal_pictures(sc, out, cycle, (verts, faces), None, None)
        return  # the measurement grid is defined on the liner's cylinder
    try:
        tables = thickness_tables((verts, faces), face_impulse=imp, face_contact_time=ctime,
                                  radius_m=sc.mould.liner_radius_m, length_m=sc.mould.liner_length_m)
    except UserError as e:  # e.g. a short run whose bed never reached the measured zone
        print(f"robomould run: warning: no thickness tables: {e}", file=sys.stderr)
        tables = None
    else:
        mm = thermal.mm_columns(cycle, (verts, faces), tables, sc.mould.liner_radius_m)
        write_points_csv(out / "thickness.csv", *tables["grid"], extra=mm["grid"])
        write_points_csv(out / "ring.csv", *tables["ring"], extra=mm["ring"])
    if not figures:
        return
    make_pictures(sc, out, tables)
    if cycle is not None:
        grid, grid_mm = (tables["grid"][0], mm["grid"]["thickness_mm"]) if tables else (None, None)
        thermal.thermal_pictures(sc, out, cycle, (verts, faces), grid, grid_mm)


def make_pictures(sc: Scenario, out: Path, tables) -> None:
    import h5py
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robomould.master.analysis import plots
    from robomould.master.analysis.thickness import circumference_profile
    if tables is not None:
        gp, gv = tables["grid"]
        rp, rv = tables["ring"]
        plots.heatmap_grid_figure([(f"rocking angle {sc.motion.rocking_angle_deg:g} deg", gp, gv)],
                                  out / "thickness_heatmap.png", suptitle="relative wall thickness (unwrapped)")
        ang, prof = circumference_profile(rp, rv)
        plots.profiles_figure([(ang, prof, "simulation")], out / "ring_profile.png",
                              title="mid-section ring: relative wall thickness")
    from robomould.scenario.build import make_model
    tau_max = make_model(sc, warn=False).tau_max  # the limits only (the run already warned about the payload)
    with h5py.File(out / "results.h5", "r") as f:
        t = f["time"][()]
        tau = f["robot/tau"][()]
        wr, wp = f["interface/work_robot"][()], f["interface/work_powder"][()]
        tw, wrench = f["mould/twist"][()], f["powder/wrench"][()]
    fig, axes = plt.subplots(3, 2, figsize=(10, 8), sharex=True)
    for i, ax in enumerate(axes.flat):
        ax.plot(t, tau[:, i], lw=0.8)
        for s in (-1, 1):
            ax.axhline(s * tau_max[i], color="r", ls="--", lw=0.8)
        ax.set_title(f"J{i + 1}: |tau| max {np.abs(tau[:, i]).max():.0f} of {tau_max[i]:.0f} N m", fontsize=9)
        ax.set_ylabel("N m")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.tight_layout()
    plots.save(fig, out / "joint_torques.png")
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    power = np.einsum("ij,ij->i", wrench, tw)
    a1.plot(t, power, lw=0.8)
    a1.set_ylabel("F.v + T.w into robot [W]")
    a1.set_title("interface power")
    a2.plot(t, wr + wp, lw=0.8)
    a2.set_ylabel("energy residual [J]")
    a2.set_xlabel("time [s]")
    a2.set_title("interface energy residual: work into robot + work into powder")
    fig.tight_layout()
    plots.save(fig, out / "interface_energy.png")
