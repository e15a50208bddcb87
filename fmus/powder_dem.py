"""PowderDEM: the DEM powder in the moving mould as an FMI 2.0 co-simulation slave (thin adapter).

The physics is dem.simulate.DemSim (built from the scenario by scenario.build.make_dem, bed
set up by DemSim.place_walls and DemSim.fill_and_settle); this module only maps FMI variables
to it, moves the mould wall between communication points, sums the interface work and
streams the results file (scenario.h5series.ResultsFile).

Inputs (world axes, docs/conventions.md): ``mould.position.{x,y,z}`` [m],
``mould.quaternion.{w,x,y,z}`` (scalar first), ``mould.velocity.*`` [m/s],
``mould.angular_velocity.*`` [rad/s], ``mould.acceleration.*`` [m/s2],
``mould.angular_acceleration.*`` [rad/s2].

Wall motion over a step [t, t+h] (parameter ``interpolation``), evaluated at every DEM
sub-step so no jump ever reaches the particles:

- ``constant_acceleration`` (Jacobi: inputs are the start-of-step state): p(s) = p + v s +
  a s^2/2, omega(s) = omega + alpha s (dem.motion.WallTrajectory.constant_acceleration).
  The previous step ended where ITS extrapolation ended, which differs from this step's
  start input by the master's extrapolation error; that offset (outputs
  ``interpolation.position_offset`` / ``angle_offset``) is not jumped over but blended out:
  the wall follows the cubic Hermite from its own current pose and twist to the end pose and
  twist of the constant-acceleration trajectory (a cubic reproduces the quadratic exactly,
  so with no offset both are the same path).
- ``hermite`` (Gauss-Seidel, robot first: inputs are the end-of-step state): cubic Hermite
  from the wall's current pose/twist (the previous inputs) to the inputs.

At initialisation the wall is put at the input pose, the bed is filled in that pose and
settled (walls at rest, at least ``powder.settle_time``, until the kinetic energy criterion
of DemSim.settle), the clock is set to the start time and the wall-contact map zeroed.

Outputs: ``wrench.force.*`` / ``wrench.torque.*`` the wrench on the mould (F, T about M's
origin, world axes) averaged over the sub-steps of the last step (connect this one),
``wrench_end.*`` its value at the step's end, ``kinetic_energy`` and ``contacts.*`` at the step's
end, ``kinetic_energy_mean`` and ``contacts_mean.*`` their means over the step's sub-steps,
``interface_work`` = -int (F.v + T.omega) dt the work into the powder through the mould, the
sub-step sum of the wall wrench times the wall twist at each sub-step's force time
(DemSim.wall_work), and ``ring.contact_<deg>`` the relative wall contact
(scenario.thickness: compressive normal impulse per m^2, kernel average, normalised by the
ring mean; 0 before any contact) at the 36 mid-section ring points.

Results file (``results.file``, HDF5): per accepted step ``steps/*`` (written in blocks of
STEP_BLOCK rows); the cumulative per-face wall-contact map every ``results.map_interval``
(``wall_contact/*``, with ``mesh/*``); particle snapshots every
``results.snapshot_interval`` (0 = none).  Flushed with every snapshot, at least every FLUSH_S
seconds of wall time, at every FMU state taken (a checkpoint's row counts are on disk) and at
terminate.  The row counts are part of the FMU state: a
restored state truncates the file to its rows, so a rolled-back step is written once.
"""
from __future__ import annotations

import dataclasses
import math
import os
import warnings
from pathlib import Path

import numpy as np

from robomould.dem.motion import WallTrajectory, rotation_angle  # (per step: not imported inside it)
from robomould.dem.state import DemState
from robomould.fmus.base import RobomouldSlave, StepRefused
from robomould.fmus.params import declare_params, scenario_from_values, translate_error

__all__ = ["PowderDEM", "INTERPOLATIONS", "ring_names", "make_powder_sim"]

INTERPOLATIONS = ("constant_acceleration", "hermite")
FLUSH_S = 1.0  # longest wall time between flushes of the results file
STEP_BLOCK = 256  # per-step rows written to the results file in blocks of at most this many
XYZ = ("x", "y", "z")
WXYZ = ("w", "x", "y", "z")
QUAT_TOL = 1e-3  # |q| may differ from 1 by this much (host interpolation); renormalised


