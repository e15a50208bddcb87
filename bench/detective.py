"""The detective's scorecard: concealed effects diagnosed blind, nulls for the false-positive rate, speed.

Cases: every candidate effect at random parameters in physical ranges (tests/detective_gen.py), from
two generators -- this package's robot/ ('robomould') and Pinocchio on the exported URDF with the
effects written apart ('pinocchio', half of the cases) -- on the excitation trajectory named
``excitation`` (five-harmonic Fourier series, every joint) and on the rock-and-roll motion (only J5
and J6 move; effects it cannot show are scored as 'indistinguishable' or 'not detected', reported
apart); concealed by irregular resampling, a random clock shift, a small encoder noise, white torque
noise at SNR 1, 2, 5 (effect RMS on the most affected joint over sigma; sigma per joint at least
0.2 % of the channel's RMS + 0.2 N m), and in a third of the cases a second effect at a quarter of
the first's effect RMS (most affected joint).  Top-1 counts when the first finding is the truth or an indistinguishable set of at
most two effects holding it.  Null recordings (no effect) give the false-positive rate.

Drum kind (``--kind drum`` or ``both``): DAOR tables of a reduced cell at ``--drum-rpm`` (15 images
12 deg of drum rotation apart), made with rolling resistance (0.05-0.25) or cohesion (Bond number
2-3: below 2 this cell's DAOR moves less than its seed scatter, above 3 the bed moves as clumps) at
random values on seeds the diagnosis never uses, in a third of the cases by LIGGGHTS (bench/liggghts:
epsd2 with the wall pair off, as this engine's relative-spin wall term differs from LIGGGHTS'
absolute one; sjkr between particles only, as the engine's default wall has no cohesion: with
LIGGGHTS' wall cohesion equal to the grains' the bed stuck to the wall and some images had no
interface to fit), in every
second case with a small sliding-friction error (mu_pp x (1 +- 3..8 %)) as a nuisance.  Our own
tables carry our cohesive index, LIGGGHTS' stand for another code's table (DAOR and its spread only).
``--drum-weak`` tables hold an effect below the detection range (rolling 0.01-0.03, Bond number
1-1.6): scored as not misnamed (no finding, or the truth among those named).  ``--drum-nulls`` null
tables (the nominal powder, other seeds).  Every diagnosis shares one simulation cache (the nominal
and design runs are made once).  Top-1 counts as for the robot; "named alone" (no indistinguishable
partner) is printed beside it.  Scored: top-1, identifiable fits within 15 %, CIs covering the
truth (this engine's tables), hold-out RMS down >= 20 %, weak tables not misnamed, null false
alarms, cost (runs, wall time).

Thickness kind (``--kind thickness`` or ``all``): bench/detective_thickness.py's scorecard (concealed
heater-zone, tack-temperature and mould-wall errors in noisy, misregistered scans of a tiny run; null
scans).

Usage: python bench/detective.py [--kind robot|drum|thickness|both|all] [--cases-per-effect N] [--nulls N]
                                 [--duration S] [--rate HZ] [--drum-cases N] [--drum-weak N] [--drum-nulls N] [--drum-rpm R ...]
                                 [--thickness-cases N] [--thickness-nulls N]
Last line: ``detective_top1: X fpr: Y drum_top1: A drum_fpr: B thickness_top1: C thickness_fpr: D``
(robot: top-1 over the excitation cases at SNR >= 2; a kind not run prints nan).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import detective_gen as G  # noqa: E402

from robomould.master.detective import diagnose  # noqa: E402
from robomould.master.detective.recording import Recording  # noqa: E402
from robomould.scenario.build import make_model  # noqa: E402
from robomould.scenario.schema import Scenario  # noqa: E402


def counted(v, truth):
    if v.top == truth:
        return True
    return any(len(g) <= 2 and v.top in g and truth in g for g in v.data["indistinguishable"])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kind", choices=("robot", "drum", "thickness", "both", "all"), default="all",
                    help="both = robot and drum; all = robot, drum and thickness")
    ap.add_argument("--cases-per-effect", type=int, default=6)
    ap.add_argument("--nulls", type=int, default=200)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--rockroll", type=int, default=1, help="rock-and-roll cases per effect")
    ap.add_argument("--drum-cases", type=int, default=9, help="drum tables with a concealed effect")
    ap.add_argument("--drum-nulls", type=int, default=10, help="drum null tables")
    ap.add_argument("--drum-weak", type=int, default=4,
                    help="drum tables with an effect below the cell's detection range (scored: not misnamed)")
    # the paper's 4, 15, 35 rpm in the 82 mm GranuDrum at the same Froude number in the 30 mm cell
    ap.add_argument("--drum-rpm", type=float, nargs="+", default=[6.6, 24.8, 57.9])
    ap.add_argument("--drum-cache", default=None, help="simulation cache folder (default: a temporary one)")
    ap.add_argument("--drum-cell", default="30,6", metavar="D_MM,W_MM",
                    help="the scorecard's cell, diameter and width in mm (default 30,6; give --drum-rpm at the "
                         "same Froude numbers, rpm x sqrt(30 / D_MM))")
    ap.add_argument("--thickness-cases", type=int, default=9, help="thickness scans with a concealed thermal effect")
    ap.add_argument("--thickness-nulls", type=int, default=10, help="thickness null scans")
    ap.add_argument("--drum-signatures", action="store_true",
                    help="instead of the scorecards: what the reduced cell shows of each effect (the table of "
                         "docs/detective.md, Limits): DAOR change, spread and cohesive-index ratios per speed")
    ap.add_argument("--drum-scatter-by-cell", action="store_true",
                    help="instead of the scorecards: mean DAOR and seed scatter at rolling resistance 0 / 0.1 / 0.2 "
                         "in the 30 x 6, 40 x 10 and 50 x 12 mm cells at the middle Froude number (3 seeds)")
    ap.add_argument("--drum-full-cell", action="store_true",
                    help="instead of the scorecards: one LIGGGHTS table with rolling resistance in the 82 mm cell, "
                         "diagnosed through a screening pass in the bench's reduced cell (prints the cost)")
    ap.add_argument("--full-rpm", type=float, nargs="+", default=[4.0, 15.0, 35.0])
    ap.add_argument("--full-mu-r", type=float, default=0.15, help="LIGGGHTS' epsd2 rolling resistance of the table")
    ap.add_argument("--full-work", default=None, help="folder of the full-cell case (table, caches, verdict)")
    a = ap.parse_args(argv)
    if a.drum_full_cell:
        drum_full_cell(a)
        return
    if a.drum_signatures:
        drum_signatures(a)
        return
    if a.drum_scatter_by_cell:
        drum_scatter_by_cell(a)
        return
    robot = drum = thick = (float("nan"), float("nan"))
    if a.kind in ("robot", "both", "all"):
        robot = robot_scorecard(a)
    if a.kind in ("drum", "both", "all"):
        drum = drum_scorecard(a)
    if a.kind in ("thickness", "all"):
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from detective_thickness import thickness_scorecard
        r = thickness_scorecard(a.thickness_cases, a.thickness_nulls)
        thick = (r["top1"] if r["cases"] else float("nan"), r["fpr"] if r["nulls"] else float("nan"))
    print(f"detective_top1: {robot[0]:.3f} fpr: {robot[1]:.3f} drum_top1: {drum[0]:.3f} drum_fpr: {drum[1]:.3f} "
          f"thickness_top1: {thick[0]:.3f} thickness_fpr: {thick[1]:.3f}")


def robot_scorecard(a):
    model = make_model(Scenario(), warn=False)
    rng = np.random.default_rng(2026)
    effects = list(G.EFFECTS)
    labels = effects + ["none"]
    conf = {e: {l: 0 for l in labels} for e in effects}
    top_ok = top_n = 0
    param_ok = param_n = 0
    rms_ok = rms_n = 0
    rows = []
    k = 0
    for e in effects:
        for c in range(a.cases_per_effect + a.rockroll):
            traj = "excitation" if c < a.cases_per_effect else "rockroll"
            gen = "pinocchio" if k % 2 else "robomould"
            snr = [1.0, 2.0, 5.0][c % 3]
            p = {e: G.random_params(e, rng, model, traj)}
            second = None
            if c % 3 == 1:
                other = effects[(effects.index(e) + 1 + c) % len(effects)]
                if other != e:
                    second = other
                    p[other] = G.random_params(other, rng, model, traj)
            if second is not None:   # the second effect small: a quarter of the main effect's RMS
                p[second] = G.scaled(second, p[second], 0.25 * G.effect_rms(e, p[e], traj, gen, model)
                                     / max(1e-12, G.effect_rms(second, p[second], traj, gen, model)))
            t, q, tau, _ = G.make_case(p, gen, traj, duration=a.duration, rate=a.rate, snr=snr, seed=10_000 + k,
                                       main=e)
            v = diagnose(Recording(t, q, tau))
            ok = counted(v, e)
            conf[e][v.top or "none"] += 1
            if traj == "excitation" and snr >= 2:
                top_n += 1
                top_ok += ok
                if ok and v.data["findings"]:
                    f = next((f for f in v.data["findings"] if f["effect"] == e), None)
                    if f is not None:
                        rms_n += 1
                        rms_ok += f["holdout_rms_after"] <= 0.8 * f["holdout_rms_before"]
                        n_id, n_in = _params(f, e, p[e], v, model)
                        param_n += n_id
                        param_ok += n_in
            rows.append((e, gen, traj, snr, "+".join(sorted(set(p) - {e})) or "-", v.top, ok))
            k += 1
            print(f"case {k:3d} {e:17s} {gen:9s} {traj:10s} snr {snr:g} second {rows[-1][4]:17s} -> "
                  f"{v.top!s:17s} {'ok' if ok else 'MISS'} {v.data['indistinguishable'] or ''}", flush=True)
    # nulls
    fp = 0
    for i in range(a.nulls):
        traj = "excitation" if i % 4 else "rockroll"
        t, q, tau, _ = G.make_case({}, "pinocchio" if i % 2 else "robomould", traj, duration=a.duration,
                                   rate=a.rate, seed=50_000 + i)
        fp += diagnose(Recording(t, q, tau)).mismatch
    fpr = fp / max(1, a.nulls)
    bound = 0.05 + 2 * math.sqrt(0.05 * 0.95 / max(1, a.nulls))
    # speed: 60 s at 250 Hz
    p = {"joint_friction": G.random_params("joint_friction", rng, model, "")}
    t, q, tau, _ = G.make_case(p, "robomould", "excitation", duration=60.0, rate=250.0, snr=2.0, seed=1)
    t0 = time.perf_counter()
    diagnose(Recording(t, q, tau))
    speed = time.perf_counter() - t0
    print("\nconfusion matrix (rows: truth, columns: first finding), all cases")
    print(" " * 18 + " ".join(f"{l[:8]:>8s}" for l in labels))
    for e in effects:
        print(f"{e:18s}" + " ".join(f"{conf[e][l]:8d}" for l in labels))
    print(f"\ntop-1 (excitation, SNR >= 2): {top_ok}/{top_n}")
    print(f"identifiable parameters within 15 %: {param_ok}/{param_n}")
    print(f"hold-out RMS down >= 20 % (found cases): {rms_ok}/{rms_n}")
    print(f"null recordings: {fp}/{a.nulls} claimed a mismatch (bound 5 % + 2 sigma = {100 * bound:.1f} %)")
    print(f"speed: 60 s at 250 Hz diagnosed in {speed:.1f} s")
    return top_ok / max(1, top_n), fpr


# ------------------------------------------------------------------------------------------ drum
def drum_setup():
    from robomould.dem.drum import DrumCell, DrumProtocol
    sc = Scenario().with_values({"powder.youngs_modulus_pa": 1e6})
    cell = DrumCell(diameter_m=0.030, width_m=0.006, mu_wall=0.5, fill_level=0.5, segments=40)
    # 15 images 12 deg of drum rotation apart (half a turn at every speed): at 6.6 rpm a fixed 0.06 s
    # interval saw 0.5 s of a bed that slumps every few degrees, and its seeds scattered 1.9 deg
    proto = DrumProtocol(n_snapshots=15, snapshot_interval_s=0.06, snapshot_angle_deg=12.0, probe_interval_s=0.04,
                         window=5, daor_tol_deg=1.0, ke_rtol=0.1, max_spinup_s=3.0, pixel_m=0.25e-3)
    return sc, cell, proto


def liggghts_table(sc, cell, proto, rpm, values, seed, workdir):
    """DAOR rows (daor, std) of LIGGGHTS on the same cell, powder and image analysis (dem.daor)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from bench.daor_vs_liggghts import daor_of, liggghts_snapshots
    from bench.liggghts.deck import DrumCase, lattice_fill
    from robomould.dem.drum import drum_particle_count
    from robomould.master.studies.drum import drum_powder, material_overrides
    s2 = sc.with_values(material_overrides({f"powder.{k}": v for k, v in values.items()}))
    p = drum_powder(s2, 1e-3)
    rows = []
    n = drum_particle_count(cell, 1e-3)
    for r in rpm:
        case = DrumCase(diameter_m=cell.diameter_m, width_m=cell.width_m, segments=cell.segments, radius_m=1e-3,
                        n_particles=n, density=p.density, youngs=p.youngs_modulus,
                        poisson=p.poisson_ratio, restitution=p.restitution, mu_pp=p.mu_pp, mu_pw=cell.mu_wall,
                        mu_r=values.get("rolling_friction", 0.0), mu_r_wall=0.0,
                        ced=values.get("cohesion_energy_density", 0.0),
                        ced_wall=0.0, rpm=r, seed=seed, z_jitter_r=0.009,
                        n_settle=12000)
        while True:   # the deck's start lattice keeps more clearance than ours: a few spheres fewer may fit
            try:
                lattice_fill(case)
                break
            except ValueError:
                n -= 1
                case = case.replace(n_particles=n)
        every = max(1, int(round(proto.image_interval_s(r) / case.time_step)))
        spin = every * int(math.ceil(max(1.2, 15.0 / r) / case.time_step / every))
        case = case.replace(n_settle=every * int(math.ceil(case.n_settle / every)))
        import tempfile
        with tempfile.TemporaryDirectory(dir=workdir) as wd:
            res = daor_of(liggghts_snapshots(case, spin, every, proto.n_snapshots, Path(wd)), case, proto.pixel_m)
        rows.append((res.daor_deg, res.daor_std_deg))
    return rows


