"""The fuller thermal treatment of a scenario: DEM at several pool masses against the main job's rescaling (issue 15).

    python bench/thermal_pool_masses.py --out DIR [--scenario FILE] [--fractions 0.25,0.5,1] [--workers 2]

The main job measures the contact fraction phi of one DEM period with the full charge and rescales
it through the cycle as phi(f) = phi(1) f^beta (f = pool / charge, beta =
thermal.pool_contact_exponent; docs/thermal.md).  The fuller treatment measures phi with the DEM
at each pool fraction of ``--fractions`` (``robomould run --set powder.mass_kg=f m`` of the same
scenario, ``--workers`` at a time; a finished run folder is re-used) and integrates the same
cycle through those rows (thermal.wall.ContactMap, linear in between).  Both cycles use the same
shell, heating and step.  Printed: the cycle to exhaustion of each and their difference, the
mean layer and the RMS of the shape difference on the 240-point grid, and the whole treatment's
wall time (the runs included) on the last line: ``fuller_treatment_wall_s: X``.
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def wall_contact(run: Path):
    """(vertices (nv, 3) m, faces (nf, 3), phi (nf,)) of a finished run folder (frame M): the mesh and
    the contact fraction the main job itself stored (thermal/contact_fraction, the coverage rule
    applied when the scenario sets it), so the approximation below is the main job's own."""
    import h5py
    with h5py.File(run / "results.h5", "r") as f:
        if "thermal/contact_fraction" not in f:
            raise SystemExit(f"{run}: no thermal/contact_fraction in results.h5 (thermal.enabled = false?)")
        return f["wall_contact/vertices"][()], f["wall_contact/faces"][()], f["thermal/contact_fraction"][()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--scenario", default=None)
    ap.add_argument("--fractions", default="0.25,0.5,1")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    from robomould.master.job.thermal import thickness_mm
    from robomould.scenario.schema import Scenario
    from robomould.scenario.thermal import ScaledContact, build_shell, run_cycle
    from robomould.scenario.thickness import grid_points
    from robomould.thermal.wall import ContactMap
    fr = sorted(float(x) for x in a.fractions.split(","))
    if not fr or fr[0] <= 0 or fr[-1] != 1.0:
        raise SystemExit("--fractions: values in (0, 1], the last one 1 (the full charge)")
    sc = Scenario.load(a.scenario)
    t0 = time.perf_counter()
    a.out.mkdir(parents=True, exist_ok=True)
    runs = {f: a.out / f"pool_{f:g}" for f in fr}
    todo = [f for f, d in runs.items() if not (d / "results.h5").is_file()]
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    base = [sys.executable, "-m", "robomould.master.cli.main", "run"] + ([a.scenario] if a.scenario else [])
    while todo:
        batch, todo = todo[:a.workers], todo[a.workers:]
        procs = [subprocess.Popen(base + ["--quiet", "--set", f"powder.mass_kg={f * sc.powder.mass_kg!r}",
                                          "--out", str(runs[f])], env=env) for f in batch]
        for f, p in zip(batch, procs):
            if p.wait() != 0:
                raise SystemExit(f"the run at pool fraction {f:g} failed (exit {p.returncode}): {runs[f]}")
    t_runs = time.perf_counter() - t0
    rows = []
    for f in fr:
        verts, faces, phi = wall_contact(runs[f])
        rows.append(phi)
    shell = build_shell(sc, verts, faces)
    approx = run_cycle(sc, shell, ScaledContact(rows[-1], sc.thermal.pool_contact_exponent))
    fuller = run_cycle(sc, shell, ContactMap(np.array(fr), np.vstack(rows)))
    pts = grid_points(sc.mould.liner_length_m)
    X = thickness_mm(approx, (verts, faces), pts, sc.mould.liner_radius_m)
    F = thickness_mm(fuller, (verts, faces), pts, sc.mould.liner_radius_m)
    area = shell.area
    for f, phi in zip(fr, rows):
        print(f"pool fraction {f:g}: area-mean contact fraction {phi @ area / area.sum():.4f} "
              f"(rescaled full charge: {(rows[-1] @ area / area.sum()) * f ** sc.thermal.pool_contact_exponent:.4f})")
    ex = lambda c: c.exhausted_s if c.exhausted_s else math.nan  # noqa: E731
    print(f"cycle to exhaustion: approximation {ex(approx) / 60:.2f} min, fuller {ex(fuller) / 60:.2f} min "
          f"({100 * (ex(approx) / ex(fuller) - 1):+.1f} %)")
    print(f"grid mean layer: approximation {X.mean():.3f} mm, fuller {F.mean():.3f} mm "
          f"({100 * (X.mean() / F.mean() - 1):+.1f} %); shape difference RMS "
          f"{100 * float(np.sqrt(np.mean((X / X.mean() - F / F.mean()) ** 2))):.1f} %")
    print(f"runs {t_runs:.0f} s, cycles {approx.wall_s + fuller.wall_s:.1f} s")
    print(f"fuller_treatment_wall_s: {time.perf_counter() - t0:.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
