"""The drum kind of the detective: DAOR tables made by the drum simulator with a concealed effect
(rolling resistance, cohesion at random values, on another seed than the nominal runs) are named
and the value recovered; a null table (the nominal powder, another seed) gives no finding; bad
tables are one-line errors; the Bond-number rule is checked against the engine's own contact laws.

A reduced cell (30 mm x 6 mm, ~290 spheres) and two speeds; every simulation goes through one
content-addressed cache shared by the module (the nominal runs and the candidates' design runs are
made once and re-used by every table).  The diagnoses on the DEM take minutes each and are marked
slow; CI runs the same diagnoses on an analytic stand-in drum (_standin_one_speed) and the null
table on the DEM."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from robomould.dem.drum import DrumCell, DrumProtocol
from robomould.master.detective.drum import diagnose_drum
from robomould.master.detective.drum_candidates import DRUM_CANDIDATES, bond_number, cohesion_for_radius
from robomould.master.detective.show import validate
from robomould.master.studies.drumcache import DrumRuns
from robomould.scenario.schema import Scenario

CELL = DrumCell(diameter_m=0.030, width_m=0.006, mu_wall=0.5, fill_level=0.5, segments=40)
PROTO = DrumProtocol(n_snapshots=10, snapshot_interval_s=0.06, probe_interval_s=0.04, window=5, daor_tol_deg=1.0,
                     ke_rtol=0.1, max_spinup_s=1.2, pixel_m=0.25e-3)
SPEEDS = [12.0, 30.0]
SC = Scenario().with_values({"powder.youngs_modulus_pa": 1e6})
KW = dict(cell=CELL, protocol=PROTO, radius_m=1e-3, replicates=4, design=4, seed=1)
RNG = np.random.default_rng(14)
TRUTH = {"rolling_resistance": float(RNG.uniform(0.08, 0.2)),
         "cohesion": float(RNG.uniform(0.6, 0.9)) * DRUM_CANDIDATES["cohesion"].bounds(SC, 1e-3)[1]}


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    from distributed import Client, LocalCluster
    root = tmp_path_factory.mktemp("drum")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      env={"NUMBA_NUM_THREADS": "1"}) as c, Client(c) as client:
        yield root, client


def _table(lab, name, values, seed=101):
    """A 'measured' table: the drum simulator at ``values`` on a seed the diagnosis never uses."""
    root, client = lab
    gen = DrumRuns(root / "cache", SC.to_toml(), 1e-3, CELL, PROTO, runner_kw=dict(client=client))
    rows = gen.get([(values, r, seed) for r in SPEEDS])
    p = root / f"{name}.csv"
    p.write_text("rpm,daor_deg,daor_std_deg\n" + "".join(f"{r:g},{x['daor_deg']!r},{x['daor_std_deg']!r}\n"
                                                        for r, x in zip(SPEEDS, rows)))
    return p


def _diagnose(lab, table, name):
    root, client = lab
    return diagnose_drum(table, SC, out=root / name, cache=root / "cache", client=client, **KW)


@pytest.mark.slow
@pytest.mark.parametrize("effect", ["rolling_resistance", "cohesion"])
def test_concealed_effect_named_and_fitted(effect, lab):
    """Named first, or in a pair the table cannot separate (cohesion at Bond number ~2.5 raises DAOR by
    about the same ~5 deg at 12 and 30 rpm as rolling resistance does: docs/detective.md, Limits).
    Slow (3-6 min each on 2 cores): in CI the same diagnosis runs on the stand-in drum
    (test_concealed_effect_named_and_fitted_on_a_standin_drum); the DEM drum's response to each
    effect is checked by tests/test_drum.py, and this route on the DEM by the scorecard in
    docs/detective.md."""
    _check_concealed(lab, effect)


def _check_concealed(lab, effect):
    c = DRUM_CANDIDATES[effect]
    v = _diagnose(lab, _table(lab, effect, {c.param: TRUTH[effect]}), effect)
    d = v.data
    validate(d)
    assert d["mismatch"], d["located"]
    names = [v.top] + [x for g in d["indistinguishable"] for x in g]
    assert v.top == effect or (effect in names and len(d["indistinguishable"][0]) <= 2), d["candidates_tried"]
    f = next(f for f in d["findings"] if f["effect"] == effect) if v.top == effect else None
    if f is not None:
        lo, hi = f["ci95"][c.key]
        assert lo <= TRUTH[effect] <= hi, (f, TRUTH[effect])
        assert f["holdout_rms_after"] < 0.8 * f["holdout_rms_before"]
        assert len(f["confirmed_deg"]) == len(SPEEDS)
    # sequential design: the named candidate was run at its fitted value and refitted with that run
    tried = next(t for t in d["candidates_tried"] if t["effects"] == [v.top])
    assert 1 <= len(tried["refined_at"]) <= 2, tried
    assert tried["design_points"] == KW["design"] + KW["replicates"] + len(tried["refined_at"])
    root = lab[0]
    improved = Scenario.load(root / effect / "improved.toml")
    assert (root / effect / "daor_vs_rpm.png").stat().st_size > 0
    if v.top == "cohesion":   # carried by the Bond-number rule to the mould's sphere radius
        k = f["parameters"][c.key]
        assert improved.powder.cohesion_energy_density == pytest.approx(
            cohesion_for_radius(k, 1e-3, SC.powder.particle_radius_m), rel=1e-6)
    assert improved.powder.mu_pw == SC.powder.mu_pw    # the cell's wall friction never enters the mould


def test_null_table_gives_no_finding_and_reuses_the_cache(lab):
    table = _table(lab, "null", {}, seed=202)
    first = _diagnose(lab, table, "null")
    for v in (first, _diagnose(lab, table, "null-again")):   # the second diagnosis runs nothing: all cached
        d = v.data
        validate(d)
        assert not d["mismatch"] and d["findings"] == [], d["located"]
    assert d["cost"]["simulations_run"] == 0 and d["cost"]["simulations_from_cache"] == 4 * len(SPEEDS)
    assert not (lab[0] / "null" / "improved.toml").exists()


# the table's cell of the screening test: larger than CELL, at speeds of the same Froude numbers as
# SPEEDS there (so the screen re-uses the module's nominal and design runs in CELL)
BIG = DrumCell(diameter_m=0.034, width_m=0.006, mu_wall=0.5, fill_level=0.5, segments=44)
BIG_SPEEDS = [11.272, 28.1801]


def test_screening_speeds_keep_the_froude_number():
    from robomould.master.detective.drum import screen_speeds
    rpm = screen_speeds(BIG_SPEEDS, BIG, CELL)
    assert rpm == [12.0, 30.0]
    for a, b in zip(BIG_SPEEDS, rpm):      # Fr = omega^2 R / g
        assert (2 * math.pi * a / 60) ** 2 * BIG.diameter_m / 2 == pytest.approx(
            (2 * math.pi * b / 60) ** 2 * CELL.diameter_m / 2, rel=1e-5)


def test_the_final_cells_design_brackets_the_screens_fit_inside_the_bounds():
    from robomould.master.detective.drum import Fit, _around
    for v, centre in ((0.12, 0.12), (0.0, 0.06), (0.3, 0.24)):   # rolling_friction bounds (0, 0.3)
        f = Fit(("rolling_resistance",), ["rolling_friction"], {"rolling_friction": (0.0, 0.3)},
                {"rolling_friction": v}, {}, 0, 0, 0, 0, np.zeros((1, 1)), 0)
        vals = [p["rolling_friction"] for p in _around(f, 0.2)]
        assert vals == pytest.approx([centre - 0.06, centre, centre + 0.06])
        assert 0.0 <= vals[0] and vals[-1] <= 0.3


K_TOP = DRUM_CANDIDATES["cohesion"].bounds(SC, 1e-3)[1]


def _standin_one_speed(values, powder_toml_text, radius_m, cell, protocol, rpm, seed):
    """A stand-in for drumcache.run_one_speed (same arguments and result), analytic: DAOR rises
    linearly with rolling resistance, saturates with sliding friction (12 deg (1 - exp(-mu/0.2)):
    near its ceiling at the nominal 0.8, so friction cannot lift the angle), rises with cohesion
    most at low speed (8 deg k / k_top x 12 rpm / rpm), grows with the Froude number and with the
    side walls (width / diameter), and scatters by 0.3 deg from run to run."""
    import tomllib
    pw = tomllib.loads(powder_toml_text).get("powder", {})
    mu = float(values.get("mu_pp", pw.get("mu_pp", 0.8)))
    mu_r = float(values.get("rolling_friction", pw.get("rolling_friction", 0.0)))
    k = float(values.get("cohesion_energy_density", pw.get("cohesion_energy_density", 0.0)))
    fr = (2 * math.pi * rpm / 60) ** 2 * cell["diameter_m"] / 2 / 9.81
    z = np.random.default_rng([int(seed), int(round(mu * 1e6)), int(round(mu_r * 1e6)), int(round(k)),
                               int(round(rpm * 1e4)), int(round(cell["diameter_m"] * 1e6))]).standard_normal()
    daor = (15.0 + 12.0 * (1 - math.exp(-mu / 0.2)) + 60.0 * mu_r + 8.0 * k / K_TOP * 12.0 / rpm
            + 25.0 * math.sqrt(fr) + 30.0 * cell["width_m"] / cell["diameter_m"] + 0.3 * z)
    return {"daor_deg": daor, "daor_std_deg": 1.0, "images": int(protocol["n_snapshots"]), "cohesive_index": 1.0,
            "steady": True}


@pytest.fixture
def standin_lab(tmp_path, monkeypatch):
    """The drum cache's runs made by the analytic stand-in, on an in-process (threaded) cluster."""
    from distributed import Client, LocalCluster

    from robomould.master.studies import drumcache
    monkeypatch.setattr(drumcache, "run_one_speed", _standin_one_speed)
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as c, \
            Client(c) as client:
        yield tmp_path, client


