"""FMI and master overhead of the robomould co-simulation, and run time against the coupling interval.

Runs the default scenario (or --set overrides) for a short horizon through the real FMUs
(fmpy) at several coupling intervals and prints, per interval: wall time, the models' own stepping
(the robot FMU's model step, the DEM sub-steps inside the powder FMU's step, both timed inside the
FMUs) and everything else in the stepping loop -- the powder FMU's per-step fixed cost (wall
trajectory, outputs, results rows), the FMI layer (pythonfmu and the FMU base around each model
step), the master (get/set, coupling, observers, checkpoints) -- as a fraction of that loop's wall
time: the baseline the fraction is measured against is the same run's own stepping loop.  The one-time costs outside the loop are
printed apart: initialisation (instantiation, fill and settle) and the results file's set-up and
finish (file creation, provenance, final flush, FMU termination).  Results are recorded and checkpoints
taken as the default run does (the scenario's output and checkpoint intervals; the output
interval is lowered to a common multiple of the coupling intervals where it is not one).
The last line reads ``overhead_fraction_at_default: X`` (target <= 0.02).

    python bench/cosim_overhead.py [--end-time-s 1.0] [--intervals 0.008 0.004 0.002 0.001]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import sys
from pathlib import Path

# bench/ from this tree; robomould must be this tree too (the FMUs' code runs in this interpreter)
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import require_tree  # noqa: E402

require_tree()


def recording_interval(default_s: float, intervals: list[float]) -> float:
    """The output interval of every run: the scenario's own where it is a multiple of every
    coupling interval, else the largest common multiple of them not above it (so the bench
    records at least as often as the default run does), and at least one common multiple."""
    from math import lcm

    from robomould.scenario.ticks import to_seconds, to_ticks
    common = lcm(*[to_ticks(h) for h in intervals])
    k = max(1, to_ticks(default_s) // common)
    return to_seconds(k * common)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--end-time-s", type=float, default=1.0, help="simulated time per run [s]")
    ap.add_argument("--intervals", type=float, nargs="+", default=[0.008, 0.004, 0.002, 0.001])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args()

    from robomould.master.cli.run_cmd import parse_sets
    from robomould.master.job.run import ensure_fmus, run_scenario
    from robomould.scenario.schema import Scenario

    sc = Scenario.load(None, parse_sets(args.set))
    out_ival = recording_interval(sc.cosim.output_interval_s, args.intervals)
    base = sc.with_values({"cosim.end_time_s": args.end_time_s, "cosim.output_interval_s": out_ival})
    default = base.cosim.coupling_interval_s
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f}; scenario default interval {default} s; "
          f"{args.end_time_s} s simulated per run; results recorded every {out_ival * 1e3:g} ms (scenario: "
          f"{sc.cosim.output_interval_s * 1e3:g} ms), checkpoints every {base.cosim.checkpoint_interval_s} s")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        fmu_dir = Path(tmp) / "fmus"
        ensure_fmus(fmu_dir)
        for h in sorted(args.intervals, reverse=True):
            out = Path(tmp) / f"h{h}"
            run_scenario(base.with_values({"cosim.coupling_interval_s": h}), out, progress=False, fmu_dir=fmu_dir)
            t = json.loads((out / "timing.json").read_text())
            rows.append({"interval_s": h, **t})
            n = max(t["steps"], 1)
            print(f"interval {h * 1e3:6.2f} ms: wall {t['wall_s']:7.2f} s, loop {t['loop_s']:7.2f} s, robot {t['robot_s']:6.2f} s, "
                  f"DEM {t['dem_s']:7.2f} s, outside the models' stepping {t['fmi_master_overhead_s']:6.2f} s "
                  f"({100 * t['overhead_fraction']:.1f} % of the stepping loop; per step: powder FMU fixed "
                  f"{1e6 * t['powder_step_fixed_s'] / n:.0f} us, FMI layer {1e6 * t['fmi_layer_s'] / n:.0f} us, "
                  f"master {1e6 * t['master_s'] / n:.0f} us), {t['steps']} steps; "
                  f"init {t['init_s']:.2f} s (compile {t['compile_s']:.1f}, fill {t['fill_s']:.1f}, settle "
                  f"{t['settle_s']:.1f}), set-up and finish {t['setup_finish_s']:.2f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    ref = min(rows, key=lambda r: abs(r["interval_s"] - default))
    slow = rows[-1]["loop_s"] / rows[0]["loop_s"]
    print(f"stepping time at {rows[-1]['interval_s'] * 1e3:g} ms / at {rows[0]['interval_s'] * 1e3:g} ms: {slow:.2f}x "
          f"(the first run's initialisation also loads the FMUs and kernels: init times are not compared)")
    print(f"overhead_fraction_at_default: {ref['overhead_fraction']:.4f}")


if __name__ == "__main__":
    main()
