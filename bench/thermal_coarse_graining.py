"""Coarse-graining study of the thermal prediction (issue 15): the same mould, motion and powder
mass run at several sphere radii through the main job, DEM period and heating cycle alike.

    python bench/thermal_coarse_graining.py --out DIR [--radii 0.01,0.007,0.005] [--end-time-s 7.5]
                                            [--jobs 2] [--figure PNG]

Each radius is one ``robomould run`` (a subprocess, one numba thread) into DIR/r<mm>/, skipped
when its results.h5 is there; the DEM period is cut to --end-time-s (the full 30 s period of the
5 mm bed, ~10 000 spheres, does not fit a shared 2-core machine). Then, against the smallest
radius (the finest bed):

- contact fraction phi per face: its area mean (the wetted share of the wall), the share of
  faces ever touched, the mean number of spheres that fit on a face, A_f / (pi r^2), and the
  RMS difference of the kernel-averaged phi maps on the 240-point grid, relative to their mean;
- cycle time to pool exhaustion and the mm thickness on the grid: mean, and RMS of the shape
  difference (each map over its own mean);
- the same cycle rerun with phi corrected by the coverage rule of
  robomould.scenario.thermal.coverage_corrected (see there) next to the raw phi.

Printed as a table; --figure draws the phi and mm maps per radius.
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench import require_tree  # noqa: E402

require_tree()


def run_radius(out: Path, r: float, end_time_s: float) -> subprocess.Popen | None:
    d = out / f"r{r * 1e3:g}"
    if (d / "results.h5").is_file() and (d / "thickness.csv").is_file():
        return None
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    log = open(out / f"r{r * 1e3:g}.log", "w")
    return subprocess.Popen([sys.executable, "-m", "robomould.master.cli.main", "run", "--quiet", "--out", str(d),
                             "--set", f"powder.particle_radius_m={r}", "--set", f"cosim.end_time_s={end_time_s}"],
                            env=env, stdout=log, stderr=subprocess.STDOUT)


def load(d: Path) -> dict:
    import h5py

    from robomould.master.analysis.thickness import read_points_csv
    from robomould.scenario.schema import Scenario
    with h5py.File(d / "results.h5", "r") as f:
        g, t = f["wall_contact"], f["thermal"]
        out = {k: g[k][()] for k in ("vertices", "faces", "face_area", "face_contact_time", "face_impulse")}
        out.update(phi=t["contact_fraction"][()], exhausted_s=float(t.attrs["exhausted_s"]),
                   duration_s=float(t.attrs["contact_duration_s"]))
    sc = Scenario.from_toml_text((d / "scenario.toml").read_text(), str(d)) if (d / "scenario.toml").is_file() \
        else None
    gp, mm = read_points_csv(d / "thickness.csv", "thickness_mm", positive="zero")
    _, rel = read_points_csv(d / "thickness.csv", "relative_thickness", positive="zero")
    out.update(sc=sc, grid=gp, mm=mm, rel=rel)
    return out


def shape_rms(a, b) -> float:
    """RMS of (a / mean a - b / mean b): the difference in shape, level removed."""
    return float(np.sqrt(np.mean((a / a.mean() - b / b.mean()) ** 2)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--radii", default="0.01,0.007,0.005")
    ap.add_argument("--end-time-s", type=float, default=7.5)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--max-cycle-s", type=float, default=14400.0, help="cap of the reruns' heating cycles")
    ap.add_argument("--time-step-s", type=float, default=None, help="the reruns' thermal step (default: the runs')")
    a = ap.parse_args(argv)
    radii = sorted((float(x) for x in a.radii.split(",")), reverse=True)
    a.out.mkdir(parents=True, exist_ok=True)
    pending = list(radii)[::-1]  # the slowest (smallest spheres) first
    running: list[subprocess.Popen] = []
    while pending or running:
        while pending and len(running) < a.jobs:
            p = run_radius(a.out, pending.pop(0), a.end_time_s)
            if p is not None:
                running.append(p)
        if running:
            running[0].wait()
            if running[0].returncode:
                raise SystemExit(f"a run failed (exit {running[0].returncode}); see {a.out}/r*.log")
            running.pop(0)

    from robomould.scenario.schema import Scenario
    from robomould.scenario.thermal import COVERAGE_KAPPA, ScaledContact, build_shell, coverage_corrected, run_cycle
    from robomould.scenario.thickness import KernelMap, grid_points
    runs = {r: load(a.out / f"r{r * 1e3:g}") for r in radii}
    ref = runs[radii[-1]]
    mesh = (ref["vertices"], ref["faces"])
    base = runs[radii[0]]["sc"] or Scenario.load()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        op = KernelMap(mesh, grid_points(base.mould.liner_length_m).wall_positions(base.mould.liner_radius_m))
    grid_of = lambda per_area: op.apply(np.asarray(per_area) * op.area)  # noqa: E731
    area = ref["face_area"]
    mean = lambda p: float(p @ area / area.sum())  # noqa: E731
    # the kappa that makes the corrected mean contact equal across all radii (least squares in log);
    # from 0.2 up: below, phi / coverage clips at 1 on every touched face and the "equal" means
    # only count the faces ever touched (a degenerate branch)
    ks = np.exp(np.linspace(np.log(0.2), np.log(5.0), 200))
    spread = [np.std(np.log([mean(coverage_corrected(runs[r]["phi"], area, r, k)) for r in radii])) for k in ks]
    k_fit = float(ks[int(np.argmin(spread))])
    res = {}
    for r in radii:
        d = runs[r]
        sc = (d["sc"] or Scenario.load(overrides={"powder.particle_radius_m": r})).with_values(
            {"thermal.max_cycle_s": a.max_cycle_s, **({"thermal.time_step_s": a.time_step_s} if a.time_step_s else {})})
        shell = build_shell(sc, d["vertices"], d["faces"])
        beta = sc.thermal.pool_contact_exponent
        phis = {"raw": d["phi"], "rule": coverage_corrected(d["phi"], area, r)}
        res[r] = {k: (p, run_cycle(sc, shell, ScaledContact(p, beta))) for k, p in phis.items()}
        res[r]["spheres"] = float(sc.powder.mass_kg) / (sc.powder.density_kg_m3 * 4.0 / 3.0 * math.pi * r ** 3)
    mm_of = lambda c: 1e3 * grid_of(c.thickness_m())  # noqa: E731
    rows = []
    for r in radii:
        d = runs[r]
        row = {"r_mm": r * 1e3, "spheres": res[r]["spheres"],
                           "footprints": float(np.median(area) / (math.pi * r * r)),
                           "touched": float(np.mean(d["phi"] > 0)), "imp_Pa_s": float(d["face_impulse"].sum() / area.sum())}
        for k in ("raw", "rule"):
            p, c = res[r][k]
            p_ref, c_ref = res[radii[-1]][k]
            row.update({f"phi_{k}": mean(p), f"phi_{k}_shape": shape_rms(grid_of(p), grid_of(p_ref)),
                        f"ex_{k}_min": (c.exhausted_s or math.nan) / 60.0, f"mm_{k}": float(mm_of(c).mean()),
                        f"mm_{k}_shape": shape_rms(mm_of(c), mm_of(c_ref))})
        row["rel_shape"] = shape_rms(d["rel"], ref["rel"])
        rows.append(row)
    cols = list(rows[0])
    print("  ".join(f"{c:>13s}" for c in cols))
    for row in rows:
        print("  ".join(f"{row[c]:13.4g}" for c in cols))
    print(f"kappa making the corrected mean contact equal over the radii: {k_fit:.3g} (the rule uses "
          f"{COVERAGE_KAPPA:g}); DEM period cut to {a.end_time_s:g} s; *_shape: RMS of the map over its mean minus "
          f"the {radii[-1] * 1e3:g} mm run's; ex_*: cycle to exhaustion [min]; imp_Pa_s: impulse per area")
    if a.figure:
        figure(a.figure, radii, runs, res, grid_of)
    return 0


def figure(path: Path, radii, runs, res, grid_of) -> None:
    """Two rows on separate colour scales: PATH (contact fraction, raw and by the rule) and
    PATH with _mm (thickness by the rule, mm)."""
    import matplotlib
    matplotlib.use("Agg")

    from robomould.master.analysis import plots
    g = runs[radii[0]]["grid"]
    panels = [(f"phi per face, r = {r * 1e3:g} mm", g, grid_of(runs[r]["phi"])) for r in radii]
    panels += [(f"phi by the rule, r = {r * 1e3:g} mm", g, grid_of(res[r]["rule"][0])) for r in radii]
    plots.heatmap_grid_figure(panels, path, ncols=len(radii), suptitle="coarse-graining: contact fraction",
                              label="contact fraction [-]")
    panels = [(f"r = {r * 1e3:g} mm, {k}", g, 1e3 * grid_of(res[r][k][1].thickness_m()))
              for k in ("raw", "rule") for r in radii]
    plots.heatmap_grid_figure(panels, path.with_name(path.stem + "_mm" + path.suffix), ncols=len(radii),
                              suptitle="coarse-graining: wall thickness", label="thickness [mm]")


if __name__ == "__main__":
    raise SystemExit(main())
