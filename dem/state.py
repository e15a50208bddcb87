"""DEM state: every array that evolves, apart from the frozen DemParams.

``DemState.copy()`` is a deep copy; DemSim.get_state()/set_state() use it, so a run continued
from a saved state is bit-identical to the uninterrupted run.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from robomould.dem.neighbours import HIST

__all__ = ["DemState"]


def _z(*shape, dtype=np.float64):
    return np.zeros(shape, dtype=dtype)


@dataclass
class DemState:
    """Arrays (n particles, world axes, SI):

    x, v, omega (n,3) position m, velocity m/s, angular velocity rad/s; radius, mass, inertia (n,)
    m, kg, kg m^2 (solid sphere 2/5 m r^2); force, torque (n,3) total at the current state;
    pair list CSR (pstart (n+1,), pj, phist (m,6) shear spring m + rolling torque N m);
    wall list CSR (wstart, wtri, whist); x_ref (n,3) and wall_pose_ref (nw,18) at the last
    list build; wall_pose (nw,18) current: p(3), R row-major(9), v(3), omega(3);
    face_impulse, face_contact_time (nf,) accumulated N s, s; wall_wrench (nw,6) the particles'
    force N and torque N m (about each wall's M origin, world axes) on each wall, from the same
    force pass as force/torque; t (s), step count, forces_valid (force/torque/wall_wrench belong
    to x, v), seed and rng_state of the filling.
    """

    x: np.ndarray = field(default_factory=lambda: _z(0, 3))
    v: np.ndarray = field(default_factory=lambda: _z(0, 3))
    omega: np.ndarray = field(default_factory=lambda: _z(0, 3))
    radius: np.ndarray = field(default_factory=lambda: _z(0))
    mass: np.ndarray = field(default_factory=lambda: _z(0))
    inertia: np.ndarray = field(default_factory=lambda: _z(0))
    force: np.ndarray = field(default_factory=lambda: _z(0, 3))
    torque: np.ndarray = field(default_factory=lambda: _z(0, 3))
    pstart: np.ndarray = field(default_factory=lambda: _z(1, dtype=np.int64))
    pj: np.ndarray = field(default_factory=lambda: _z(0, dtype=np.int64))
    phist: np.ndarray = field(default_factory=lambda: _z(0, HIST))
    wstart: np.ndarray = field(default_factory=lambda: _z(1, dtype=np.int64))
    wtri: np.ndarray = field(default_factory=lambda: _z(0, dtype=np.int64))
    whist: np.ndarray = field(default_factory=lambda: _z(0, HIST))
    x_ref: np.ndarray = field(default_factory=lambda: _z(0, 3))
    wall_pose_ref: np.ndarray = field(default_factory=lambda: _z(0, 18))
    wall_pose: np.ndarray = field(default_factory=lambda: _z(0, 18))
    face_impulse: np.ndarray = field(default_factory=lambda: _z(0))
    face_contact_time: np.ndarray = field(default_factory=lambda: _z(0))
    wall_wrench: np.ndarray = field(default_factory=lambda: _z(0, 6))
    t: float = 0.0
    step: int = 0
    forces_valid: bool = False
    lists_valid: bool = False
    seed: int = 1
    rng_state: dict | None = None

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @classmethod
    def from_particles(cls, x, radius, density, v=None, omega=None, wall_pose=None, n_faces=0, seed=1):
        """State of solid spheres at x (n,3) with radii (n,), density (kg/m^3)."""
        x = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 3)
        n = len(x)
        r = np.ascontiguousarray(np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))).copy()
        m = density * 4.0 / 3.0 * np.pi * r ** 3
        st = cls(x=x.copy(), v=_z(n, 3) if v is None else np.array(v, dtype=np.float64).reshape(n, 3),
                 omega=_z(n, 3) if omega is None else np.array(omega, dtype=np.float64).reshape(n, 3),
                 radius=r, mass=m, inertia=0.4 * m * r ** 2, force=_z(n, 3), torque=_z(n, 3),
                 pstart=_z(n + 1, dtype=np.int64), wstart=_z(n + 1, dtype=np.int64), x_ref=x.copy(),
                 face_impulse=_z(n_faces), face_contact_time=_z(n_faces), seed=seed)
        if wall_pose is not None:
            st.wall_pose = np.array(wall_pose, dtype=np.float64)
            st.wall_pose_ref = st.wall_pose.copy()
        return st

    def copy(self) -> "DemState":
        kw = {}
        for f in fields(self):
            val = getattr(self, f.name)
            if isinstance(val, np.ndarray):
                val = val.copy()
            elif isinstance(val, dict):
                import copy as _copy
                val = _copy.deepcopy(val)
            kw[f.name] = val
        return DemState(**kw)

    def kinetic_energy(self) -> float:
        """Translational + rotational kinetic energy (J)."""
        return float(0.5 * np.sum(self.mass * np.einsum("ij,ij->i", self.v, self.v))
                     + 0.5 * np.sum(self.inertia * np.einsum("ij,ij->i", self.omega, self.omega)))
