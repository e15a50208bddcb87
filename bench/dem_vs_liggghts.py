"""Rotating-drum benchmark: this DEM engine against LIGGGHTS, same problem, same machine, same run.

Problem (bench/liggghts/deck.py ``DrumCase``): the GranuDrum cell (82 mm diameter, flat side walls,
mesh ``dem.geometry.drum_mesh``) with spheres of radius 1 mm started on the same lattice in both
codes (z-jittered by +-0.009 r, ``--jitter``: LIGGGHTS keeps the exact lattice's z symmetry and
settles it as stacked 2-D monolayers, a sparser bed than ours; both codes print their neighbours
per atom so the beds can be compared), about half filled: ``small`` = 20 mm wide, 7300 spheres;
``large`` = 80 mm wide, 29200.
Contact law ``hertz tangential history`` (rolling friction ``epsd2`` with ``--rolling``), the same
E, nu, e, mu_pp, mu_pw (drum wall), density, time step (0.2 Rayleigh times), neighbour skin and
tensile handling (``--limit-force`` for LIGGGHTS' ``limitForce on`` in both; default: both allow
the tensile damped force near separation, LIGGGHTS' default).

Phases in both codes: settle with the drum at rest for ``--settle`` steps (untimed, both codes at
once, one core each), then turn the drum about +z at ``--rpm`` in ``--repeats`` timed runs of
``--steps`` steps each (LIGGGHTS' own ``Loop time`` of each run; our wall clock around
``advance``), interleaved: round k runs LIGGGHTS, then ours on 1 and on 2 threads (reversed in odd
rounds), each code continuing its own rotation, and the code not running waits on its input pipe.
The machine's speed was seen to drift by +-20 % within minutes, which times one code after the
other could not tell from a difference between the codes; the ratio within each round is printed
beside the best-of ratio.  LIGGGHTS on 2 MPI ranks is timed apart (an idle MPI rank busy-polls).  Figures: particle-steps per second (= particles x steps /
time), the cost per particle-step, LIGGGHTS on 1 and 2 MPI ranks, this engine on 1 and 2 numba
threads, and the JIT compile time measured apart (a fresh process with an empty numba cache, then
a fresh process with the cache filled).  Last line: ``speedup_vs_liggghts: X`` with X the smaller
over both sizes of (our 1-thread rate / LIGGGHTS 1-process rate).

LIGGGHTS: Debian/Ubuntu ``sudo apt-get install -y liggghts openmpi-bin`` (the script says so and
exits when it is missing).  Run:  ``python bench/dem_vs_liggghts.py`` (about 10 min on 2 cores);
``--quick`` for a short smoke run.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import require_tree  # noqa: E402

require_tree()

import numpy as np  # noqa: E402

from bench.liggghts.deck import (DrumCase, LiggghtsMissing, LiggghtsSession, drum_case,  # noqa: E402
                                 find_liggghts, lattice_fill, run_liggghts)


# ---------------------------------------------------------------- our engine (runs in a subprocess)
def build_sim(case: DrumCase):
    """Our engine's simulation of ``case`` (same start lattice, material, dt, skin, tensile rule)."""
    from bench.engine_adapter import build_drum_sim
    return build_drum_sim(case)


def _session_worker(case_json: str) -> None:
    """Child process of :class:`OursSession`: settle, print READY, then one timed run per
    ``run T`` line on stdin (T threads), one RESULT line each; ``summary`` prints the bed's figures."""
    from bench.engine_adapter import DrumTimer
    timer = DrumTimer(DrumCase(**json.loads(case_json)))
    print("READY", flush=True)
    for line in sys.stdin:
        cmd = line.split()
        if not cmd:
            continue
        if cmd[0] == "run":
            print("RESULT " + json.dumps(timer.run(int(cmd[1]))), flush=True)
        elif cmd[0] == "summary":
            print("RESULT " + json.dumps(timer.summary()), flush=True)
        elif cmd[0] == "quit":
            break


