"""Shared helpers of the DEM tests (not a test module)."""
import numpy as np

from robomould.dem.geometry import box_mesh
from robomould.dem.params import DemParams
from robomould.dem.simulate import DemSim
from robomould.dem.state import DemState
from robomould.dem.walls import MeshWall


def two_body_sim(params, x, v, omega=None, box=1.0, mu_wall=None):
    """A few particles in a big box container (walls far away unless placed near the floor)."""
    wall = MeshWall(box_mesh([box, box, box]), mu=mu_wall, name="box")
    st = DemState.from_particles(np.asarray(x, float), params.radius, params.density, v=v, omega=omega)
    return DemSim(params, [wall], st)


def run_collect(sim, n_steps, every=1):
    """Step and record (n_contacts pp, pw, x, v, omega) after each block of steps."""
    rec = []
    for _ in range(n_steps // every):
        sim.advance(n_steps=every)
        s = sim.state
        rec.append((sim.n_contacts[0], sim.n_contacts[1], s.x.copy(), s.v.copy(), s.omega.copy()))
    return rec
