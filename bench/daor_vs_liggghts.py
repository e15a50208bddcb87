"""DAOR of the same drum and powder from this engine and from LIGGGHTS, analysed by the same code.

Both codes run one ``DrumCase`` (bench/liggghts/deck.py: GranuDrum cell, r = 1 mm spheres from the
same lattice, same material, dt, skin, tensile rule), settle with the drum at rest, turn at the
given rpm for ``--spinup`` seconds, then take ``--snapshots`` particle snapshots ``--interval``
seconds apart.  Every snapshot is rendered and analysed by ``dem.daor`` (render_backlit,
fit_interface, daor), so the two DAORs differ only by the simulations.  Runs with and without
rolling friction (``epsd2``, ``--mu-r``).  Target (issue 5): |DAOR_ours - DAOR_LIGGGHTS| <= 2 deg.

Spin-up: at least ``--spinup`` seconds and at least a quarter turn of the drum (a slow drum must
turn its bed up to the angle of repose before the interface can be steady).

epsd2 at the drum wall (issue 5's +8.9 deg): LIGGGHTS' ``rolling_model_epsd2.h`` takes, for a wall
contact, the particle's absolute spin (``cdata.wr = cr omega_i / r``, the surface model's value;
the moving mesh's rotation is not subtracted), while this engine uses the spin relative to the
wall (omega_i - omega_wall).  In a turning drum a particle carried with the wall spins at Omega:
LIGGGHTS then winds its rolling spring up to the cap mu_r R |Fn| against that spin, ours applies
nothing.  The variant ``LIGGGHTS wall mu_r = 0`` (``--wall-variant``) switches rolling friction
off at the wall pair (type 1-2) in LIGGGHTS only, to measure how much of the difference that
wall term makes.  Particle-particle epsd2 is the same in both codes (k_r = k_t R*^2, cap
mu_r R* |Fn|, no dashpot).

Start lattice jitter (``--jitter``, default 0.009 r in z, seeded, the same positions for both
codes).  ``lattice_fill`` puts the spheres on a cubic lattice of spacing >= 2.02 r: neighbouring
z layers never touch, every contact normal lies in an x-y plane, and LIGGGHTS keeps that symmetry
exactly -- its bed stays a stack of independent 2-D monolayers (in the 5 mm quick cell all 1800
spheres were still at z = +-1.01 mm after 1.7 s at 35 rpm, packed hexagonally), while this engine's
round-off breaks it and its bed becomes 3-D.  The two then differ by up to 26 deg (35 rpm), which is
a difference of start state, not of contact law.  A z jitter below 0.01 r (no start overlap)
breaks the symmetry in both codes.

Full run (4, 15, 35 rpm x 2 models, 7300 spheres) is long on 2 cores (about an hour or more);
``--quick`` runs a narrower cell (5 mm, ~1800 spheres); ``--quick-all`` the same cell at every
``--rpm``.  Last line: ``max_daor_difference_deg: X``.
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import require_tree  # noqa: E402

require_tree()

from bench.liggghts.deck import LiggghtsMissing, drum_case, find_liggghts, run_liggghts  # noqa: E402


def _read_dump(path: Path) -> np.ndarray:
    lines = path.read_text().splitlines()
    k = next(i for i, l in enumerate(lines) if l.startswith("ITEM: ATOMS"))
    cols = lines[k].split()[2:]
    data = np.array([l.split() for l in lines[k + 1:] if l.strip()], dtype=float)
    return data[:, [cols.index("x"), cols.index("y"), cols.index("z")]]


def daor_of(snapshots, case, pixel_m):
    from robomould.dem.daor import daor, render_backlit
    imgs, view = [], None
    for x in snapshots:
        img, view = render_backlit(x, case.radius_m, 0.5 * case.diameter_m, pixel_m)
        imgs.append(img)
    return daor(imgs, view)


def liggghts_snapshots(case, spin_steps, every, n, workdir):
    c = case.replace(n_steps=spin_steps + every * n, n_repeats=1)
    run_liggghts(c, workdir, ranks=1, dump_every=every)
    files = sorted(Path(workdir).glob("rot_*.dump"), key=lambda p: int(p.stem.split("_")[1]))
    step0 = c.n_settle
    keep = [f for f in files if int(f.stem.split("_")[1]) - step0 >= spin_steps + every]
    return [_read_dump(f) for f in keep[:n]]


def _jittered_lattice(amplitude: float, seed: int = 2026):
    """Context: deck.lattice_fill (used by both codes' set-up) with a seeded z jitter of
    +-amplitude x r, so neighbouring z layers are no longer exactly 2.02 r apart."""
    import contextlib
    import bench.engine_adapter as adapter
    import bench.liggghts.deck as deck

    @contextlib.contextmanager
    def patched():
        orig = deck.lattice_fill

        def fill(case):
            p = orig(case).copy()
            rng = np.random.default_rng(seed)
            p[:, 2] += rng.uniform(-amplitude, amplitude, len(p)) * case.radius_m
            return np.ascontiguousarray(p)
        deck.lattice_fill = adapter.lattice_fill = fill
        try:
            yield
        finally:
            deck.lattice_fill = adapter.lattice_fill = orig
    return patched()


def _no_wall_rolling(case_mu_r):
    """Context: LIGGGHTS decks written with rolling friction 0 for the particle-wall pair (1-2)."""
    import contextlib
    import bench.liggghts.deck as deck

    @contextlib.contextmanager
    def patched():
        orig = deck.write_deck

        def write(case, workdir, dump_every=0):
            path = orig(case, workdir, dump_every=dump_every)
            txt = path.read_text()
            m = case.mu_r
            old = f"coefficientRollingFriction peratomtypepair 2 {m} {m} {m} {m}"
            if old not in txt:
                raise RuntimeError("deck layout changed: coefficientRollingFriction line not found")
            path.write_text(txt.replace(old, f"coefficientRollingFriction peratomtypepair 2 {m} 0.0 0.0 0.0"))
            return path
        deck.write_deck = write
        try:
            yield
        finally:
            deck.write_deck = orig
    return patched()


def ours_snapshots(case, spin_steps, every, n):
    from bench.engine_adapter import build_drum_sim, rotation
    sim = build_drum_sim(case)
    sim.advance(n_steps=case.n_settle, trajectory=None)
    sim.advance(n_steps=spin_steps, trajectory=rotation(sim, case, spin_steps))
    out = []
    for _ in range(n):
        sim.advance(n_steps=every, trajectory=rotation(sim, case, every))
        out.append(sim.state.x.copy())
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rpm", nargs="+", type=float, default=[4.0, 15.0, 35.0])
    ap.add_argument("--mu-r", type=float, default=0.3, help="epsd2 rolling friction of the rolling variant")
    ap.add_argument("--spinup", type=float, default=1.5, help="s of rotation before the first snapshot")
    ap.add_argument("--interval", type=float, default=0.1, help="s between snapshots")
    ap.add_argument("--snapshots", type=int, default=10)
    ap.add_argument("--settle", type=int, default=20000)
    ap.add_argument("--pixel", type=float, default=0.2e-3)
    ap.add_argument("--quick", action="store_true", help="5 mm cell, 1800 spheres, 15 rpm only")
    ap.add_argument("--quick-all", action="store_true", help="5 mm cell, 1800 spheres, every --rpm")
    ap.add_argument("--models", nargs="+", choices=("off", "epsd2"), default=["off", "epsd2"],
                    help="rolling models to compare (off = mu_r 0, epsd2 = --mu-r)")
    ap.add_argument("--jitter", type=float, default=0.009,
                    help="z jitter of the start lattice in radii (0 = the exact lattice; see the module doc)")
    ap.add_argument("--wall-variant", action="store_true",
                    help="also run LIGGGHTS with epsd2 off at the wall pair (see the module doc)")
    a = ap.parse_args(argv)
    try:
        find_liggghts()
    except LiggghtsMissing as e:
        print(str(e), file=sys.stderr)
        return 2
    kw = {}
    if a.quick:
        a.rpm, a.snapshots, a.spinup, a.settle = [15.0], 5, 0.6, 12000
        kw = dict(width_m=0.005, n_particles=1800)
    if a.quick_all:
        a.settle = 12000
        kw = dict(width_m=0.005, n_particles=1800)
    worst = 0.0
    import contextlib
    jit = _jittered_lattice(a.jitter) if a.jitter > 0 else contextlib.nullcontext()
    jit.__enter__()
    print(f"start lattice z jitter: {a.jitter} r", flush=True)
    for mu_r in [0.0 if m == "off" else a.mu_r for m in a.models]:
        for rpm in a.rpm:
            case = drum_case("small", rpm=rpm, mu_r=mu_r, **kw)
            every = max(1, int(round(a.interval / case.time_step)))
            # LIGGGHTS dumps on multiples of `every`: settle and spin-up are whole multiples of it
            t_spin = max(a.spinup, 15.0 / rpm)  # >= a quarter turn
            spin = every * int(math.ceil(t_spin / case.time_step / every))
            case = case.replace(n_settle=every * int(math.ceil(a.settle / every)))
            with tempfile.TemporaryDirectory() as wd:
                lg = daor_of(liggghts_snapshots(case, spin, every, a.snapshots, Path(wd)), case, a.pixel)
            us = daor_of(ours_snapshots(case, spin, every, a.snapshots), case, a.pixel)
            d = us.daor_deg - lg.daor_deg
            worst = max(worst, abs(d))
            print(f"rpm {rpm:5.1f} mu_r {mu_r:.2f}: ours {us.daor_deg:6.2f} +- {us.daor_std_deg:.2f} deg, LIGGGHTS "
                  f"{lg.daor_deg:6.2f} +- {lg.daor_std_deg:.2f} deg, difference {d:+.2f} deg "
                  f"({'ok' if abs(d) <= 2.0 else 'ABOVE 2 deg'}; 2 s.e. of the difference "
                  f"{2 * math.hypot(us.daor_std_deg, lg.daor_std_deg) / math.sqrt(a.snapshots):.2f})", flush=True)
            if mu_r > 0 and a.wall_variant:
                with _no_wall_rolling(mu_r), tempfile.TemporaryDirectory() as wd:
                    lw = daor_of(liggghts_snapshots(case, spin, every, a.snapshots, Path(wd)), case, a.pixel)
                print(f"rpm {rpm:5.1f} mu_r {mu_r:.2f}: LIGGGHTS with wall mu_r = 0: {lw.daor_deg:6.2f} +- "
                      f"{lw.daor_std_deg:.2f} deg (ours - this: {us.daor_deg - lw.daor_deg:+.2f} deg)", flush=True)
    jit.__exit__(None, None, None)
    print(f"max_daor_difference_deg: {worst:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