class OursSession:
    """This engine in a child process that settles the case once, then runs one timed rotation
    run per :meth:`run` call (between calls it blocks on its input, using no CPU), so that its
    runs interleave with LIGGGHTS' (:class:`bench.liggghts.deck.LiggghtsSession`)."""

    def __init__(self, case: DrumCase, threads: int):
        env = dict(os.environ, NUMBA_NUM_THREADS=str(threads), OMP_NUM_THREADS="1")
        env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
        self.proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--session-worker",
                                      json.dumps(case.__dict__)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)

    def _line(self, prefix: str) -> str:
        for line in self.proc.stdout:
            if line.startswith(prefix):
                return line
        raise RuntimeError(f"engine session ended (rc {self.proc.wait()}):\n{self.proc.stderr.read()[-3000:]}")

    def wait_ready(self) -> None:
        self._line("READY")

    def _ask(self, cmd: str) -> dict:
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()
        return json.loads(self._line("RESULT ")[7:])

    def run(self, threads: int) -> dict:
        return self._ask(f"run {threads}")

    def finish(self) -> dict:
        out = self._ask("summary")
        self.proc.stdin.write("quit\n")
        self.proc.stdin.close()
        self.proc.wait(timeout=60)
        return out


def interleaved(case: DrumCase, workdir: Path, threads=(1, 2)) -> tuple[dict, dict]:
    """LIGGGHTS (one process) and this engine (each thread count), timed in alternating rounds.

    Both settle at the same time (untimed, one core each); then ``case.n_repeats`` rounds, each
    one timed run of every code, the order reversed every other round (L, ours 1, ours 2 / ours 2,
    ours 1, L): a drift of the machine's speed within minutes then reaches both codes alike, and
    the ratio of the runs of one round is measured minutes apart at most.  Returns (LIGGGHTS
    figures as ``run_liggghts`` gives them, ours per thread count)."""
    lg = LiggghtsSession(case, workdir).start()
    us = OursSession(case, max(threads))
    try:
        lg.wait_settled()
        us.wait_ready()
        runs = {th: [] for th in threads}
        lcpu = []
        for k in range(max(int(case.n_repeats), 1)):
            order = ["L"] + list(threads)
            for who in (order if k % 2 == 0 else order[::-1]):
                if who == "L":
                    lcpu.append(lg.run())
                else:
                    runs[who].append(us.run(who))
        l1 = lg.finish()
        summary = us.finish()
    finally:
        for p in (lg.proc, us.proc):
            if p is not None and p.poll() is None:
                p.kill()
    n = summary["n"]
    ours = dict(summary, rate={}, time_s={}, times_s={}, cpu_s={}, cpu_rate={}, paired={})
    for th, rs in runs.items():
        walls = [r["wall_s"] for r in rs]
        b = int(np.argmin(walls))
        key = str(th)
        ours["rate"][key] = n * case.n_steps / walls[b]
        ours["time_s"][key], ours["times_s"][key], ours["cpu_s"][key] = walls[b], walls, rs[b]["cpu_s"]
        ours["cpu_rate"][key] = n * case.n_steps * len(rs) / sum(r["cpu_s"] for r in rs)
        # this engine's rate over LIGGGHTS' in each round (the runs of a round are minutes apart at most)
        ours["paired"][key] = [(n * case.n_steps / w) / (l1["atoms"] * l1["n_steps"] / lw)
                               for w, lw in zip(walls, l1["loops_s"])]
        ours["rebuilds_per_run"] = float(np.mean([r["rebuilds"] for r in rs]))
    return l1, ours


def _child(args: list[str], env_extra: dict | None = None, timeout: float = 7200) -> dict:
    env = dict(os.environ)
    env.update(env_extra or {})
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve())] + args, capture_output=True, text=True,
                          env=env, timeout=timeout, cwd=ROOT)
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"engine run failed (rc {proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")


def jit_times(case: DrumCase) -> dict:
    """Compile time with an empty numba cache, then the start-up with the cache filled (fresh processes)."""
    small = case.replace(n_particles=500, n_settle=10, n_steps=10)
    with tempfile.TemporaryDirectory() as cache:
        env = {"NUMBA_CACHE_DIR": cache, "NUMBA_NUM_THREADS": "2"}
        cold = _child(["--jit-worker", json.dumps(small.__dict__)], env)
        warm = _child(["--jit-worker", json.dumps(small.__dict__)], env)
    return {"cold_s": cold["first_s"], "warm_s": warm["first_s"], "import_s": warm["import_s"]}


