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

Usage: python bench/detective.py [--cases-per-effect N] [--nulls N] [--duration S] [--rate HZ]
Last line: ``detective_top1: X fpr: Y`` (top-1 over the excitation cases at SNR >= 2).
"""
from __future__ import annotations

import argparse
import math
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
    ap.add_argument("--cases-per-effect", type=int, default=6)
    ap.add_argument("--nulls", type=int, default=200)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--rockroll", type=int, default=1, help="rock-and-roll cases per effect")
    a = ap.parse_args(argv)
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
    print(f"detective_top1: {top_ok / max(1, top_n):.3f} fpr: {fpr:.3f}")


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