@pytest.mark.parametrize("effect", ["rolling_resistance", "cohesion"])
def test_concealed_effect_named_and_fitted_on_a_standin_drum(effect, standin_lab):
    """The diagnosis of the DEM test above (named, CI covering the truth, hold-out improved, the
    sequential design, improved.toml) in seconds, on a drum whose response is known."""
    _check_concealed(standin_lab, effect)


def test_the_screening_route_on_a_standin_drum(standin_lab):
    """The screening route (the next test's, on the DEM) in seconds: the same assertions on a drum
    whose response is known (_standin_one_speed)."""
    _check_screening_route(standin_lab)


@pytest.mark.slow
def test_a_screening_cell_names_the_effect_and_the_table_cell_fits_it(lab):
    """A table made in the larger cell with rolling resistance: every candidate is screened in the
    smaller cell on the table's departures from the larger cell's nominal; only the kept ones are
    run in the larger cell, around the screen's fit, and fitted there; the fit brings the larger
    cell's re-simulated DAOR towards the table.  (Cohesion is left out to keep it CI-sized: the
    route, not the rolling/cohesion ambiguity, is under test.)  Slow (2-6 min on 2 cores): in CI
    the route runs on the stand-in drum above."""
    _check_screening_route(lab)


def _check_screening_route(lab):
    root, client = lab
    c = DRUM_CANDIDATES["rolling_resistance"]
    truth = TRUTH["rolling_resistance"]
    gen = DrumRuns(root / "cache", SC.to_toml(), 1e-3, BIG, PROTO, runner_kw=dict(client=client))
    rows = gen.get([({c.param: truth}, r, 101) for r in BIG_SPEEDS])
    table = root / "big.csv"
    table.write_text("rpm,daor_deg,daor_std_deg\n" + "".join(f"{r:g},{x['daor_deg']!r},{x['daor_std_deg']!r}\n"
                                                             for r, x in zip(BIG_SPEEDS, rows)))
    names = ["rolling_resistance", "sliding_friction"]
    v = diagnose_drum(table, SC, out=root / "screened", cache=root / "cache", client=client, screen_cell=CELL,
                      candidates=names, **dict(KW, cell=BIG))
    d = v.data
    validate(d)
    scr = d["screening"]
    assert d["mismatch"] and scr["rpm"] == SPEEDS and scr["cell"]["diameter_m"] == CELL.diameter_m
    assert [t["effects"][0] for t in scr["candidates_tried"]] == names
    assert scr["kept"] == ["rolling_resistance"], scr["candidates_tried"]   # friction cannot lift spheres
    # the screen saw the table's departures from this cell's nominal, carried onto its own nominal
    np.testing.assert_allclose(np.subtract(scr["table_daor_deg"], scr["nominal_daor_deg"]),
                               np.subtract(d["table"]["daor_deg"], d["nominal"]["daor_deg"]), rtol=0, atol=1e-9)
    # the table's cell fitted only the kept candidate: 3 values around the screen's fit, the
    # nominal replicates and one refinement run at its own fit
    (t,) = d["candidates_tried"]
    assert t["effects"] == ["rolling_resistance"] and len(t["refined_at"]) == 1
    assert t["design_points"] == 3 + KW["replicates"] + 1
    assert v.top == "rolling_resistance", t
    f = d["findings"][0]
    assert f["holdout_rms_after"] < 0.8 * f["holdout_rms_before"]
    nominal_rms = np.sqrt(np.mean(np.subtract(d["nominal"]["daor_deg"], d["table"]["daor_deg"]) ** 2))
    assert np.sqrt(np.mean(np.square(f["confirmed_residual_deg"]))) < 0.6 * nominal_rms, (f, nominal_rms)
    cost = d["cost"]
    assert cost["simulations"] == cost["screening"]["simulations"] + cost["final_cell"]["simulations"]
    # the scatter at the fit: the nominal's seeds run at the fitted value, which the CI rests on
    K, at = KW["replicates"], f["scatter_at_fit"]
    assert at["seeds"] == K and at["value"] == {c.param: pytest.approx(f["ranking_fit"][c.key], rel=1e-5)}
    assert f["confirmed_seeds"] == [K] * len(BIG_SPEEDS)
    # the table's cell ran the nominal, 3 design values, 1 refinement value and the K seeds at the
    # fit (one fewer where the fit is the refinement value) -- nothing else (its look-ups: the
    # design again in the refinement and in the refit after the replicates)
    S = len(BIG_SPEEDS)
    new_at_fit = K - (at["value"] in t["refined_at"])
    assert cost["final_cell"]["simulations_run"] == S * (K + 3 + 1 + new_at_fit)
    assert cost["final_cell"]["simulations"] == S * (K + 3 + (3 + 1) + K + (3 + 1))
    assert cost["final_cell"]["worker_cpu_s"] > 0
    assert "Screened first in a 30 mm x 6 mm cell" in (root / "screened" / "report.md").read_text()