def drum_scorecard(a):
    import tempfile

    from robomould.master.detective.drum import diagnose_drum
    from robomould.master.detective.drum_candidates import DRUM_CANDIDATES
    from robomould.master.studies.drumcache import DrumRuns
    try:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        from bench.liggghts.deck import find_liggghts
        find_liggghts()
        have_liggghts = True
    except Exception as e:   # noqa: BLE001 -- any reason LIGGGHTS cannot run: our own tables only
        print(f"LIGGGHTS not available ({e}); every drum table from this engine")
        have_liggghts = False
    from distributed import Client, LocalCluster
    sc, cell, proto = drum_setup()
    d_mm, w_mm = (float(x) for x in a.drum_cell.split(","))
    if (d_mm, w_mm) != (30.0, 6.0):   # side walls 6 mm apart flatten the response above mu_r ~0.13 and
        # scatter the bed by 1.2-2.3 deg from seed to seed; wider cells show less of both
        cell = scaled_cell(cell, d_mm, w_mm)
    rpm = [float(r) for r in a.drum_rpm]
    rng = np.random.default_rng(1414)
    work = Path(a.drum_cache or tempfile.mkdtemp(prefix="drumbench-"))
    cache = work / "cache"
    t0 = time.perf_counter()
    top_ok = alone_ok = found = par_ok = par_n = rms_ok = rms_n = fp = weak_ok = weak_n = cov_ok = cov_n = 0
    lig_ident = 0
    BOND_MAX = DRUM_CANDIDATES["cohesion"].BOND_MAX
    hi_coh = DRUM_CANDIDATES["cohesion"].bounds(sc, 1e-3)[1]
    runs = cached = 0
    walls = []
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      env={"NUMBA_NUM_THREADS": "1"}) as cl, Client(cl) as client:
        gen = DrumRuns(cache, sc.to_toml(), 1e-3, cell, proto, runner_kw=dict(client=client))

        def table(name, values, seed, by_liggghts):
            # our own tables carry our cohesive index; LIGGGHTS' stand for another code's table: DAOR only
            if by_liggghts:
                rows = [r + (None,) for r in liggghts_table(sc, cell, proto, rpm, values, seed, work)]
            else:
                rows = [(x["daor_deg"], x["daor_std_deg"], x["cohesive_index"])
                        for x in gen.get([(values, r, seed) for r in rpm])]
            p = work / f"{name}.csv"
            ci = rows[0][2] is not None
            p.write_text("rpm,daor_deg,daor_std_deg" + (",cohesive_index" if ci else "") + "\n" + "".join(
                f"{r:g},{d!r},{sd!r}" + (f",{c!r}" if ci else "") + "\n" for r, (d, sd, c) in zip(rpm, rows)))
            return p

        def diag(p, name):
            nonlocal runs, cached
            t = time.perf_counter()
            v = diagnose_drum(p, sc, cell=cell, protocol=proto, radius_m=1e-3, out=work / name, cache=cache,
                              client=client, replicates=4, design=4, seed=1)
            walls.append(time.perf_counter() - t)
            runs += v.data["cost"]["simulations_run"]
            cached += v.data["cost"]["simulations_from_cache"]
            return v

        def draw(e, weak):
            """A concealed value: in the range where this cell shows it (measured: rolling resistance
            0.05 raises DAOR by 3-4 deg at every speed; cohesion below Bond number 2 by < 2 deg, above
            3 the bed moves as clumps), or below it for the weak cases."""
            if e == "cohesion":
                return float(rng.uniform(1.0, 1.6) if weak else rng.uniform(2.0, 3.0)) * hi_coh / BOND_MAX
            return float(rng.uniform(0.01, 0.03) if weak else rng.uniform(0.05, 0.25))
        effects = ["rolling_resistance", "cohesion"]
        for k in range(a.drum_cases + a.drum_weak):
            weak = k >= a.drum_cases
            e = effects[k % 2]
            c = DRUM_CANDIDATES[e]
            val = draw(e, weak)
            values = {c.param: val}
            if k % 2 == 1:
                values["mu_pp"] = sc.powder.mu_pp * (1 + rng.choice([-1, 1]) * rng.uniform(0.03, 0.08))
            lig = have_liggghts and k % 3 == 2
            name = f"{'weak' if weak else 'case'}{k}"
            v = diag(table(name, values, 500 + k, lig), name)
            d = v.data
            ok = counted(v, e)
            named = {v.top} | {x for g in d["indistinguishable"] for x in g} if v.top else set()
            good = ((not named) or e in named) if weak else ok
            if weak:
                weak_n += 1
                weak_ok += good
            else:
                top_ok += ok
                alone_ok += v.top == e and not d["indistinguishable"]
                found += bool(d["mismatch"])
            f = next((f for f in d["findings"] if f["effect"] == e), None)
            note = ""
            if f is not None and not weak:
                x = f["parameters"][c.key]
                rms_n += 1
                rms_ok += f["holdout_rms_after"] <= 0.8 * f["holdout_rms_before"]
                if f["identifiable"][c.key] and not lig:    # LIGGGHTS' parameter is another code's
                    par_n += 1
                    par_ok += abs(x - val) <= 0.15 * val
                lig_ident += bool(f["identifiable"][c.key] and lig)
                lo, hi = f["ci95"][c.key]
                if not lig:      # LIGGGHTS' parameter is another code's: its value is no truth for ours
                    cov_n += 1
                    cov_ok += lo <= val <= hi
                at = f.get("scatter_at_fit")
                note = (f"fit {x:.4g} (CI {lo:.4g}..{hi:.4g}), hold-out "
                        f"{f['holdout_rms_before']:.2f} -> {f['holdout_rms_after']:.2f}"
                        + (f", seed sd at the fit {at['run_to_run_std']['mean_daor']:.2f} deg (nominal "
                           f"{at['nominal_run_to_run_std']['mean_daor']:.2f})" if at else ""))
            extra = f" Bo {val * BOND_MAX / hi_coh:.2f}" if e == "cohesion" else ""
            verdict = "ok" if good else "MISS"
            print(f"drum {'weak' if weak else 'case'} {k + 1:2d} {e:18s} {'LIGGGHTS' if lig else 'robomould':9s} "
                  f"truth {val:.4g}{extra}" + (f" mu_pp {values['mu_pp']:.3f}" if "mu_pp" in values else "")
                  + f" -> {v.top!s:18s} {verdict} {note} {d['indistinguishable'] or ''} ({walls[-1]:.0f} s)",
                  flush=True)
        for i in range(a.drum_nulls):
            v = diag(table(f"null{i}", {}, 900 + i, False), f"null{i}")
            fp += v.mismatch
            print(f"drum null {i + 1:2d}: {'FALSE ALARM ' + str(v.top) if v.mismatch else 'no finding'} "
                  f"({v.data['located']['words']})", flush=True)
    n = max(1, a.drum_cases)
    wall = time.perf_counter() - t0
    print(f"\ndrum top-1: {top_ok}/{a.drum_cases} (named alone: {alone_ok}, mismatch detected: {found})")
    print(f"drum identifiable parameters within 15 % (this engine's tables): {par_ok}/{par_n}"
          f" (LIGGGHTS tables with an identifiable fit: {lig_ident})")
    print(f"drum CIs covering the truth (this engine's tables, effect named first): {cov_ok}/{cov_n}")
    print(f"drum hold-out RMS down >= 20 % (found cases): {rms_ok}/{rms_n}")
    print(f"drum weak effects (below this cell's detection range) not misnamed: {weak_ok}/{weak_n}")
    print(f"drum null tables: {fp}/{a.drum_nulls} claimed a mismatch")
    print(f"drum cost: {runs} runs simulated, {cached} from the cache; {wall:.0f} s in all; one diagnosis "
          f"{np.median(walls):.0f} s median ({len(rpm)} speeds, {cell.diameter_m * 1e3:g} mm cell)")
    return top_ok / n, fp / max(1, a.drum_nulls)


