"""The child processes of dem/kernel_cache.py: call every DEM kernel once with DemSim's argument
types, so numba's cache holds them before any simulation runs (see kernel_cache for why).

The kernels are compiled in two parts that run side by side, one process each (a numba compile
is single-threaded, and the two parts take about as long):

* ``steps``: the force pass, the kick/drift, the sub-step driver and the wall reductions
  (dem/kernels.py), through a DemSim whose neighbour lists are built by NumPy stand-ins of the
  same types (so this part never compiles the list builders);
* ``lists``: the wall-motion kernels (dem/motion.py), the neighbour-list builders
  (dem/neighbours.py) and the fill's winding-number kernel (dem/fill.py), through a DemSim whose
  force pass is left out.

Each part patches the module it drives, so each runs in a process of its own.
"""
from __future__ import annotations

import sys

PARTS = ("steps", "lists")


def _case():
    from robomould.dem.geometry import drum_mesh
    from robomould.dem.params import DemParams
    from robomould.dem.walls import MeshWall
    p = DemParams.from_material(radius=2e-3, mu_pp=0.5, mu_pw=0.3, gravity=(0.0, -9.81, 0.0))
    return p, [MeshWall(drum_mesh(0.05, 0.02, 32), mu=0.3, name="drum")]


def _motion() -> None:
    import numpy as np

    from robomould.dem.motion import WallTrajectory, rotation_angle
    ca = WallTrajectory.constant_acceleration(0.0, 1e-3, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, 3.0))
    herm = WallTrajectory.hermite(0.0, 1e-3, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, 3.0), (0, 0, 0),
                                  (1, 0, 0, 0), (0, 0, 0), (0, 0, 3.0))
    for tr in (ca, herm):
        tr.pose_rows(np.array([1e-4, 2e-4]))
        tr.sample([1e-3])
        tr.step_poses(0.0, 1e-4, 2)  # (the advance's and the powder FMU's per-step calls)
        tr.row_at(1e-3)
    rotation_angle(np.array([1.0, 0, 0, 0]), np.array([0.0, 1, 0, 0]))


def exercise_steps() -> None:
    """The step kernels with DemSim's argument types; lists from NumPy stand-ins (empty rows)."""
    import numpy as np

    from robomould.dem import simulate
    from robomould.dem.motion import WallTrajectory
    from robomould.dem.neighbours import HIST
    from robomould.dem.state import DemState

    def no_lists(x, *args):  # the builders' return types: CSR start, partners, history
        return np.zeros(x.shape[0] + 1, np.int64), np.zeros(0, np.int64), np.zeros((0, HIST))

    simulate.build_pair_list, simulate.build_wall_list = no_lists, no_lists
    p, walls = _case()
    sim = simulate.DemSim(p, walls)
    g = np.arange(4) * 5e-3 - 7.5e-3
    x = np.array([(a, b, c) for a in g for b in g for c in g[1:3]])
    sim.set_state(DemState.from_particles(x, p.radius, p.density, wall_pose=sim.state.wall_pose,
                                          n_faces=sim.n_faces))
    sim.advance(n_steps=20, trajectory=None)
    traj = WallTrajectory.constant_acceleration(sim.time, 20 * sim.dt, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0),
                                                (0, 0, 3.0))
    sim.advance(n_steps=20, trajectory=traj)
    sim.advance(h=10.5 * sim.dt, trajectory=None)
    sim.step_outputs()
    _ = sim.kinetic_energy


def exercise_lists() -> None:
    """The motion, list and fill kernels with DemSim's argument types (no force pass)."""
    from robomould.dem import simulate
    _motion()
    simulate.DemSim._initial_forces = lambda self: None
    p, walls = _case()
    sim = simulate.DemSim(p, walls)
    sim.fill(n=100, seed=0)
    sim._rebuild()


if __name__ == "__main__":
    {"steps": exercise_steps, "lists": exercise_lists}[sys.argv[1]]()  # python -m robomould.dem.warmup steps|lists
