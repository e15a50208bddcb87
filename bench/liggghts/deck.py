"""Rotating-drum benchmark case written as a LIGGGHTS 3.x input deck (Python writes the deck).

One :class:`DrumCase` describes the problem both codes run: the GranuDrum cell (closed cylinder,
axis z_M, flat side walls, mesh from :func:`dem.geometry.drum_mesh`), monodisperse spheres, the
material (E, nu, restitution e, sliding friction mu_pp / mu_pw, optional rolling friction mu_r with
LIGGGHTS' ``epsd2`` model), the time step, and the tensile-force handling of the Hertz normal law.

Both codes start from the *same* particle positions (a cubic lattice inside the cell, lowest
layers first, :func:`lattice_fill`), settle under gravity -y with the drum at rest (untimed), then
turn the drum about +z at ``rpm`` for ``n_steps`` steps (timed).  LIGGGHTS' time is its own
``Loop time`` of that last ``run``; our engine's time is the wall clock around its stepping loop.

LIGGGHTS conventions we rely on:
- ``atom_style granular`` data file lines ``id type diameter density x y z`` (SI units);
- mesh walls (``fix mesh/surface`` + ``fix wall/gran``) are contacted from either side, so the
  inward-facing normals of our container mesh are accepted as they are;
- ``pair_style gran model hertz tangential history``: Hertz normal force with damping
  ``-2 sqrt(5/6) beta sqrt(S_n m*) v_n``, beta = ln e / sqrt(ln^2 e + pi^2), S_n = 2 E* sqrt(R* delta),
  Mindlin tangential spring k_t = 8 G* sqrt(R* delta) kept in the contact history and capped at
  mu F_n.  Without ``limitForce on`` the damped normal force may turn tensile near separation
  (LIGGGHTS' default); ``limitForce on`` clips it at zero.
"""
from __future__ import annotations

import dataclasses
import math
import os
import re
import resource
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

INSTALL_HINT = ("LIGGGHTS not found. Install the Debian/Ubuntu package:  sudo apt-get install -y liggghts "
                "openmpi-bin   (provides /usr/bin/liggghts, LIGGGHTS-PUBLIC 3.8, and mpirun); or build "
                "LIGGGHTS-PUBLIC from https://github.com/CFDEMproject/LIGGGHTS-PUBLIC and set LIGGGHTS=/path/to/lmp")


class LiggghtsMissing(RuntimeError):
    """The LIGGGHTS executable (or mpirun, for several ranks) is not installed."""


@dataclass(frozen=True)
class DrumCase:
    """The rotating-drum problem, SI units.  ``mu_r = 0`` switches rolling friction off."""
    diameter_m: float = 0.082
    width_m: float = 0.020
    segments: int = 96          # triangles around the circumference of the drum mesh
    radius_m: float = 1.0e-3
    n_particles: int = 7300
    density: float = 916.0      # HDPE, kg/m^3
    youngs: float = 5.0e6       # Pa (soft, as the engine's default)
    poisson: float = 0.3
    restitution: float = 0.5
    mu_pp: float = 0.8
    mu_pw: float = 0.3          # the drum cell's wall
    mu_r: float = 0.0           # epsd2 rolling friction coefficient; 0 = off
    mu_r_wall: float | None = None  # epsd2 at the particle-wall pair (None: mu_r)
    ced: float = 0.0            # sjkr cohesion energy density particle-particle, J/m^3; 0 (and ced_wall 0) = off
    ced_wall: float = 0.0       # sjkr cohesion energy density particle-wall, J/m^3
    limit_force: bool = False   # False: LIGGGHTS default (tensile allowed); True: limitForce on
    rpm: float = 15.0
    dt: float = 0.0             # 0 -> dt_fraction * Rayleigh time
    dt_fraction: float = 0.2
    skin_m: float = 0.5e-3      # neighbour-list skin (the engine default: half a radius)
    n_settle: int = 20000
    n_steps: int = 5000
    n_repeats: int = 3          # timed rotation runs back to back; the best is reported (shared machine)
    gravity: float = 9.81
    seed: int = 12345
    z_jitter_r: float = 0.0     # seeded +-z jitter of the start lattice, in radii (see lattice_fill)

    @property
    def rayleigh_time(self) -> float:
        """t_R = pi R sqrt(rho/G) / (0.1631 nu + 0.8766), G = E / (2 (1 + nu))."""
        g = self.youngs / (2.0 * (1.0 + self.poisson))
        return math.pi * self.radius_m * math.sqrt(self.density / g) / (0.1631 * self.poisson + 0.8766)

    @property
    def time_step(self) -> float:
        return self.dt if self.dt > 0 else self.dt_fraction * self.rayleigh_time

    @property
    def omega(self) -> float:
        return self.rpm * 2.0 * math.pi / 60.0

    def replace(self, **kw) -> "DrumCase":
        return dataclasses.replace(self, **kw)


