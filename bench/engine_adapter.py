"""The rotating-drum benchmark case (bench/liggghts/deck.py DrumCase) in this project's DEM engine.

Same start lattice, material, time step, skin and tensile rule as the LIGGGHTS deck; the drum
wall is a :class:`dem.walls.MeshWall` of :func:`dem.geometry.drum_mesh` with friction mu_pw,
turning about +z at the case's rpm from the settled state (pose q(t) = exp(Omega (t - t0) z/2)).
"""
from __future__ import annotations

import math
import time

import numpy as np

from bench.liggghts.deck import DrumCase, lattice_fill


def make_params(case: DrumCase):
    from robomould.dem.params import DemParams
    return DemParams.from_material(
        radius=case.radius_m, density=case.density, youngs_modulus=case.youngs, poisson_ratio=case.poisson,
        restitution=case.restitution, mu_pp=case.mu_pp, mu_pw=case.mu_pw,
        rolling_model="epsd2" if case.mu_r > 0 else "off", rolling_friction=case.mu_r,
        limit_force=case.limit_force, gravity=(0.0, -case.gravity, 0.0), dt=case.time_step, skin=case.skin_m)


def build_drum_sim(case: DrumCase):
    from robomould.dem.geometry import drum_mesh
    from robomould.dem.simulate import DemSim
    from robomould.dem.state import DemState
    from robomould.dem.walls import MeshWall
    params = make_params(case)
    wall = MeshWall(drum_mesh(case.diameter_m, case.width_m, case.segments), mu=case.mu_pw, name="drum")
    sim = DemSim(params, [wall])
    st = DemState.from_particles(lattice_fill(case), case.radius_m, case.density, wall_pose=sim.state.wall_pose,
                                 n_faces=sim.n_faces)
    sim.set_state(st)
    return sim


def rotation(sim, case: DrumCase, n_steps: int):
    """Trajectory turning the drum at +Omega about z from the current time and pose for n_steps steps."""
    from robomould.dem.motion import WallTrajectory
    t0 = sim.time
    R = sim.state.wall_pose[0, 3:12].reshape(3, 3)
    ang = math.atan2(R[1, 0], R[0, 0])  # current angle about z
    q0 = (math.cos(0.5 * ang), 0.0, 0.0, math.sin(0.5 * ang))
    return WallTrajectory.constant_acceleration(t0, n_steps * sim.dt, (0, 0, 0), q0, (0, 0, 0),
                                                (0, 0, case.omega))


class DrumTimer:
    """The drum case settled once (untimed, one thread), then timed rotation runs on demand, one
    per ``run(threads)`` call, each continuing that thread count's own run from where its last
    run ended (as LIGGGHTS' back-to-back ``run`` commands do); for interleaved timing against
    LIGGGHTS (bench/dem_vs_liggghts.py).  ``run`` returns wall and CPU seconds of the stepping."""

    def __init__(self, case: DrumCase):
        import numba
        self.case = case
        self.sim = build_drum_sim(case)
        numba.set_num_threads(1)
        t0 = time.perf_counter()
        done = 0
        while done < case.n_settle:
            k = min(2000, case.n_settle - done)
            self.sim.advance(n_steps=k, trajectory=None)
            done += k
        self.settle_s = time.perf_counter() - t0
        self.ke_settled = float(self.sim.kinetic_energy)
        self.settled = self.sim.get_state()
        self.n = int(self.settled.n)
        self._states: dict[int, object] = {}
        self._current: int | None = None

    def run(self, threads: int) -> dict:
        import numba
        sim = self.sim
        if self._current != threads:
            if self._current is not None:
                self._states[self._current] = sim.get_state()
            sim.set_state(self._states.get(threads, self.settled))
            self._current = threads
        numba.set_num_threads(int(threads))
        traj = rotation(sim, self.case, self.case.n_steps)
        r0 = sim.n_rebuilds
        t1, c1 = time.perf_counter(), time.process_time()
        sim.advance(n_steps=self.case.n_steps, trajectory=traj)
        wall, cpu = time.perf_counter() - t1, time.process_time() - c1
        return {"wall_s": wall, "cpu_s": cpu, "rebuilds": sim.n_rebuilds - r0,
                "rate": self.n * self.case.n_steps / wall}

    def summary(self) -> dict:
        sim = self.sim
        return {"n": self.n, "settle_s": self.settle_s, "ke_settled": self.ke_settled,
                "contacts": list(sim.n_contacts), "ke_end": float(sim.kinetic_energy),
                # neighbour-list pairs per particle (a half list within 2 r + skin), as LIGGGHTS' "Ave neighs/atom"
                "neighs_per_atom": float(len(sim.state.pj)) / max(int(sim.state.n), 1)}


def first_steps(case: DrumCase) -> float:
    """Wall time of building the simulation and its first few steps (compiles or loads the kernels)."""
    t0 = time.perf_counter()
    sim = build_drum_sim(case)
    sim.advance(n_steps=max(case.n_settle, 1), trajectory=None)
    sim.advance(n_steps=max(case.n_steps, 1), trajectory=rotation(sim, case, max(case.n_steps, 1)))
    return time.perf_counter() - t0


if __name__ == "__main__":  # quick manual check: python -m bench.engine_adapter
    c = DrumCase(n_settle=2000, n_steps=500)
    timer = DrumTimer(c)
    print(timer.run(1), timer.run(2), timer.summary())
    s = build_drum_sim(c)
    print(np.asarray(s.state.x).shape)
