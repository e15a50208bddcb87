"""The child process of dem/kernel_cache.py: call every DEM kernel once with DemSim's argument
types, so numba's cache holds them before any simulation runs (see kernel_cache for why)."""
from __future__ import annotations


def exercise() -> None:
    """Call every kernel once with DemSim's argument types: a 100-sphere drum, filled, stepped at
    rest, then turning (list rebuilds included)."""
    import numpy as np

    from robomould.dem.geometry import drum_mesh
    from robomould.dem.motion import WallTrajectory, rotation_angle
    from robomould.dem.params import DemParams
    from robomould.dem.simulate import DemSim
    from robomould.dem.walls import MeshWall

    p = DemParams.from_material(radius=2e-3, mu_pp=0.5, mu_pw=0.3, gravity=(0.0, -9.81, 0.0))
    sim = DemSim(p, [MeshWall(drum_mesh(0.05, 0.02, 32), mu=0.3, name="drum")])
    sim.fill(n=100, seed=0)
    sim.advance(n_steps=50, trajectory=None)
    traj = WallTrajectory.constant_acceleration(sim.time, 50 * sim.dt, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0),
                                                (0, 0, 3.0))
    sim.advance(n_steps=50, trajectory=traj)
    sim.advance(h=10.5 * sim.dt, trajectory=None)
    herm = WallTrajectory.hermite(sim.time, 10 * sim.dt, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, 3.0),
                                  (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, 3.0))
    sim.advance(n_steps=10, trajectory=herm)
    herm.sample([sim.time])
    rotation_angle(np.array([1.0, 0, 0, 0]), np.array([0.0, 1, 0, 0]))


if __name__ == "__main__":
    exercise()