def drum_case(size: str = "small", **kw) -> DrumCase:
    """``small``: the 82 mm x 20 mm cell, ~7300 spheres; ``large``: 4x wider (80 mm), ~4x the particles."""
    if size == "small":
        return DrumCase(**kw)
    if size == "large":
        base = dict(width_m=0.080, n_particles=29200)
        base.update(kw)
        return DrumCase(**base)
    raise ValueError(f"drum case size = {size!r}: allowed 'small' or 'large'")


def lattice_fill(case: DrumCase) -> np.ndarray:
    """(n, 3) start positions in frame M: a cubic lattice inside the cell, lowest (-y) layers first.

    The spacing is chosen so the lattice in the whole cell (clearance one radius plus 5 % from every
    wall) holds a little more than ``n_particles``; the lowest ``n_particles`` points are kept, so the
    spheres start apart (spacing > diameter) and fall a few millimetres when gravity acts.
    """
    r = case.radius_m
    rin = 0.5 * case.diameter_m - 1.05 * r
    hz = 0.5 * case.width_m - 1.05 * r
    if rin <= r or hz < 0:
        raise ValueError("drum too small for the particle radius")
    vol = math.pi * rin ** 2 * 2 * hz
    s = (vol / (1.15 * case.n_particles)) ** (1.0 / 3.0)
    for _ in range(60):
        s = max(s, 2.02 * r)
        xs = np.arange(-rin, rin + 1e-12, s)
        zs = np.arange(-hz, hz + 1e-12, s) if hz > 0 else np.zeros(1)
        zs = zs - 0.5 * (zs[-1] + zs[0])
        X, Y, Z = np.meshgrid(xs, xs, zs, indexing="ij")
        p = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
        p = p[p[:, 0] ** 2 + p[:, 1] ** 2 <= rin ** 2]
        if len(p) >= case.n_particles:
            break
        if s <= 2.02 * r:
            raise ValueError(f"n_particles = {case.n_particles}: does not fit in the cell "
                             f"(at most {len(p)} on the start lattice)")
        s *= 0.98
    order = np.lexsort((p[:, 2], p[:, 0], p[:, 1]))  # y first (lowest layers), then x, z
    p = p[order[: case.n_particles]].copy()
    if case.z_jitter_r > 0:
        # the exact lattice keeps z layers 2.02 r apart, and LIGGGHTS preserves that symmetry
        # (its bed settles as stacked 2-D monolayers); below 0.01 r the jitter makes no overlap
        rng = np.random.default_rng(case.seed)
        p[:, 2] += rng.uniform(-case.z_jitter_r, case.z_jitter_r, len(p)) * case.radius_m
    return np.ascontiguousarray(p)


def write_stl(case: DrumCase, path: Path) -> Path:
    """The drum mesh of :func:`dem.geometry.drum_mesh` as ASCII STL (metres, inward normals)."""
    from robomould.dem.geometry import drum_mesh
    mesh = drum_mesh(case.diameter_m, case.width_m, case.segments)
    lines = ["solid drum"]
    for tri, n in zip(mesh.triangles, mesh.face_normals):
        lines.append(f"  facet normal {n[0]:.9e} {n[1]:.9e} {n[2]:.9e}")
        lines.append("    outer loop")
        for v in tri:
            lines.append(f"      vertex {v[0]:.9e} {v[1]:.9e} {v[2]:.9e}")
        lines.append("    endloop")
        lines.append("  endfacet")
    lines.append("endsolid drum")
    path.write_text("\n".join(lines) + "\n")
    return path