def ring_names() -> list[str]:
    from robomould.scenario.thickness import ring_points
    return [f"ring.contact_{int(round(a)):03d}" for a in ring_points().angle_deg]


def make_powder_sim(scenario, pose):
    """DemSim of the scenario's powder and mould (scenario.build.make_dem) with the wall at
    ``pose`` = (p, q), filled (powder.mass_kg, powder.seed) and settled there (walls at rest, at
    least cosim.settle_time_s, then until DemSim.settle's kinetic-energy criterion, at most 10 s
    more: DemSim.fill_and_settle); clock and contact maps not yet reset.  ``powder.threads = "auto"``
    gives it a dem.threads.ThreadTuner over 1 .. scenario.build.dem_threads threads; a number is
    the caller's to set (PowderDEM does, in the thread that steps it)."""
    from robomould.scenario.build import dem_threads, make_dem
    p, q = pose
    sim = make_dem(scenario)
    if scenario.powder.threads == "auto":  # measured: the faster count on this machine now (dem/threads.py)
        from robomould.dem.threads import ThreadTuner
        sim.thread_tuner = ThreadTuner(dem_threads(scenario))
    sim.place_walls(p, q)
    sim.fill_and_settle(scenario.powder.mass_kg, scenario.powder.seed, min_time=float(scenario.cosim.settle_time_s))
    return sim