def drum_signatures(a, seeds=(1, 2), nominal_seeds=(1, 2, 3, 4)):
    """Each effect at a few values in the bench's reduced cell, ``seeds`` per value, against the
    nominal powder's ``nominal_seeds``: mean DAOR change (deg), spread and cohesive index as ratios
    to the nominal's, per speed.  Runs go through the drum cache (--drum-cache), shared with the
    scorecard's (the same cell, protocol and seeds)."""
    import tempfile

    from distributed import Client, LocalCluster

    from robomould.master.detective.drum_candidates import DRUM_CANDIDATES
    from robomould.master.studies.drumcache import DrumRuns
    sc, cell, proto = drum_setup()
    d_mm, w_mm = (float(x) for x in a.drum_cell.split(","))
    if (d_mm, w_mm) != (30.0, 6.0):   # side walls 6 mm apart flatten the response above mu_r ~0.13 and
        # scatter the bed by 1.2-2.3 deg from seed to seed; wider cells show less of both
        cell = scaled_cell(cell, d_mm, w_mm)
    rpm = [float(r) for r in a.drum_rpm]
    coh = DRUM_CANDIDATES["cohesion"]
    k_per_bo = coh.bounds(sc, 1e-3)[1] / coh.BOND_MAX
    rows = [(f"rolling {x:g}", {"rolling_friction": x}) for x in (0.05, 0.08, 0.15, 0.22)]
    rows += [(f"cohesion Bo {b:g}", {"cohesion_energy_density": b * k_per_bo}) for b in (1.5, 2.0, 2.25, 3.0, 4.0)]
    rows += [(f"mu_pp {x:g} (nominal {sc.powder.mu_pp:g})", {"mu_pp": x}) for x in (0.5, 1.0)]
    cache = Path(a.drum_cache or tempfile.mkdtemp(prefix="drumsig-")) / "cache"
    t0 = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      env={"NUMBA_NUM_THREADS": "1"}) as cl, Client(cl) as client:
        g = DrumRuns(cache, sc.to_toml(), 1e-3, cell, proto, runner_kw=dict(client=client))
        nom = g.get([({}, r, s) for s in nominal_seeds for r in rpm])
        res = g.get([(v, r, s) for _, v in rows for s in seeds for r in rpm])
    S, K = len(rpm), len(nominal_seeds)

    def stat(runs, key, fn=np.mean):
        return [fn([x[key] for x in runs[s::S] if x is not None]) if any(x is not None for x in runs[s::S])
                else float("nan") for s in range(S)]
    d0, sp0, ci0 = stat(nom, "daor_deg"), stat(nom, "daor_std_deg"), stat(nom, "cohesive_index")
    sd0 = stat(nom, "daor_deg", lambda v: float(np.std(v, ddof=1)))
    print(f"reduced cell {1e3 * cell.diameter_m:g} mm x {1e3 * cell.width_m:g} mm, {proto.n_snapshots} images "
          f"{proto.snapshot_angle_deg:g} deg apart, {len(seeds)} seeds per value against {K} nominal seeds")
    print("| powder | " + " | ".join(f"{r:g} rpm" for r in rpm) + " |")
    print("|---|" + "---|" * S)
    print("| nominal DAOR (seed sd) | " + " | ".join(f"{x:.1f} ({y:.2f})" for x, y in zip(d0, sd0)) + " |")
    n = len(seeds) * S
    for i, (name, _) in enumerate(rows):
        runs = res[i * n:(i + 1) * n]
        d, sp, ci = stat(runs, "daor_deg"), stat(runs, "daor_std_deg"), stat(runs, "cohesive_index")
        print(f"| {name} | " + " | ".join(f"{x - x0:+.1f}, x{y / y0:.2f}, x{z / z0:.2f}" for x, x0, y, y0, z, z0
                                           in zip(d, d0, sp, sp0, ci, ci0)) + " |")
    print(f"signature runs: {g.ran} simulated, {g.reused} from the cache, {time.perf_counter() - t0:.0f} s")