def write_data(case: DrumCase, positions: np.ndarray, path: Path) -> Path:
    """LIGGGHTS data file (atom_style granular): id type diameter density x y z."""
    h = 0.5 * case.diameter_m + 2e-3
    hz = 0.5 * case.width_m + 2e-3
    out = [f"LIGGGHTS data file: rotating drum benchmark, {len(positions)} spheres", "",
           f"{len(positions)} atoms", "2 atom types", "",
           f"{-h:.6e} {h:.6e} xlo xhi", f"{-h:.6e} {h:.6e} ylo yhi", f"{-hz:.6e} {hz:.6e} zlo zhi", "",
           "Atoms", ""]
    d = 2.0 * case.radius_m
    for i, (x, y, z) in enumerate(positions, start=1):
        out.append(f"{i} 1 {d:.9e} {case.density:.6e} {x:.9e} {y:.9e} {z:.9e}")
    path.write_text("\n".join(out) + "\n")
    return path


def _models(case: DrumCase) -> str:
    s = "model hertz tangential history"
    if case.ced > 0 or case.ced_wall > 0:
        s += " cohesion sjkr"
    if case.mu_r > 0:
        s += " rolling_friction epsd2"
    if case.limit_force:
        s += " limitForce on"
    return s


def write_deck(case: DrumCase, workdir: Path, dump_every: int = 0, timed_runs: bool = True) -> Path:
    """Write drum.stl, drum.data and in.drum into ``workdir``; return the deck's path.

    Phases: ``run n_settle`` (drum at rest, untimed) then ``fix move/mesh rotate`` about +z with
    period 60/rpm and ``run n_steps`` (the timed run).  ``dump_every > 0`` dumps positions during
    the rotation (for DAOR), otherwise nothing is written during the timed run.  ``timed_runs``
    False: the deck stops after defining the rotation (:class:`LiggghtsSession` sends the runs).
    """
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    write_stl(case, workdir / "drum.stl")
    write_data(case, lattice_fill(case), workdir / "drum.data")
    mu_r = case.mu_r
    e, mpp, mpw = case.restitution, case.mu_pp, case.mu_pw
    period = 60.0 / case.rpm if case.rpm > 0 else 0.0
    L = [
        "# generated by bench/liggghts/deck.py -- rotating drum benchmark",
        "atom_style granular",
        "atom_modify map array",
        "boundary f f f",
        "newton off",
        "communicate single vel yes",
        "units si",
        # LIGGGHTS refuses E < 5 MPa in SI units unless told the particles are meant to be soft
        *(["soft_particles yes"] if case.youngs < 5e6 else []),
        # split the domain across x only: the bed fills the lower half (-y), a y split idles a rank
        "processors * 1 1",
        "read_data drum.data",
        f"neighbor {case.skin_m:.6e} bin",
        "neigh_modify delay 0",
        f"fix m1 all property/global youngsModulus peratomtype {case.youngs:.6e} {case.youngs:.6e}",
        f"fix m2 all property/global poissonsRatio peratomtype {case.poisson} {case.poisson}",
        f"fix m3 all property/global coefficientRestitution peratomtypepair 2 {e} {e} {e} {e}",
        # type 1 = particles, type 2 = the drum wall: (1,1) = mu_pp, (1,2) = (2,1) = mu_pw
        f"fix m4 all property/global coefficientFriction peratomtypepair 2 {mpp} {mpw} {mpw} {mpw}",
    ]
    if mu_r > 0:
        mrw = mu_r if case.mu_r_wall is None else case.mu_r_wall
        L.append(f"fix m5 all property/global coefficientRollingFriction peratomtypepair 2 "
                 f"{mu_r} {mrw} {mrw} {mrw}")
    if case.ced > 0 or case.ced_wall > 0:
        # (1,1) particle-particle, (1,2) = (2,1) particle-wall; (2,2) never meets
        L.append(f"fix m6 all property/global cohesionEnergyDensity peratomtypepair 2 "
                 f"{case.ced} {case.ced_wall} {case.ced_wall} {case.ced_wall}")
    L += [
        f"pair_style gran {_models(case)}",
        "pair_coeff * *",
        f"timestep {case.time_step:.9e}",
        f"fix grav all gravity {case.gravity} vector 0.0 -1.0 0.0",
        "fix cad all mesh/surface file drum.stl type 2",
        f"fix walls all wall/gran {_models(case)} mesh n_meshes 1 meshes cad",
        "fix integr all nve/sphere",
        "compute rke all erotate/sphere",
        "thermo_style custom step atoms ke c_rke",
        f"thermo {max(case.n_settle // 10, 1)}",
        "thermo_modify lost ignore norm no",
        "compute_modify thermo_temp dynamic yes",
        f"run {case.n_settle}",
        "write_dump all custom settled.dump id x y z vx vy vz",
    ]
    if period > 0:
        L.append(f"fix rot all move/mesh mesh cad rotate origin 0. 0. 0. axis 0. 0. 1. period {period:.9e}")
    if dump_every > 0:
        L.append(f"dump dmp all custom {dump_every} rot_*.dump id x y z radius")
    L += [f"thermo {max(case.n_steps // 5, 1)}"]
    if timed_runs:
        L += [f"run {case.n_steps}"] * max(int(case.n_repeats), 1)
    deck = workdir / "in.drum"
    deck.write_text("\n".join(L) + "\n")
    return deck


