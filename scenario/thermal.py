"""Scenario -> thermal engine: the ``[thermal]`` section built into robomould.thermal objects, the
DEM period's wall-contact map turned into contact fractions, and one heating cycle integrated.

Coupling (what keeps a 10-30 min cycle cheap; docs/thermal.md):

- **Contact fraction.** The DEM simulates one motion period (tens of seconds) with the full charge.
  A face's contact fraction is the share of that period during which at least one particle pressed
  on it, phi_f = face_contact_time_f / T_period (the wall-contact map every run records).  Wall
  temperatures change on the shell's time constant rho c e / h (minutes), far slower than a rock
  period, so the thermal model sees the period-mean phi_f (RotoSim-style time averaging).
- **Pool depletion.** The pool loses the deposited mass; the DEM is not rerun.  The simulated
  period's map is rescaled with the pool's mass fraction f = pool / charge:
  phi_f(f) = phi_f(1) f^beta, beta = ``thermal.pool_contact_exponent`` (default 0.33: the wetted
  arc of a bed segment of half-angle theta in a horizontal cylinder is theta / pi while its fill is
  (theta - sin theta cos theta) / pi ~ theta^3, so the footprint grows as fill^(1/3); a beta below 1
  also lets the pool empty in finite time, where beta = 1 would only decay exponentially).  ``ContactMap`` rows measured by the DEM at several
  pool masses are the fuller treatment it is checked against (tests/test_thermal_coupling.py).
- **Coarse-graining.** A face counts as pressed while any sphere touches it, which undercounts the
  bed on faces comparable to a sphere's footprint; ``coverage_corrected`` (thermal.contact_coverage_kappa)
  divides the Poisson coverage out (docs/thermal.md, coarse-graining study).
- **Directly coupled.** A live source (``DemContact``: the DEM stepped with the cycle, deposited
  particles taken out) is what the approximation is checked against on a shortened cycle.
- **Heaters.** Zone powers are set once per thermal step, from the scenario's power schedule at
  the step's end, from a proportional set-point controller on the zone's mean wall temperature at
  the step's start, or from any ``control`` callable (an external controller FMU: fmus/thermal.py).

Time runs in integer 1 ns ticks (scenario/ticks.py); a step ends on every requested map time.
Temperatures in degC are user-facing only: everything here is SI (K).
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from robomould.scenario.errors import UserError
from robomould.scenario.schema import MAX_ZONES, Scenario, ScenarioError
from robomould.scenario.ticks import to_seconds, to_ticks
from robomould.thermal.errors import ThermalInputError
from robomould.thermal.wall import MATERIALS, Heating, Ledger, Polymer, Shell, ThermalState, WallMaterial, step
from robomould.thermal.zones import Schedule, Zone, zone_faces

__all__ = ["C_TO_K", "AIR_RHO_CP", "wall_material", "polymer", "build_shell", "obj_groups", "group_faces",
           "scenario_zones", "CellHeating", "contact_fraction", "COVERAGE_KAPPA", "face_coverage", "coverage_corrected",
           "ScaledContact", "DemContact", "wall_thickness", "thermal_preflight", "CycleResult", "run_cycle"]

C_TO_K = 273.15
#: internal air, rho c_p [J/(m^3 K)] at 20 degC and 1 atm (1.204 kg/m^3 x 1005 J/(kg K))
AIR_RHO_CP = 1.204 * 1005.0


def _k(x_degC: float) -> float:
    return float(x_degC) + C_TO_K


def wall_material(sc: Scenario) -> WallMaterial:
    """The wall's rho, c, k: the material's handbook values unless a key overrides one."""
    t = sc.thermal
    base = MATERIALS[t.wall_material]
    pick = lambda v, d: d if v == "auto" else float(v)  # noqa: E731
    return WallMaterial(base.name, pick(t.wall_density_kg_m3, base.rho), pick(t.wall_specific_heat_J_kgK, base.c),
                        pick(t.wall_conductivity_W_mK, base.k))


def polymer(sc: Scenario) -> Polymer:
    """The powder's polymer; its solid density is the DEM particles' (powder.density_kg_m3)."""
    t = sc.thermal
    return Polymer(tack_K=_k(t.tack_degC), melt_K=_k(t.melt_degC), rho_solid=float(sc.powder.density_kg_m3),
                   c=t.polymer_specific_heat_J_kgK, latent=t.polymer_latent_heat_J_kg, k=t.polymer_conductivity_W_mK)


def build_shell(sc: Scenario, vertices, faces) -> Shell:
    """The mould wall on the DEM's mesh (frame M): one face = one lumped shell element; the internal
    air is the enclosed volume's (|V| from the divergence theorem) times AIR_RHO_CP."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    tri = v[f]
    volume = abs(float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()) / 6.0)
    t = sc.thermal
    return Shell.from_mesh(v, f, wall_thickness(sc, tri.mean(axis=1)), wall_material(sc), polymer=polymer(sc), h_air=t.h_air_W_m2K,
                           h_contact=t.h_contact_W_m2K, air_capacity=max(volume, 1e-9) * AIR_RHO_CP,
                           charge_kg=float(sc.powder.mass_kg))