def scaled_cell(cell30, d_mm: float, w_mm: float):
    """The bench's reduced cell at another diameter and width (wall polygon of ~40 segments per 30 mm)."""
    from dataclasses import replace
    return replace(cell30, diameter_m=d_mm * 1e-3, width_m=w_mm * 1e-3, segments=int(round(40 * d_mm / 30.0)))


def drum_scatter_by_cell(a, mus=(0.0, 0.1, 0.2), seeds=(1, 2, 3), cells=((30, 6), (40, 10), (50, 12))):
    """What one table of each cell can tell: the mean DAOR's slope in rolling resistance and its
    seed-to-seed scatter (pooled over the values), at 24.8 rpm scaled to the same Froude number."""
    import tempfile

    from distributed import Client, LocalCluster

    from robomould.dem.drum import drum_particle_count
    from robomould.master.studies.drumcache import DrumRuns
    sc, cell30, proto = drum_setup()
    work = Path(a.drum_cache or tempfile.mkdtemp(prefix="drumcells-"))
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      env={"NUMBA_NUM_THREADS": "1"}) as cl, Client(cl) as client:
        for d_mm, w_mm in cells:
            cell = scaled_cell(cell30, d_mm, w_mm)
            rpm = float(f"{24.8 * math.sqrt(30.0 / d_mm):.6g}")
            sims = DrumRuns(work / "cache", sc.to_toml(), 1e-3, cell, proto, runner_kw=dict(client=client))
            res = sims.get([({"rolling_friction": m} if m else {}, rpm, sd) for m in mus for sd in seeds])
            A = np.array([[r["daor_deg"] if r else np.nan for r in res[i * len(seeds):(i + 1) * len(seeds)]]
                          for i in range(len(mus))])
            pooled = float(np.sqrt(np.nanmean(np.nanvar(A, axis=1, ddof=1))))
            cpus = [r["cpu_s"] for r in res if r and "cpu_s" in r]
            cpu = float(np.mean(cpus)) if cpus else float("nan")
            means = " / ".join(f"{x:.2f}" for x in np.nanmean(A, 1))
            sds = " / ".join(f"{x:.2f}" for x in np.nanstd(A, 1, ddof=1))
            print(f"cell {d_mm:g} x {w_mm:g} mm, {drum_particle_count(cell, 1e-3)} spheres, {rpm:g} rpm: mean DAOR "
                  f"at mu_r {' / '.join(f'{m:g}' for m in mus)}: {means} deg; seed sd {sds} (pooled {pooled:.2f}) "
                  f"deg; {cpu:.0f} CPU s a run", flush=True)
            sims.close()


