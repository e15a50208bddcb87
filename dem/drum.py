"""The GranuDrum experiment in simulation: fill, rotate, detect steady state, snapshots, DAOR table.

``run_drum(params, rpm=(4, 15, 35))`` builds the drum cell (:func:`dem.geometry.drum_mesh`, its own
wall friction ``DrumCell.mu_wall``) in the lab frame of the instrument (drum axis z horizontal,
gravity -y, image plane x-y), fills it to ``fill_level`` of its volume (bulk, at a random-packing
solid fraction ``packing``), settles the bed, then for each speed:

1. turns the drum about +z at Omega = 2 pi rpm / 60 (counter-clockwise in the image; the angle
   carries on from the previous speed, as the instrument's drum does);
2. runs to steady state: every ``probe_interval_s`` it records the interface angle of a rendered
   image and the kinetic energy; the flow is steady when, over the last ``2 window`` probes, the
   means of both halves agree within ``z`` standard errors (or within an absolute tolerance,
   ``daor_tol_deg`` and ``ke_rtol``) for both series (:func:`is_stationary`).  Not steady within
   ``max_spinup_s``: the row is kept with ``steady = False`` and a warning;
3. takes ``n_snapshots`` images ``snapshot_interval_s`` apart (or, with ``snapshot_angle_deg``,
   that much drum rotation apart: 1/6 x angle/rpm seconds, so every speed samples the same turn of
   the bed -- in the slumping regime an avalanche recurs per angle turned, not per second) and
   analyses them with :func:`dem.daor.daor` (same code as for photographs).

``protocol.ramp = 'updown'`` visits the speeds increasing then decreasing, half the snapshots on
each pass, and pools them per speed (the instrument's hysteresis protocol).

Results: a list of rows ``rpm, froude, daor_deg, daor_std_deg, cohesive_index`` (+ steady,
spin-up time).  With ``out_dir``: ``daor.csv`` written row by row (flushed), one PNG per speed with
the interface and fitted line, and ``drum.h5`` with every snapshot's particle positions (appended
and flushed per speed; attributes unit/shape/frame, plus the caller's ``attrs``, e.g. provenance).
"""
from __future__ import annotations

import csv
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robomould.dem.daor import DrumView, daor, fit_interface, froude, render_backlit, save_interface_image
from robomould.dem.errors import DemInputError

__all__ = ["DrumCell", "DrumProtocol", "DrumRow", "run_drum", "is_stationary", "drum_particle_count",
           "start_positions"]


