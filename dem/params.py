"""Frozen DEM parameters (SI) and the time-step rules.

Contact law: LIGGGHTS ``pair_style gran model hertz tangential history`` (LIGGGHTS 3.x,
normal_model_hertz.h / tangential_model_history.h), written out in docs/dem.md:

    Y* = 1/((1-nu1^2)/E1 + (1-nu2^2)/E2),   G* = 1/(2(2-nu1)(1+nu1)/E1 + 2(2-nu2)(1+nu2)/E2)
    R* = r1 r2/(r1+r2) (wall: r1),          m* = m1 m2/(m1+m2) (wall: m1)
    kn = 4/3 Y* sqrt(R* d),  kt = 8 G* sqrt(R* d),  Sn = 2 Y* sqrt(R* d),  St = kt
    beta = ln e / sqrt(ln^2 e + pi^2),  gamma_{n,t} = -2 sqrt(5/6) beta sqrt(S_{n,t} m*)

Time step: Rayleigh time T_R = pi r sqrt(rho/G) / (0.1631 nu + 0.8766) of the smallest
particle (Li et al. 2005; the rule LIGGGHTS' users size their step with).  Default step
``dt_fraction`` (0.2) x T_R; a user step above ``DT_MAX_FRACTION`` (0.5) x T_R is refused.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from robomould.dem.errors import DemInputError

__all__ = ["DemParams", "DT_DEFAULT_FRACTION", "DT_MAX_FRACTION", "effective_moduli", "beta_from_restitution"]

DT_DEFAULT_FRACTION = 0.2   # default step / Rayleigh time
DT_MAX_FRACTION = 0.5       # refused above this (stability + contact resolution, see docs/dem.md)


def effective_moduli(E1: float, nu1: float, E2: float, nu2: float) -> tuple[float, float]:
    """(Y*, G*) of two materials as LIGGGHTS' MODEL_PARAMS createYeff/createGeff."""
    y = 1.0 / ((1.0 - nu1 ** 2) / E1 + (1.0 - nu2 ** 2) / E2)
    g = 1.0 / (2.0 * (2.0 - nu1) * (1.0 + nu1) / E1 + 2.0 * (2.0 - nu2) * (1.0 + nu2) / E2)
    return y, g


def beta_from_restitution(e: float) -> float:
    """beta = ln e / sqrt(ln^2 e + pi^2) (<= 0; 0 for e = 1)."""
    if e >= 1.0:
        return 0.0
    le = math.log(e)
    return le / math.sqrt(le * le + math.pi ** 2)


def _check(name: str, value: float, lo: float | None, hi: float | None, lo_open=False, hi_open=False,
           unit: str = "") -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise DemInputError(f"{name} = {value!r}: expected a number") from None
    bad = not math.isfinite(v)
    if lo is not None and (v < lo or (lo_open and v == lo)):
        bad = True
    if hi is not None and (v > hi or (hi_open and v == hi)):
        bad = True
    if bad:
        rng = ("(" if lo_open else "[") + ("-inf" if lo is None else repr(lo)) + ", " + \
              ("inf" if hi is None else repr(hi)) + (")" if hi_open else "]")
        raise DemInputError(f"{name} = {value!r}{' ' + unit if unit else ''}: out of range, allowed {rng}")
    return v