def find_liggghts() -> str:
    """Path of the LIGGGHTS executable ($LIGGGHTS, then liggghts / lmp_serial / lmp_mpi on PATH)."""
    cand = [os.environ.get("LIGGGHTS", "")] + ["liggghts", "lmp_serial", "lmp_mpi", "liggghts_serial"]
    for c in cand:
        if c and shutil.which(c):
            return shutil.which(c)
    raise LiggghtsMissing(INSTALL_HINT)


_LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
_NEIGHS = re.compile(r"Ave neighs/atom = ([0-9.eE+-]+)")


def run_liggghts(case: DrumCase, workdir: Path, ranks: int = 1, dump_every: int = 0,
                 timeout_s: float = 3600.0) -> dict:
    """Run the deck; return the timed run's figures.

    Keys: ``loop_s`` (LIGGGHTS' Loop time of the fastest of the n_repeats rotation runs),
    ``loops_s`` (all of them), ``settle_s``, ``n_steps``, ``atoms`` (particles still in the run),
    ``ranks``, ``rate`` (particle-steps per second of the fastest timed run), ``wall_s`` (whole
    process), ``log`` (path of the log).
    """
    import time
    exe = find_liggghts()
    deck = write_deck(case, workdir, dump_every=dump_every)
    cmd = [exe, "-in", deck.name, "-log", "log.liggghts", "-echo", "none"]  # "-screen none" crashes 3.8 (fprintf to NULL in the mesh reader)
    if ranks > 1:
        mpirun = shutil.which("mpirun") or shutil.which("mpiexec")
        if mpirun is None:
            raise LiggghtsMissing("mpirun not found: sudo apt-get install -y openmpi-bin")
        cmd = [mpirun, "--oversubscribe", "--bind-to", "none", "-np", str(ranks)] + cmd
        if os.geteuid() == 0:
            cmd.insert(1, "--allow-run-as-root")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    logp = Path(workdir) / "log.liggghts"
    t0 = time.perf_counter()
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    with open(Path(workdir) / "screen.txt", "w") as out:
        proc = subprocess.Popen(cmd, cwd=workdir, stdout=out, stderr=subprocess.STDOUT, text=True, env=env)
        # CPU time of the timed phase (single process only): the process's utime+stime when the
        # settling run's Loop line appears, subtracted from its total at exit.
        cpu_mark = None
        while proc.poll() is None:
            if time.perf_counter() - t0 > timeout_s:
                proc.kill()
                raise RuntimeError(f"LIGGGHTS ran over {timeout_s} s in {workdir}")
            if ranks == 1 and cpu_mark is None and logp.exists() and len(_LOOP.findall(logp.read_text())) >= 1:
                cpu_mark = _proc_cpu(proc.pid)
            time.sleep(0.02)
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall = time.perf_counter() - t0
    cpu_total = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    log = logp.read_text() if logp.exists() else ""
    loops = _LOOP.findall(log)
    nrep = max(int(case.n_repeats), 1)
    if proc.returncode != 0 or len(loops) < 1 + nrep:
        screen = (Path(workdir) / "screen.txt").read_text()
        tail = "\n".join((log or screen).splitlines()[-25:])
        raise RuntimeError(f"LIGGGHTS failed (rc {proc.returncode}) in {workdir}:\n{tail}\n{screen[-2000:]}")
    settle, rots = loops[-1 - nrep], loops[-nrep:]
    times = [float(r[0]) for r in rots]
    loop_s, atoms, nsteps = min(times), int(rots[-1][3]), int(rots[-1][2])
    cpu_rot = (cpu_total - cpu_mark) if cpu_mark is not None else float("nan")
    neighs = _NEIGHS.findall(log)
    return dict(neighs_per_atom=float(neighs[-1]) if neighs else float("nan"),
                loop_s=loop_s, loops_s=times, settle_s=float(settle[0]), n_steps=nsteps, atoms=atoms,
                ranks=int(rots[-1][1]), rate=atoms * nsteps / loop_s, wall_s=wall, log=str(logp),
                cpu_timed_s=cpu_rot, cpu_rate=atoms * nsteps * nrep / cpu_rot if cpu_mark is not None else float("nan"))


