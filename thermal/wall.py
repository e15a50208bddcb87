"""The heated mould wall, the air and powder inside it, and the polymer layer that grows on it.

Model (per mesh face f of the mould, frame M; SI, temperatures in K):

- **Shell.** Each face is a thin wall lumped through its thickness e_f (Biot number h e / k << 1:
  ``biot_number``), heat capacity per area C_f = rho c e_f [J/(m^2 K)], conduction along the
  shell to each neighbour g through their shared edge (two-point flux: G_fg = k e L_fg / |x_f - x_g|
  [W/K], e the mean of the two thicknesses).
- **Outside.** A heater flux q_f(t) [W/m^2] (heater zones), an oven: h_out (T_oven(t) - T_f), fans
  or other losses: h_loss(t) (T_amb - T_f).
- **Inside.** Where powder touches the wall (contact fraction phi_f in [0, 1], from the DEM) the wall
  exchanges heat with the powder pool through the deposited layer and a contact coefficient,
  U_c = 1 / (delta_f / k_p + 1 / h_contact); elsewhere with the internal air (one node, its trace the
  PIAT curve), U_a = 1 / (delta_f / k_p + 1 / h_air); delta_f = m_f / rho_p the layer thickness.
- **Deposition.** Powder sticks where it touches a surface above the tack temperature: the layer's
  surface T_s = T_f - U_c (T_f - T_pool) delta_f / k_p >= T_tack (checked at the start of a step).
  There the heat through the contact heats the powder to melting and melts it (a heat-limited
  sintering front): dm_f/dt = phi_f U_c (T_f - T_pool) / (c_p (T_melt - T_pool) + L); it does not
  warm the pool.  The pool loses what deposits: pool + deposit = charge exactly, at every step.
- **Nodes.** Air: C_air dT_air/dt = sum_f A_f (1 - phi_f) U_a (T_f - T_air).  Pool: M_pool c_p dT_pool/dt
  = sum over faces not depositing of A_f phi_f U_c (T_f - T_pool).

Time stepping: backward Euler for the temperatures (one sparse linear solve a step; unconditionally
stable for the stiff shell conduction), layer thickness and the depositing set frozen over the step,
deposits from the solved end-of-step temperatures, so the energy ledger (``Ledger``) closes to
round-off: heat in - heat out = change of wall, air, pool and deposit enthalpy.  The step in which
the pool runs out is split at the moment it does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csc_matrix
from scipy.sparse.linalg import splu

from robomould.thermal.errors import ThermalInputError

__all__ = ["WallMaterial", "Polymer", "Shell", "ThermalState", "Ledger", "Heating", "ContactMap",
           "MATERIALS", "HDPE", "biot_number", "step", "run"]


EMPTY_FRACTION = 1e-12  # a pool below this fraction of the charge is empty (ThermalState.pool_empty)


def _positive(name: str, value: float, unit: str, allow_zero: bool = False) -> float:
    v = float(value)
    ok = math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
    if not ok:
        raise ThermalInputError(f"{name} = {value!r} {unit}: must be a finite number {'>= 0' if allow_zero else '> 0'}")
    return v


def _kelvin(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ThermalInputError(f"{name} = {value!r} K: a temperature must be above absolute zero (> 0 K)")
    return v


@dataclass(frozen=True)
class WallMaterial:
    """Mould wall: density rho [kg/m^3], specific heat c [J/(kg K)], conductivity k [W/(m K)]."""

    name: str
    rho: float
    c: float
    k: float

    def __post_init__(self):
        for n, u in (("rho", "kg/m^3"), ("c", "J/(kg K)"), ("k", "W/(m K)")):
            _positive(f"wall material {self.name}: {n}", getattr(self, n), u)


# handbook values at room temperature (Incropera & DeWitt, Fundamentals of Heat and Mass Transfer,
# table A.1): plain carbon steel (AISI 1010) and aluminium alloy 6061 (a common rotomoulding mould)
MATERIALS = {"steel": WallMaterial("steel", 7832.0, 434.0, 63.9),
             "aluminium": WallMaterial("aluminium", 2700.0, 896.0, 167.0)}


@dataclass(frozen=True)
class Polymer:
    """The powder's polymer: tack and melting temperatures [K], solid density [kg/m^3], specific
    heat [J/(kg K)], latent heat of melting [J/kg], conductivity of the layer [W/(m K)]."""

    tack_K: float
    melt_K: float
    rho_solid: float
    c: float
    latent: float
    k: float

    def __post_init__(self):
        _kelvin("polymer tack temperature", self.tack_K)
        _kelvin("polymer melting temperature", self.melt_K)
        if self.tack_K > self.melt_K:
            raise ThermalInputError(f"polymer tack temperature {self.tack_K:g} K is above the melting temperature "
                                    f"{self.melt_K:g} K: powder becomes tacky before it melts (tack <= melt)")
        _positive("polymer solid density", self.rho_solid, "kg/m^3")
        _positive("polymer specific heat", self.c, "J/(kg K)")
        _positive("polymer latent heat", self.latent, "J/kg", allow_zero=True)
        _positive("polymer conductivity", self.k, "W/(m K)")


# rotomoulding-grade HDPE (Crawford & Throne, Rotational Molding Technology, 2002, ch. 2 and 5):
# tack ~ 110 C where the powder starts to stick, peak melting ~ 130 C, solid density 950 kg/m^3,
# c_p ~ 2300 J/(kg K) averaged over the heating range, latent heat ~ 200 kJ/kg, k ~ 0.4 W/(m K)
HDPE = Polymer(tack_K=383.15, melt_K=403.15, rho_solid=950.0, c=2300.0, latent=2.0e5, k=0.4)


@dataclass(frozen=True, eq=False)
class Shell:
    """Frozen parameters of the wall and the inside (see module doc).

    Arrays (n faces): ``area`` [m^2], ``centroid`` (n, 3) [m] frame M, ``thickness`` [m]; the
    conduction graph ``edges`` (m, 2) face pairs with conductances ``conductance`` (m,) [W/K]."""

    area: np.ndarray
    centroid: np.ndarray
    thickness: np.ndarray
    material: WallMaterial
    edges: np.ndarray
    conductance: np.ndarray
    polymer: Polymer = HDPE
    h_air: float = 10.0          # wall (or layer) -> internal air [W/(m^2 K)]
    h_contact: float = 100.0     # wall (or layer) -> touching powder [W/(m^2 K)]
    air_capacity: float = 100.0  # internal air [J/K]
    charge_kg: float = 5.0

    def __post_init__(self):
        n = np.asarray(self.area).size
        for name, shape in (("area", (n,)), ("centroid", (n, 3)), ("thickness", (n,))):
            a = np.array(getattr(self, name), dtype=float)
            if a.shape != shape or not np.all(np.isfinite(a)):
                raise ThermalInputError(f"shell {name}: shape {a.shape}, expected {shape} finite values")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if np.any(self.area <= 0) or np.any(self.thickness <= 0):
            raise ThermalInputError("shell: every face needs an area > 0 and a wall thickness > 0")
        e = np.array(self.edges, dtype=np.int64).reshape(-1, 2)
        g = np.array(self.conductance, dtype=float).reshape(-1)
        if len(e) != len(g) or (len(e) and (e.min() < 0 or e.max() >= n)) or np.any(g < 0):
            raise ThermalInputError("shell: edges must pair face indices and conductances be >= 0")
        for a in (e, g):
            a.setflags(write=False)
        object.__setattr__(self, "edges", e)
        object.__setattr__(self, "conductance", g)
        for name in ("h_air", "h_contact", "air_capacity"):
            _positive(f"shell {name}", getattr(self, name), "")
        _positive("powder charge", self.charge_kg, "kg", allow_zero=True)

    @property
    def n(self) -> int:
        return self.area.size

    @property
    def capacity(self) -> np.ndarray:
        """Heat capacity per area of each face, rho c e [J/(m^2 K)]."""
        return self.material.rho * self.material.c * self.thickness

    @classmethod
    def from_mesh(cls, vertices, faces, thickness_m, material: WallMaterial, **kw) -> "Shell":
        """The shell of a triangle mesh (frame M): areas, centroids and the edge conductances
        G = k e L / d between faces that share an edge (L its length, d the centroid distance)."""
        v = np.asarray(vertices, float)
        f = np.asarray(faces, np.int64)
        tri = v[f]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        cen = tri.mean(axis=1)
        e = np.broadcast_to(np.asarray(thickness_m, float), (len(f),)).copy()
        edge_v = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        owner = np.tile(np.arange(len(f)), 3)
        order = np.lexsort((edge_v[:, 1], edge_v[:, 0]))
        ev, ow = edge_v[order], owner[order]
        same = np.all(ev[1:] == ev[:-1], axis=1)
        a, b = ow[:-1][same], ow[1:][same]
        L = np.linalg.norm(v[ev[:-1][same][:, 0]] - v[ev[:-1][same][:, 1]], axis=1)
        d = np.linalg.norm(cen[a] - cen[b], axis=1)
        G = material.k * 0.5 * (e[a] + e[b]) * L / np.maximum(d, 1e-300)
        return cls(area, cen, e, material, np.column_stack([a, b]), G, **kw)


def biot_number(shell: Shell, h: float) -> float:
    """Largest Biot number h e / k over the faces: the shell is lumped through its thickness
    when it is well below 0.1."""
    return float(h * shell.thickness.max() / shell.material.k)


@dataclass
class ThermalState:
    """Temperatures [K] of the faces ``T`` (n,), the internal air and the pool; deposited mass per
    area ``deposit`` (n,) [kg/m^2]; time [s]."""

    T: np.ndarray
    T_air: float
    T_pool: float
    deposit: np.ndarray
    t: float = 0.0

    @classmethod
    def uniform(cls, shell: Shell, T_K: float) -> "ThermalState":
        T = _kelvin("initial temperature", T_K)
        return cls(np.full(shell.n, T), T, T, np.zeros(shell.n))

    def pool_kg(self, shell: Shell) -> float:
        """Powder left in the pool: the charge minus what deposited."""
        return shell.charge_kg - float(self.deposit @ shell.area)

    def pool_empty(self, shell: Shell) -> bool:
        """The pool is empty: what is left is below EMPTY_FRACTION of the charge (round-off of the
        deposit sum, never a physical amount)."""
        return self.pool_kg(shell) <= EMPTY_FRACTION * shell.charge_kg

    def thickness_m(self, shell: Shell) -> np.ndarray:
        """Layer thickness per face [m]: deposited mass per area / solid density."""
        return self.deposit / shell.polymer.rho_solid


@dataclass
class Ledger:
    """Energy booked over a run [J]: heat in through the outside, heat out, and what was stored."""

    heat_in: float = 0.0
    heat_out: float = 0.0

    def stored(self, shell: Shell, s: ThermalState) -> float:
        """Enthalpy relative to 0 K of wall, air, pool and deposit (deposit at melt + latent)."""
        p = shell.polymer
        return float(shell.capacity * shell.area @ s.T + shell.air_capacity * s.T_air
                     + s.pool_kg(shell) * p.c * s.T_pool + (s.deposit @ shell.area) * (p.c * p.melt_K + p.latent))


class Heating:
    """What heats and cools the outside of the wall at time t (callables of t, SI):
    ``flux(t)`` (n,) heater flux [W/m^2]; ``h_out``, ``oven(t)``: oven coefficient [W/(m^2 K)] and air
    temperature [K]; ``loss(t)`` (n,) loss coefficient [W/(m^2 K)] to ``ambient_K``."""

    def __init__(self, n: int, flux=None, h_out: float = 0.0, oven=None, loss=None, ambient_K: float = 293.15):
        self.n = n
        self.flux = flux or (lambda t: np.zeros(n))
        self.h_out = _positive("oven coefficient h_out", h_out, "W/(m^2 K)", allow_zero=True)
        self.oven = oven or (lambda t: ambient_K)
        self.loss = loss or (lambda t: np.zeros(n))
        self.ambient_K = _kelvin("ambient temperature", ambient_K)


@dataclass(frozen=True, eq=False)
class ContactMap:
    """Contact fraction of each face with the powder, as a function of the pool's mass fraction:
    rows ``phi`` (k, n) measured (DEM) at pool fractions ``pool_fraction`` (k,) increasing in (0, 1];
    linear in between, the first row below, zero with an empty pool."""

    pool_fraction: np.ndarray
    phi: np.ndarray

    def __post_init__(self):
        x = np.array(self.pool_fraction, float).reshape(-1)
        p = np.array(self.phi, float)
        p = p.reshape(1, -1) if p.ndim == 1 else p
        if p.shape[0] != x.size or x.size == 0:
            raise ThermalInputError(f"contact map: {x.size} pool fractions but {p.shape[0]} rows of contact")
        if np.any(np.diff(x) <= 0) or x[0] <= 0 or x[-1] > 1:
            raise ThermalInputError("contact map: pool fractions must increase within (0, 1]")
        if np.any(~np.isfinite(p)) or p.min() < 0 or p.max() > 1:
            raise ThermalInputError("contact map: contact fractions must lie in [0, 1]")
        object.__setattr__(self, "pool_fraction", x)
        object.__setattr__(self, "phi", p)

    def at(self, fraction: float) -> np.ndarray:
        if fraction <= 0:
            return np.zeros(self.phi.shape[1])
        x = self.pool_fraction
        if fraction <= x[0] or x.size == 1:
            return self.phi[0]
        i = min(int(np.searchsorted(x, fraction)), x.size - 1)
        w = (fraction - x[i - 1]) / (x[i] - x[i - 1])
        return (1 - w) * self.phi[i - 1] + w * self.phi[i]


def _face_factor(shell: Shell, diag: np.ndarray):
    """LU factors of the faces' matrix K = diag(diag) - sum_edges G (e_fg + e_gf) (CSC, SuperLU with a
    minimum-degree ordering of K + K^T, K being symmetric).  The sparsity pattern is built once per
    shell (kept on it); each call only writes the diagonal."""
    pat = getattr(shell, "_k_pattern", None)
    if pat is None:
        n = shell.n
        i, j = shell.edges[:, 0], shell.edges[:, 1]
        G = shell.conductance
        rows = np.concatenate([i, j, np.arange(n)])
        cols = np.concatenate([j, i, np.arange(n)])
        K = csc_matrix((np.concatenate([-G, -G, np.ones(n)]), (rows, cols)), shape=(n, n))
        K.sum_duplicates()
        K.sort_indices()
        col = np.repeat(np.arange(n), np.diff(K.indptr))
        on_diag = np.flatnonzero(K.indices == col)
        base = K.data.copy()
        base[on_diag] = 0.0
        pat = (K, base, on_diag[np.argsort(col[on_diag])])
        object.__setattr__(shell, "_k_pattern", pat)
    K, base, on_diag = pat
    K.data = base.copy()
    K.data[on_diag] += diag
    return splu(K, permc_spec="MMD_AT_PLUS_A")


def _solve(shell: Shell, s: ThermalState, heating: Heating, phi: np.ndarray, dt: float):
    """One backward-Euler step of the temperatures; returns (T, T_air, T_pool, U_c, depositing,
    heat_in, heat_out) with the end-of-step fluxes."""
    n, p = shell.n, shell.polymer
    A, C = shell.area, shell.capacity
    t1 = s.t + dt
    delta = s.deposit / p.rho_solid
    Uc = 1.0 / (delta / p.k + 1.0 / shell.h_contact)
    Ua = 1.0 / (delta / p.k + 1.0 / shell.h_air)
    pool = s.pool_kg(shell)
    T_s = s.T - Uc * (s.T - s.T_pool) * delta / p.k
    dep = (phi > 0) & (T_s >= p.tack_K) & (not s.pool_empty(shell))
    q, hl, To = np.asarray(heating.flux(t1), float), np.asarray(heating.loss(t1), float), float(heating.oven(t1))
    pool_heat_capacity = max(pool, 0.0) * p.c
    has_pool = pool_heat_capacity > 0
    ca = A * (1 - phi) * Ua          # face <-> air [W/K]
    # face <-> pool [W/K]; with no powder left nothing touches the wall (the contact map gives 0 too)
    cp = A * phi * Uc if has_pool else np.zeros(n)
    i, j = shell.edges[:, 0], shell.edges[:, 1]
    G = shell.conductance
    diag_f = A * C / dt + A * (heating.h_out + hl) + ca + cp + np.bincount(i, G, n) + np.bincount(j, G, n)
    cp_pool = np.where(dep, 0.0, cp)  # depositing faces' contact heat melts powder, not the pool
    # the system [K -ca -cp; -ca' d_air 0; -cp_pool' 0 d_pool] [T; T_air; T_pool] = [b_f; b_air; b_pool]
    # by block elimination: K (the faces' sparse symmetric conduction matrix) factorised once and
    # applied to b_f, ca and cp, then the 2 x 2 system of the two nodes -- the same solution as one
    # sparse solve of the whole, without the fill the two nodes coupled to every face cause in it
    b_f = A * C / dt * s.T + A * q + A * heating.h_out * To + A * hl * heating.ambient_K
    X = _face_factor(shell, diag_f).solve(np.column_stack([b_f, ca, cp]))
    d_air = shell.air_capacity / dt + ca.sum()
    b_air = shell.air_capacity / dt * s.T_air
    if has_pool:
        d_pool = pool_heat_capacity / dt + cp_pool.sum()
        a = np.array([[d_air - ca @ X[:, 1], -(ca @ X[:, 2])],
                      [-(cp_pool @ X[:, 1]), d_pool - cp_pool @ X[:, 2]]])
        T_air, T_pool = np.linalg.solve(a, [b_air + ca @ X[:, 0], pool_heat_capacity / dt * s.T_pool + cp_pool @ X[:, 0]])
    else:  # no pool: its node is decoupled (cp = 0) and keeps its temperature
        T_air, T_pool = (b_air + ca @ X[:, 0]) / (d_air - ca @ X[:, 1]), s.T_pool
    T_air, T_pool = float(T_air), float(T_pool)
    T = X[:, 0] + X[:, 1] * T_air + X[:, 2] * T_pool
    heat_in = dt * float(A @ (q + heating.h_out * np.maximum(To - T, 0.0)))
    heat_out = dt * float(A @ (heating.h_out * np.maximum(T - To, 0.0) + hl * (T - heating.ambient_K)))
    return T, T_air, T_pool, Uc, dep, heat_in, heat_out


def step(shell: Shell, s: ThermalState, heating: Heating, contact: ContactMap, dt: float,
         ledger: Ledger | None = None, _split: bool = True, _empty: bool = False) -> ThermalState:
    """Advance the state by ``dt`` seconds (see module doc); books energy into ``ledger``.

    The step in which the pool runs out is split at the moment it does (estimated from the step's
    deposition rate); the first part deposits exactly what is left (``_empty``), so the pool is
    empty to round-off (``ThermalState.pool_empty``) at the end of the step it ran out in, whichever
    way the shorter part's rate rounds."""
    _positive("thermal time step dt", dt, "s")
    p = shell.polymer
    pool = s.pool_kg(shell)
    frac = pool / shell.charge_kg if shell.charge_kg > 0 else 0.0
    phi = contact.at(frac)
    T, T_air, T_pool, Uc, dep, hin, hout = _solve(shell, s, heating, phi, dt)
    H = p.c * (p.melt_K - T_pool) + p.latent
    dm = np.maximum(np.where(dep, dt * phi * Uc * (T - T_pool) / H, 0.0), 0.0)  # kg/m^2
    total = float(dm @ shell.area)
    if total > max(pool, 0.0) or (_empty and total > 0.0):  # (an emptied pool may sit a round-off below 0)
        if _split:  # the pool runs out inside this step: step to that moment, then on without powder
            part = dt * pool / total
            mid = step(shell, s, heating, contact, part, ledger, _split=False, _empty=True)
            empty = ContactMap(np.array([1.0]), np.zeros((1, shell.n)))
            return step(shell, mid, heating, empty, dt - part, ledger, _split=False) if dt - part > 0 else mid
        # what remains of the pool is all that deposits; the contact heat it did not need goes
        # back into the wall it was drawn from, or the little more it needs comes from it (mass
        # and energy both close exactly)
        f = pool / total
        T = T + (1.0 - f) * dm * H / shell.capacity
        dm = dm * f
    if ledger is not None:
        ledger.heat_in += hin
        ledger.heat_out += hout
    return ThermalState(T, T_air, T_pool, s.deposit + dm, s.t + dt)


def run(shell: Shell, s: ThermalState, heating: Heating, contact: ContactMap, t_end: float, dt: float,
        record_every: int = 1, ledger: Ledger | None = None):
    """Step from ``s.t`` to ``t_end`` in steps of ``dt`` (integer step count; the last one shortened
    to land on t_end); returns (final state, records) with records a dict of arrays per recorded
    step: time [s], T_air, T_pool [K], pool_kg, T_mean [K]."""
    _positive("thermal time step dt", dt, "s")
    n_steps = int(math.ceil((t_end - s.t) / dt - 1e-9))
    t0 = s.t
    rec: dict[str, list] = {"time": [], "T_air": [], "T_pool": [], "pool_kg": [], "T_mean": []}
    for k in range(1, n_steps + 1):
        t_next = min(t0 + k * dt, t_end)
        s = step(shell, s, heating, contact, t_next - s.t, ledger)
        if k % record_every == 0 or k == n_steps:
            for name, v in (("time", s.t), ("T_air", s.T_air), ("T_pool", s.T_pool), ("pool_kg", s.pool_kg(shell)),
                            ("T_mean", float(s.T @ shell.area / shell.area.sum()))):
                rec[name].append(v)
    return s, {k: np.array(v) for k, v in rec.items()}

