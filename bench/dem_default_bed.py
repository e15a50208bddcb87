"""The default scenario's DEM bed: particle-steps per second on 1 and 2 threads, beside the drum.

Problem: the default scenario's powder (scenario.build.make_dem: 82 L liner mesh, 5 kg of 10 mm
spheres) filled and settled in the mould at the home pose, then driven through the first
``--time`` seconds of the scenario's prescribed rock-and-roll motion (robot.motion reference ->
robot.kinematics mould pose and twist at every coupling point, cubic Hermite between them,
dem.motion.WallTrajectory.hermite), in steps of the scenario's coupling interval -- the DEM work of
the main job, without the robot dynamics and the FMI layer.  Beside it the bench drum of
bench/dem_vs_liggghts.py (small: 20 mm wide, 7300 spheres of 1 mm) turning at 15 rpm.

Timing: each round restores the same start state and times the segment on 1 thread, then on 2
threads (order reversed in odd rounds); the two runs must end bit-identical (thread-count
determinism), else the bench stops.  Rate = particles x DEM sub-steps / wall time of
``DemSim.advance`` (whole advance: sub-steps, list rebuilds and its per-call fixed cost).  Also
printed: list rebuilds per 1000 sub-steps, pair and wall candidates per particle, the share of the
sub-step time spent in list rebuilds.

Last lines: ``default_bed_rate_1thread: X`` (M particle-steps/s), ``default_bed_two_threads: Y``
(2-thread rate / 1-thread rate, median over rounds), ``default_bed_vs_drum: Z`` (default-bed rate /
drum rate, one thread), ``default_bed_cpu_rate_1thread: C`` (the best 1-thread run's rate per
second of process CPU time: the figure to compare on a loaded machine, where the wall clock also
counts the time the process waited for a core), ``default_bed_rebuilds_per_1000: R``.
Run: ``python bench/dem_default_bed.py`` (about 2 min on 2 cores); ``--time 0.5 --rounds 1`` for a smoke run;
``--one-thread --drum-steps 0`` times the 1-thread runs only (A/B rounds on a loaded machine).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import require_tree  # noqa: E402

require_tree()

import numba  # noqa: E402
import numpy as np  # noqa: E402


def default_bed(time_s: float, overrides: dict | None = None):
    """(sim, trajectories): the default scenario's settled bed and the wall trajectory of every
    coupling step over [0, time_s] (prescribed motion, no robot dynamics)."""
    from robomould.dem.motion import WallTrajectory
    from robomould.fmus.powder_dem import make_powder_sim
    from robomould.robot.kinematics import mould_pose, mould_twist
    from robomould.scenario.build import make_model, make_motion
    from robomould.scenario.schema import Scenario
    sc = Scenario.load(None, overrides or None)
    model = make_model(sc, warn=False)
    motion = make_motion(sc)
    h = float(sc.cosim.coupling_interval_s)
    n = max(1, int(round(time_s / h)))

    def at(t):
        q, qd, _ = motion.reference(t)
        p, quat = mould_pose(model, q)
        tw = mould_twist(model, q, qd)
        return p, quat, tw[:3], tw[3:]

    ends = [at(k * h) for k in range(n + 1)]
    sim = make_powder_sim(sc, ends[0][:2])
    sim.thread_tuner = None  # the bench sets the thread count of each timed run itself
    sim.place_walls(*ends[0])
    sim.time = 0.0
    trajs = [WallTrajectory.hermite(k * h, h, *ends[k], *ends[k + 1]) for k in range(n)]
    return sim, trajs, h


def run_segment(sim, state, trajs, h, threads):
    numba.set_num_threads(threads)
    sim.set_state(state)
    sim.n_rebuilds = 0
    t0 = time.perf_counter()
    c0 = time.process_time()
    for tr in trajs:
        sim.time = tr.t0
        sim.advance(h, tr)
    cpu = time.process_time() - c0
    wall = time.perf_counter() - t0
    steps = sim.state.step - state.step
    return wall, steps, sim.n_rebuilds, sim.get_state(), cpu


def drum_rate(steps: int, threads: int = 1) -> float:
    from bench.engine_adapter import build_drum_sim, rotation
    from bench.liggghts.deck import drum_case
    case = drum_case("small")
    sim = build_drum_sim(case)
    sim.advance(n_steps=4000)  # a short settle: the rate of a loose bed is what the bench compares
    numba.set_num_threads(threads)
    t0 = time.perf_counter()
    sim.advance(n_steps=steps, trajectory=rotation(sim, case, steps))
    return sim.state.n * steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--time", type=float, default=2.0, help="simulated seconds of the motion per timed run")
    ap.add_argument("--rounds", type=int, default=3, help="timed rounds (each: 1 and 2 threads)")
    ap.add_argument("--drum-steps", type=int, default=2000, help="sub-steps of the drum comparison")
    ap.add_argument("--one-thread", action="store_true", help="time the 1-thread runs only")
    args = ap.parse_args()
    print(f"load average before: {open('/proc/loadavg').read().split()[:3]}", flush=True)
    two = min(2, numba.config.NUMBA_NUM_THREADS)
    numba.set_num_threads(1)
    sim, trajs, h = default_bed(2 * args.time)
    # the timed segment is the second half: the bed is moving by then, as in the run
    half = len(trajs) // 2
    for k, tr in enumerate(trajs[:half]):
        sim.time = k * h
        sim.advance(h, tr)
    state = sim.get_state()
    trajs = trajs[half:]
    st = sim.state
    print(f"default bed: {st.n} spheres, {sim.n_faces} faces, DEM step {sim.dt:.4g} s, coupling {h * 1e3:g} ms, "
          f"{len(trajs)} steps; pair candidates/particle {len(st.pj) / max(st.n, 1):.2f}, wall candidates/particle "
          f"{len(st.wtri) / max(st.n, 1):.2f}, contacts (pp, pw) {sim.n_contacts}", flush=True)
    r1, r2, ratios, cpu1 = [], [], [], []
    for r in range(args.rounds):
        if args.one_thread:
            w1, n1, rb1, _, c1 = run_segment(sim, state, trajs, h, 1)
            r1.append(st.n * n1 / w1), cpu1.append(st.n * n1 / c1)
            print(f"round {r}: 1 thread {w1:.3f} s wall ({r1[-1] / 1e6:.3f} M/s), {c1:.3f} s CPU "
                  f"({cpu1[-1] / 1e6:.3f} M/s); {n1} sub-steps, {1000 * rb1 / n1:.1f} rebuilds per 1000", flush=True)
            continue
        order = (1, two) if r % 2 == 0 else (two, 1)
        res = {}
        for th in order:
            res[th] = run_segment(sim, state, trajs, h, th)
        (w1, n1, rb1, s1, c1), (w2, n2, rb2, s2, _) = res[1], res[two]
        if not (np.array_equal(s1.x, s2.x) and np.array_equal(s1.v, s2.v)):
            raise SystemExit("bench: 1 and 2 threads ended in different states: thread-count determinism broken")
        a, b = st.n * n1 / w1, st.n * n2 / w2
        r1.append(a), r2.append(b), ratios.append(b / a), cpu1.append(st.n * n1 / c1)
        print(f"round {r}: 1 thread {w1:.3f} s ({a / 1e6:.3f} M/s; CPU {c1:.3f} s), {two} threads {w2:.3f} s "
              f"({b / 1e6:.3f} M/s, {b / a:.2f}x); {n1} sub-steps, {1000 * rb1 / n1:.1f} rebuilds per 1000",
              flush=True)
    d1 = drum_rate(args.drum_steps, 1) if args.drum_steps > 0 else float("nan")
    print(f"drum (7300 spheres of 1 mm, 15 rpm), 1 thread: {d1 / 1e6:.3f} M/s", flush=True)
    print(f"load average after: {open('/proc/loadavg').read().split()[:3]}")
    best = max(r1)
    print(f"default_bed_rate_1thread: {best / 1e6:.3f}")
    if ratios:
        print(f"default_bed_two_threads: {statistics.median(ratios):.3f}")
    print(f"default_bed_vs_drum: {best / d1:.3f}")
    print(f"default_bed_cpu_rate_1thread: {max(cpu1) / 1e6:.3f}")
    print(f"default_bed_rebuilds_per_1000: {1000 * rb1 / n1:.1f}")

if __name__ == "__main__":
    main()