class PowderDEM(RobomouldSlave):
    """DEM powder in the moving mould (robomould): mould pose, twist, acceleration in; wrench on the
    mould, kinetic energy, contacts, interface work and the mid-section wall contact out."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        declare_params(self, "PowderDEM")
        self.string("interpolation", causality="parameter", start="constant_acceleration",
                    description="Wall motion between communication points: 'constant_acceleration' from the "
                                "start-of-step inputs (Jacobi) or 'hermite' between the previous and the new "
                                "inputs (Gauss-Seidel, robot first)")
        self.string("results.file", causality="parameter", start="",
                    description="HDF5 file the FMU streams its results to (empty = none); relative paths are "
                                "relative to the host's working directory")
        self.real("results.map_interval", causality="parameter", unit="s", start=0.1, lo=0.0, hi=1e6,
                  description="Simulated time between per-face wall-contact maps in the results file "
                              "(0 = every step)")
        self.real("results.snapshot_interval", causality="parameter", unit="s", start=0.0, lo=0.0, hi=1e6,
                  description="Simulated time between particle snapshots in the results file (0 = none)")
        from robomould.scenario.thickness import DEFAULT_KERNEL_RADIUS_M
        self.real("ring.kernel_radius", causality="parameter", unit="m", start=DEFAULT_KERNEL_RADIUS_M,
                  lo=1e-4, hi=1.0, description="Kernel radius of the wall-contact average at the ring points")

        lim = dict(lo=-1e4, hi=1e4)
        self.vector("mould.position", causality="input", unit="m", description="position of M's origin, world",
                    **lim)
        self.vector("mould.quaternion", WXYZ, causality="input", unit="1", start=(1.0, 0.0, 0.0, 0.0),
                    description="orientation of M (w,x,y,z), scalar first, v_W = R(q) v_M", lo=-1.001, hi=1.001)
        self.vector("mould.velocity", causality="input", unit="m/s", description="velocity of M's origin, world",
                    **lim)
        self.vector("mould.angular_velocity", causality="input", unit="rad/s",
                    description="angular velocity of M, world axes", **lim)
        self.vector("mould.acceleration", causality="input", unit="m/s2",
                    description="acceleration of M's origin, world (used by constant_acceleration)",
                    lo=-1e6, hi=1e6)
        self.vector("mould.angular_acceleration", causality="input", unit="rad/s2",
                    description="angular acceleration of M, world (used by constant_acceleration)",
                    lo=-1e6, hi=1e6)

        self.vector("wrench.force", causality="output", unit="N",
                    description="force of the powder on the mould, mean over the last step, world")
        self.vector("wrench.torque", causality="output", unit="N.m",
                    description="torque of the powder on the mould about M's origin, mean over the last step, world")
        self.vector("wrench_end.force", causality="output", unit="N",
                    description="force of the powder on the mould at the end of the last step, world")
        self.vector("wrench_end.torque", causality="output", unit="N.m",
                    description="torque about M's origin at the end of the last step, world")
        self.real("kinetic_energy", causality="output", unit="J",
                  description="translational + rotational kinetic energy of the particles")
        self.integer("contacts.particle_particle", causality="output",
                     description="number of particle-particle contacts at the end of the last step")
        self.integer("contacts.particle_wall", causality="output",
                     description="number of particle-wall contacts at the end of the last step")
        self.real("kinetic_energy_mean", causality="output", unit="J",
                  description="kinetic energy averaged over the sub-steps of the last step (synchronised velocities)")
        self.real("contacts_mean.particle_particle", causality="output", unit="1",
                  description="particle-particle contacts averaged over the sub-steps of the last step")
        self.real("contacts_mean.particle_wall", causality="output", unit="1",
                  description="particle-wall contacts averaged over the sub-steps of the last step")
        self.integer("particles", causality="output", description="number of particles")
        self.real("interface_work", causality="output", unit="J",
                  description="work flowing into the powder through the mould, -int (F.v + T.w) dt")
        self.real("interpolation.position_offset", causality="output", unit="m",
                  description="distance between the wall's own position and the start-of-step input position "
                              "(blended out over the step; 0 with hermite)")
        self.real("interpolation.angle_offset", causality="output", unit="rad",
                  description="rotation between the wall's own orientation and the start-of-step input")
        for key, what in (("compile", "waiting for the DEM kernels to compile (0 when cached)"),
                          ("fill", "placing the bed"), ("settle", "settling the bed"),
                          ("dem_substeps", "the DEM sub-steps of every step (kick, force passes, list rebuilds): "
                                           "the rest of timing.model_step_s is the step's fixed cost")):
            self.real(f"timing.{key}_s", causality="local", unit="s", description=f"wall time spent {what}")
        self.real("timing.dem_threads_mean", causality="local", unit="1",
                  description="numba threads of the DEM kernels, mean over the particle sub-steps (with "
                              "powder.threads = auto the measured faster count: dem/threads.py)")
        # the sim's own counters, read when asked (by the master at the end of a run), not copied every step
        for name, read in (("timing.dem_substeps_s", lambda sim: float(sim.wall_time_s["substeps"])),
                           ("timing.dem_threads_mean", lambda sim: float(sim.mean_threads()))):
            vr = next(vr for vr, v in self.vars.items() if v.name == name)
            self.vars[vr].getter = (lambda read=read: 0.0 if self.sim is None else read(self.sim))
        self._ring = ring_names()
        for n, a in zip(self._ring, range(0, 360, 10)):
            self.real(n, causality="output", unit="1",
                      description=f"relative wall contact at the mid-section ring point angle {a} deg, axial 0 m "
                                  "(normal impulse per m^2 / ring mean; 0 before any contact)")
            vr = next(vr for vr, v in self.vars.items() if v.name == n)
            self.vars[vr].getter = (lambda n=n: self._ring_value(n))
        self.sim = None
        self._threads = None  # a fixed powder.threads resolved (scenario.build.dem_threads), set up once
        self._out = None  # the results file (scenario.h5series.ResultsFile), opened at the first record
        self._tables: dict = {}

    # ------------------------------------------------------------------ inputs
    #: the inputs in the order _inputs returns them: p (3), q (4), v, omega, a, alpha (3 each)
    _INPUTS = tuple(f"mould.{name}.{c}" for name, comps in (
        ("position", XYZ), ("quaternion", WXYZ), ("velocity", XYZ), ("angular_velocity", XYZ),
        ("acceleration", XYZ), ("angular_acceleration", XYZ)) for c in comps)

    def _inputs(self):
        """(p, q, v, omega, a, alpha) of the inputs (views of one array: one read per step); q
        renormalised where its norm is off by more than 1e-9, refused beyond QUAT_TOL."""
        val = self._val
        u = np.array([val[n] for n in self._INPUTS], dtype=float)
        q = u[3:7]
        w, x, y, z = u[3:7].tolist()
        if abs(w * w + x * x + y * y + z * z - 1.0) > 1e-12:  # (else |q| = 1 within 1e-12: nothing to do)
            nq = float(np.linalg.norm(q))
            if abs(nq - 1.0) > QUAT_TOL:
                raise StepRefused(f"input mould.quaternion = {q.tolist()} has norm {nq:.6g}; a unit quaternion "
                                  f"(w,x,y,z) is required (norm within {QUAT_TOL} of 1)")
            if abs(nq - 1.0) > 1e-9:  # (below, WallTrajectory's own normalisation is all it takes)
                q = q / nq
        return u[0:3], q, u[7:10], u[10:13], u[13:16], u[16:19]

    # ------------------------------------------------------------------ setup
    def model_setup(self, t0):
        values = {p: self[p] for p in self.meta}
        try:
            self.scenario = scenario_from_values(values, "PowderDEM")
        except Exception as e:
            raise ValueError(translate_error(str(e), "PowderDEM")) from None
        if self["interpolation"] not in INTERPOLATIONS:
            raise ValueError(f"parameter interpolation = {self['interpolation']!r}: allowed "
                             + " or ".join(repr(i) for i in INTERPOLATIONS))
        self._threads = None
        self._use_threads()  # filling and settling run the same kernels (auto: the sim's tuner takes over)
        path = self["results.file"]
        if path:
            d = Path(path).resolve().parent
            if not d.is_dir() or not os.access(d, os.W_OK):
                raise ValueError(f"parameter results.file = {path!r}: directory {str(d)!r} does not exist or is "
                                 "not writable")
        try:
            p, q, v, w, _, _ = self._inputs()
        except StepRefused as e:
            raise ValueError(f"initial inputs: {e}") from None
        self.sim = make_powder_sim(self.scenario, (p, q))
        if self.sim.thread_tuner is None:  # each advance sets it where it runs (a host may step FMUs from worker threads)
            self.sim.threads = self._threads
        st = self.sim.state
        self.sim.time = float(t0)
        self.sim.reset_face_maps()
        # the wall's own state (pose + twist) = the initial inputs (the pose is where it settled)
        self.sim.place_walls(p, q, v, w)
        self._wall = np.concatenate([p, q, v, w])
        self._t0 = float(t0)
        self._pos = {"steps": 0, "maps": 0, "snaps": 0}
        self._ring_cache = (-1, None)
        self._ring_op = None
        from robomould.scenario.build import mould_mesh
        self._mesh = mould_mesh(self.scenario)
        self._write_outputs()
        self._write_timing()
        self["interface_work"] = 0.0
        self._weight = float(self.sim.state.mass.sum() * np.linalg.norm(self.sim.params.gravity))
        self.log(f"{self.instance_name}: {st.n} particles, {self._weight / 9.81:.6g} kg, DEM step "
                 f"{self.sim.dt:.4g} s, {self.sim.n_faces} wall faces, settled in {self.sim.settled_time_s:.3g} s, "
                 f"interpolation {self['interpolation']}")

    def _write_timing(self):
        wt = self.sim.wall_time_s
        for key, name in (("compile", "compile"), ("fill", "fill"), ("settle", "settle")):
            self[f"timing.{name}_s"] = float(wt[key])

    _WRENCH = tuple(f"{name}.{c}" for name in ("wrench.force", "wrench.torque", "wrench_end.force",
                                                "wrench_end.torque") for c in XYZ)

    def _write_outputs(self, wm=None, we=None, ke=None):
        """The output variables from the sim (``wm``, ``we``, ``ke``: its wrench_mean, wrench_end and
        kinetic_energy where the caller has them already)."""
        sim, val = self.sim, self._val
        wm = sim.wrench_mean if wm is None else wm
        we = sim.wrench_end if we is None else we
        val.update(zip(self._WRENCH, wm.tolist() + we.tolist()))
        val["kinetic_energy"] = float(sim.kinetic_energy if ke is None else ke)  # (read back by _record)
        val["contacts.particle_particle"] = int(sim.n_contacts[0])
        val["contacts.particle_wall"] = int(sim.n_contacts[1])
        val["kinetic_energy_mean"] = float(sim.kinetic_energy_mean)
        val["contacts_mean.particle_particle"] = float(sim.n_contacts_mean[0])
        val["contacts_mean.particle_wall"] = float(sim.n_contacts_mean[1])
        val["particles"] = int(sim.state.n)

    # ------------------------------------------------------------------ step
    def trajectory(self, t, h, inputs):
        """The wall's WallTrajectory over [t, t+h] for these inputs (see module doc)."""
        # (the inputs were range- and NaN-checked by the base and q by _inputs, the wall's own state
        # comes from such inputs: the trajectories skip their argument checks)
        p, q, v, w, a, al = inputs
        wall = self._wall
        wp, wq, wv, ww = wall[:3], wall[3:7], wall[7:10], wall[10:13]
        val = self._val
        if val["interpolation"] == "hermite":
            val["interpolation.position_offset"] = 0.0
            val["interpolation.angle_offset"] = 0.0
            return WallTrajectory.hermite(t, h, wp, wq, wv, ww, p, q, v, w, checked=False)
        ca = WallTrajectory.constant_acceleration(t, h, p, q, v, w, a, al, checked=False)
        d = wp - p
        val["interpolation.position_offset"] = math.sqrt(d.dot(d))  # (np.linalg.norm's formula)
        val["interpolation.angle_offset"] = float(rotation_angle(q, wq))
        if (wall[:3] == p).all() and (wall[3:7] == q).all() and (wall[7:10] == v).all() and (wall[10:13] == w).all():
            return ca
        r = ca.row_at(t + h)
        return WallTrajectory.hermite(t, h, wp, wq, wv, ww, r[:3], r[3:7], r[7:10], r[10:13], checked=False)

    def _use_threads(self):
        # numba's thread count is per calling thread: set it where the kernels run (a host may
        # step FMUs from worker threads): here for the fill and settle of model_setup, then by
        # every DemSim.advance (sim.threads, or with "auto" the sim's ThreadTuner)
        if self.sim is not None and self.sim.thread_tuner is not None:
            return
        import numba
        if self._threads is None:
            from robomould.scenario.build import dem_threads
            self._threads = dem_threads(self.scenario)
        if numba.get_num_threads() != self._threads:
            numba.set_num_threads(self._threads)

    def model_step(self, t, h):
        sim = self.sim
        inputs = self._inputs()
        traj = self.trajectory(t, h, inputs)
        sim.time = float(t)  # the master's tick time, never accumulated here
        sim.advance(h, traj)
        wm, we, ke = sim.step_outputs()
        # a non-finite force reaches the velocities at the step's last half kick, and the positions
        # move only by finite velocities: the wrench and the kinetic energy at the end tell (a sum
        # is finite only if every term is)
        if not (math.isfinite(wm.sum()) and math.isfinite(ke)):
            raise FloatingPointError(f"DEM state not finite after the step (wrench {wm.tolist()}, kinetic energy "
                                     f"{ke!r} J); time step {sim.dt:.3g} s too large for the contact stiffness or "
                                     "the wall motion?")
        self._write_outputs(wm, we, ke)
        val = self._val
        val["interface_work"] -= sim.wall_work
        if val["interpolation"] == "hermite":  # the path ends on the inputs: keep them exactly
            self._wall = np.concatenate(inputs[:4])
        else:
            wall = traj.row_at(t + h)
            q = wall[3:7]
            q /= math.sqrt(q.dot(q))  # (np.linalg.norm's own formula, without its ~5 us of checks)
            self._wall = wall
        sim.time = float(t + h)
        self._record(t + h, wm, we)

    # ------------------------------------------------------------------ ring output
    def _ring_value(self, name):
        if self.sim is None:
            return 0.0
        step = self.sim.state.step
        if self._ring_cache[0] != step:
            self._ring_cache = (step, self._ring_values())
        return float(self._ring_cache[1][self._ring.index(name)])

    def _ring_values(self) -> np.ndarray:
        """scenario.thickness's relative thickness of the face impulse at the ring points, through
        its KernelMap (built once: the map is linear in the face values, so a read costs one
        sparse product)."""
        imp = self.sim.state.face_impulse
        if not np.any(imp > 0):
            return np.zeros(len(self._ring))
        try:
            if getattr(self, "_ring_op", None) is None:
                self._ring_op = self._ring_map()
            h = self._ring_op.apply(imp, "face_impulse")
            return h / float(np.mean(h))
        except Exception as e:  # a getter must not raise: report and give NaN
            self.log(f"{self.instance_name}: ring wall contact: {e}", status=_status("warning"))
            return np.full(len(self._ring), np.nan)

    def _ring_map(self):
        from robomould.scenario.thickness import KernelMap, ring_points
        pos = ring_points().wall_positions(self.scenario.mould.liner_radius_m)
        with warnings.catch_warnings(record=True) as caught:  # a coarse mesh: say so once, in the log
            warnings.simplefilter("always")
            op = KernelMap((self._mesh.vertices, self._mesh.faces), pos, float(self["ring.kernel_radius"]))
        for w in caught:
            self.log(f"{self.instance_name}: ring wall contact: {w.message}", status=_status("warning"))
        return op

    # ------------------------------------------------------------------ results file
    def _due(self, t_end, interval, rows):
        if interval <= 0:
            return True
        return t_end - self._t0 >= (rows + 1) * interval * (1.0 - 1e-9)

    def _record(self, t_end, wm, we):
        """Count (the counts are state: they schedule the maps and snapshots) and write the rows of
        the step that ended at t_end (``wm``, ``we``: the sim's wrench_mean and wrench_end)."""
        if self._out is None and self["results.file"]:
            self._open_file()
        sim, st, pos = self.sim, self.sim.state, self._pos
        rows = {"steps": {"time": t_end, "wrench_mean": wm, "wrench_end": we,
                          "kinetic_energy": self["kinetic_energy"], "contacts": np.array(sim.n_contacts, dtype=np.int64),
                          "kinetic_energy_mean": sim.kinetic_energy_mean,
                          "contacts_mean": np.array(sim.n_contacts_mean), "interface_work": self["interface_work"],
                          "mould_pose": self._wall[:7]}}
        if self._due(t_end, self["results.map_interval"], pos["maps"]):
            rows["maps"] = {"time": t_end, "face_impulse": st.face_impulse, "face_contact_time": st.face_contact_time}
        snap = self["results.snapshot_interval"]
        if snap > 0 and self._due(t_end, snap, pos["snaps"]):
            rows["snaps"] = {"time": t_end, "x": st.x, "v": st.v, "omega": st.omega}
        for key, row in rows.items():
            pos[key] += 1
            if self._out is not None:
                self._tables[key].append(row)
        if self._out is not None:
            self._out.tick()

    def _open_file(self):
        """A new results file at the start; after a restored state (e.g. a resumed run) the file the
        state belongs to, cut to the state's row counts."""
        from robomould.scenario.h5series import ResultsFile
        path = self["results.file"]
        if all(v == 0 for v in self._pos.values()):
            self._out = ResultsFile(path, "w", flush_s=FLUSH_S)
            self._create()
            return
        if not Path(path).is_file():
            raise FileNotFoundError(f"results.file {path!r}: the restored state has {self._pos} rows written "
                                    "but the file does not exist")
        self._out = ResultsFile(path, "r+", flush_s=FLUSH_S)
        for key, (grp, cols, block) in self._layout().items():
            self._tables[key] = self._out.table(grp, names=list(cols), block=block, flush_on_write=key == "snaps")
        self._truncate()

    def _layout(self):
        """{row kind: (group, {name: Column}, block)} of the results file."""
        from robomould.scenario.h5series import Column as C
        nf, n = self.sim.n_faces, self.sim.state.n
        steps = {
            "time": C((), "s", "-", "end time of each accepted step"),
            "wrench_mean": C((6,), "N, N m", "world", "(F, T about M's origin) on the mould, step mean"),
            "wrench_end": C((6,), "N, N m", "world", "(F, T about M's origin) on the mould, step end"),
            "kinetic_energy": C((), "J", "-", "particle kinetic energy"),
            "contacts": C((2,), "-", "-", "(particle-particle, particle-wall) contacts", np.int64),
            "kinetic_energy_mean": C((), "J", "-", "particle kinetic energy, step mean over the sub-steps"),
            "contacts_mean": C((2,), "-", "-", "(particle-particle, particle-wall) contacts, step mean"),
            "interface_work": C((), "J", "-", "work into the powder, -int (F.v + T.w) dt over the sub-steps"),
            "mould_pose": C((7,), "m, -", "world", "wall position and quaternion (w,x,y,z) at the step end")}
        maps = {
            "time": C((), "s", "-", "time of each map"),
            "face_impulse": C((nf,), "N s", "M (mesh faces)",
                              "compressive normal impulse per face, accumulated since the start time"),
            "face_contact_time": C((nf,), "s", "M (mesh faces)",
                                   "time in compressive contact per face, accumulated since the start time")}
        snaps = {"time": C((), "s", "-", "time of each snapshot")}
        for name, unit, what in (("x", "m", "positions"), ("v", "m/s", "velocities"),
                                 ("omega", "rad/s", "angular velocities")):
            snaps[name] = C((n, 3), unit, "world", f"particle {what}")
        # per-step rows in blocks (a flush per 2 ms step cost more than the step's own writes); maps
        # written at once and flushed with the file (at least every FLUSH_S of wall time, and at every
        # FMU state taken: on a busy machine a flush took ~7 ms and maps come every 0.1 s simulated;
        # on a quiet one the difference was not measurable, docs/validation/performance.md);
        # snapshots (rare, large) at once, each with a flush
        return {"steps": ("steps", steps, STEP_BLOCK), "maps": ("wall_contact", maps, 1),
                "snaps": ("snapshots", snaps, 1)}

    def _create(self):
        from robomould.scenario.h5series import write_const
        from robomould.scenario.provenance import provenance_attrs
        f = self._out.h5
        for k, v in provenance_attrs(self.scenario.to_toml()).items():
            f.attrs[k] = v
        f.attrs["fmu"] = type(self).__name__
        f.attrs["interpolation"] = self["interpolation"]
        f.attrs["start_time"] = self._t0
        m = f.create_group("mesh")
        write_const(m, "vertices", self._mesh.vertices, "m", "(nv, 3)", "M", "mould mesh vertices")
        write_const(m, "faces", np.asarray(self._mesh.faces, dtype=np.int64), "-", "(nf, 3)", "-",
                    "vertex indices of each face (normals into the powder)")
        write_const(m, "face_area", np.asarray(self._mesh.area_faces), "m^2", "(nf,)", "-", "face areas")
        for key, (grp, cols, block) in self._layout().items():
            self._tables[key] = self._out.table(grp, cols, block=block, flush_on_write=key == "snaps")
        f["wall_contact"].attrs["interval_s"] = self["results.map_interval"]
        f["snapshots"].attrs["interval_s"] = self["results.snapshot_interval"]
        write_const(f["snapshots"], "radius", self.sim.state.radius, "m", "(n,)", "-", "particle radii")
        self._out.flush()

    def _truncate(self):
        try:
            self._out.truncate({self._tables[k]: self._pos[k] for k in self._tables})
        except ValueError as e:
            raise ValueError(f"results.file {self['results.file']!r}: {e} by the restored state") from None

    # ------------------------------------------------------------------ state
    def model_state(self):
        if self.sim is None:
            return None
        if self._out is not None:  # the saved row counts then describe the file itself, on disk:
            self._out.flush()      # a checkpoint must survive a kill of the host
        st = self.sim.get_state()  # a DemState copy, kept as its fields: an FMU state is plain data
        return {"dem": {f.name: getattr(st, f.name) for f in dataclasses.fields(st)},
                "window": self.sim.window_outputs(), "wall": self._wall.copy(), "pos": dict(self._pos)}

    def set_model_state(self, s):
        if s is None:
            return
        self.sim.set_state(DemState(**s["dem"]))
        self.sim.set_window_outputs(s["window"])
        self._wall = s["wall"]
        self._pos = dict(s["pos"])
        self._ring_cache = (-1, None)
        if self._out is not None:  # rows after the restored point are discarded (the earlier ones are written)
            self._truncate()

    def model_terminate(self):
        if self._out is not None:
            self._out.close()
            self._out = None


def _status(name):
    from pythonfmu.enums import Fmi2Status
    return getattr(Fmi2Status, name)
