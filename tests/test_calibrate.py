"""robomould calibrate: the GP surrogate, measured-table errors, and the closed loop (a DAOR table
made by the drum simulator at hidden parameters is fitted back)."""
import csv
import json
import math

import numpy as np
import pytest

from robomould.dem.drum import DrumCell, DrumProtocol, run_drum
from robomould.master.studies.calibrate import CONFIRM_ROUNDS, GP, calibrate, parse_fit, read_measured
from robomould.master.cli.main import main
from robomould.master.studies.drum import drum_powder
from robomould.scenario.errors import UserError
from robomould.scenario.schema import Scenario


# ---------------------------------------------------------------- the Gaussian process
def test_gp_recovers_a_smooth_function_and_its_noise():
    """Noisy samples of sin(2 pi x) (noise sd 0.05): the posterior mean is within 3 posterior sd
    (+ noise) of the truth, its error is well below the function's scale, the learned noise is
    near the true one, and the variance grows away from the data."""
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 0.7, 30)
    y = np.sin(2 * np.pi * x) + rng.normal(0, 0.05, x.size)
    gp = GP(x[:, None], y, seed=1)
    xs = np.linspace(0.05, 0.65, 25)
    m, v = gp.predict(xs[:, None])
    err = m - np.sin(2 * np.pi * xs)
    assert np.max(np.abs(err)) < 0.08
    assert np.all(np.abs(err) < 3 * np.sqrt(v) + 0.05)
    assert 0.025 < math.sqrt(gp.extra_noise_var) < 0.1
    _, v_far = gp.predict(np.array([[0.98]]))
    assert v_far[0] > 10 * np.mean(v)


def test_gp_known_noise_and_believer_update():
    """Exact data (known noise 0): the mean interpolates; a believer point at the predicted mean
    leaves the mean there and shrinks the variance."""
    x = np.linspace(0, 1, 8)[:, None]
    y = np.cos(3 * x[:, 0])
    gp = GP(x, y, noise=np.zeros(8), seed=2)
    m, _ = gp.predict(x)
    assert np.max(np.abs(m - y)) < 0.02
    u = np.array([0.43])
    m0, v0 = gp.predict(u[None, :])
    g2 = gp.with_point(u, m0[0], 0.0)
    m1, v1 = g2.predict(u[None, :])
    assert m1[0] == pytest.approx(m0[0], abs=1e-6)
    assert v1[0] < 0.5 * v0[0]


# ---------------------------------------------------------------- measured tables: errors
def _write(tmp_path, text, name="m.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, extra, words", [
    ("speed,angle\n4,30\n15,33\n", [], "missing column(s) rpm, daor_deg"),
    ("rpm,daor_deg\n4,thirty\n15,33\n", [], "line 2: daor_deg = 'thirty' is not a number"),
    ("rpm,daor_deg\n-4,30\n15,33\n", [], "rpm = -4: allowed (0, 200]"),
    ("rpm,daor_deg\n4,30\n", ["--fit", "mu_pp", "rolling_friction"], "2 free parameters but only 1 measured speed"),
    ("rpm,daor_deg\n", [], "header only"),
    ("rpm,daor_deg\n4,30\n4,31\n", [], "given more than once"),
    ("rpm,daor_deg\n4,95\n15,33\n", [], "daor_deg = 95: allowed [0, 90)"),
    ("rpm,daor_deg,daor_std_deg\n4,30,-1\n15,33,1\n", [], "daor_std_deg = -1: allowed >= 0"),
    ("rpm,daor_deg\n4,30\n15,33\n", ["--fit", "stickiness"], "unknown parameter"),
    ("rpm,daor_deg\n4,30\n15,33\n", ["--bounds", "mu_pp=0.9:0.1"], "need 0 <= LO < HI"),
])
def test_malformed_measured_csv_is_one_line_cli_error(tmp_path, capsys, text, extra, words):
    p = _write(tmp_path, text)
    rc = main(["calibrate", str(p), "--out", str(tmp_path / "out")] + extra)
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert words in err, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out" / "candidates.csv").exists()