def _jit_worker(case_json: str) -> None:
    t0 = time.perf_counter()
    import robomould.dem.simulate  # noqa: F401  (imports the kernel modules; compiling happens at first call)
    from bench.engine_adapter import first_steps
    t_imp = time.perf_counter() - t0
    case = DrumCase(**json.loads(case_json))
    first = first_steps(case)
    print("RESULT " + json.dumps({"first_s": first, "import_s": t_imp}), flush=True)


def _fmt(xs) -> str:
    return "[" + ", ".join(f"{x:.2f}" for x in xs) + "]"


# ---------------------------------------------------------------- machine
def machine() -> str:
    out = [f"python {platform.python_version()}, nproc {os.cpu_count()}"]
    try:
        ls = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        keep = ("Model name", "CPU(s):", "Thread(s) per core", "L2 cache", "L3 cache")
        out += [" ".join(l.split()) for l in ls.splitlines() if l.strip().startswith(keep)]
    except OSError:
        pass
    return "; ".join(out)


def load() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


# ---------------------------------------------------------------- main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", default=["small", "large"], choices=["small", "large"])
    ap.add_argument("--steps", type=int, default=4000, help="timed rotation steps")
    ap.add_argument("--settle", type=int, default=20000, help="untimed settling steps (drum at rest)")
    ap.add_argument("--rpm", type=float, default=15.0)
    ap.add_argument("--repeats", type=int, default=5,
                    help="timed rounds (one run of each code per round, alternating order); best kept")
    ap.add_argument("--rolling", type=float, default=0.0, help="epsd2 rolling friction mu_r (0 = off)")
    ap.add_argument("--limit-force", action="store_true", help="clip the normal force at zero in both codes")
    ap.add_argument("--skin", type=float, default=0.5e-3, help="neighbour skin, m (both codes)")
    ap.add_argument("--jitter", type=float, default=0.009,
                    help="seeded z jitter of the shared start lattice, in radii (0 = the exact lattice, which "
                         "LIGGGHTS settles as stacked 2-D monolayers with fewer neighbours: not the same bed)")
    ap.add_argument("--quick", action="store_true", help="smoke run: small case, few steps")
    ap.add_argument("--no-jit", action="store_true", help="skip the compile-time measurement")
    ap.add_argument("--serial-only", action="store_true",
                    help="skip LIGGGHTS on 2 ranks and ours on 2 threads (an overloaded machine makes them meaningless)")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    ap.add_argument("--jit-worker", nargs=1, help=argparse.SUPPRESS)
    ap.add_argument("--session-worker", nargs=1, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.jit_worker:
        _jit_worker(a.jit_worker[0])
        return 0
    if a.session_worker:
        _session_worker(a.session_worker[0])
        return 0
    if a.quick:
        a.sizes, a.steps, a.settle = ["small"], 500, 3000

    try:
        exe = find_liggghts()
    except LiggghtsMissing as e:
        print(str(e), file=sys.stderr)
        return 2
    print(f"machine: {machine()}")
    print(f"liggghts: {exe}")
    figures = {"machine": machine(), "sizes": {}}
    ratios = []
    for size in a.sizes:
        case = drum_case(size, n_settle=a.settle, n_steps=a.steps, rpm=a.rpm, mu_r=a.rolling,
                         limit_force=a.limit_force, skin_m=a.skin, n_repeats=a.repeats, z_jitter_r=a.jitter)
        n = case.n_particles
        print(f"\n== {size}: {n} spheres r = {case.radius_m * 1e3:g} mm, drum {case.diameter_m * 1e3:g} x "
              f"{case.width_m * 1e3:g} mm, dt = {case.time_step:.4g} s, {case.n_settle} settle + "
              f"{case.n_steps} timed steps at {case.rpm:g} rpm, skin {case.skin_m * 1e3:g} mm, "
              f"mu_r = {case.mu_r:g}, limitForce {'on' if case.limit_force else 'off'}")
        threads = (1,) if a.serial_only else (1, 2)
        with tempfile.TemporaryDirectory() as wd:
            print(f"  load before: {load()}")
            l1, ours = interleaved(case, Path(wd) / "np1", threads)
            print(f"  load after the interleaved rounds: {load()}")
            # two ranks are timed on their own: an idle MPI rank busy-polls, so an interleaved
            # 2-rank LIGGGHTS would load the core this engine's runs use
            l2 = None if a.serial_only else run_liggghts(case, Path(wd) / "np2", ranks=2)
        print(f"  LIGGGHTS 1 process : {l1['rate']:.4g} particle-steps/s (best loop {l1['loop_s']:.2f} s of "
              f"{_fmt(l1['loops_s'])}; {l1['atoms']} atoms)  cost {1e9 / l1['rate']:.1f} ns/particle-step; "
              f"{l1['neighs_per_atom']:.2f} neighbours per atom")
        if l2:
            print(f"  LIGGGHTS 2 ranks   : {l2['rate']:.4g} particle-steps/s  ({l2['rate'] / l1['rate']:.2f}x of 1)")
        o1 = ours["rate"]["1"]
        o2 = ours["rate"].get("2", float("nan"))
        print(f"  ours 1 thread      : {o1:.4g} particle-steps/s (best {ours['time_s']['1']:.2f} s of "
              f"{_fmt(ours['times_s']['1'])}; CPU {ours['cpu_s']['1']:.2f} s)  cost {1e9 / o1:.1f} ns/particle-step")
        if not a.serial_only:
            print(f"  ours 2 threads     : {o2:.4g} particle-steps/s  (speed-up 1->2 threads {o2 / o1:.2f}x)")
        print(f"  ours: settled KE {ours['ke_settled']:.3g} J, contacts (pp, pw) {ours['contacts']}, "
              f"{ours['neighs_per_atom']:.2f} neighbours per atom, "
              f"{ours['rebuilds_per_run']:.1f} list rebuilds per timed run")
        r = o1 / l1["rate"]
        ratios.append(r)
        pr = ours["paired"]["1"]
        print(f"  ours 1 thread / LIGGGHTS in each round: {_fmt(pr)} (median {float(np.median(pr)):.3f})")
        rc = ours["cpu_rate"]["1"] / l1["cpu_rate"]
        print(f"  per CPU second (all repeats, load-robust): LIGGGHTS {l1['cpu_rate']:.4g}, ours "
              f"{ours['cpu_rate']['1']:.4g} particle-steps/s; ratio {rc:.3f}")
        l2r = l2["rate"] if l2 else float("nan")
        print(f"  ratio ours/LIGGGHTS one core: {r:.3f}" + ("" if a.serial_only else f"; two cores: {o2 / l2r:.3f}"))
        figures["sizes"][size] = {"n": n, "liggghts_1": l1["rate"], "liggghts_2": l2r, "ours_1": o1,
                                  "ours_2": o2, "ratio_1core": r, "ratio_2core": o2 / l2r,
                                  "dt": case.time_step, "steps": case.n_steps, "load": load(),
                                  "liggghts_cpu_rate": l1["cpu_rate"], "ours_cpu_rate": ours["cpu_rate"]["1"],
                                  "ratio_cpu": rc, "paired_1core": pr,
                                  "liggghts_loops_s": l1["loops_s"], "ours_times_s": ours["times_s"]}
    if not a.no_jit:
        j = jit_times(drum_case("small"))
        print(f"\nJIT: first steps with an empty numba cache {j['cold_s']:.1f} s (compile); fresh process with "
              f"the cache filled {j['warm_s']:.2f} s (+ import {j['import_s']:.2f} s)")
        figures["jit"] = j
    print(f"load after: {load()}")
    if a.json:
        a.json.write_text(json.dumps(figures, indent=2))
    print(f"speedup_vs_liggghts: {min(ratios):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
