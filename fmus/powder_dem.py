"""PowderDEM: the DEM powder in the moving mould as an FMI 2.0 co-simulation slave (thin adapter).

The physics is dem.simulate.DemSim (built from the scenario by master.dem_setup.make_dem);
this module only maps FMI variables to it, moves the mould wall between communication
points, integrates the interface work and streams the results file.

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
``interface_work`` = -int (F.v + T.omega) dt into the powder with the mean wrench and the
mean wall twist over the sub-steps (h F_mean . twist_mean per step), and
``ring.contact_<deg>`` the relative wall contact (master.thickness: compressive normal
impulse per m^2, kernel average, normalised by the ring mean; 0 before any contact) at the
36 mid-section ring points.

Results file (``results.file``, HDF5, flushed at each write): per accepted step
``steps/*``; the cumulative per-face wall-contact map every ``results.map_interval``
(``wall_contact/*``, with ``mesh/*``); particle snapshots every
``results.snapshot_interval`` (0 = none).  The row counts are part of the FMU state: a
restored state truncates the file to its rows, so a rolled-back step is written once.
"""
from __future__ import annotations

import math
import os
import time
import warnings
from pathlib import Path

import numpy as np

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
    from robomould.master.analysis.thickness import ring_points
    return [f"ring.contact_{int(round(a)):03d}" for a in ring_points().angle_deg]


def _pose_row(p, q, v, w):
    from robomould.dem.motion import pose_array
    return pose_array(np.asarray(p, float), np.asarray(q, float), np.asarray(v, float), np.asarray(w, float))