def test_missing_file_and_fit_names(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        read_measured(tmp_path / "nope.csv")
    assert parse_fit(None, 3) == ["mu_pp", "rolling_friction"]
    assert parse_fit(["mu_r,cohesion"], 2) == ["rolling_friction", "cohesion_energy_density"]
    with pytest.raises(UserError, match="given twice"):
        parse_fit(["mu_pp", "mu_pp"], 3)
    m = read_measured(_write(tmp_path, "# GranuDrum, HDPE\nrpm,daor_deg,daor_std_deg\n4,30.5,1.2\n15,33,0.8\n"))
    assert m.rpm.tolist() == [4.0, 15.0] and m.daor_std_deg.tolist() == [1.2, 0.8] and m.cohesive_index is None


# ---------------------------------------------------------------- the closed loop (real simulator)
TINY = DrumCell(diameter_m=0.035, width_m=0.008, mu_wall=0.5, fill_level=0.5, segments=48)
TINY_PROTO = DrumProtocol(n_snapshots=6, snapshot_interval_s=0.06, probe_interval_s=0.04, window=5,
                          daor_tol_deg=1.0, ke_rtol=0.1, max_spinup_s=1.5, pixel_m=0.25e-3)
SPEEDS = [20.0, 40.0]
HIDDEN_MU_PP = 0.08


@pytest.fixture(scope="module")
def cluster():
    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      env={"NUMBA_NUM_THREADS": "1"}) as c, Client(c) as client:
        yield client


def _standin_daor(values, powder_toml_text, radius_m, cell, protocol, rpm, seed):
    """A stand-in for master.studies.drum.candidate_daor (same arguments and result), analytic, with
    the DEM drum's shape at these speeds: DAOR = 12 + 24 (1 - exp(-mu_pp / 0.07)) + 0.12 rpm deg,
    a seed-to-seed scatter of 1 deg."""
    mu = float(values["mu_pp"])
    out = {"daor": [], "std": [], "n": [], "ci": [], "steady": []}
    for r in rpm:
        z = np.random.default_rng([int(seed), int(round(mu * 1e9)), int(round(r * 1e3))]).standard_normal()
        out["daor"].append(12.0 + 24.0 * (1 - math.exp(-mu / 0.07)) + 0.12 * r + z)
        out["std"].append(1.5)
        out["n"].append(int(protocol["n_snapshots"]))
        out["ci"].append(1.0)
        out["steady"].append(True)
    return out


def test_calibration_closes_the_loop_on_a_standin_drum(tmp_path, monkeypatch):
    """The closed loop below (the fit, its files, the resume) in seconds, on an analytic drum
    (_standin_daor) run by an in-process cluster; the DEM drum's response to mu_pp is checked by
    tests/test_drum.py and the DEM fit loop by tests/test_detective_drum.py."""
    from distributed import Client, LocalCluster

    from robomould.master.studies import drum
    monkeypatch.setattr(drum, "candidate_daor", _standin_daor)
    base = Scenario().with_values({"powder.youngs_modulus_pa": 1e6})
    got = _standin_daor({"mu_pp": HIDDEN_MU_PP}, base.to_toml(), 1e-3, {}, {"n_snapshots": 6}, SPEEDS, 11)
    rows = [(r, d, s) for r, d, s in zip(SPEEDS, got["daor"], got["std"])]
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as c, \
            Client(c) as client:
        confirms = _closes_the_loop(tmp_path, client, base, rows)
    # the GP's first optimum lies in the design's gap (0.02..0.067, where its mean reverts towards its
    # constant mean: chi2 0.65 at 0.03 against 1.7 at 0.08): the confirmation run there (DAOR ~20 deg
    # for a table at 30) moves the optimum, and the second confirmation, near 0.08, holds
    assert confirms == 2


@pytest.mark.slow
def test_calibration_closes_the_loop(tmp_path, cluster):
    """A DAOR table simulated at mu_pp = 0.08 (seed 11) is fitted back with mu_pp free in
    [0.02, 0.3] (candidates on seed 1, so the 'measurement' has its own noise): within 0.04 of the
    hidden value, with a finite 1-sigma uncertainty, and the confirmation run within 3 deg of the
    table at every speed.  In this drum at 20 / 40 rpm DAOR is ~15 deg at mu_pp = 0.02, ~28 / 31
    deg at 0.08 and ~33 / 37 deg at 0.2, with a seed-to-seed scatter of ~1 deg.
    Then the re-run from the same folder takes every candidate from candidates.csv.  Slow (2-4 min
    on 2 cores): in CI the loop runs on the stand-in drum above."""
    base = Scenario().with_values({"powder.youngs_modulus_pa": 1e6})
    hidden = drum_powder(base.with_values({"powder.mu_pp": HIDDEN_MU_PP}), 1e-3)
    rows = [(r.rpm, r.daor_deg, r.daor_std_deg) for r in run_drum(hidden, SPEEDS, TINY, TINY_PROTO, seed=11)]
    _closes_the_loop(tmp_path, cluster, base, rows)