def wall_thickness(sc: Scenario, centroid) -> np.ndarray:
    """Wall thickness per face [m]: thermal.wall_thickness_m, and wall_region_thickness_m on the faces
    whose centroid (frame M) lies in the region thermal.wall_region_axial_m x wall_region_angle_deg."""
    t = sc.thermal
    e = np.full(len(centroid), float(t.wall_thickness_m))
    ax, an = t.wall_region_axial_m, t.wall_region_angle_deg
    if (ax or an) and t.wall_region_thickness_m != "auto":
        region = Zone("thermal.wall_region", Schedule.constant(0.0), tuple(ax) if ax else None,
                      tuple(an) if an else None)
        try:
            inside = zone_faces([region], centroid)[0]
        except ThermalInputError as err:
            raise ScenarioError(f"{err} (keys thermal.wall_region_axial_m / _angle_deg)") from None
        e[inside] = float(t.wall_region_thickness_m)
    return e


def _schedule(sc: Scenario, key: str, to_si=lambda x: x) -> Schedule:
    vals = [to_si(x) for x in sc[f"thermal.{key}"]]
    times = sc.thermal.schedule_times_s if len(vals) > 1 else [0.0]  # one value: a constant
    return Schedule(np.array(times, float), np.array(vals, float), f"thermal.{key}")


def obj_groups(path) -> dict[str, np.ndarray]:
    """Centroids (k, 3) [m, frame M] of the triangles of each named group ('g' or 'o' line) of an
    OBJ file, polygons split into fans from their first vertex (as the mesh loader splits them)."""
    verts: list[list[float]] = []
    polys: dict[str, list[list[int]]] = {}
    cur = ""
    with open(path, errors="replace") as fh:
        for line in fh:
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "v" and len(parts) >= 4:
                verts.append([float(x) for x in parts[1:4]])
            elif parts[0] in ("g", "o"):
                cur = " ".join(parts[1:])
            elif parts[0] == "f" and len(parts) >= 4:
                idx = [int(tok.split("/")[0]) for tok in parts[1:]]
                polys.setdefault(cur, []).append([i - 1 if i > 0 else len(verts) + i for i in idx])
    v = np.asarray(verts, float).reshape(-1, 3)
    out = {}
    for name, ps in polys.items():
        tris = [(p[0], p[j], p[j + 1]) for p in ps for j in range(1, len(p) - 1)]
        out[name] = v[np.asarray(tris, np.int64)].mean(axis=1) if tris else np.zeros((0, 3))
    return out