def drum_full_cell(a):
    """The route for a table from the instrument's own cell (docs/detective.md, Screening): a LIGGGHTS
    table with rolling resistance in the 82 mm x 20 mm GranuDrum cell at the paper's speeds, the
    claimed powder without it; every candidate screened in the reduced cell at the same Froude
    numbers, the kept ones fitted in the 82 mm cell.  Prints the verdict and the cost."""
    import json
    import tempfile

    from distributed import Client, LocalCluster

    from robomould.dem.drum import DrumCell, DrumProtocol
    from robomould.master.detective.drum import diagnose_drum
    sc, small, small_proto = drum_setup()
    full = DrumCell(mu_wall=small.mu_wall)            # 82 mm x 20 mm, the same drum wall friction
    proto = DrumProtocol()                            # 20 images 0.1 s apart, as `robomould drum`
    rpm = [float(r) for r in a.full_rpm]
    work = Path(a.full_work or tempfile.mkdtemp(prefix="drumfull-"))
    work.mkdir(parents=True, exist_ok=True)
    table = work / "table.csv"
    if not table.exists():                            # the table is made once; a rerun reuses it
        t = time.perf_counter()
        rows = liggghts_table(sc, full, proto, rpm, {"rolling_friction": a.full_mu_r}, 7, work)
        table.write_text("rpm,daor_deg,daor_std_deg\n" + "".join(f"{r:g},{d!r},{sd!r}\n"
                                                                 for r, (d, sd) in zip(rpm, rows)))
        print(f"LIGGGHTS table (epsd2 mu_r {a.full_mu_r:g}, 82 mm cell): "
              + ", ".join(f"{r:g} rpm {d:.2f} +- {sd:.2f}" for r, (d, sd) in zip(rpm, rows))
              + f" deg ({time.perf_counter() - t:.0f} s)", flush=True)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      env={"NUMBA_NUM_THREADS": "1"}) as cl, Client(cl) as client:
        v = diagnose_drum(table, sc, cell=full, protocol=proto, screen_cell=small, screen_protocol=small_proto,
                          radius_m=1e-3, out=work / "verdict", cache=work / "cache", client=client, replicates=3,
                          design=5, seed=1, progress=lambda m: print(m, flush=True))
    d = v.data
    print(json.dumps({"located": d["located"]["words"], "screening_kept": d["screening"]["kept"] if "screening" in d
                      else None, "findings": [{"effect": f["effect"], "parameters": f["parameters"], "ci95": f["ci95"],
                                               "confirmed_residual_deg": f.get("confirmed_residual_deg"),
                                               "holdout": [f["holdout_rms_before"], f["holdout_rms_after"]]}
                                              for f in d["findings"]],
                      "indistinguishable": d["indistinguishable"], "cost": d["cost"]}, indent=1, default=str))
    c = d["cost"]
    print(f"load average at the end: {os.getloadavg()[0]:.2f} (other work shares the cores: the CPU seconds are "
          f"the runs' own cost)")
    print(f"full_cell_diagnosis_h: {c['wall_s'] / 3600:.2f} wall, {c['worker_cpu_s'] / 2 / 3600:.2f} "
          f"= the runs' CPU over 2 cores")