@dataclass(frozen=True)
class DemParams:
    """All DEM model parameters, SI units.  Build with :meth:`from_material` (validates).

    Particle material: density, youngs_modulus, poisson_ratio.  Walls: wall_youngs_modulus,
    wall_poisson_ratio (default: the particle material).  Restitution e (particle-particle)
    and restitution_wall.  Friction: mu_pp here; the wall friction mu_pw is a property of
    each :class:`dem.walls.MeshWall` (``mu_pw`` here is the default a wall takes).
    Options (off by default, LIGGGHTS names): rolling_model 'epsd2' with rolling_friction
    mu_r; cohesion_model 'sjkr' with cohesion_energy_density k (J/m^3) between particles and
    wall_cohesion_energy_density (J/m^3, default 0) between a particle and a wall (another material).
    limit_force: False = the normal force may turn tensile near separation (LIGGGHTS'
    default); True = clipped at zero (``limitForce on``).
    dt: time step (None = DT_DEFAULT_FRACTION x Rayleigh time).  skin: Verlet skin (m).
    """

    radius: float = 0.01
    radius_spread: float = 0.0
    density: float = 916.0
    youngs_modulus: float = 5e6
    poisson_ratio: float = 0.3
    wall_youngs_modulus: float = 5e6
    wall_poisson_ratio: float = 0.3
    restitution: float = 0.5
    restitution_wall: float = 0.5
    mu_pp: float = 0.8
    mu_pw: float = 0.3
    rolling_model: str = "off"
    rolling_friction: float = 0.0
    cohesion_model: str = "off"
    cohesion_energy_density: float = 0.0
    wall_cohesion_energy_density: float = 0.0
    limit_force: bool = False
    gravity: tuple = (0.0, 0.0, -9.81)
    dt: float | None = None
    skin: float | None = None
    ke_settled: float = 1e-6

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_material(cls, radius=0.01, density=916.0, youngs_modulus=5e6, poisson_ratio=0.3,
                      restitution=0.5, mu_pp=0.8, mu_pw=0.3, *, radius_spread=0.0,
                      wall_youngs_modulus=None, wall_poisson_ratio=None, restitution_wall=None,
                      rolling_model="off", rolling_friction=0.0, cohesion_model="off",
                      cohesion_energy_density=0.0, wall_cohesion_energy_density=0.0, limit_force=False,
                      gravity=(0.0, 0.0, -9.81),
                      dt=None, skin=None, ke_settled=1e-6) -> "DemParams":
        """Validated parameters; every bad value raises DemInputError naming field, value, range."""
        p = cls(radius=radius, radius_spread=radius_spread, density=density, youngs_modulus=youngs_modulus,
                poisson_ratio=poisson_ratio,
                wall_youngs_modulus=youngs_modulus if wall_youngs_modulus is None else wall_youngs_modulus,
                wall_poisson_ratio=poisson_ratio if wall_poisson_ratio is None else wall_poisson_ratio,
                restitution=restitution, restitution_wall=restitution if restitution_wall is None else
                restitution_wall, mu_pp=mu_pp, mu_pw=mu_pw, rolling_model=rolling_model,
                rolling_friction=rolling_friction, cohesion_model=cohesion_model,
                cohesion_energy_density=cohesion_energy_density,
                wall_cohesion_energy_density=wall_cohesion_energy_density, limit_force=bool(limit_force),
                gravity=tuple(float(g) for g in gravity), dt=dt, skin=skin, ke_settled=ke_settled)
        p.validate()
        return p

    def replace(self, **kw) -> "DemParams":
        p = replace(self, **kw)
        p.validate()
        return p

    def validate(self) -> None:
        _check("radius", self.radius, 0.0, None, lo_open=True, unit="m")
        _check("radius_spread", self.radius_spread, 0.0, 0.9, hi_open=False)
        _check("density", self.density, 0.0, None, lo_open=True, unit="kg/m^3")
        _check("youngs_modulus", self.youngs_modulus, 0.0, None, lo_open=True, unit="Pa")
        _check("wall_youngs_modulus", self.wall_youngs_modulus, 0.0, None, lo_open=True, unit="Pa")
        _check("poisson_ratio", self.poisson_ratio, -1.0, 0.5, lo_open=True, hi_open=True)
        _check("wall_poisson_ratio", self.wall_poisson_ratio, -1.0, 0.5, lo_open=True, hi_open=True)
        _check("restitution", self.restitution, 0.0, 1.0, lo_open=True)
        _check("restitution_wall", self.restitution_wall, 0.0, 1.0, lo_open=True)
        _check("mu_pp", self.mu_pp, 0.0, None)
        _check("mu_pw", self.mu_pw, 0.0, None)
        if self.rolling_model not in ("off", "epsd2"):
            raise DemInputError(f"rolling_model = {self.rolling_model!r}: allowed 'off' or 'epsd2'")
        if self.cohesion_model not in ("off", "sjkr"):
            raise DemInputError(f"cohesion_model = {self.cohesion_model!r}: allowed 'off' or 'sjkr'")
        _check("rolling_friction", self.rolling_friction, 0.0, None)
        _check("cohesion_energy_density", self.cohesion_energy_density, 0.0, None, unit="J/m^3")
        _check("wall_cohesion_energy_density", self.wall_cohesion_energy_density, 0.0, None, unit="J/m^3")
        if len(self.gravity) != 3 or not all(math.isfinite(g) for g in self.gravity):
            raise DemInputError(f"gravity = {self.gravity!r}: expected 3 finite numbers (m/s^2, world axes)")
        _check("ke_settled", self.ke_settled, 0.0, None, lo_open=True)
        if self.skin is not None:
            _check("skin", self.skin, 0.0, None, lo_open=True, unit="m")
        if self.dt is not None:
            _check("dt", self.dt, 0.0, None, lo_open=True, unit="s")
            lim = self.stable_time_step()
            if self.dt > lim:
                raise DemInputError(f"dt = {self.dt:.6g} s: above the stable limit {lim:.6g} s "
                                    f"({DT_MAX_FRACTION} x Rayleigh time {self.rayleigh_time():.6g} s); "
                                    f"allowed (0, {lim:.6g}]")

    # ------------------------------------------------------------------ derived
    @property
    def r_min(self) -> float:
        return self.radius * (1.0 - self.radius_spread)

    @property
    def r_max(self) -> float:
        return self.radius * (1.0 + self.radius_spread)

    @property
    def shear_modulus(self) -> float:
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    def rayleigh_time(self) -> float:
        """T_R = pi r_min sqrt(rho/G) / (0.1631 nu + 0.8766) (s), smallest particle."""
        nu = self.poisson_ratio
        return math.pi * self.r_min * math.sqrt(self.density / self.shear_modulus) / (0.1631 * nu + 0.8766)

    def stable_time_step(self) -> float:
        """Largest accepted step: DT_MAX_FRACTION x Rayleigh time."""
        return DT_MAX_FRACTION * self.rayleigh_time()

    def time_step(self) -> float:
        """The step used: ``dt`` or DT_DEFAULT_FRACTION x Rayleigh time."""
        return DT_DEFAULT_FRACTION * self.rayleigh_time() if self.dt is None else float(self.dt)

    def skin_length(self) -> float:
        """Verlet skin (m): ``skin`` or 0.5 x mean radius."""
        return 0.5 * self.radius if self.skin is None else float(self.skin)

    def particle_mass(self, r=None) -> float:
        r = self.radius if r is None else r
        return self.density * 4.0 / 3.0 * math.pi * r ** 3

    def pp_moduli(self) -> tuple[float, float]:
        return effective_moduli(self.youngs_modulus, self.poisson_ratio, self.youngs_modulus, self.poisson_ratio)

    def pw_moduli(self) -> tuple[float, float]:
        return effective_moduli(self.youngs_modulus, self.poisson_ratio, self.wall_youngs_modulus,
                                self.wall_poisson_ratio)

    def kernel_constants(self) -> np.ndarray:
        """Float64 array the kernels read (see dem.kernels.C_* indices)."""
        ypp, gpp = self.pp_moduli()
        ypw, gpw = self.pw_moduli()
        return np.array([ypp, gpp, beta_from_restitution(self.restitution), self.mu_pp,
                         ypw, gpw, beta_from_restitution(self.restitution_wall),
                         self.rolling_friction if self.rolling_model == "epsd2" else 0.0,
                         self.cohesion_energy_density if self.cohesion_model == "sjkr" else 0.0,
                         1.0 if self.limit_force else 0.0,
                         1.0 if self.rolling_model == "epsd2" else 0.0,
                         self.wall_cohesion_energy_density if self.cohesion_model == "sjkr" else 0.0],
                        dtype=np.float64)