def _proc_cpu(pid: int) -> float:
    """utime + stime (s) of a running process from /proc/<pid>/stat."""
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


class LiggghtsSession:
    """One serial LIGGGHTS process driven through its standard input, so that its timed runs can
    be interleaved with another code's (both see the same machine state; between its runs LIGGGHTS
    blocks on the read, using no CPU).

    ``start()`` sends the deck (settle, rotation fix) without waiting; ``wait_settled()`` waits for
    it; each ``run()`` sends ``run n_steps`` and waits for it, returning the process's CPU seconds
    of that run; ``finish()`` closes the input and returns the figures of the timed runs from
    LIGGGHTS' own log (``Loop time`` per run), as :func:`run_liggghts` does.
    """

    def __init__(self, case: DrumCase, workdir: Path, timeout_s: float = 3600.0):
        self.case, self.workdir, self.timeout_s = case, Path(workdir), timeout_s
        self.proc = None
        self._k = 0
        self.cpu_runs: list[float] = []

    def start(self) -> "LiggghtsSession":
        import time
        exe = find_liggghts()
        deck = write_deck(self.case, self.workdir, timed_runs=False)
        self._out = open(self.workdir / "screen.txt", "w")
        self.proc = subprocess.Popen([exe, "-log", "log.liggghts", "-echo", "none"], cwd=self.workdir,
                                     stdin=subprocess.PIPE, stdout=self._out, stderr=subprocess.STDOUT,
                                     text=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
        self._t0 = time.perf_counter()
        self._send(f"include {deck.name}", "shell touch mark_settled")
        return self

    def _send(self, *lines: str) -> None:
        self.proc.stdin.write("\n".join(lines) + "\n")
        self.proc.stdin.flush()

    def _wait(self, mark: str) -> None:
        import time
        path = self.workdir / mark
        while not path.exists():
            if self.proc.poll() is not None:
                raise RuntimeError(f"LIGGGHTS exited (rc {self.proc.returncode}) in {self.workdir}:\n"
                                   + (self.workdir / "screen.txt").read_text()[-2000:])
            if time.perf_counter() - self._t0 > self.timeout_s:
                self.proc.kill()
                raise RuntimeError(f"LIGGGHTS ran over {self.timeout_s} s in {self.workdir}")
            time.sleep(0.005)

    def wait_settled(self) -> None:
        self._wait("mark_settled")

    def run(self) -> float:
        self._k += 1
        c0 = _proc_cpu(self.proc.pid)
        self._send(f"run {self.case.n_steps}", f"shell touch mark_{self._k}")
        self._wait(f"mark_{self._k}")
        cpu = _proc_cpu(self.proc.pid) - c0
        self.cpu_runs.append(cpu)
        return cpu

    def finish(self) -> dict:
        self.proc.stdin.close()
        rc = self.proc.wait(timeout=120)
        self._out.close()
        logp = self.workdir / "log.liggghts"
        log = logp.read_text() if logp.exists() else ""
        loops = _LOOP.findall(log)
        if rc != 0 or len(loops) < 1 + self._k:
            raise RuntimeError(f"LIGGGHTS failed (rc {rc}) in {self.workdir}:\n" + "\n".join(log.splitlines()[-25:]))
        rots = loops[-self._k:]
        times = [float(r[0]) for r in rots]
        atoms, nsteps = int(rots[-1][3]), int(rots[-1][2])
        neighs = _NEIGHS.findall(log)
        return dict(neighs_per_atom=float(neighs[-1]) if neighs else float("nan"), loop_s=min(times),
                    loops_s=times, settle_s=float(loops[-1 - self._k][0]), n_steps=nsteps, atoms=atoms,
                    ranks=1, rate=atoms * nsteps / min(times), log=str(logp), cpu_runs_s=self.cpu_runs,
                    cpu_rate=atoms * nsteps * len(self.cpu_runs) / sum(self.cpu_runs))