def group_faces(sc: Scenario, key: str, centroid) -> tuple[int, ...]:
    """The faces (indices into ``centroid``, the loaded mould mesh's face centroids) of the OBJ face
    group that scenario key ``key`` names: each mesh face whose centroid is a triangle centroid of
    the group (to 1e-9 of the mesh's size; the loader may reorder faces but keeps the triangles)."""
    from scipy.spatial import cKDTree
    name, path = sc[key], sc.mould.mesh_path
    if not str(path).lower().endswith(".obj"):
        raise ScenarioError(f"{key} = {name!r}: face groups are read from an OBJ mesh, mould.mesh_path = "
                            f"{str(path)[:200]!r} is not one")
    groups = obj_groups(path)
    if name not in groups:
        known = ", ".join(repr(g) for g in groups if g) or "none"
        raise ScenarioError(f"{key} = {name!r}: no such face group in mould.mesh_path {str(path)[:200]!r} (its "
                            f"groups: {known[:300]})")
    c = np.asarray(centroid, float)
    g = groups[name]
    if not len(g):
        return ()
    size = float(np.ptp(c, axis=0).max()) or 1.0
    d, _ = cKDTree(g).query(c)
    return tuple(int(i) for i in np.nonzero(d <= 1e-9 * size)[0])


def scenario_zones(sc: Scenario, centroid=None) -> list[tuple[Zone, Schedule]]:
    """The heater zones present (those with a schedule): (zone, schedule) with the schedule in W
    (power control) or K (set-point control); zone k is named ``thermal.zone<k>``.  A zone given as
    a face group of the user mesh (``thermal.zone<k>_mesh_group``) needs the mesh's face
    centroids ``centroid`` (default: the scenario's mould mesh, loaded)."""
    t = sc.thermal
    power = t.zone_control == "power"
    out = []
    for k in range(1, MAX_ZONES + 1):
        key = f"zone{k}_power_W" if power else f"zone{k}_setpoint_degC"
        if not sc[f"thermal.{key}"]:
            continue
        sched = _schedule(sc, key, (lambda x: x) if power else _k)
        ax, an = sc[f"thermal.zone{k}_axial_m"], sc[f"thermal.zone{k}_angle_deg"]
        faces = None
        if sc[f"thermal.zone{k}_mesh_group"]:
            if centroid is None:
                from robomould.scenario.build import mould_mesh
                centroid = mould_mesh(sc).triangles_center
            faces = group_faces(sc, f"thermal.zone{k}_mesh_group", centroid)
        elif not ax and not an:
            ax = (-math.inf, math.inf)  # the whole mould
        zone = Zone(f"thermal.zone{k}", sched if power else Schedule.constant(0.0),
                    tuple(ax) if ax else None, tuple(an) if an else None, faces)
        out.append((zone, sched))
    return out


