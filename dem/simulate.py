"""DemSim: the DEM engine object the FMU adapter and the master wrap.

    sim = DemSim(params, [MeshWall(mesh, mu=0.3, name="mould")], state)
    sim.fill(mass=5.0); sim.settle()
    sim.advance(h, WallTrajectory.constant_acceleration(t0, h, p, q, v, w, a, alpha))
    sim.wrench_end, sim.wrench_mean, sim.kinetic_energy, sim.n_contacts, wall.face_impulse
    sim.kinetic_energy_mean, sim.n_contacts_mean          # window means over the last advance
    sim.wall_work                                         # work on the walls over the last advance

Setting up a bed in a placed mould: ``sim.place_walls(p, q)`` then
``sim.fill_and_settle(mass, seed, min_time)`` (or ``fill`` and ``settle`` apart).

``advance(h)`` takes N = ceil(h / dt) equal sub-steps of h/N (<= the parameter step), the wall
pose/twist evaluated at every sub-step time.  Wrenches are the force and torque the particles
exert on the walls about each wall's M origin, world axes (sum over walls for ``wrench_*``).
Window means (``*_mean``) average over the N sub-steps of the last advance.  The mean wrench is
the impulse the walls received within [t0, t0 + h], over h: velocity Verlet gives the force of
time t_k half before and half after t_k, so it is the trapezoid (F_0/2 + F_1 + ... + F_{N-1} +
F_N/2) / N over the force times t0 .. t0 + h (F_0, the state's ``wall_wrench``, from the force
pass before the advance).  The others are means of sub-steps 1..N, each at its force time: the
kinetic energy at the synchronised velocities v_{k-1/2} + dt/2 a_k, the contact counts of the
force pass.  The window integral ``wall_work`` = dt sum_k (F_k . v_k + T_k . omega_k), by the same
trapezoid over k = 0..N, is the work the particles did on the walls over the advance; F_k, T_k
the wrench of sub-step k, v_k, omega_k the wall's twist at its force time (the work into the powder
is its negative).  End values (``wrench_end``, ``kinetic_energy``, ``n_contacts``) are at t0 + h.
"""
from __future__ import annotations

import math
import time

import numba
import numpy as np
from numba import njit

from robomould.dem.errors import DemInputError
from robomould.dem.kernels import N_CHUNKS, compute_forces, frame_coords, kick_drift, reduce_walls, run_steps
from robomould.dem.motion import WallTrajectory, pose_array
from robomould.dem.neighbours import build_pair_list, build_triangle_bins, build_wall_list, chunk_bounds, chunk_spans
from robomould.dem.params import DemParams
from robomould.dem.state import DemState
from robomould.dem.walls import MeshWall, pack_walls
from robomould.dem import kernel_cache
from robomould.dem.kernel_cache import ensure_cached

__all__ = ["DemSim"]