def make_powder_sim(scenario, pose):
    """DemSim of the scenario's powder and mould (master.dem_setup.make_dem) with the wall at
    ``pose`` = (p, q), filled (powder.mass_kg, powder.seed) and settled there (walls at rest, at
    least cosim.settle_time_s, then until DemSim.settle's kinetic-energy criterion, at most 10 s
    more); clock and contact maps not yet reset."""
    from robomould.scenario.build import make_dem
    p, q = pose
    sim = make_dem(scenario)
    st = sim.get_state()
    st.wall_pose = _pose_row(p, q, np.zeros(3), np.zeros(3))[None, :].copy()
    st.wall_pose_ref = st.wall_pose.copy()
    st.lists_valid = False
    st.forces_valid = False
    st.seed = int(scenario.powder.seed)
    sim.set_state(st)
    sim.fill(mass=scenario.powder.mass_kg, seed=int(scenario.powder.seed))
    settle = float(scenario.cosim.settle_time_s)
    sim.settled_time_s = sim.settle(max_time=settle + 10.0, min_time=settle)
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
        from robomould.master.analysis.thickness import DEFAULT_KERNEL_RADIUS_M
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
        self._ring = ring_names()
        for n, a in zip(self._ring, range(0, 360, 10)):
            self.real(n, causality="output", unit="1",
                      description=f"relative wall contact at the mid-section ring point angle {a} deg, axial 0 m "
                                  "(normal impulse per m^2 / ring mean; 0 before any contact)")
            vr = next(vr for vr, v in self.vars.items() if v.name == n)
            self.vars[vr].getter = (lambda n=n: self._ring_value(n))
        self.sim = None
        self._h5 = None
        self._last_flush = 0.0
        self._step_rows: list[dict] = []

    # ------------------------------------------------------------------ inputs
    def _inputs(self):
        p = self.vec("mould.position")
        q = self.vec("mould.quaternion", WXYZ)
        nq = float(np.linalg.norm(q))
        if abs(nq - 1.0) > QUAT_TOL:
            raise StepRefused(f"input mould.quaternion = {q.tolist()} has norm {nq:.6g}; a unit quaternion "
                              f"(w,x,y,z) is required (norm within {QUAT_TOL} of 1)")
        if abs(nq - 1.0) > 1e-9:  # (below, WallTrajectory's own normalisation is all it takes)
            q = q / nq
        return (p, q, self.vec("mould.velocity"), self.vec("mould.angular_velocity"),
                self.vec("mould.acceleration"), self.vec("mould.angular_acceleration"))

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
        self._use_threads()  # filling and settling run the same kernels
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
        st = self.sim.state
        st.t = float(t0)
        self.sim.reset_face_maps()
        # the wall's own state (pose + twist) = the initial inputs
        st.wall_pose = _pose_row(p, q, v, w)[None, :].copy()
        self._wall = np.concatenate([p, q, v, w])
        self._t0 = float(t0)
        self._pos = {"steps": 0, "maps": 0, "snaps": 0}
        self._ring_cache = (-1, None)
        self._ring_op = None
        from robomould.scenario.build import mould_mesh
        self._mesh = mould_mesh(self.scenario)
        self._write_outputs(self.sim.wrench_mean, 0.0)
        self["interface_work"] = 0.0
        self._weight = float(self.sim.state.mass.sum() * np.linalg.norm(self.sim.params.gravity))
        self.log(f"{self.instance_name}: {st.n} particles, {self._weight / 9.81:.6g} kg, DEM step "
                 f"{self.sim.dt:.4g} s, {self.sim.n_faces} wall faces, settled in {self.sim.settled_time_s:.3g} s, "
                 f"interpolation {self['interpolation']}")

    def _write_outputs(self, wrench_mean, _unused):
        sim = self.sim
        self.set_vec("wrench.force", wrench_mean[:3])
        self.set_vec("wrench.torque", wrench_mean[3:])
        we = sim.wrench_end
        self.set_vec("wrench_end.force", we[:3])
        self.set_vec("wrench_end.torque", we[3:])
        self["kinetic_energy"] = float(sim.kinetic_energy)
        self["contacts.particle_particle"] = int(sim.n_contacts[0])
        self["contacts.particle_wall"] = int(sim.n_contacts[1])
        self["kinetic_energy_mean"] = float(sim.kinetic_energy_mean)
        self["contacts_mean.particle_particle"] = float(sim.n_contacts_mean[0])
        self["contacts_mean.particle_wall"] = float(sim.n_contacts_mean[1])
        self["particles"] = int(sim.state.n)

    # ------------------------------------------------------------------ step
    def trajectory(self, t, h, inputs):
        """The wall's WallTrajectory over [t, t+h] for these inputs (see module doc)."""
        from robomould.dem.motion import WallTrajectory, quat_log, quat_mul
        p, q, v, w, a, al = inputs
        wp, wq, wv, ww = self._wall[:3], self._wall[3:7], self._wall[7:10], self._wall[10:13]
        if self["interpolation"] == "hermite":
            self["interpolation.position_offset"] = 0.0
            self["interpolation.angle_offset"] = 0.0
            return WallTrajectory.hermite(t, h, wp, wq, wv, ww, p, q, v, w)
        ca = WallTrajectory.constant_acceleration(t, h, p, q, v, w, a, al)
        self["interpolation.position_offset"] = float(np.linalg.norm(wp - p))
        dq = quat_mul(q, np.array([wq[0], -wq[1], -wq[2], -wq[3]]))
        self["interpolation.angle_offset"] = float(np.linalg.norm(quat_log(dq)))
        if np.array_equal(self._wall, np.concatenate([p, q, v, w])):
            return ca
        p1, q1, v1, w1 = (x[0] for x in ca.sample(np.array([t + h])))
        return WallTrajectory.hermite(t, h, wp, wq, wv, ww, p1, q1, v1, w1)

    def _use_threads(self):
        # numba's thread count is per calling thread: set it where the kernels run (a host may
        # step FMUs from worker threads)
        import numba
        numba.set_num_threads(max(1, min(int(self.scenario.powder.threads), numba.config.NUMBA_NUM_THREADS)))

    def model_step(self, t, h):
        self._use_threads()
        sim = self.sim
        inputs = self._inputs()
        traj = self.trajectory(t, h, inputs)
        sim.state.t = float(t)  # the master's tick time, never accumulated here
        n = max(1, int(math.ceil(h / sim.dt * (1.0 - 1e-12))))
        times = t + (h / n) * np.arange(1, n + 1)
        _, _, tv, tw = traj.sample(times)
        sim.advance(h, traj)
        wm = sim.wrench_mean
        if not (np.all(np.isfinite(wm)) and np.all(np.isfinite(sim.state.x))):
            raise FloatingPointError(f"DEM state not finite after the step (wrench {wm.tolist()}); time step "
                                     f"{sim.dt:.3g} s too large for the contact stiffness or the wall motion?")
        self._write_outputs(wm, 0.0)
        self["interface_work"] -= h * float(wm[:3] @ tv.mean(axis=0) + wm[3:] @ tw.mean(axis=0))
        if self["interpolation"] == "hermite":  # the path ends on the inputs: keep them exactly
            self._wall = np.concatenate(inputs[:4])
        else:
            pe, qe, ve, we = (x[0] for x in traj.sample(np.array([t + h])))
            self._wall = np.concatenate([pe, qe / np.linalg.norm(qe), ve, we])
        sim.state.t = float(t + h)
        self._record(t + h)

    # ------------------------------------------------------------------ ring output
    def _ring_value(self, name):
        if self.sim is None:
            return 0.0
        step = self.sim.state.step
        if self._ring_cache[0] != step:
            self._ring_cache = (step, self._ring_values())
        return float(self._ring_cache[1][self._ring.index(name)])

    def _ring_values(self) -> np.ndarray:
        """master.thickness.relative_thickness of the face impulse at the ring points, through its
        linear operator (built once: the map is linear in the face values, so a read costs one
        sparse product instead of a new quadrature; tests compare it with relative_thickness)."""
        imp = self.sim.state.face_impulse
        if not np.any(imp > 0):
            return np.zeros(len(self._ring))
        try:
            if getattr(self, "_ring_op", None) is None:
                self._ring_op = self._ring_operator()
            w, den = self._ring_op
            h = (w @ imp) / den
            return h / float(np.mean(h))
        except Exception as e:  # a getter must not raise: report and give NaN
            self.log(f"{self.instance_name}: ring wall contact: {e}", status=_status("warning"))
            return np.full(len(self._ring), np.nan)

    def _ring_operator(self):
        from scipy.sparse import coo_matrix
        from scipy.spatial import cKDTree

        from robomould.master.analysis import thickness as th
        v, f = np.asarray(self._mesh.vertices, float), np.asarray(self._mesh.faces, np.int64)
        tri = v[f]
        area = th._face_areas(tri)
        sigma = float(self["ring.kernel_radius"])
        pos = th.ring_points().wall_positions(self.scenario.mould.liner_radius_m)
        qp, qf, qfrac = th._quadrature(tri, sigma / th.SUBDIVISION_PER_SIGMA)
        d = cKDTree(pos).sparse_distance_matrix(cKDTree(qp), th.TRUNCATION_SIGMAS * sigma, output_type="coo_matrix")
        k = np.exp(-0.5 * (d.data / sigma) ** 2) * qfrac[d.col]
        w = coo_matrix((k, (d.row, qf[d.col])), shape=(len(pos), len(f))).tocsr()
        den = np.bincount(d.row, weights=k * area[qf[d.col]], minlength=len(pos))
        if np.any(den <= 0):
            raise ValueError("a ring point has no mould face within 3 kernel radii: is the mesh in frame M, "
                             "with mould.liner_radius its cylinder radius?")
        return w, den

    # ------------------------------------------------------------------ results file
    def _due(self, t_end, interval, rows):
        if interval <= 0:
            return True
        return t_end - self._t0 >= (rows + 1) * interval * (1.0 - 1e-9)

    def _record(self, t_end):
        if not self["results.file"]:
            self._pos["steps"] += 1
            return
        f = self._file()
        sim = self.sim
        st = sim.state
        row = {"time": t_end, "wrench_mean": sim.wrench_mean, "wrench_end": sim.wrench_end,
               "kinetic_energy": sim.kinetic_energy, "contacts": np.array(sim.n_contacts, dtype=np.int64),
               "kinetic_energy_mean": sim.kinetic_energy_mean, "contacts_mean": np.array(sim.n_contacts_mean),
               "interface_work": self["interface_work"], "mould_pose": self._wall[:7]}
        # per-step rows are buffered and written in blocks: one resize per dataset and block
        self._step_rows.append({k: np.array(v, copy=True) for k, v in row.items()})
        self._pos["steps"] += 1
        if self._due(t_end, self["results.map_interval"], self._pos["maps"]):
            _append(f["wall_contact"], self._pos["maps"],
                    {"time": t_end, "face_impulse": st.face_impulse, "face_contact_time": st.face_contact_time})
            self._pos["maps"] += 1
            wrote_map = True
        else:
            wrote_map = False
        snap = self["results.snapshot_interval"]
        if snap > 0 and self._due(t_end, snap, self._pos["snaps"]):
            _append(f["snapshots"], self._pos["snaps"], {"time": t_end, "x": st.x, "v": st.v, "omega": st.omega})
            self._pos["snaps"] += 1
            wrote_map = True
        # a flush per 2 ms step cost more than the step's own HDF5 writes: flush with every map or
        # snapshot and at least every FLUSH_S seconds of wall time (and at terminate)
        now = time.monotonic()
        if wrote_map or now - self._last_flush > FLUSH_S:
            self._write_step_rows()
            f.flush()
            self._last_flush = now
        elif len(self._step_rows) >= STEP_BLOCK:
            self._write_step_rows()

    def _write_step_rows(self):
        """Write the buffered per-step rows (they end at row self._pos['steps'])."""
        rows, self._step_rows = self._step_rows, []
        if not rows or self._h5 is None:
            return
        g = self._h5["steps"]
        n1 = self._pos["steps"]
        n0 = n1 - len(rows)
        for k in rows[0]:
            ds = g[k]
            ds.resize(n1, axis=0)
            ds[n0:n1] = np.stack([r[k] for r in rows])

    def _file(self):
        import h5py
        if self._h5 is not None:
            return self._h5
        path = self["results.file"]
        if all(v == 0 for v in self._pos.values()):
            self._h5 = self._create(h5py.File(path, "w"))
        else:  # a restored state (e.g. a resumed run): continue the file the state belongs to
            if not Path(path).is_file():
                raise FileNotFoundError(f"results.file {path!r}: the restored state has {self._pos} rows written "
                                        "but the file does not exist")
            self._h5 = h5py.File(path, "r+")
            self._truncate()
        return self._h5

    def _create(self, f):
        from robomould.scenario.provenance import provenance_attrs
        sim = self.sim
        nf, n = sim.n_faces, sim.state.n
        for k, v in provenance_attrs(self.scenario.to_toml()).items():
            f.attrs[k] = v
        f.attrs["fmu"] = type(self).__name__
        f.attrs["interpolation"] = self["interpolation"]
        f.attrs["start_time"] = self._t0
        m = f.create_group("mesh")
        _const(m, "vertices", self._mesh.vertices, "m", "(nv, 3)", "M", "mould mesh vertices")
        _const(m, "faces", np.asarray(self._mesh.faces, dtype=np.int64), "-", "(nf, 3)", "-",
               "vertex indices of each face (normals into the powder)")
        _const(m, "face_area", np.asarray(self._mesh.area_faces), "m^2", "(nf,)", "-", "face areas")
        s = f.create_group("steps")
        _series(s, "time", (), "s", "-", "end time of each accepted step")
        _series(s, "wrench_mean", (6,), "N, N m", "world", "(F, T about M's origin) on the mould, step mean")
        _series(s, "wrench_end", (6,), "N, N m", "world", "(F, T about M's origin) on the mould, step end")
        _series(s, "kinetic_energy", (), "J", "-", "particle kinetic energy")
        _series(s, "contacts", (2,), "-", "-", "(particle-particle, particle-wall) contacts", dtype=np.int64)
        _series(s, "kinetic_energy_mean", (), "J", "-", "particle kinetic energy, step mean over the sub-steps")
        _series(s, "contacts_mean", (2,), "-", "-", "(particle-particle, particle-wall) contacts, step mean")
        _series(s, "interface_work", (), "J", "-", "work into the powder, -int (F.v + T.w) dt")
        _series(s, "mould_pose", (7,), "m, -", "world", "wall position and quaternion (w,x,y,z) at the step end")
        w = f.create_group("wall_contact")
        w.attrs["interval_s"] = self["results.map_interval"]
        _series(w, "time", (), "s", "-", "time of each map")
        _series(w, "face_impulse", (nf,), "N s", "M (mesh faces)",
                "compressive normal impulse per face, accumulated since the start time")
        _series(w, "face_contact_time", (nf,), "s", "M (mesh faces)",
                "time in compressive contact per face, accumulated since the start time")
        sn = f.create_group("snapshots")
        sn.attrs["interval_s"] = self["results.snapshot_interval"]
        _const(sn, "radius", sim.state.radius, "m", "(n,)", "-", "particle radii")
        _series(sn, "time", (), "s", "-", "time of each snapshot")
        for name, unit, what in (("x", "m", "positions"), ("v", "m/s", "velocities"),
                                 ("omega", "rad/s", "angular velocities")):
            _series(sn, name, (n, 3), unit, "world", f"particle {what}")
        f.flush()
        return f

    def _truncate(self):
        f = self._h5
        for grp, key in (("steps", "steps"), ("wall_contact", "maps"), ("snapshots", "snaps")):
            rows = self._pos[key]
            for ds in f[grp].values():
                if ds.maxshape and ds.maxshape[0] is None:
                    if ds.shape[0] < rows:
                        raise ValueError(f"results.file {self['results.file']!r}: {grp}/{ds.name} has "
                                         f"{ds.shape[0]} rows, the restored state expects {rows}")
                    ds.resize(rows, axis=0)
        f.flush()

    # ------------------------------------------------------------------ state
    def model_state(self):
        if self.sim is None:
            return None
        self._write_step_rows()  # the saved row counts then describe the file itself,
        if self._h5 is not None:  # on disk: a checkpoint must survive a kill of the host
            self._h5.flush()
        sim = self.sim
        return {"dem": sim.get_state(), "wrench_end": sim.wall_wrench_end.copy(),
                "wrench_mean": sim.wall_wrench_mean.copy(), "n_contacts": tuple(sim.n_contacts),
                "ke_mean": sim.kinetic_energy_mean, "n_contacts_mean": tuple(sim.n_contacts_mean),
                "wall": self._wall.copy(), "pos": dict(self._pos)}

    def set_model_state(self, s):
        if s is None:
            return
        sim = self.sim
        sim.set_state(s["dem"])
        sim.wall_wrench_end = s["wrench_end"]
        sim.wall_wrench_mean = s["wrench_mean"]
        sim.n_contacts = tuple(s["n_contacts"])
        sim.kinetic_energy_mean = s["ke_mean"]
        sim.n_contacts_mean = tuple(s["n_contacts_mean"])
        self._wall = s["wall"]
        self._pos = dict(s["pos"])
        self._ring_cache = (-1, None)
        self._step_rows = []  # rows after the restored point are discarded (the earlier ones are written)
        if self._h5 is not None:
            self._truncate()

    def model_terminate(self):
        if self._h5 is not None:
            self._write_step_rows()
            self._h5.flush()
            self._h5.close()
            self._h5 = None


def _status(name):
    from pythonfmu.enums import Fmi2Status
    return getattr(Fmi2Status, name)


def _const(g, name, data, unit, shape, frame, doc):
    ds = g.create_dataset(name, data=data)
    ds.attrs.update({"unit": unit, "shape": shape, "frame": frame, "description": doc})


def _series(g, name, tail, unit, frame, doc, dtype=np.float64):
    ds = g.create_dataset(name, shape=(0,) + tail, maxshape=(None,) + tail, dtype=dtype,
                          chunks=(max(1, min(1024, 2 ** 20 // max(1, 8 * int(np.prod(tail))))),) + tail)
    ds.attrs.update({"unit": unit, "shape": "(n" + "".join(f", {k}" for k in tail) + ")", "frame": frame,
                     "description": doc})


def _append(g, row, values):
    for k, v in values.items():
        ds = g[k]
        ds.resize(row + 1, axis=0)
        ds[row] = v