class CellHeating:
    """The outside of the wall in the scenario's cell: heater zones (power set per step in
    ``powers`` [W], spread evenly over each zone's area) or an oven, plus the constant loss and
    the fans, h = loss_h + fan_h x fan_level(t), to the ambient.  ``heating`` is the engine's
    Heating reading ``powers``; ``zone_T(state)`` the zones' area-mean wall temperatures [K]."""

    def __init__(self, sc: Scenario, shell: Shell):
        t = sc.thermal
        self.mode = t.heating
        self.control_mode = t.zone_control
        self.zones = scenario_zones(sc, shell.centroid) if t.heating == "zones" else []
        self.names = [z.name for z, _ in self.zones]
        try:
            self.masks = (zone_faces([z for z, _ in self.zones], shell.centroid) if self.zones
                          else np.zeros((0, shell.n), bool))
        except ThermalInputError as e:
            raise ScenarioError(f"{e} (keys thermal.zone<k>_axial_m / _angle_deg / _mesh_group)") from None
        self.zone_area = self.masks @ shell.area
        self._area = shell.area
        self.powers = np.zeros(len(self.zones))
        fan = _schedule(sc, "fan_level")
        h_loss, h_fan = t.loss_h_W_m2K, t.fan_h_W_m2K
        n = shell.n
        flux = (lambda _t: (self.powers / self.zone_area) @ self.masks) if self.zones else None
        oven = _schedule(sc, "oven_air_degC", _k) if t.heating == "oven" else None
        self.heating = Heating(n, flux=flux, h_out=t.oven_h_W_m2K if oven else 0.0, oven=oven,
                               loss=lambda _t: np.full(n, h_loss + h_fan * fan(_t)), ambient_K=_k(t.ambient_degC))
        self.gain, self.p_max = t.zone_gain_W_K, t.zone_max_power_W
        if self.zones and t.zone_control == "setpoint" and not t.controller_fmu:
            # the explicit proportional law is a stable discrete loop only while gain dt / C < 2
            cap = (self.masks * (shell.area * shell.capacity)) @ np.ones(n)
            r = float(self.gain * t.time_step_s / cap.min())
            if r > 1.0:
                raise ScenarioError(f"thermal.zone_gain_W_K = {self.gain!r} W/K with thermal.time_step_s = "
                                    f"{t.time_step_s!r} s: gain x step / zone heat capacity = {r:.3g} > 1 (the "
                                    f"smallest zone holds {cap.min():.4g} J/K): the set-point loop would "
                                    "oscillate; lower the gain or the step")

    def zone_T(self, s: ThermalState) -> np.ndarray:
        return (self.masks * self._area) @ s.T / self.zone_area if len(self.zones) else np.zeros(0)

    def scenario_control(self, t0: float, t1: float, zone_T: np.ndarray) -> np.ndarray:
        """The scenario's zone powers for the step (t0, t1]: the power schedule at t1, or the
        proportional set-point law P = clip(gain (T_set(t1) - T_zone(t0)), 0, P_max)."""
        if self.control_mode == "power":
            return np.array([s(t1) for _, s in self.zones])
        sp = np.array([s(t1) for _, s in self.zones])
        return np.clip(self.gain * (sp - zone_T), 0.0, self.p_max)


def contact_fraction(face_contact_time, duration_s: float) -> np.ndarray:
    """phi_f = time a face was pressed by powder / the simulated period, in [0, 1]."""
    c = np.asarray(face_contact_time, float)
    if not duration_s > 0:
        raise UserError(f"wall-contact map duration = {duration_s!r} s: must be > 0")
    if np.any(~np.isfinite(c)) or np.any(c < 0):
        raise UserError("face_contact_time: values must be finite and >= 0")
    return np.minimum(c / duration_s, 1.0)


#: contacts per sphere footprint of a sphere-wall contact map (fit of the coarse-graining study,
#: docs/thermal.md: 10 and 7 mm spheres on the default liner, checked on 5 mm)
COVERAGE_KAPPA = 0.58


def face_coverage(area_m2, radius_m: float, kappa: float = COVERAGE_KAPPA) -> np.ndarray:
    """Probability that a face lying under the powder bed carries at least one sphere contact at a
    given instant: 1 - exp(-kappa A_f / (pi r^2)), the Poisson chance of a contact on a face that
    holds A_f / (pi r^2) sphere footprints (kappa: contacts per footprint).  -> 1 on faces much
    larger than a footprint, ~ kappa A_f / (pi r^2) on faces much smaller."""
    a = np.asarray(area_m2, float)
    if not (radius_m > 0 and kappa > 0):
        raise UserError(f"sphere radius = {radius_m!r} m, kappa = {kappa!r}: both must be > 0")
    return -np.expm1(-kappa * a / (math.pi * radius_m ** 2))


def coverage_corrected(phi, area_m2, radius_m: float, kappa: float = COVERAGE_KAPPA) -> np.ndarray:
    """The coarse-graining rule: the share of time the bed covers a face, phi_f / coverage_f
    (``face_coverage``), at most 1.  phi counts a face as touched while any sphere presses on it,
    so on faces comparable to a sphere's footprint it undercounts the bed by the coverage; the
    quotient no longer depends on the sphere size (docs/thermal.md, coarse-graining)."""
    return np.minimum(np.asarray(phi, float) / face_coverage(area_m2, radius_m, kappa), 1.0)


