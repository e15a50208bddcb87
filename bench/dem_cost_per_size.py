"""Cost per particle-step of this DEM engine against the bed's size: the bench drum from 7300 to
100 000 spheres, one thread.

Problem: the rotating drum of bench/dem_vs_liggghts.py (bench/liggghts/deck.py ``DrumCase``: 82 mm
diameter, spheres of 1 mm, the same material, time step and skin) made wider in proportion to the
particle count, so the bed's depth and contact density stay those of the ``small`` case (7300
spheres in 20 mm): ``--sizes`` particle counts, width 20 mm x N / 7300.  Each size starts on the
deck's lattice, falls for ``--settle`` steps with the drum at rest (untimed), then turns at 15 rpm
for ``--steps`` steps, timed ``--rounds`` times from the same settled state (the first round after
a short untimed run that loads the kernels' code and data).

Figures per size: process CPU time per particle-step (the machine is shared: CPU time is what one
core spent; wall time is printed beside it), the median over rounds, pair candidates and contacts
per particle, list rebuilds.  Last lines: ``ns_per_particle_step_<N>: X`` per size and
``cost_ratio_largest_to_smallest: Y`` (flat cost: 1.0).
Run: ``python bench/dem_cost_per_size.py`` (about 8 min on one core); ``--sizes 7300 29200 --steps
300`` for a smoke run.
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

SMALL_N = 7300        # the small drum's spheres ...
SMALL_WIDTH_M = 0.020  # ... in this width


def one_size(n: int, settle: int, steps: int, rounds: int) -> dict:
    """The drum of n spheres settled, then ``rounds`` timed turning runs of ``steps`` steps."""
    from bench.engine_adapter import build_drum_sim, rotation
    from bench.liggghts.deck import drum_case
    case = drum_case("small", n_particles=n, width_m=SMALL_WIDTH_M * n / SMALL_N)
    sim = build_drum_sim(case)
    done = 0
    while done < settle:
        k = min(2000, settle - done)
        sim.advance(n_steps=k)
        done += k
    state = sim.get_state()
    sim.advance(n_steps=min(steps, 100), trajectory=rotation(sim, case, min(steps, 100)))
    cpu, wall, rebuilds = [], [], []
    for _ in range(rounds):
        sim.set_state(state)
        r0 = sim.n_rebuilds
        tr = rotation(sim, case, steps)
        c0, w0 = time.process_time(), time.perf_counter()
        sim.advance(n_steps=steps, trajectory=tr)
        cpu.append(1e9 * (time.process_time() - c0) / (sim.state.n * steps))
        wall.append(1e9 * (time.perf_counter() - w0) / (sim.state.n * steps))
        rebuilds.append(sim.n_rebuilds - r0)
    st = sim.state
    return {"n": int(st.n), "width_mm": 1e3 * case.width_m, "cpu_ns": cpu, "wall_ns": wall, "rebuilds": rebuilds,
            "candidates": len(st.pj) / st.n, "contacts": sim.n_contacts[0] / st.n}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[7300, 29200, 100000], help="particle counts")
    ap.add_argument("--settle", type=int, default=12000, help="untimed steps at rest before the timed runs (the bed falls and settles)")
    ap.add_argument("--steps", type=int, default=1000, help="steps per timed run")
    ap.add_argument("--rounds", type=int, default=3, help="timed runs per size")
    args = ap.parse_args()
    numba.set_num_threads(1)
    print(f"load average before: {open('/proc/loadavg').read().split()[:3]}", flush=True)
    res = []
    for n in args.sizes:
        r = one_size(n, args.settle, args.steps, args.rounds)
        res.append(r)
        print(f"{r['n']} spheres ({r['width_mm']:.0f} mm wide): CPU ns per particle-step "
              f"{' '.join(f'{x:.1f}' for x in r['cpu_ns'])} (wall {' '.join(f'{x:.1f}' for x in r['wall_ns'])}); "
              f"pair candidates {r['candidates']:.2f}, contacts {r['contacts']:.2f} per particle, "
              f"rebuilds {r['rebuilds']} per {args.steps} steps", flush=True)
    print(f"load average after: {open('/proc/loadavg').read().split()[:3]}")
    med = [statistics.median(r["cpu_ns"]) for r in res]
    for r, m in zip(res, med):
        print(f"ns_per_particle_step_{r['n']}: {m:.1f}")
    print(f"cost_ratio_largest_to_smallest: {med[-1] / med[0]:.3f}")


if __name__ == "__main__":
    main()