def test_bond_number_rule_follows_the_engine_contact_laws():
    """Bo = F_coh / W at the overlap where the engine's Hertz force equals one sphere's weight,
    with the engine's own sjkr area: equal to bond_number(); the carried cohesion keeps it."""
    from scipy.optimize import brentq

    from robomould.dem.contact import sjkr_area_pp
    from robomould.dem.params import DemParams
    for R in (1e-3, 1e-2):
        p = DemParams.from_material(radius=R, youngs_modulus=1e6, poisson_ratio=0.3, density=916.0)
        e_star = p.pp_moduli()[0]
        W = 4.0 / 3.0 * math.pi * R ** 3 * p.density * 9.81
        delta = brentq(lambda dl: 4.0 / 3.0 * e_star * math.sqrt(R / 2) * dl ** 1.5 - W, 1e-15, R)
        k = 3e3
        bo = k * sjkr_area_pp(2 * R - delta, R, R) / W
        # bond_number takes A = pi R delta: the engine's exact circle differs by a factor 1 - delta/(4R)
        assert bond_number(k, R, 1e6, 0.3, 916.0) == pytest.approx(bo, rel=0.5 * delta / R)
        assert abs(bond_number(k, R, 1e6, 0.3, 916.0) / bo - 1) > 0.1 * delta / R   # the neglected term, no more
    k1 = 5e3
    assert bond_number(cohesion_for_radius(k1, 1e-3, 1e-2), 1e-2, 1e6, 0.3, 916.0) == pytest.approx(
        bond_number(k1, 1e-3, 1e6, 0.3, 916.0), rel=1e-12)