@dataclass(frozen=True, eq=False)
class ScaledContact:
    """The pool-depletion approximation: phi(f) = phi_sim f^beta (module doc); phi_sim measured with
    the full charge (f = 1).  Has the engine's ContactMap interface (``at``)."""

    phi_sim: np.ndarray
    beta: float = 0.33

    def at(self, fraction: float) -> np.ndarray:
        if fraction <= 0:
            return np.zeros_like(self.phi_sim)
        return self.phi_sim * min(fraction, 1.0) ** self.beta


class DemContact:
    """The directly coupled contact source (``run_cycle``'s live ``contact``): a running DEM of the
    pool stepped with the thermal model instead of one period's statistics.

    ``sim`` is a DemSim whose first wall is the mould (its mesh = the shell's faces, frame M =
    the wall's body frame), filled and settled; ``trajectory`` moves that wall on DEM time
    ``sim.state.t`` (cycle time 0 = the DEM time at construction).  Before each thermal step
    (t0, t1] ``advance`` takes out of the DEM the particles whose mass deposited since the last
    step -- drawn among the spheres touching the wall, weighted by the new deposit of the face each
    touches, never the last sphere -- then runs the DEM over the step; ``at`` returns that step's
    own contact fraction phi_f = face_contact_time_f / (t1 - t0).  The DEM's powder follows the
    thermal pool to within half a particle's mass (``removed_kg`` against the deposit)."""

    def __init__(self, sim, trajectory, shell: Shell, seed: int = 0):
        from scipy.spatial import cKDTree
        self.sim, self.trajectory, self.shell = sim, trajectory, shell
        self.rng = np.random.default_rng(seed)
        self.normals = np.asarray(sim.walls[0].normals, float)
        if self.normals.shape != (shell.n, 3):
            raise UserError(f"DemContact: the DEM's mould has {len(self.normals)} faces, the shell {shell.n}")
        self._tree = cKDTree(shell.centroid)
        self.owed = np.zeros(shell.n)        # kg deposited on each face not yet taken out of the DEM
        self._last = np.zeros(shell.n)       # deposit [kg/m^2] at the previous call
        self.phi = np.zeros(shell.n)
        self.charge_kg = float(sim.state.mass.sum())
        self.removed_kg = 0.0

    def at(self, fraction: float) -> np.ndarray:
        return self.phi if fraction > 0 else np.zeros_like(self.phi)

    def advance(self, t0_s: float, t1_s: float, state: ThermalState) -> None:
        self.owed += (state.deposit - self._last) * self.shell.area
        self._last = state.deposit.copy()
        self._take_out()
        sim = self.sim
        sim.reset_face_maps()
        sim.advance(t1_s - t0_s, self.trajectory)
        self.phi = np.minimum(sim.walls[0].face_contact_time / (t1_s - t0_s), 1.0)

    def _take_out(self) -> None:
        from robomould.dem.state import DemState
        st = self.sim.state
        total = float(self.owed.sum())
        if st.n < 2 or total < 0.5 * float(st.mass.min()):
            return
        R, p = st.wall_pose[0, 3:12].reshape(3, 3), st.wall_pose[0, :3]
        xm = (st.x - p) @ R  # world -> M: R^T (x - p)
        _, f = self._tree.query(xm)
        gap = np.abs(np.einsum("ij,ij->i", xm - self.shell.centroid[f], self.normals[f])) - st.radius
        touching = gap < 0.1 * st.radius
        keep = np.ones(st.n, bool)
        while keep.sum() > 1 and total >= 0.5 * float(st.mass[keep].mean()):
            w = np.where(touching & keep, np.maximum(self.owed[f], 0.0), 0.0)
            if w.sum() <= 0:  # no touching sphere on a face that deposited: any touching one, else any
                w = (touching & keep).astype(float) if (touching & keep).any() else keep.astype(float)
            i = int(self.rng.choice(st.n, p=w / w.sum()))
            keep[i] = False
            self.owed[f[i]] -= st.mass[i]
            total -= float(st.mass[i])
            self.removed_kg += float(st.mass[i])
        if keep.all():
            return
        density = float(st.mass[0] / (4.0 / 3.0 * math.pi * st.radius[0] ** 3))
        new = DemState.from_particles(st.x[keep], st.radius[keep], density, v=st.v[keep], omega=st.omega[keep],
                                      wall_pose=st.wall_pose, n_faces=st.face_contact_time.size, seed=st.seed)
        new.t, new.step, new.rng_state = st.t, st.step, st.rng_state
        self.sim.set_state(new)