@dataclass(frozen=True)
class DrumCell:
    """The drum cell: diameter, width (m), wall friction (None -> params.mu_pw), fill level (bulk
    fraction of the drum volume) and the solid fraction of the settled bed used to count particles."""
    diameter_m: float = 0.082
    width_m: float = 0.020
    mu_wall: float | None = 0.3
    fill_level: float = 0.5
    packing: float = 0.58
    segments: int = 96

    def __post_init__(self):
        for name in ("diameter_m", "width_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise DemInputError(f"drum {name} = {v!r}: must be > 0")
        if self.mu_wall is not None and not (math.isfinite(self.mu_wall) and self.mu_wall >= 0):
            raise DemInputError(f"drum mu_wall = {self.mu_wall!r}: allowed [0, inf)")
        if not 0 < self.fill_level < 1:
            raise DemInputError(f"drum fill_level = {self.fill_level!r}: allowed (0, 1)")
        if not 0.3 <= self.packing <= 0.74:
            raise DemInputError(f"drum packing = {self.packing!r}: allowed [0.3, 0.74] (solid fraction)")
        if self.segments < 16:
            raise DemInputError(f"drum segments = {self.segments!r}: must be >= 16")


@dataclass(frozen=True)
class DrumProtocol:
    """How the instrument is run (times in s, pixel in m)."""
    n_snapshots: int = 20
    snapshot_interval_s: float = 0.1
    probe_interval_s: float = 0.05
    window: int = 10
    z: float = 2.0
    daor_tol_deg: float = 0.5
    ke_rtol: float = 0.05
    min_spinup_s: float = 0.0
    max_spinup_s: float = 20.0
    pixel_m: float = 0.2e-3
    central_fraction: float = 0.6
    ramp: str = "up"            # 'up' (speeds as given) or 'updown' (up then down, snapshots split)
    snapshot_angle_deg: float | None = None   # images this much drum rotation apart (overrides the interval)

    def image_interval_s(self, rpm: float) -> float:
        """Time between two images at ``rpm``: ``snapshot_angle_deg`` of rotation (6 rpm deg/s), or
        ``snapshot_interval_s``."""
        if self.snapshot_angle_deg is None:
            return float(self.snapshot_interval_s)
        return float(self.snapshot_angle_deg) / (6.0 * float(rpm))

    def __post_init__(self):
        if int(self.n_snapshots) < 1:
            raise DemInputError(f"n_snapshots = {self.n_snapshots!r}: must be >= 1")
        if self.ramp == "updown" and int(self.n_snapshots) < 2:
            raise DemInputError("n_snapshots must be >= 2 with ramp 'updown' (half on each pass)")
        for name in ("snapshot_interval_s", "probe_interval_s", "max_spinup_s", "pixel_m", "z"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise DemInputError(f"{name} = {v!r}: must be > 0")
        if int(self.window) < 3:
            raise DemInputError(f"window = {self.window!r}: must be >= 3 probes")
        if not 0 < self.central_fraction <= 1:
            raise DemInputError(f"central_fraction = {self.central_fraction!r}: allowed (0, 1]")
        if self.ramp not in ("up", "updown"):
            raise DemInputError(f"ramp = {self.ramp!r}: allowed 'up' or 'updown'")
        a = self.snapshot_angle_deg
        if a is not None and not (isinstance(a, (int, float)) and math.isfinite(a) and 0 < a <= 360):
            raise DemInputError(f"snapshot_angle_deg = {a!r}: allowed (0, 360] deg of drum rotation, or None")


@dataclass
class DrumRow:
    rpm: float
    froude: float
    daor_deg: float
    daor_std_deg: float
    cohesive_index: float
    steady: bool
    spinup_s: float
    angles_deg: list = field(default_factory=list)


def is_stationary(series, window: int, z: float = 2.0, tol: float = 0.0) -> bool:
    """Moving-window stationarity: the last ``2 window`` values split in two halves whose means
    differ by at most max(z x standard error of the difference, tol).  Fewer values: False.

    The standard error sqrt(s_a^2/w + s_b^2/w) ignores autocorrelation, so the test is
    conservative for a correlated series (it declares steady state later, never earlier).
    """
    y = np.asarray(series, dtype=float)
    w = int(window)
    if len(y) < 2 * w:
        return False
    a, b = y[-2 * w:-w], y[-w:]
    se = math.sqrt(np.var(a, ddof=1) / w + np.var(b, ddof=1) / w)
    return abs(float(b.mean() - a.mean())) <= max(z * se, tol)


def drum_particle_count(cell: DrumCell, radius: float) -> int:
    """Spheres for the fill level: fill_level x drum volume x packing / sphere volume."""
    vol = math.pi * (0.5 * cell.diameter_m) ** 2 * cell.width_m
    return max(1, int(round(cell.fill_level * vol * cell.packing / (4.0 / 3.0 * math.pi * radius ** 3))))


def start_positions(cell: DrumCell, params, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) start positions and (n,) radii: a cubic lattice filling the whole cell (clearance
    1.05 r_max from every wall, spacing >= 2.04 r_max), lowest (-y) sites first, jittered by
    +-1 % of r_max; radii uniform in [r_min, r_max] from ``seed``.  The spheres then fall to a bed.
    """
    rng = np.random.default_rng(seed)
    rm = params.r_max
    rin = 0.5 * cell.diameter_m - 1.05 * rm
    hz = 0.5 * cell.width_m - 1.05 * rm
    if rin <= rm or hz < 0:
        raise DemInputError(f"particle radius {rm:.4g} m: too large for the drum ({cell.diameter_m} m x "
                            f"{cell.width_m} m)")
    s = max((math.pi * rin ** 2 * 2 * max(hz, rm) / (1.1 * n)) ** (1 / 3), 2.04 * rm)
    while True:
        xs = np.arange(-rin, rin + 1e-12, s)
        zs = np.arange(-hz, hz + 1e-12, s)
        zs = zs - 0.5 * (zs[0] + zs[-1])
        X, Y, Z = np.meshgrid(xs - 0.5 * (xs[0] + xs[-1]), xs - 0.5 * (xs[0] + xs[-1]), zs, indexing="ij")
        p = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
        p = p[p[:, 0] ** 2 + p[:, 1] ** 2 <= rin ** 2]
        if len(p) >= n:
            break
        if s <= 2.04 * rm:
            raise DemInputError(f"drum fill: {n} spheres of radius {rm:.4g} m do not fit the start lattice "
                                f"({len(p)} sites); lower fill_level or the particle radius")
        s = max(0.97 * s, 2.04 * rm)
    p = p[np.lexsort((p[:, 2], p[:, 0], p[:, 1]))[:n]]
    p += rng.uniform(-0.01 * rm, 0.01 * rm, p.shape)
    radii = np.full(n, params.radius) if params.radius_spread == 0 else rng.uniform(params.r_min, rm, n)
    return np.ascontiguousarray(p), radii


def _check_rpm(rpm) -> list[float]:
    try:
        r = [float(v) for v in (rpm if np.iterable(rpm) else [rpm])]
    except (TypeError, ValueError):
        raise DemInputError(f"rpm = {rpm!r}: expected numbers") from None
    if not r:
        raise DemInputError("rpm: empty list, give at least one speed")
    for v in r:
        if not (math.isfinite(v) and 0 < v <= 200):
            raise DemInputError(f"rpm = {v!r}: allowed (0, 200]")
    return r


class _Drum:
    """The running experiment: simulation, drum angle, image rendering."""

    def __init__(self, params, cell: DrumCell, protocol: DrumProtocol, seed: int):
        from robomould.dem.geometry import drum_mesh
        from robomould.dem.params import DemParams
        from robomould.dem.simulate import DemSim
        from robomould.dem.state import DemState
        from robomould.dem.walls import MeshWall
        if not isinstance(params, DemParams):
            raise DemInputError(f"params must be a DemParams, got {type(params).__name__}")
        g = float(np.linalg.norm(params.gravity))
        if not g > 0:
            raise DemInputError(f"gravity = {params.gravity!r}: the drum experiment needs gravity (|g| > 0)")
        self.params = params.replace(gravity=(0.0, -g, 0.0))  # drum axis horizontal: gravity -y
        self.g = g
        self.cell, self.protocol = cell, protocol
        wall = MeshWall(drum_mesh(cell.diameter_m, cell.width_m, cell.segments), mu=cell.mu_wall, name="drum")
        self.sim = DemSim(self.params, [wall])
        x, r = start_positions(cell, self.params, drum_particle_count(cell, params.radius), seed)
        self.sim.set_state(DemState.from_particles(x, r, self.params.density, wall_pose=self.sim.state.wall_pose,
                                                   n_faces=self.sim.n_faces, seed=seed))
        # Let the lattice fall into a bed.  A strict rest is not needed: the spin-up of the first speed
        # runs until its own steady state, which also absorbs what is left of the settling.
        try:
            self.sim.settle(max_time=1.0, ke_per_weight=1e-4, check_interval=0.02)
        except DemInputError:
            pass
        self.angle = 0.0
        self.view = DrumView(protocol.pixel_m, 0.5 * cell.diameter_m)

    def turn(self, rpm: float, duration: float):
        from robomould.dem.motion import WallTrajectory
        om = 2.0 * math.pi * rpm / 60.0
        q0 = (math.cos(0.5 * self.angle), 0.0, 0.0, math.sin(0.5 * self.angle))
        traj = WallTrajectory.constant_acceleration(self.sim.time, duration, (0, 0, 0), q0, (0, 0, 0), (0, 0, om))
        self.sim.advance(duration, traj)
        self.angle = (self.angle + om * duration) % (2.0 * math.pi)

    def image(self):
        st = self.sim.state
        img, view = render_backlit(st.x, st.radius, 0.5 * self.cell.diameter_m, self.protocol.pixel_m)
        return img, view


def run_drum(params, rpm=(4.0, 15.0, 35.0), cell: DrumCell = DrumCell(), protocol: DrumProtocol = DrumProtocol(),
             out_dir=None, seed: int = 1, attrs: dict | None = None, progress=None) -> list[DrumRow]:
    """Simulate the drum at each speed and return one :class:`DrumRow` per speed (see module doc)."""
    speeds = _check_rpm(rpm)
    if not isinstance(cell, DrumCell):
        raise DemInputError(f"cell must be a DrumCell, got {type(cell).__name__}")
    if not isinstance(protocol, DrumProtocol):
        raise DemInputError(f"protocol must be a DrumProtocol, got {type(protocol).__name__}")
    drum = _Drum(params, cell, protocol, seed)
    pr = protocol
    if pr.ramp == "updown":
        order = [(v, pr.n_snapshots // 2) for v in sorted(speeds)]
        order += [(v, pr.n_snapshots - pr.n_snapshots // 2) for v in sorted(speeds, reverse=True)]
    else:
        order = [(v, pr.n_snapshots) for v in speeds]
    out = Path(out_dir) if out_dir is not None else None
    writer = _Writer(out, drum, attrs) if out is not None else None
    pooled: dict[float, dict] = {}
    try:
        for v, nshot in order:
            spin, steady = _spin_up(drum, v)
            imgs, snaps = [], []
            for k in range(nshot):
                drum.turn(v, pr.image_interval_s(v))
                img, view = drum.image()
                imgs.append(img)
                snaps.append(drum.sim.state.x.copy())
            acc = pooled.setdefault(v, {"imgs": [], "steady": True, "spin": 0.0, "passes": 0})
            acc["imgs"] += imgs
            acc["steady"] &= steady
            acc["spin"] += spin
            acc["passes"] += 1
            if writer:
                writer.snapshots(v, acc["passes"], snaps)
            if progress:
                progress(f"{v:g} rpm: steady={steady} after {spin:.2f} s, {nshot} snapshots")
        rows = []
        for v in speeds:
            acc = pooled[v]
            res = daor(acc["imgs"], drum.view, central_fraction=pr.central_fraction)
            if not acc["steady"]:
                warnings.warn(f"drum at {v:g} rpm: no steady state within max_spinup_s = {pr.max_spinup_s} s; "
                              "DAOR taken anyway (row marked steady = False)", RuntimeWarning, stacklevel=2)
            row = DrumRow(v, float(froude(v, cell.diameter_m, drum.g)), res.daor_deg, res.daor_std_deg,
                          res.cohesive_index, bool(acc["steady"]), acc["spin"], [float(a) for a in res.angles_deg])
            rows.append(row)
            if writer:
                writer.row(row, acc["imgs"][-1], res.fits[-1])
    finally:
        if writer:
            writer.close()
    return rows


def _spin_up(drum: _Drum, rpm: float) -> tuple[float, bool]:
    pr = drum.protocol
    angles, kes = [], []
    t = 0.0
    while t < pr.max_spinup_s - 1e-12:
        drum.turn(rpm, pr.probe_interval_s)
        t += pr.probe_interval_s
        img, view = drum.image()
        try:
            angles.append(abs(fit_interface(img, view, pr.central_fraction).angle_deg))
        except DemInputError:
            angles.append(float("nan"))  # no interface in this frame (e.g. a splash); not steady yet
        kes.append(drum.sim.kinetic_energy)
        if t + 1e-12 < pr.min_spinup_s or np.any(np.isnan(angles[-2 * pr.window:])):
            continue
        ke_scale = abs(float(np.mean(kes[-2 * pr.window:]))) if len(kes) >= 2 * pr.window else 0.0
        if (is_stationary(angles, pr.window, pr.z, pr.daor_tol_deg)
                and is_stationary(kes, pr.window, pr.z, pr.ke_rtol * ke_scale)):
            return t, True
    return t, False


class _Writer:
    """daor.csv row by row, one PNG per speed, drum.h5 snapshots per speed; all flushed as they come."""

    def __init__(self, out: Path, drum: _Drum, attrs: dict | None):
        import h5py
        out.mkdir(parents=True, exist_ok=True)
        self.out = out
        self.view = drum.view
        self.csvf = open(out / "daor.csv", "w", newline="")
        self.csv = csv.writer(self.csvf)
        self.csv.writerow(["rpm", "froude", "daor_deg", "daor_std_deg", "cohesive_index"])
        self.csvf.flush()
        self.h5 = h5py.File(out / "drum.h5", "w")
        for k, v in (attrs or {}).items():
            self.h5.attrs[k] = str(v)
        p = drum.params
        self.h5.attrs["drum"] = (f"diameter_m={drum.cell.diameter_m}, width_m={drum.cell.width_m}, "
                                 f"mu_wall={drum.cell.mu_wall}, fill_level={drum.cell.fill_level}")
        self.h5.attrs["powder"] = repr(p)
        r = self.h5.create_dataset("radius", data=drum.sim.state.radius)
        r.attrs.update(unit="m", shape="(n,)", frame="-")
        self.h5.flush()

    def snapshots(self, rpm: float, npass: int, snaps):
        d = self.h5.create_dataset(f"snapshots/rpm_{rpm:g}/pass_{npass}", data=np.stack(snaps))
        d.attrs.update(unit="m", shape="(n_snapshots, n, 3)",
                       frame="drum lab frame: origin drum centre, z drum axis, y up (gravity -y)")
        self.h5.flush()

    def row(self, row: DrumRow, img, fit):
        self.csv.writerow([f"{row.rpm:g}", f"{row.froude:.6g}", f"{row.daor_deg:.4f}", f"{row.daor_std_deg:.4f}",
                           f"{row.cohesive_index:.6g}"])
        self.csvf.flush()
        save_interface_image(img, self.view, fit,
                             self.out / f"daor_{row.rpm:g}rpm.png",
                             title=f"{row.rpm:g} rpm: DAOR {row.daor_deg:.1f} +/- {row.daor_std_deg:.1f} deg")

    def close(self):
        self.csvf.close()
        self.h5.close()