@njit(cache=True)
def _block_sum(a, lo, n):
    """sum(a[lo:lo + n]), n <= 128, as NumPy's pairwise summation sums a block: sequentially below
    8 terms, else in eight running sums (every 8th term each) combined pairwise, then the rest."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = lo + 8
    end8 = lo + n - n % 8
    while i < end8:
        r0 += a[i]; r1 += a[i + 1]; r2 += a[i + 2]; r3 += a[i + 3]
        r4 += a[i + 4]; r5 += a[i + 5]; r6 += a[i + 6]; r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < lo + n:
        res += a[i]
        i += 1
    return res


@njit(cache=True)
def _pairwise_sum(a, n):
    """sum(a[:n]) in NumPy's order for float64 (np.add.reduce's pairwise summation: a block of up
    to 128 terms by :func:`_block_sum`, a longer run split in two at a multiple of 8 near its
    middle and the halves' sums added), so the result is NumPy's to the last bit.  The recursion
    is unrolled onto a small stack (numba's cache does not reload recursive functions)."""
    if n <= 128:
        return _block_sum(a, 0, n)
    los = np.empty(64, np.int64)
    ns = np.empty(64, np.int64)
    stage = np.empty(64, np.int64)
    left = np.empty(64)
    top = 0
    los[0], ns[0], stage[0] = 0, n, 0
    ret = 0.0
    while True:
        lo, m = los[top], ns[top]
        if m <= 128:
            ret = _block_sum(a, lo, m)
            top -= 1
        else:
            m2 = m // 2
            m2 -= m2 % 8
            if stage[top] == 0:  # first the left part
                stage[top] = 1
                top += 1
                los[top], ns[top], stage[top] = lo, m2, 0
                continue
            if stage[top] == 1:  # the left part's sum is in ret: then the right part
                left[top] = ret
                stage[top] = 2
                top += 1
                los[top], ns[top], stage[top] = lo + m2, m - m2, 0
                continue
            ret = left[top] + ret  # both parts done
            top -= 1
        if top < 0:
            return ret


@njit(cache=True)
def _close_window(n, half_dt, f_start, tw_start, f_end, wsum, wwork, pose_end, ncnt, wall_pose, wall_wrench,
                  wrench_mean):
    """The end of DemSim.advance's window over its n sub-steps, in one compiled call: per wall
    (rows of f_start, the wrench F_0 at the window's start, tw_start its twist there)
    wall_pose = pose_end, wall_wrench = F_N = f_end, wrench_mean = (sum_k F_k + (F_0 - F_N)/2) / n
    (the trapezoid over the force times), wwork += half_dt (F_0 . tw_0 - F_N . tw_N) (the
    window's work sum turned into the same trapezoid); returns the contact counts of the last
    force pass (particle-particle, particle-wall: ncnt summed over chunks).  The operations and
    their order are those of the NumPy it replaces (``(wsum + 0.5 * (F_0 - F_N)) / n`` and
    ``wwork + half_dt * (einsum('wd,wd->w', F_0, tw_0) - einsum(..., F_N, tw_N))``: einsum sums six
    products in two running sums, even and odd terms), so the results are bit-identical to it."""
    for w in range(wwork.shape[0]):
        for d in range(18):
            wall_pose[w, d] = pose_end[w, d]
        for d in range(6):
            wall_wrench[w, d] = f_end[w, d]
            wrench_mean[w, d] = (wsum[w, d] + 0.5 * (f_start[w, d] - f_end[w, d])) / n
        a0 = f_start[w, 0] * tw_start[w, 0] + f_start[w, 2] * tw_start[w, 2] + f_start[w, 4] * tw_start[w, 4]
        a1 = f_start[w, 1] * tw_start[w, 1] + f_start[w, 3] * tw_start[w, 3] + f_start[w, 5] * tw_start[w, 5]
        b0 = f_end[w, 0] * pose_end[w, 12] + f_end[w, 2] * pose_end[w, 14] + f_end[w, 4] * pose_end[w, 16]
        b1 = f_end[w, 1] * pose_end[w, 13] + f_end[w, 3] * pose_end[w, 15] + f_end[w, 5] * pose_end[w, 17]
        wwork[w] = wwork[w] + half_dt * ((a0 + a1) - (b0 + b1))
    npp = 0
    npw = 0
    for c in range(ncnt.shape[0]):
        npp += ncnt[c, 0]
        npw += ncnt[c, 1]
    return npp, npw


@njit(cache=True)
def _step_outputs(wall_wrench_mean, wall_wrench, mass, v, inertia, omega, buf):
    """(wrench_mean (6,), wrench_end (6,), kinetic_energy) of DemSim in one compiled call: the
    sums over the walls in NumPy's order for an axis-0 reduction (0 + row 0 + row 1 ...) and
    :func:`_kinetic_energy`, bit for bit the values of the three properties."""
    wm = np.zeros(6)
    we = np.zeros(6)
    for w in range(wall_wrench_mean.shape[0]):
        for d in range(6):
            wm[d] += wall_wrench_mean[w, d]
            we[d] += wall_wrench[w, d]
    return wm, we, _kinetic_energy(mass, v, inertia, omega, buf)


@njit(cache=True)
def _kinetic_energy(mass, v, inertia, omega, buf):
    """sum_i m_i |v_i|^2 / 2 + I_i |omega_i|^2 / 2 [J] (spheres), the same operations in the
    same order as DemState.kinetic_energy's NumPy (einsum's per-row (x^2 + z^2) + y^2, then
    np.sum), so the value is bit-identical to it; ``buf`` (n,) is scratch.  Compiled: the NumPy
    expression cost ~40 us per call, the step's end value is read every communication step."""
    n = mass.shape[0]
    for i in range(n):
        buf[i] = mass[i] * ((v[i, 0] * v[i, 0] + v[i, 2] * v[i, 2]) + v[i, 1] * v[i, 1])
    tr = 0.0 + _pairwise_sum(buf, n)
    for i in range(n):
        buf[i] = inertia[i] * ((omega[i, 0] * omega[i, 0] + omega[i, 2] * omega[i, 2]) + omega[i, 1] * omega[i, 1])
    return 0.5 * tr + 0.5 * (0.0 + _pairwise_sum(buf, n))


class DemSim:
    """DEM of spheres in moving mesh walls.  See module docstring."""

    def __init__(self, params: DemParams, walls, state: DemState | None = None):
        if not isinstance(params, DemParams):
            raise DemInputError(f"params must be a DemParams, got {type(params).__name__}")
        params.validate()
        ensure_cached()  # run cache-loaded kernels only: freshly compiled ones round differently (dem/kernel_cache.py)
        #: where this object's wall-clock time went [s] (not state: a restored state keeps counting):
        #: compile = this process's wait for the kernel compile (once per process, booked on the first
        #: DemSim), fill, settle (of fill_and_settle; its steps are not counted below), substeps =
        #: the sub-step work of advance (kick, force passes, list rebuilds), advance = all of
        #: advance (the rest of it is its per-call fixed cost)
        self.wall_time_s = {"compile": kernel_cache.take_compile_s(),
                            "fill": 0.0, "settle": 0.0, "substeps": 0.0, "advance": 0.0}
        if isinstance(walls, MeshWall):
            walls = [walls]
        self.params = params
        self.walls = list(walls)
        self.dt = params.time_step()
        self.skin = params.skin_length()
        self._const = params.kernel_constants()
        self._g = np.array(params.gravity, dtype=np.float64)
        self._wp = pack_walls(self.walls, params.mu_pw)
        self.n_faces = len(self._wp["tri_v"])
        self._bins = build_triangle_bins(self._wp["verts"], self._wp["tri_v"], self._wp["tri_wall"],
                                         len(self.walls), params.r_max + self.skin, self._wp["tri_n"])
        for w in self.walls:
            w._sim = self
        nw = len(self.walls)
        self.wall_wrench_mean = np.zeros((nw, 6))
        self.wall_work_window = np.zeros(nw)
        self.n_rebuilds = 0
        #: a dem.threads.ThreadTuner choosing numba's thread count for each advance (None: the
        #: caller's setting stands); results do not depend on it
        self.thread_tuner = None
        #: without a tuner: numba's thread count each advance runs on (None: the caller's setting
        #: stands); set where the kernels run, since numba's count is per calling thread
        self.threads: int | None = None
        #: particle sub-steps stepped at each thread count {threads: particle sub-steps}
        self.work_by_threads: dict[int, float] = {}
        self.n_contacts = (0, 0)
        self.kinetic_energy_mean = 0.0
        self.n_contacts_mean = (0.0, 0.0)
        if state is None:
            state = DemState.from_particles(np.zeros((0, 3)), np.zeros(0), params.density,
                                            wall_pose=self._identity_poses(), n_faces=self.n_faces)
        self.set_state(state)

    # ------------------------------------------------------------------ state
    def _identity_poses(self):
        return np.tile(pose_array(np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3)),
                       (len(self.walls), 1))

    def get_state(self) -> DemState:
        return self.state.copy()

    @property
    def wall_wrench_end(self) -> np.ndarray:
        """(n_walls, 6) each wall's wrench at the state's force pass (DemState.wall_wrench)."""
        return self.state.wall_wrench

    @wall_wrench_end.setter
    def wall_wrench_end(self, value) -> None:
        self.state.wall_wrench = np.array(value, dtype=np.float64)

    # the outputs of the last advance (window means and integrals, end values): not part of
    # DemState, which describes the particles and walls; a caller that restores a state and
    # wants the outputs of the step that led to it saves these too
    _WINDOW = ("wall_wrench_end", "wall_wrench_mean", "wall_work_window", "n_contacts", "kinetic_energy_mean",
               "n_contacts_mean")

    def window_outputs(self) -> dict:
        """The outputs of the last advance (copies), for :meth:`set_window_outputs`."""
        return {k: (getattr(self, k).copy() if isinstance(getattr(self, k), np.ndarray) else getattr(self, k))
                for k in self._WINDOW}

    def set_window_outputs(self, values: dict) -> None:
        """Restore what :meth:`window_outputs` returned (after :meth:`set_state` of the same point)."""
        for k in self._WINDOW:
            v = values[k]
            setattr(self, k, np.array(v, dtype=float) if isinstance(v, np.ndarray) else v)

    @property
    def seed(self) -> int:
        """Seed of :meth:`fill` when none is given (kept in the state: a restored state restores it)."""
        return int(self.state.seed)

    @seed.setter
    def seed(self, value: int) -> None:
        self.state.seed = int(value)

    def place_walls(self, p, q, v=None, omega=None) -> None:
        """Put the walls at pose (p, q) with twist (v, omega) [default 0], instantly.

        p (3,) [m], q (4,) unit quaternion (w, x, y, z), v (3,) [m/s], omega (3,) [rad/s], world
        axes, or one row per wall ((n_walls, 3) ...).  When the pose changes, the neighbour lists
        are rebuilt and the stored forces (the first half-kick of the next advance) recomputed at
        the new pose, the contact history untouched.  On an unchanged pose only the twist is
        stored: the stored forces stay (a twist takes effect from the next force pass).  Nothing
        moves in between: place walls before filling, or where the particles clear the move."""
        nw = len(self.walls)
        z = np.zeros((nw, 3))
        try:
            rows = [np.broadcast_to(np.asarray(a, dtype=float), (nw, k)) if a is not None else z
                    for a, k in ((p, 3), (q, 4), (v, 3), (omega, 3))]
        except ValueError:
            raise DemInputError(f"place_walls: p (3,), q (4,), v (3,), omega (3,) or one row per wall "
                                f"({nw} walls) expected, got p = {p!r}, q = {q!r}") from None
        pose = pose_array(*rows)
        if not np.all(np.isfinite(pose)):
            raise DemInputError(f"place_walls: pose/twist must be finite, got p = {p!r}, q = {q!r}")
        st = self.state
        if np.array_equal(pose[:, :12], st.wall_pose[:, :12]):
            st.wall_pose = pose
            return
        st.wall_pose = pose
        st.wall_pose_ref = pose.copy()
        st.lists_valid = False
        st.forces_valid = False
        self.set_state(st)

    def set_state(self, state: DemState) -> None:
        st = state.copy()
        nw = len(self.walls)
        if st.wall_pose.shape != (nw, 18):
            st.wall_pose = self._identity_poses()
            st.wall_pose_ref = st.wall_pose.copy()
            st.lists_valid = False
        if st.face_impulse.shape != (self.n_faces,):
            st.face_impulse = np.zeros(self.n_faces)
            st.face_contact_time = np.zeros(self.n_faces)
        if np.any(st.radius <= 0) or not np.all(np.isfinite(st.radius)):
            bad = st.radius[(st.radius <= 0) | ~np.isfinite(st.radius)][0]
            raise DemInputError(f"particle radius = {bad!r} m: must be > 0")
        if st.n and st.radius.max() > self.params.r_max * (1 + 1e-9):
            raise DemInputError(f"particle radius {st.radius.max():.6g} m exceeds the parameters' largest radius "
                                f"r_max = {self.params.r_max:.6g} m (cell and skin sizes are built on it)")
        self.state = st
        self._alloc()
        if not st.lists_valid:
            self._rebuild()
        if st.forces_valid and st.wall_wrench.shape != (len(self.walls), 6):
            st.forces_valid = False  # a state from before wall_wrench was kept: recompute its forces
        if not st.forces_valid:
            self._initial_forces()

    def _alloc(self):
        n = self.state.n
        nw = max(len(self.walls), 1)
        self._fbuf = np.zeros((N_CHUNKS, n, 3))
        self._tbuf = np.zeros((N_CHUNKS, n, 3))
        self._wbuf = np.zeros((N_CHUNKS, nw, 6))
        self._fimp = np.zeros((N_CHUNKS, self.n_faces))
        self._fflag = np.zeros((N_CHUNKS, self.n_faces), dtype=np.int8)
        self._ftouch = np.zeros((N_CHUNKS, self.n_faces + 1), dtype=np.int64)
        self._ncnt = np.zeros((N_CHUNKS, 2), dtype=np.int64)
        self._disp = np.zeros((n, 4))  # kick_drift's displacements since the build (kernels.lists_stale)
        self._xref_m = frame_coords(self.state.x_ref, self.state.wall_pose_ref[:len(self.walls)])
        self._ke_buf = np.zeros(n)
        self._wrench_step = np.zeros((nw, 6))
        self._scratch()

    def _scratch(self):
        m = len(self.state.wtri)
        self._wreg = np.zeros(m, dtype=np.int64)
        self._wd2 = np.zeros(m)
        self._wq = np.zeros((m, 3))
        self._bounds = chunk_bounds(N_CHUNKS, self.state.pstart, self.state.wstart)
        self._span = chunk_spans(self._bounds, self.state.pstart, self.state.pj)
        # the force pass's touching entries of one row, per chunk (kernels.compute_forces)
        longest = max(int(np.diff(self.state.pstart).max(initial=0)), int(np.diff(self.state.wstart).max(initial=0)),
                      1)
        self._ptouch = np.zeros((N_CHUNKS, longest), dtype=np.int64)
        # its lazy history resets: the last force pass that found each pair (wall entry) in contact,
        # the pass counter (the history is as if reset at once here: new lists, a state set or an
        # advance's end)
        self._pstamp = np.full(len(self.state.pj), -1, dtype=np.int64)
        self._wstamp = np.full(m, -1, dtype=np.int64)
        self._npass = np.zeros(1, dtype=np.int64)
        # compute_forces zeroes only each chunk's span of its buffers: the rest must be zero
        self._fbuf[:] = 0.0
        self._tbuf[:] = 0.0

    def _rebuild(self):
        st = self.state
        st.pstart, st.pj, st.phist = build_pair_list(st.x, st.radius, self.skin, st.pstart, st.pj, st.phist)
        if len(self.walls):
            b, wp = self._bins, self._wp
            st.wstart, st.wtri, st.whist = build_wall_list(st.x, st.radius, self.skin, st.wall_pose, wp["verts"],
                                                           wp["tri_v"], b["g_origin"], b["g_cs"], b["g_dims"],
                                                           b["g_coff"], b["g_start"], b["g_tris"], b["g_plane"],
                                                           st.wstart, st.wtri, st.whist)
        else:
            st.wstart = np.zeros(st.n + 1, dtype=np.int64)
        st.x_ref = st.x.copy()
        st.wall_pose_ref = st.wall_pose.copy()
        self._xref_m = frame_coords(st.x_ref, st.wall_pose_ref)
        st.lists_valid = True
        self.n_rebuilds += 1
        self._scratch()

    def _forces(self, poses, dt, phist=None, whist=None):
        st, wp = self.state, self._wp
        compute_forces(st.x, st.v, st.omega, st.radius, st.mass, st.pstart, st.pj,
                       st.phist if phist is None else phist, st.wstart, st.wtri,
                       st.whist if whist is None else whist, self._wreg, self._wd2, self._wq, poses, wp["verts"],
                       wp["tri_v"], wp["tri_n"], wp["tri_wall"], wp["tri_mu"], wp["tri_edges"], wp["edge_tris"],
                       wp["edge_owner"], wp["vert_owner"], wp["vt_start"], wp["vt_idx"], self._const, dt,
                       self._bounds, self._span, self._fbuf, self._tbuf, self._wbuf, self._fimp, self._fflag, self._ftouch,
                       self._ncnt, self._ptouch, self._pstamp.copy(),
                       self._wstamp.copy(), int(self._npass[0]))

    def _initial_forces(self):
        """Forces at the current state without touching the contact history (a fresh state)."""
        st = self.state
        self._forces(st.wall_pose, self.dt, st.phist.copy(), st.whist.copy())
        kick_drift(st.x, st.v, st.omega, st.force, st.torque, st.mass, st.inertia, self._fbuf, self._tbuf,
                   self._g, 0.0, 0.0, st.x_ref, st.wall_pose, self._xref_m, self._disp, True, 0.0)
        reduce_walls(self._wbuf, self._fimp, self._fflag, 0.0, np.zeros(self.n_faces), np.zeros(self.n_faces),
                     self._wrench_step)
        st.wall_wrench = self._wrench_step[:len(self.walls)].copy()
        self.wall_wrench_mean = st.wall_wrench.copy()
        self.n_contacts = (int(self._ncnt[:, 0].sum()), int(self._ncnt[:, 1].sum()))
        self.kinetic_energy_mean = st.kinetic_energy()
        self.n_contacts_mean = (float(self.n_contacts[0]), float(self.n_contacts[1]))
        st.forces_valid = True

    # ------------------------------------------------------------------ stepping
    def _poses_for(self, trajectory, times):
        nw = len(self.walls)
        k = len(times)
        out = np.zeros((k, nw, 18))
        if nw == 0:
            return out
        trajs = trajectory if isinstance(trajectory, (list, tuple)) else [trajectory] * nw
        if len(trajs) != nw:
            raise DemInputError(f"advance: {len(trajs)} trajectories for {nw} walls")
        for w, tr in enumerate(trajs):
            if tr is None:  # the wall keeps its current pose, at rest
                out[:, w, :] = self.state.wall_pose[w]
                out[:, w, 12:] = 0.0
            else:
                out[:, w, :] = tr.pose_rows(times)
        return out

    def advance(self, h: float | None = None, trajectory=None, n_steps: int | None = None):
        """Advance by h seconds (or n_steps parameter steps) with the walls following ``trajectory``
        (a WallTrajectory, one per wall in a list, or None = walls at rest at their current pose)."""
        t_call = time.perf_counter()
        tuner = self.thread_tuner
        n_threads = numba.get_num_threads()  # (numba's count of the calling thread)
        wanted = self.threads if tuner is None else tuner.threads()
        if wanted is not None:
            if wanted != n_threads:
                numba.set_num_threads(wanted)
                n_threads = wanted
        st = self.state
        if n_steps is None:
            if h is None or not (h > 0) or not math.isfinite(h):
                raise DemInputError(f"advance h = {h!r} s: must be a finite number > 0")
            n = max(1, int(math.ceil(h / self.dt * (1.0 - 1e-12))))
            dt = h / n
        else:
            if int(n_steps) < 1:
                raise DemInputError(f"advance n_steps = {n_steps!r}: must be >= 1")
            n = int(n_steps)
            dt = self.dt
            h = n * dt
        t0 = st.t
        nw = len(self.walls)
        if nw == 1 and isinstance(trajectory, WallTrajectory):  # (the FMU's case: one compiled call)
            poses = trajectory.step_poses(t0, dt, n).reshape(n, 1, 18)
        else:
            poses = self._poses_for(trajectory, t0 + dt * np.arange(1, n + 1))
        f_start = st.wall_wrench.copy()            # the wall wrench at t0 (the stored forces')
        tw_start = st.wall_pose[:nw, 12:18].copy()  # and the wall twist there
        skin2 = self.skin ** 2
        wsum = np.zeros(self._wrench_step.shape)
        wins = np.zeros(3)
        wwork = np.zeros(nw)
        g = self._g
        t_sub = time.perf_counter()
        wp = self._wp
        k = 0
        check = True
        first = True  # the first call begins with the half kick with the stored forces and the drift
        while k < n:
            k = run_steps(k, check, first, poses, st.x, st.v, st.omega, st.force, st.torque, st.radius, st.mass,
                          st.inertia, st.pstart, st.pj, st.phist, st.wstart, st.wtri, st.whist, self._wreg,
                          self._wd2, self._wq, wp["verts"], wp["tri_v"], wp["tri_n"], wp["tri_wall"], wp["tri_mu"],
                          wp["tri_edges"], wp["edge_tris"], wp["edge_owner"], wp["vert_owner"], wp["vt_start"],
                          wp["vt_idx"], self._const, dt, self._bounds, self._span, self._fbuf, self._tbuf,
                          self._wbuf, self._fimp, self._fflag, self._ftouch, self._ncnt, self._ptouch, self._pstamp,
                          self._wstamp, self._npass, g, st.x_ref,
                          self._xref_m, self._disp, skin2, st.face_impulse, st.face_contact_time, self._wrench_step, wsum,
                          wins, wwork)
            first = False
            if k < n:  # lists out of date before sub-step k: rebuild at its poses, then go on
                st.wall_pose = poses[k]
                self._rebuild()
                check = False
        self.wall_time_s["substeps"] += time.perf_counter() - t_sub
        st.t = t0 + h
        st.step += n
        st.forces_valid = True
        # velocity Verlet gives the particles the impulse of the force at t_k half before and half
        # after t_k: what the walls received within [t0, t0 + h] is the trapezoid over the force
        # times t0 .. t0 + h, dt (F_0/2 + F_1 + ... + F_N/2), not dt (F_1 + ... + F_N): _close_window
        st.wall_pose = np.empty((nw, 18))
        st.wall_wrench = np.empty((nw, 6))
        self.wall_wrench_mean = np.empty((nw, 6))
        npp, npw = _close_window(n, 0.5 * dt, f_start, tw_start, self._wrench_step, wsum, wwork, poses[-1], self._ncnt,
                                 st.wall_pose, st.wall_wrench, self.wall_wrench_mean)
        self.n_contacts = (npp, npw)
        self.kinetic_energy_mean = float(wins[0] / n)
        self.n_contacts_mean = (float(wins[1] / n), float(wins[2] / n))
        self.wall_work_window = wwork
        self.last_dt = dt
        t_done = time.perf_counter()
        self.wall_time_s["advance"] += t_done - t_call
        self.work_by_threads[n_threads] = self.work_by_threads.get(n_threads, 0.0) + float(st.n) * n
        if tuner is not None:
            tuner.record(float(st.n) * n, t_done - t_call)
        return self

    def mean_threads(self) -> float:
        """Mean numba thread count over the particle sub-steps stepped so far (0 before any)."""
        w = sum(self.work_by_threads.values())
        return sum(k * v for k, v in self.work_by_threads.items()) / w if w > 0 else 0.0

    # ------------------------------------------------------------------ outputs
    @property
    def wrench_end(self) -> np.ndarray:
        """(6,) F, T on all walls at the last sub-step (N, N m about M origin, world axes)."""
        return self.wall_wrench_end.sum(axis=0) if len(self.walls) else np.zeros(6)

    @property
    def wrench_mean(self) -> np.ndarray:
        """(6,) wrench averaged over the sub-steps of the last advance."""
        return self.wall_wrench_mean.sum(axis=0) if len(self.walls) else np.zeros(6)

    def step_outputs(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(:attr:`wrench_mean`, :attr:`wrench_end`, :attr:`kinetic_energy`) in one compiled call
        (a coupling step reads all three)."""
        st = self.state
        wm, we, ke = _step_outputs(self.wall_wrench_mean, st.wall_wrench, st.mass, st.v, st.inertia, st.omega,
                                   self._ke_scratch())
        return wm, we, float(ke)

    def _ke_scratch(self) -> np.ndarray:
        """The (n,) scratch of :func:`_kinetic_energy`, sized to the current particle count."""
        if self._ke_buf.shape[0] != self.state.n:
            self._ke_buf = np.zeros(self.state.n)
        return self._ke_buf

    @property
    def wall_work(self) -> float:
        """Work the particles did on all walls over the last advance, sum_k (F_k . v_k + T_k . omega_k) dt
        [J] (module docstring); the work into the powder through the walls is its negative."""
        return float(self.wall_work_window.sum())

    @property
    def kinetic_energy(self) -> float:
        """Translational + rotational kinetic energy of the particles [J] (DemState.kinetic_energy,
        compiled: :func:`_kinetic_energy`)."""
        st = self.state
        return float(_kinetic_energy(st.mass, st.v, st.inertia, st.omega, self._ke_scratch()))

    @property
    def time(self) -> float:
        """The clock [s]: advance(h) moves it by h (t0 + h, never accumulated in sub-steps)."""
        return self.state.t

    @time.setter
    def time(self, t: float) -> None:
        """Set the clock (e.g. to a master's tick time before a step); nothing else changes:
        wall trajectories are sampled at clock + sub-step offsets."""
        if not math.isfinite(t):
            raise DemInputError(f"time = {t!r} s: must be finite")
        self.state.t = float(t)

    def face_maps(self) -> dict:
        """Per wall name: {'impulse': (nf,) N s, 'contact_time': (nf,) s}."""
        return {w.name: {"impulse": w.face_impulse, "contact_time": w.face_contact_time} for w in self.walls}

    def reset_face_maps(self) -> None:
        self.state.face_impulse[:] = 0.0
        self.state.face_contact_time[:] = 0.0

    # ------------------------------------------------------------------ filling
    def fill(self, mass: float | None = None, n: int | None = None, fill_fraction: float | None = None,
             wall: int = 0, seed: int | None = None):
        """Place particles inside wall ``wall`` without overlaps (see dem.fill.place_particles)."""
        from robomould.dem.fill import place_particles
        st = place_particles(self, mass=mass, n=n, fill_fraction=fill_fraction, wall=wall, seed=seed)
        self.set_state(st)
        return self

    def settle(self, max_time: float = 5.0, check_interval: float = 0.05, ke_per_weight: float | None = None,
               min_time: float = 0.0):
        """Run with walls at rest until the kinetic energy per particle falls below
        ke_per_weight x m g d (default DemParams.ke_settled = 1e-6); returns the settled time (s).
        Raises DemInputError if not settled within max_time."""
        from robomould.dem.fill import settle
        return settle(self, max_time=max_time, check_interval=check_interval, ke_per_weight=ke_per_weight,
                      min_time=min_time)

    def fill_and_settle(self, mass: float, seed: int, min_time: float = 0.0, extra_time: float = 10.0) -> float:
        """A bed of ``mass`` [kg] in the walls where they stand: :meth:`fill` (seed ``seed``, also
        kept as :attr:`seed`), then :meth:`settle` with walls at rest for at least ``min_time`` [s]
        and then until the kinetic-energy criterion, at most ``extra_time`` [s] more (else
        DemInputError).  Returns the settled time [s], also kept as ``settled_time_s``.  Clock and
        wall-contact maps run on from the fill: callers that start a run here reset them."""
        self.seed = seed
        t0 = time.perf_counter()
        self.fill(mass=mass, seed=self.seed)
        t1 = time.perf_counter()
        stepping = {k: self.wall_time_s[k] for k in ("substeps", "advance")}
        self.settled_time_s = self.settle(max_time=min_time + extra_time, min_time=min_time)
        self.wall_time_s.update(stepping)  # settling's steps are booked as settling, not as stepping
        self.wall_time_s["fill"] += t1 - t0
        self.wall_time_s["settle"] += time.perf_counter() - t1
        return self.settled_time_s