def thermal_preflight(sc: Scenario, mesh=None) -> None:
    """Refuse what only the mould mesh shows, before any step: heater zones that overlap or cover
    no face (ScenarioError naming the zone's keys), a Biot number that breaks the lumped wall."""
    if not sc.thermal.enabled:
        return
    if mesh is None:
        from robomould.scenario.build import mould_mesh
        mesh = mould_mesh(sc)
    try:
        shell = build_shell(sc, mesh.vertices, mesh.faces)
    except ThermalInputError as e:
        raise ScenarioError(f"[thermal]: {e}") from None
    CellHeating(sc, shell)
    t = sc.thermal
    h = max(t.loss_h_W_m2K + t.fan_h_W_m2K, t.oven_h_W_m2K, t.h_contact_W_m2K)
    bi = h * float(shell.thickness.max()) / shell.material.k
    if bi > 0.1:
        raise ScenarioError(f"thermal.wall_thickness_m = {t.wall_thickness_m!r} m (largest face {shell.thickness.max():.4g} m): Biot number h e / k = {bi:.3g} "
                            f"(h = {h:g} W/(m^2 K), k = {shell.material.k:g} W/(m K)) exceeds 0.1; the wall is not "
                            "lumped through its thickness")


@dataclass
class CycleResult:
    """One heating cycle.  Per step (k + 1 rows, the start included): ``time`` [s], ``T_air``,
    ``T_pool``, ``T_mean`` [K], ``pool_kg``, ``deposited_fraction`` [-], ``zone_T`` (k+1, nz) [K],
    ``zone_power`` (k+1, nz) [W] (the power of the step ending there; 0 at the start).  Maps at
    ``map_time`` (m,) [s]: ``T_map`` (m, nf) [K], ``deposit_map`` (m, nf) [kg/m^2], per mesh face
    (frame M).  ``exhausted_s``: the step end at which the pool was empty (None: not exhausted),
    ``cycle_s`` the cycle's end, ``wall_s`` the integration's own wall time."""

    shell: Shell
    zone_names: list[str]
    time: np.ndarray
    T_air: np.ndarray
    T_pool: np.ndarray
    T_mean: np.ndarray
    pool_kg: np.ndarray
    deposited_fraction: np.ndarray
    zone_T: np.ndarray
    zone_power: np.ndarray
    map_time: np.ndarray
    T_map: np.ndarray
    deposit_map: np.ndarray
    final: ThermalState
    exhausted_s: float | None
    cycle_s: float
    ledger: Ledger = field(default_factory=Ledger)
    wall_s: float = 0.0

    def thickness_m(self) -> np.ndarray:
        """Final layer thickness per face [m] = deposited mass per area / solid density."""
        return self.final.thickness_m(self.shell)