@pytest.mark.parametrize("text, message", [
    ("rpm,daor_deg\n10,35\n", "one speed"),
    ("rpm,daor_deg\n10,35\n10,36\n", "given more than once"),
    ("rpm,daor_deg\n10,0\n30,36\n", "daor_deg = 0: allowed (0, 90)"),
    ("rpm,daor_deg\n10,35\n30,90\n", "daor_deg = 90: allowed (0, 90)"),
    ("rpm,daor_deg,flowability\n10,35,1\n30,36,2\n", "unknown column(s) 'flowability'"),
    ("rpm,daor_deg,daor_std_deg\n10,35,1.2\n30,36,0\n", "daor_std_deg = 0: allowed > 0"),
])
def test_bad_tables_are_one_line_errors(text, message, tmp_path):
    p = tmp_path / "t.csv"
    p.write_text(text)
    _one_line(tmp_path, [str(p)], message)


def _one_line(tmp_path, args, message):
    r = subprocess.run([sys.executable, "-m", "robomould.master.cli.main", "diagnose", "drum", *args, "--out",
                        str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert message in r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("args, message", [
    (["--refine", "-1"], "--refine = -1: allowed 0..10 rounds"),
    (["--refine", "11"], "--refine = 11: allowed 0..10 rounds"),
    (["--interval-deg", "0"], "--interval-deg = 0.0: allowed (0, 360]"),
    (["--screen-cell", "90,6"], "--screen-cell = '90,6': diameter allowed (0, 82) mm"),
    (["--screen-cell", "30"], "--screen-cell = '30': give DIAMETER_MM,WIDTH_MM"),
    (["--screen-cell", "30,25"], "width (0, 20] mm"),
])
def test_bad_diagnosis_options_are_one_line_errors(args, message, tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("rpm,daor_deg\n10,35\n30,36\n")
    _one_line(tmp_path, [str(p), *args], message)


def _fit(effect, chi2, p):
    from robomould.master.detective.drum import Fit
    f = Fit((effect,), [effect], {}, {}, {}, 50.0, chi2, 3.0, 1.0, np.zeros((1, 3)), 6, aic=chi2 + 2, accepted=True)
    f.extra["chi2_residual_p"] = p
    return f


def test_a_candidate_the_table_cannot_reject_is_named_beside_the_best():
    """Within Delta AIC 2 always; up to 6 only while the other's own residual is within noise; a
    candidate the residual rejects, or one 6 units behind, is not a partner."""
    from robomould.master.detective.drum import PLAUSIBLE, choose
    best = _fit("rolling_resistance", 1.0, 0.8)
    near = _fit("cohesion", 2.9, 0.01)                  # 1.9 behind: indistinguishable even if rejected
    plausible = _fit("cohesion", 1.0 + PLAUSIBLE - 0.1, 0.2)
    rejected = _fit("cohesion", 4.0, 0.03)
    far = _fit("cohesion", 1.0 + PLAUSIBLE + 0.1, 0.5)
    assert choose([best, near])[1] == [["rolling_resistance", "cohesion"]]
    assert choose([plausible, best])[1] == [["rolling_resistance", "cohesion"]]
    for other in (rejected, far):
        top, groups = choose([other, best])
        assert top is best and groups == []


def test_among_indistinguishable_fits_one_inside_its_range_ranks_above_one_at_a_bound():
    """Cohesion fitted at the top of its range, 1.3 chi2 units ahead of rolling resistance inside its
    range (the 82 mm case): rolling resistance is named first, cohesion beside it; with both inside,
    or the bound fit clearly ahead, the chi2 order stands."""
    from robomould.master.detective.drum import at_bound, choose
    coh = _fit("cohesion", 8.2, 0.3)
    coh.best, coh.bounds = {"coh": 3.0}, {"coh": (0.0, 3.0)}
    rol = _fit("rolling_resistance", 9.5, 0.3)
    rol.best, rol.bounds = {"mu_r": 0.125}, {"mu_r": (0.0, 0.3)}
    assert at_bound(coh) and not at_bound(rol)
    top, groups = choose([coh, rol])
    assert top is rol and groups == [["rolling_resistance", "cohesion"]]
    coh.best = {"coh": 2.9}
    assert choose([coh, rol]) == (coh, [["cohesion", "rolling_resistance"]])
    coh.best, coh.chi2_after, coh.aic = {"coh": 3.0}, 1.0, 3.0      # 8.5 ahead: not a partner
    assert choose([coh, rol]) == (coh, [])


def test_the_ci_uses_students_t_at_the_nominal_seeds_degrees_of_freedom():
    """tau^2 is estimated from S (K - 1) degrees of freedom: the 95 % half-width is t_0.975(dof) sigma,
    wider than 1.96 sigma for few seeds and tending to it for many."""
    from scipy.stats import t as student

    from robomould.master.detective.drum import Fit, _finding
    c = DRUM_CANDIDATES["rolling_resistance"]
    halves = []
    for dof in (4, 9, 1000):
        f = Fit(("rolling_resistance",), [c.param], {c.param: (0.0, 0.3)}, {c.param: 0.1}, {c.param: 0.004},
                30.0, 3.0, 2.0, 0.8, np.zeros((1, 2)), 8, aic=5.0, accepted=True)
        f.extra["dof"] = dof
        lo, hi = _finding(f, "rolling_resistance", None, SC, 1e-3, None)["ci95"][c.key]
        halves.append((hi - lo) / 2)
        assert (hi - lo) / 2 == pytest.approx(student.ppf(0.975, dof) * 0.004, rel=1e-12)
    assert halves[0] > halves[1] > halves[2] > 1.96 * 0.004 * 0.999


# ------------------------------------------------ the scatter at the fit, on an analytic "drum"
def _analytic_run(mu_r: float, rpm: float, seed: int) -> dict:
    """A stand-in drum whose run-to-run scatter grows with rolling resistance (0.5 deg without it, 2.5
    deg at mu_r 0.2), as a slumping bed's does: DAOR = 30 + 40 mu_r + 0.1 rpm + sd(mu_r) z, z ~ N(0, 1)
    drawn from (seed, mu_r, rpm), 15 images of spread 1.5 deg."""
    z = np.random.default_rng([int(seed), int(round(mu_r * 1e6)), int(round(rpm * 1e3))]).standard_normal()
    return {"daor_deg": 30.0 + 40.0 * mu_r + 0.1 * rpm + (0.5 + 10.0 * mu_r) * z, "daor_std_deg": 1.5,
            "images": 15}


def test_the_ci_rests_on_the_scatter_at_the_fit_and_covers_the_truth():
    """Tables drawn at mu_r in 0.1..0.2 (one realisation each, scatter 1.5-2.5 deg) against a nominal
    powder whose seeds scatter by 0.5 deg: the CI from the nominal's scatter is far too narrow (it
    covers the truth in about a third of the tables), the CI after the replicates at the fit in about
    90 %, and the verdict says how large the scatter there is."""
    from robomould.master.detective.drum import (_at_fit, _finding, _nominal, _table, _variance, detect,
                                                 fit_effects)
    from robomould.master.studies.calibrate import Measured
    c = DRUM_CANDIDATES["rolling_resistance"]
    rpm, K = [6.6, 24.8, 57.9], 4

    def runs_for(points, seeds=None):
        seeds = seeds or [1] * len(points)
        return [[_analytic_run(p.get(c.param, 0.0), r, sd) for r in rpm] for p, sd in zip(points, seeds)]
    nruns = runs_for([{}] * K, [1 + k for k in range(K)])
    rng = np.random.default_rng(5)
    covered = {"nominal": 0, "at_fit": 0}
    n = 24
    for i in range(n):
        truth = float(rng.uniform(0.1, 0.2))
        rows = [_analytic_run(truth, r, 1000 + i) for r in rpm]
        table = _table(Measured(np.array(rpm), np.array([x["daor_deg"] for x in rows])), 15)
        nom = _nominal(table, nruns)
        assert detect(table, nom, _variance(table, nom, 0.25, K))[0]
        fit = fit_effects(("rolling_resistance",), table, nom, runs_for, SC, 1e-3, 4, 1, 0.25, K)
        refit, reps, scatter = _at_fit(fit, table, nom, runs_for, SC, 1e-3, 4, 1, 0.25, K, lambda m: None)
        assert len(reps) == K and scatter["seeds"] == K and scatter["dof"] == len(rpm) * (K - 1)
        assert scatter["run_to_run_std"]["mean_daor"] > scatter["nominal_run_to_run_std"]["mean_daor"]
        for name, f in (("nominal", _finding(fit, "rolling_resistance", table, SC, 1e-3, None)),
                        ("at_fit", _finding(fit, "rolling_resistance", table, SC, 1e-3, reps, refit, scatter))):
            lo, hi = f["ci95"][c.key]
            covered[name] += lo <= truth <= hi
    # about 90 % (36 of 40 tables when this test was written; 14 of 40 on the nominal's scatter), not
    # quite 95 %: a table low by chance is fitted where the flow scatters less than at the truth
    assert covered["at_fit"] >= 19, covered        # at 90 % coverage, 24 tables give >= 19 in 96 % of samples
    assert covered["nominal"] <= covered["at_fit"] - 6, covered


def test_on_a_plateau_of_the_response_the_ci_spans_the_plateau():
    """DAOR that stops rising above mu_r 0.13 (as the 30 mm cell's does: 48-50 deg at 6.6 rpm from
    0.13 to 0.24): a table drawn at 0.2 fits anywhere on the plateau, so its CI must reach across it
    and the value is not identifiable -- however the surrogate wiggles between single seeded runs."""
    from robomould.master.detective.drum import _at_fit, _finding, _nominal, _table, fit_effects
    from robomould.master.studies.calibrate import Measured
    c = DRUM_CANDIDATES["rolling_resistance"]
    rpm, K = [6.6, 24.8, 57.9], 4

    def run(mu_r, r, seed):
        z = np.random.default_rng([int(seed), int(round(mu_r * 1e6)), int(round(r * 1e3))]).standard_normal()
        return {"daor_deg": 30.0 + 40.0 * min(mu_r, 0.13) + 0.1 * r + 1.0 * z, "daor_std_deg": 1.5, "images": 15}

    def runs_for(points, seeds=None):
        seeds = seeds or [1] * len(points)
        return [[run(p.get(c.param, 0.0), r, sd) for r in rpm] for p, sd in zip(points, seeds)]
    nruns = runs_for([{}] * K, [1 + k for k in range(K)])
    for i in range(4):
        rows = [run(0.2, r, 700 + i) for r in rpm]
        table = _table(Measured(np.array(rpm), np.array([x["daor_deg"] for x in rows])), 15)
        nom = _nominal(table, nruns)
        fit = fit_effects(("rolling_resistance",), table, nom, runs_for, SC, 1e-3, 4, 1, 0.25, K,
                          extra_points=[{c.param: 0.2}, {c.param: 0.25}, {c.param: 0.16}])
        refit, reps, scatter = _at_fit(fit, table, nom, runs_for, SC, 1e-3, 4, 1, 0.25, K, lambda m: None)
        f = _finding(fit, "rolling_resistance", table, SC, 1e-3, reps, refit, scatter)
        lo, hi = f["ci95"][c.key]
        assert lo <= 0.15 and hi >= 0.25 and not f["identifiable"][c.key], (i, f["parameters"], lo, hi)