def _closes_the_loop(tmp_path, cluster, base, rows):
    meas_path = tmp_path / "measured.csv"
    with open(meas_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["rpm", "daor_deg", "daor_std_deg"])
        for r in rows:
            w.writerow(list(r))
    meas = read_measured(meas_path)
    out = tmp_path / "fit"
    kw = dict(base_scenario=base, radius_m=1e-3, cell=TINY, protocol=TINY_PROTO, bounds={"mu_pp": (0.02, 0.3)},
              n_initial=4, rounds=1, batch=2, seed=1, client=cluster, measured_images=TINY_PROTO.n_snapshots,
              replicates=2)
    res = calibrate(meas, ["mu_pp"], out, **kw)
    fit, sig = res.best["mu_pp"], res.sigma["mu_pp"]
    assert abs(fit - HIDDEN_MU_PP) <= 0.04, (res, rows)
    assert 0 < sig < 0.1
    assert np.all(np.abs(res.residual_deg) < 3.0), res
    # files: the log has every candidate, the powder file is a scenario robomould run accepts
    log = list(csv.DictReader(open(out / "candidates.csv")))
    confirms = sum(r["kind"] == "confirm" for r in log)
    assert len(log) == res.n_evaluations == 4 + 1 + 2 + confirms and 1 <= confirms <= CONFIRM_ROUNDS
    assert {r["kind"] for r in log} == {"design", "replicate", "round1", "confirm"}
    info = json.loads((out / "calibration.json").read_text())
    assert info["best"]["mu_pp"] == pytest.approx(fit) and len(info["residual_deg"]) == 2
    import tomllib
    toml = (out / "powder.toml").read_text()
    pw = tomllib.loads(toml)["powder"]
    assert "particle_radius_m" not in pw and "mu_pw" not in pw and set(tomllib.loads(toml)) == {"powder"}
    sc = Scenario.load(out / "powder.toml")
    assert sc.powder.mu_pp == pytest.approx(fit) and sc.powder.youngs_modulus_pa == 1e6
    assert sc.powder.particle_radius_m == Scenario().powder.particle_radius_m  # untouched by the fit
    # overlay on another scenario, as a user would
    merged = Scenario().with_values({"powder.mu_pw": 0.45, "motion.rocking_angle_deg": 70}).with_values(
        {f"powder.{k}": v for k, v in pw.items()})
    assert merged.powder.mu_pp == pytest.approx(fit) and merged.powder.mu_pw == 0.45
    assert (out / "calibration.png").stat().st_size > 0
    # resume: nothing is simulated again
    said = []
    res2 = calibrate(meas, ["mu_pp"], out, progress=said.append, **kw)
    assert res2.best == res.best and res2.n_evaluations == res.n_evaluations
    assert said and all("from candidates.csv" in s or "the optimum moved" in s for s in said)
    return confirms


@pytest.mark.slow
def test_calibration_closes_the_loop_two_parameters(tmp_path):
    """mu_pp and rolling friction at three speeds in the same small drum (LocalCluster, ~3 min on
    2 idle cores), hidden (0.1, 0.1).  DAOR at 8/20/40 rpm hardly separates the two (both raise it
    at every speed; the first run found a correlation of -0.98 and fitted (0.064, 0.19) with
    sigma (0.08, 0.23)), so the test asks what the fit can promise: the fitted powder reproduces the
    table (residual < 2 deg at every speed) and the hidden values lie inside the fit's own 95 %
    uncertainty ellipse (Mahalanobis d^2 < 5.99 for 2 dof), and the two are reported correlated."""
    base = Scenario().with_values({"powder.youngs_modulus_pa": 1e6})
    hidden = drum_powder(base.with_values({"powder.mu_pp": 0.1, "powder.rolling_model": "epsd2",
                                           "powder.rolling_friction": 0.1}), 1e-3)
    proto = DrumProtocol(n_snapshots=10, snapshot_interval_s=0.06, probe_interval_s=0.04, window=5,
                         daor_tol_deg=1.0, ke_rtol=0.1, max_spinup_s=2.0, pixel_m=0.25e-3)
    rows = run_drum(hidden, [8.0, 20.0, 40.0], TINY, proto, seed=11)
    p = tmp_path / "m.csv"
    p.write_text("rpm,daor_deg,daor_std_deg\n" + "".join(f"{r.rpm},{r.daor_deg},{r.daor_std_deg}\n" for r in rows))
    res = calibrate(read_measured(p), ["mu_pp", "rolling_friction"], tmp_path / "fit", base_scenario=base,
                    cell=TINY, protocol=proto, bounds={"mu_pp": (0.02, 0.4), "rolling_friction": (0.0, 0.3)},
                    rounds=3, seed=1, n_workers=2, measured_images=10)
    assert np.all(np.abs(res.residual_deg) < 2.0), res
    d = np.array([res.best["mu_pp"] - 0.1, res.best["rolling_friction"] - 0.1])
    C = np.array(res.covariance)
    assert np.all(np.isfinite(C)) and float(d @ np.linalg.solve(C, d)) < 5.99, res
    assert res.correlation[0][1] < -0.5, res