def run_cycle(sc: Scenario, shell: Shell, contact, control: Callable | None = None,
              heating: CellHeating | None = None) -> CycleResult:
    """Integrate the heating cycle of ``sc`` on ``shell`` with ``contact`` (``.at(pool fraction)``
    -> phi (nf,)).  ``control(t0, t1, zone_T) -> powers [W]`` replaces the scenario's zone control
    (an external controller); it is called once per step, before the step, with the zones' mean
    wall temperatures [K] at t0.  Ends at thermal.cycle_end_s, or ('auto') at the first step end
    with an empty pool, not before the last map time, at most thermal.max_cycle_s.  A ``contact``
    with an ``advance(t0_s, t1_s, state)`` method is a live source (the directly coupled run,
    ``DemContact``): it is called before each step with the state at t0 and measures the step's
    contact from the pool that state leaves."""
    t = sc.thermal
    w0 = _time.perf_counter()
    heat = heating or CellHeating(sc, shell)
    ctrl = control or heat.scenario_control
    auto = t.cycle_end_s == "auto"
    dt = to_ticks(float(t.time_step_s), "thermal.time_step_s")
    end = to_ticks(float(t.max_cycle_s if auto else t.cycle_end_s), "thermal cycle end")
    maps = [to_ticks(float(x), "thermal.map_times_s") for x in t.map_times_s]
    must = sorted(set([k * dt for k in range(1, end // dt + 1)] + [end] + maps))
    s = ThermalState.uniform(shell, _k(t.initial_degC))
    ledger = Ledger()
    nz = len(heat.zones)
    rec = {k: [] for k in ("time", "T_air", "T_pool", "T_mean", "pool_kg", "zone_T", "zone_power")}
    hist_T, hist_dep, hist_tick = [], [], []

    def record(tick: int, st: ThermalState, p: np.ndarray) -> None:
        for name, v in (("time", to_seconds(tick)), ("T_air", st.T_air), ("T_pool", st.T_pool),
                        ("T_mean", float(st.T @ shell.area / shell.area.sum())), ("pool_kg", st.pool_kg(shell)),
                        ("zone_T", heat.zone_T(st)), ("zone_power", p)):
            rec[name].append(v)
        hist_T.append(st.T.copy())
        hist_dep.append(st.deposit.copy())
        hist_tick.append(tick)

    record(0, s, np.zeros(nz))
    exhausted = None
    tick = 0
    live = getattr(contact, "advance", None)
    for nxt in must:
        p = np.asarray(ctrl(to_seconds(tick), to_seconds(nxt), heat.zone_T(s)), float).reshape(-1)
        if p.shape != (nz,) or np.any(~np.isfinite(p)) or np.any(p < 0):
            raise UserError(f"zone powers from the controller: {p.tolist()} W; expected {nz} finite values >= 0 "
                            f"(zones {', '.join(heat.names) or 'none'})")
        heat.powers[:] = p
        if live is not None:
            live(to_seconds(tick), to_seconds(nxt), s)
        s = step(shell, s, heat.heating, contact, to_seconds(nxt - tick), ledger)
        tick = nxt
        record(tick, s, p.copy())
        if exhausted is None and s.pool_empty(shell):
            exhausted = to_seconds(tick)
        if auto and exhausted is not None and (not maps or tick >= maps[-1]):
            break
    ticks = np.array(hist_tick)
    if maps:
        sel = [int(np.searchsorted(ticks, m)) for m in maps]
    else:  # six evenly spaced over the cycle, its end included (the nearest step ends)
        sel = sorted(set(int(np.argmin(np.abs(ticks - ticks[-1] * i / 5))) for i in range(6)))
    pool = np.array(rec["pool_kg"])
    return CycleResult(
        shell, heat.names, np.array(rec["time"]), np.array(rec["T_air"]), np.array(rec["T_pool"]),
        np.array(rec["T_mean"]), pool, 1.0 - pool / shell.charge_kg,
        np.array(rec["zone_T"]).reshape(len(pool), nz), np.array(rec["zone_power"]).reshape(len(pool), nz),
        ticks[sel] / 1e9, np.array([hist_T[i] for i in sel]), np.array([hist_dep[i] for i in sel]), s, exhausted,
        to_seconds(tick), ledger, _time.perf_counter() - w0)