def _params(f, e, p, v=None, model=None):
    if e == "link_inertials":   # the identifiable base combinations against the true bodies'
        b = v.ctx.cache["link_base"]
        truth = b["beta"][b["ex"]] @ G.link_truth_parameters(model, p).ravel()
        pairs = [(bp["value"], tv) for bp, tv in zip(f["base_parameters"], truth) if bp["identifiable"]]
        return len(pairs), sum(abs(x - tv) <= 0.15 * abs(tv) for x, tv in pairs)
    keys = {"joint_friction": [("robot.coulomb_Nm", "coulomb"), ("robot.viscous_Nm_s_rad", "viscous")],
            "gravity_balancer": [("robot.balancer_preload_N", "preload"), ("robot.balancer_stiffness_N_m", "stiffness")],
            "rotor_inertia": [("robot.rotor_inertia_kgm2", "rotor")], "drive_gain": [("robot.drive_gain", "gain")],
            "sensor_delay": [("robot.sensor_delay_s", "delay")],
            "payload": [("robot.payload_extra_mass_kg", "mass"), ("robot.payload_extra_com_m", "com")],
            "joint_elasticity": [("robot.gear_stiffness_Nm_rad", "stiffness"), ("robot.rotor_inertia_kgm2", "rotor")]}[e]
    n = ok = 0
    for key, name in keys:
        val, ident, tv = f["parameters"][key], f["identifiable"][key], np.asarray(p[name])
        if isinstance(val, list):
            for j, (x, i) in enumerate(zip(val, ident)):
                if i:
                    n += 1
                    ok += abs(x - tv[j]) <= 0.15 * abs(tv[j])
        elif ident:
            n += 1
            ok += abs(val - float(tv)) <= 0.15 * abs(float(tv))
    return n, ok


if __name__ == "__main__":
    main()
