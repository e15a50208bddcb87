"""Directly coupled DEM + thermal run against the cheap approximation on a shortened cycle (issue 15).

    python bench/thermal_direct_coupling.py [--seeds 1,2] [--rpm 16] [--power-W 6000]

The case: the small liner of tests/test_thermal_coupling.py (R 0.08 m, L 0.10 m, 0.16 kg of
6 mm HDPE spheres, turning about its axis), shortened so that the DEM can run the whole cycle:
wall, air and powder start at 100 degC (below the tack temperature), the default zone holds the
wall at its 250 degC set-point with up to --power-W, the contact coefficient is 1000 W/(m^2 K),
thermal steps of 0.5 s, a 300 s cap: meant to empty the pool within minutes of process time (the
2026-12-16 run's directly coupled pool outlasted the cap: docs/validation/thermal_studies.md).

- direct: robomould.scenario.thermal.DemContact — the DEM runs through the cycle with the thermal
  model; each thermal step sees its own measured contact, and the particles whose mass deposited
  are taken out of the DEM (pool and deposit fed back);
- approximation: the main job's treatment — one revolution of the full charge measured first
  (its mean contact fraction), rescaled by (pool fraction)^beta through the cycle.

Printed per seed: cycle time to exhaustion of each, their difference, the times at which each has
deposited 50, 90, 95 and 99 % of the charge (``t50_direct_s`` ...: the comparison that still holds
when the directly coupled pool has a slow tail of its last few spheres), and the thickness maps'
difference on the 240-point grid (level: mean; shape: RMS of each map over its mean).
"""
from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

R, L, SEG, MASS, RADIUS = 0.08, 0.10, 24, 0.16, 0.006


def scenario(power_W: float = 6000.0, **over):
    from robomould.scenario.schema import Scenario
    return Scenario.load(overrides={"powder.mass_kg": MASS, "thermal.zone_max_power_W": power_W,
                                    "thermal.initial_degC": 100.0, "thermal.time_step_s": 0.5,
                                    "thermal.h_contact_W_m2K": 1000.0, "thermal.max_cycle_s": 300.0,
                                    "mould.liner_radius_m": R, "mould.liner_length_m": L,
                                    "mould.mesh_segments": SEG, **over})


def settled_dem(mesh, seed: int):
    from robomould.dem.params import DemParams
    from robomould.dem.simulate import DemSim
    from robomould.dem.walls import MeshWall
    p = DemParams.from_material(radius=RADIUS).replace(gravity=(0.0, -9.81, 0.0))
    sim = DemSim(p, [MeshWall(mesh, name="mould")])
    sim.fill_and_settle(MASS, seed, min_time=0.2)
    return sim


def spin(t0: float, rpm: float, span_s: float = 1e4):
    """The mould turning about z_M at ``rpm`` from DEM time t0 (valid for ``span_s``)."""
    from robomould.dem.motion import WallTrajectory
    om = 2 * math.pi * rpm / 60
    return WallTrajectory.constant_acceleration(t0, span_s, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, om))


FRACTIONS = (0.5, 0.9, 0.95, 0.99)


def time_to(c, f: float) -> float:
    """Cycle time [s] at which the deposited fraction first reaches ``f`` (linear between steps;
    nan when it never does)."""
    d = np.asarray(c.deposited_fraction, float)
    k = int(np.argmax(d >= f)) if np.any(d >= f) else -1
    if k < 0:
        return math.nan
    if k == 0:
        return float(c.time[0])
    t0, t1, d0, d1 = c.time[k - 1], c.time[k], d[k - 1], d[k]
    return float(t0 + (f - d0) / max(1e-300, d1 - d0) * (t1 - t0))


def compare(seed: int = 1, rpm: float = 16.0, power_W: float = 6000.0) -> dict:
    """Both treatments of one seed; returns the figures printed by main()."""
    from robomould.scenario.build import mould_mesh
    from robomould.scenario.thermal import DemContact, ScaledContact, build_shell, contact_fraction, run_cycle
    from robomould.scenario.thickness import KernelMap, grid_points
    sc = scenario(power_W)
    m = mould_mesh(sc)
    shell = build_shell(sc, m.vertices, m.faces)
    w0 = time.perf_counter()
    sim = settled_dem(m, seed)
    state0 = sim.get_state()
    # the approximation's input: one revolution of the full charge, as the main job measures it
    rev = 60.0 / rpm
    sim.reset_face_maps()
    sim.advance(rev, spin(sim.state.t, rpm))
    phi = contact_fraction(sim.walls[0].face_contact_time, rev)
    approx = run_cycle(sc, shell, ScaledContact(phi, sc.thermal.pool_contact_exponent))
    # the directly coupled run from the same settled bed
    sim.set_state(state0)
    live = DemContact(sim, spin(sim.state.t, rpm), shell, seed=seed)
    direct = run_cycle(sc, shell, live)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        op = KernelMap(m, grid_points(L).wall_positions(R), 0.03)
    mm = lambda c: 1e3 * op.apply(c.thickness_m() * op.area)  # noqa: E731
    X, D = mm(approx), mm(direct)
    dep = float(direct.final.deposit @ shell.area)
    both = bool(direct.exhausted_s and approx.exhausted_s)
    return {"seed": seed, "direct_s": direct.exhausted_s, "approx_s": approx.exhausted_s,
            "direct_deposited": float(direct.deposited_fraction[-1]),
            "approx_deposited": float(approx.deposited_fraction[-1]),
            "cycle_diff": approx.exhausted_s / direct.exhausted_s - 1.0 if both else math.nan,
            "level_diff": X.mean() / D.mean() - 1.0,
            "shape_rms": float(np.sqrt(np.mean((X / X.mean() - D / D.mean()) ** 2))),
            "mm_direct": float(D.mean()), "mm_approx": float(X.mean()),
            **{f"t{round(100 * f)}_direct_s": time_to(direct, f) for f in FRACTIONS},
            **{f"t{round(100 * f)}_approx_s": time_to(approx, f) for f in FRACTIONS},
            "phi_mean": float(phi @ shell.area / shell.area.sum()),
            "removed_minus_deposit_kg": live.removed_kg - dep, "particle_kg": float(sim.state.mass[0]),
            "wall_s": time.perf_counter() - w0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--rpm", type=float, default=16.0)
    ap.add_argument("--power-W", type=float, default=6000.0)
    a = ap.parse_args(argv)
    for s in a.seeds.split(","):
        r = compare(int(s), a.rpm, a.power_W)
        print("  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()), flush=True)
        if r["direct_s"] is None:
            print(f"seed {s}: the directly coupled pool did not run out by thermal.max_cycle_s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
