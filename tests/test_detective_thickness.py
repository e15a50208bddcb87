"""robomould diagnose thickness: concealed effects in scans of a tiny run are named and fitted.

One tiny co-simulation (10 spheres of 30 mm, a 0.3 m liner of 16 segments, one full turn of the mould
in 2.4 s, three axial heater zones under power control) is the nominal run.  Scans are made from its
contact fractions by the project's thermal model (scenario/thermal.run_cycle, master/job/thermal's
kernel map: not the diagnosis's own sampler) with a concealed change, at scattered points off the
run's grid, with scan noise (proportional and additive) and a registration error of the mark (a few
degrees); the diagnosis must name the change and bracket its value.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from robomould.scenario.schema import Scenario

sys.path.insert(0, str(Path(__file__).resolve().parent))

from thickness_gen import TINY, finished_copy, make_scan  # noqa: E402


@pytest.fixture(scope="module")
def nominal(tmp_path_factory):
    from robomould.master.job.run import run_scenario
    base = tmp_path_factory.mktemp("thickness_nominal")
    run_scenario(Scenario.load(overrides=TINY), base / "run", progress=False, fmu_dir=base / "fmus")
    return base / "run"


def _named(d, effect):
    """Named right: the top finding, or (by the issue's rule) in an indistinguishable group with it."""
    if not d["findings"]:
        return False
    return d["findings"][0]["effect"] == effect or any(effect in g for g in d["indistinguishable"])


def _check_value(d, effect, label, truth):
    f = next(x for x in d["candidates_tried"] if x["effect"] == effect)
    assert f["parameter"] == label
    lo, hi = f["ci95"]
    assert lo <= truth <= hi, (f["value"], f["ci95"], truth)
    assert f["holdout_rms_after"] < f["holdout_rms_before"]
    return f


def test_hotter_zone_is_named_with_its_power_and_written_to_improved_toml(nominal, tmp_path, capsys):
    from robomould.master.cli.main import main
    from robomould.master.detective.show import validate
    scan = make_scan(nominal, tmp_path / "scan.csv", {"thermal.zone2_power_W": [520.0]}, seed=1)
    rc = main(["diagnose", "thickness", str(scan), "--run", str(nominal), "--out", str(tmp_path / "d"),
               "--max-resims", "0", "--no-figures"])
    out = capsys.readouterr().out
    assert rc == 0 and "mismatch" in out and "cost:" in out and "thermal cycles" in out
    assert "no --replicate run: the DEM's run-to-run scatter is unknown" in out
    d = json.loads((tmp_path / "d" / "verdict.json").read_text())
    validate(d)
    assert d["kind"] == "thickness" and d["mismatch"]
    assert d["findings"][0]["effect"] == "heater_zone" and d["findings"][0]["where"]["zone"] == "thermal.zone2"
    _check_value(d, "heater_zone", "zone2.power_factor", 1.3)
    # the registration nuisance found the mark's 3 deg
    assert abs(d["located"]["registration"]["fitted_delta_deg"] - 3.0) < 1.5
    improved = Scenario.load(tmp_path / "d" / "improved.toml")
    fac = d["findings"][0]["parameters"]["zone2.power_factor"]
    assert improved.thermal.zone2_power_W == pytest.approx([400.0 * fac])
    assert improved.thermal.zone1_power_W == [400.0]


def test_cooler_zone_and_wrong_tack_temperature_are_named(nominal, tmp_path):
    from robomould.master.detective.thickness import diagnose_thickness
    cases = [({"thermal.zone1_power_W": [300.0]}, "heater_zone", "zone1.power_factor", 0.75),
             ({"thermal.tack_degC": 95.0}, "tack_temperature", "thermal.tack_degC", 95.0)]
    for k, (over, effect, label, truth) in enumerate(cases):
        scan = make_scan(nominal, tmp_path / f"scan{k}.csv", over, seed=10 + k, offset_deg=-4.0)
        d = diagnose_thickness(scan, nominal, max_resims=0, figures=False).data
        assert d["mismatch"] and _named(d, effect), (effect, d["findings"], d["indistinguishable"])
        _check_value(d, effect, label, truth)


def test_thinner_wall_over_a_band_is_named(nominal, tmp_path):
    from robomould.master.detective.thickness import diagnose_thickness
    over = {"thermal.wall_region_axial_m": [0.05, 1.0], "thermal.wall_region_thickness_m": 0.002}
    scan = make_scan(nominal, tmp_path / "scan.csv", over, seed=21, offset_deg=2.0)
    v = diagnose_thickness(scan, nominal, out=tmp_path / "d", max_resims=0, figures=False,
                           candidates=["mould_wall", "tack_temperature"])
    d = v.data
    assert d["mismatch"] and _named(d, "mould_wall")
    f = _check_value(d, "mould_wall", "thermal.wall_region_thickness_m", 0.002)
    assert f["variant"] == "region zone3"      # the panel of zone 3: [0.05, 1] m
    improved = Scenario.load(tmp_path / "d" / "improved.toml")
    assert improved.thermal.wall_region_axial_m == [0.05, 1.0]
    assert improved.thermal.wall_region_thickness_m == pytest.approx(f["value"])


def test_null_scans_give_no_finding(nominal, tmp_path):
    """The nominal physics, other noise and another mark offset: no mismatch in >= 9 of 10."""
    from robomould.master.detective.thickness import diagnose_thickness
    flagged = []
    for seed in range(10):
        scan = make_scan(nominal, tmp_path / f"null{seed}.csv", None, seed=100 + seed,
                         offset_deg=float(np.random.default_rng(seed).uniform(-6, 6)))
        d = diagnose_thickness(scan, nominal, max_resims=0, figures=False, candidates=[]).data
        flagged.append(d["mismatch"])
        assert d["located"]["outliers"]["count"] == 0     # Gaussian scan noise: no reading screened out
        if not d["mismatch"]:
            assert d["findings"] == [] and d["unexplained"] is None
    assert sum(flagged) <= 1, flagged


def test_bad_readings_are_screened_out_listed_and_change_nothing_else(nominal, tmp_path):
    """Three gross readings (a gauge that lost coupling reads near zero, one that doubled, a typed 10
    mm too many) in the hotter-zone scan: exactly those three are listed and left out, and the
    diagnosis is that of the clean scan; kept in (--outlier-sigmas 0), they inflate the noise."""
    from robomould.master.detective.thickness import diagnose_thickness
    clean = make_scan(nominal, tmp_path / "clean.csv", {"thermal.zone2_power_W": [520.0]}, seed=1)
    lines = clean.read_text().splitlines()
    bad_rows = {7: lambda x: 0.02 * x, 50: lambda x: 2.0 * x, 120: lambda x: x + 10.0}
    for i, f in bad_rows.items():
        z, a, x = lines[1 + i].split(",")
        lines[1 + i] = f"{z},{a},{f(float(x)):.5f}"
    dirty = tmp_path / "dirty.csv"
    dirty.write_text("\n".join(lines) + "\n")
    kw = dict(max_resims=0, figures=False, candidates=["heater_zone"])
    d0 = diagnose_thickness(clean, nominal, **kw).data
    d1 = diagnose_thickness(dirty, nominal, **kw).data
    o = d1["located"]["outliers"]
    assert o["count"] == 3 and d0["located"]["outliers"]["count"] == 0
    got = sorted((round(q["axial_m"], 5), round(q["angle_deg"], 3)) for q in o["points"])
    want = sorted((float(lines[1 + i].split(",")[0]), float(lines[1 + i].split(",")[1])) for i in bad_rows)
    assert got == want
    assert d1["recording"]["points"] == d0["recording"]["points"] - 3
    assert d1["findings"][0]["effect"] == d0["findings"][0]["effect"] == "heater_zone"
    (k, v1), = d1["findings"][0]["parameters"].items()
    lo, hi = d0["findings"][0]["ci95"][k]
    assert lo <= v1 <= hi
    kept = diagnose_thickness(dirty, nominal, outlier_z=0, **kw).data
    assert kept["located"]["outliers"]["count"] == 0
    assert kept["located"]["noise_sigma"] > 3 * d1["located"]["noise_sigma"]


def test_a_gauge_that_reads_six_percent_thick_is_named_as_the_recording(nominal, tmp_path, capsys):
    """The nominal part, every reading x 1.06 (a gauge set to another sound velocity): the physics
    candidates redistribute a fixed powder mass and cannot raise every wall at once; gauge_scale is
    named, about the recording, its factor bracketed, and no improved scenario is written."""
    from robomould.master.cli.main import main
    from robomould.master.detective.show import validate
    scan = make_scan(nominal, tmp_path / "scan.csv", None, seed=4)
    lines = scan.read_text().splitlines()
    body = [ln.rsplit(",", 1) for ln in lines[1:]]
    scan.write_text(lines[0] + "\n" + "".join(f"{a},{1.06 * float(x):.5f}\n" for a, x in body))
    rc = main(["diagnose", "thickness", str(scan), "--run", str(nominal), "--out", str(tmp_path / "d"),
               "--max-resims", "0", "--no-figures"])
    assert rc == 0, capsys.readouterr()
    d = json.loads((tmp_path / "d" / "verdict.json").read_text())
    validate(d)
    assert d["mismatch"] and d["findings"][0]["effect"] == "gauge_scale", d["candidates_tried"]
    f = d["findings"][0]
    assert f["about"] == "recording" and f["scenario_keys"] == {}
    lo, hi = f["ci95"]["gauge.scale_factor"]
    assert lo <= 1.06 <= hi and hi - lo < 0.1
    assert not (tmp_path / "d" / "improved.toml").exists()


@pytest.fixture(scope="module")
def finished(nominal, tmp_path_factory):
    """The nominal run as a finished part (thickness_gen.finished_copy: a cycle that exhausts the pool)."""
    return finished_copy(nominal, tmp_path_factory.mktemp("thickness_finished") / "run")


def test_a_gauge_error_beside_a_cooler_zone_both_are_named(finished, tmp_path):
    """A finished part with zone 1 at 0.8 of its power, read by a gauge x 1.08: the gauge is named
    first (it moves every reading), and the second stage -- each other exact candidate fitted with the
    first's change in place, then both refitted in turn -- names the zone; both values bracketed, the
    improved scenario carrying the zone's power only."""
    from robomould.master.detective.show import validate
    from robomould.master.detective.thickness import diagnose_thickness
    scan = make_scan(finished, tmp_path / "scan.csv", {"thermal.zone1_power_W": [320.0]}, seed=1, gauge_scale=1.08)
    v = diagnose_thickness(scan, finished, out=tmp_path / "d", max_resims=0, figures=False)
    d = v.data
    validate(d)
    got = {f["effect"]: f for f in d["findings"]}
    assert set(got) == {"heater_zone", "gauge_scale"}, d["findings"]
    assert d["findings"][1]["on_top_of"] == d["findings"][0]["effect"]
    for eff, key, truth in (("heater_zone", "zone1.power_factor", 0.8), ("gauge_scale", "gauge.scale_factor", 1.08)):
        lo, hi = got[eff]["ci95"][key]
        assert lo <= truth <= hi, (eff, got[eff]["parameters"], (lo, hi))
    assert got["heater_zone"]["where"]["zone"] == "thermal.zone1"
    assert d["findings"][1]["holdout_rms_after"] < d["findings"][1]["holdout_rms_before"]
    assert d["unexplained"] is None
    fac = got["heater_zone"]["parameters"]["zone1.power_factor"]
    assert v.improved is not None and v.improved.thermal.zone1_power_W == pytest.approx([400.0 * fac])
    assert v.improved.thermal.zone2_power_W == [400.0]
    # one effect alone stays one finding
    alone = diagnose_thickness(make_scan(finished, tmp_path / "one.csv", {"thermal.zone1_power_W": [320.0]},
                                         seed=2), finished, max_resims=0, figures=False).data
    assert [f["effect"] for f in alone["findings"]] == ["heater_zone"], alone["findings"]


def test_bad_input_is_one_line_errors(nominal, tmp_path, capsys):
    import shutil

    from robomould.master.cli.main import main
    good = make_scan(nominal, tmp_path / "good.csv", None, seed=3)
    lines = good.read_text().splitlines()
    bad = {"outside": "axial_m,angle_deg,thickness_mm\n0.9,10,2.0\n" + "\n".join(lines[2:]) + "\n",
           "missing": "axial_m,angle_deg\n" + "".join(f"{ln.rsplit(',', 1)[0]}\n" for ln in lines[1:]),
           "nan": "\n".join(lines[:3]) + "\n0.01,12.5,nan\n" + "\n".join(lines[3:]) + "\n"}
    expect = {"outside": "outside the mould's cylindrical part", "missing": "lacks column(s) thickness_mm",
              "nan": "thickness_mm"}
    for name, text in bad.items():
        p = tmp_path / f"{name}.csv"
        p.write_text(text)
        rc = main(["diagnose", "thickness", str(p), "--run", str(nominal), "--out", str(tmp_path / name)])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and expect[name] in err, (name, err)
    # a run folder without thickness tables
    empty = tmp_path / "run_without_tables"
    empty.mkdir()
    shutil.copy(nominal / "scenario.toml", empty / "scenario.toml")
    rc = main(["diagnose", "thickness", str(good), "--run", str(empty), "--out", str(tmp_path / "e")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "has no thickness.csv" in err
    rc = main(["diagnose", "thickness", str(good), "--out", str(tmp_path / "f")])
    assert rc == 2 and "needs --run" in capsys.readouterr().err
    rc = main(["diagnose", "thickness", str(good), "--run", str(nominal), "--out", str(tmp_path / "g"),
               "--candidates", "heater_zone,cohesion"])
    assert rc == 2 and "candidate 'cohesion'" in capsys.readouterr().err
    # the options this kind added: a design size out of range, a replicate that is no run
    rc = main(["diagnose", "thickness", str(good), "--run", str(nominal), "--out", str(tmp_path / "h"),
               "--design-dem", "12"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "--design-dem = 12: allowed 3 .. 9" in err, err
    rc = main(["diagnose", "thickness", str(good), "--run", str(nominal), "--out", str(tmp_path / "i"),
               "--replicate", str(nominal), "--replicate", str(empty)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "has no thickness.csv" in err, err
    for z in ("2", "nan"):
        rc = main(["diagnose", "thickness", str(good), "--run", str(nominal), "--out", str(tmp_path / "j"),
                   "--outlier-sigmas", z])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and "--outlier-sigmas" in err and "3 .. 20" in err, err
    assert not any((tmp_path / x).exists() for x in "hij")   # nothing written


def _fake_resim(scale_per_deg):
    """An in-model 're-simulation' whose wall shifts thickness from one end to the other as the rocking
    angle grows (a known family of maps: the fitting and the resumable cache, not the DEM, are tested)."""
    import h5py

    def fn(sc, out, nominal_dir):
        import shutil
        out.mkdir(parents=True, exist_ok=True)
        (out / "scenario.toml").write_text(sc.to_toml())
        shutil.copy(nominal_dir / "results.h5", out / "results.h5")
        with h5py.File(out / "results.h5", "r+") as f:
            th = f["thermal/thickness"][()]
            zc = f["wall_contact/vertices"][()][f["wall_contact/faces"][()]].mean(axis=1)[:, 2]
            d = sc.motion.rocking_angle_deg - 10.0
            f["thermal/thickness"][...] = th * (1.0 + scale_per_deg * d * zc / 0.15)
        fn.calls += 1
    fn.calls = 0
    return fn


def test_in_model_candidate_fitted_on_precomputed_maps_and_resumed(nominal, tmp_path):
    """rocking_angle through the re-simulation path (a 3-value design, 2 new runs, cached): the
    concealed +1.5 deg is named and bracketed; a second diagnosis in the same folder re-simulates
    nothing."""
    import h5py

    from robomould.master.detective.thickness import diagnose_thickness
    from robomould.master.detective.thickness_candidates import Forward
    fake = _fake_resim(0.03)
    resim = lambda sc, out: fake(sc, out, nominal)  # noqa: E731
    # the scan: the fake family at 11.5 deg, sampled by the project's kernel map
    truth = tmp_path / "truth"
    fake(Scenario.load(nominal / "scenario.toml").with_values({"motion.rocking_angle_deg": 11.5}), truth, nominal)
    with h5py.File(truth / "results.h5", "r") as f:
        th = f["thermal/thickness"][()]
    fake.calls = 0
    from robomould.master.job.thermal import face_map_at
    from robomould.scenario.thickness import Points
    rng = np.random.default_rng(5)
    z, a = rng.uniform(-0.14, 0.14, 400), rng.uniform(0, 360, 400)
    with h5py.File(nominal / "results.h5", "r") as f:
        mesh = (f["wall_contact/vertices"][()], f["wall_contact/faces"][()])
    mm = 1e3 * face_map_at(mesh, Points(z, a), 0.16)(th)
    keep = np.flatnonzero(mm > 0.5)[:180]
    mm = mm[keep] * (1 + 0.03 * rng.standard_normal(keep.size))
    scan = tmp_path / "scan.csv"
    scan.write_text("axial_m,angle_deg,thickness_mm\n" + "".join(f"{p:.5f},{q:.3f},{x:.5f}\n"
                                                                  for p, q, x in zip(z[keep], a[keep], mm)))
    kw = dict(out=tmp_path / "d", figures=False, candidates=["rocking_angle", "tack_temperature"], resim_fn=resim)
    d = diagnose_thickness(scan, nominal, **kw).data
    # the 3-value design (2 runs), then the named candidate's design made twice as dense (2 midpoints)
    assert fake.calls == 4 and d["cost"]["resimulations"] == 4 and d["cost"]["resimulations_reused"] == 0
    assert d["findings"][0]["effect"] == "rocking_angle" and d["findings"][0]["re_simulated"]
    f = _check_value(d, "rocking_angle", "motion.rocking_angle_deg", 11.5)
    assert f["design"] == pytest.approx([8.0, 9.0, 10.0, 11.0, 12.0]) and f["densified"] == pytest.approx([9.0, 11.0])
    d2 = diagnose_thickness(scan, nominal, **kw).data
    assert fake.calls == 4 and d2["cost"]["resimulations"] == 0 and d2["cost"]["resimulations_reused"] == 4
    assert d2["findings"][0]["parameters"] == d["findings"][0]["parameters"]
    # a cap of the design's two runs leaves none for the denser design: the 3-value fit stands, said so
    d4 = diagnose_thickness(scan, nominal, out=tmp_path / "d4", figures=False, candidates=["rocking_angle"],
                            resim_fn=resim, max_resims=3).data
    t = d4["candidates_tried"][0]
    assert "densified" not in t and len(t["design"]) == 3 and d4["cost"]["resimulations"] == 2
    assert "leaves 1 run(s), the denser design needs 2" in t["not_densified"]
    # the cap: one re-simulation allowed is too few for a 3-value design; the candidate is skipped, said so
    d3 = diagnose_thickness(scan, nominal, out=tmp_path / "d3", figures=False, candidates=["rocking_angle"],
                            resim_fn=resim, max_resims=1).data
    assert "re-simulation cap" in d3["not_applicable"]["rocking_angle"]
    assert Forward  # the forward model's module is part of the public surface


def test_in_model_design_stays_inside_what_the_robot_can_do():
    """The default scenario turns 2 times per half-rock, J6 swinging to its +-360 deg limit: motion
    timing's +20 % (2.4) would be refused by the robot, so its range stops at 2.0; the lower end and
    the other keys keep their +-20 %."""
    from types import SimpleNamespace

    from robomould.master.detective.thickness_candidates import THICKNESS_CANDIDATES
    run = SimpleNamespace(sc=Scenario())
    (p,) = THICKNESS_CANDIDATES["motion_timing"].variants(run, None)
    assert (p.lo, p.hi, p.nominal) == (pytest.approx(1.6), 2.0, 2.0)
    (r,) = THICKNESS_CANDIDATES["rocking_angle"].variants(run, None)
    assert (r.lo, r.hi) == (pytest.approx(40.0), pytest.approx(60.0))


def test_a_refused_resimulation_skips_its_candidate_and_says_why(nominal, tmp_path):
    from robomould.master.detective.thickness import diagnose_thickness
    from robomould.scenario.errors import UserError

    def refuse(sc, out):
        raise UserError("motion.rocking_angle_deg = 12: refused by the test")
    scan = make_scan(nominal, tmp_path / "scan.csv", {"thermal.tack_degC": 125.0}, seed=3)
    d = diagnose_thickness(scan, nominal, out=tmp_path / "d", figures=False,
                           candidates=["rocking_angle", "tack_temperature"], resim_fn=refuse).data
    assert d["not_applicable"]["rocking_angle"].startswith("re-simulation failed: motion.rocking_angle_deg = 12")
    assert [c["effect"] for c in d["candidates_tried"]] == ["tack_temperature"]


@pytest.mark.slow
def test_rocking_angle_concealed_in_a_real_resimulation(nominal, tmp_path):
    """The in-model path with the DEM: a part made at 11.5 deg rocking (the run: 10 deg), diagnosed with
    rocking_angle's 3-value design (8, 10, 12 deg; two co-simulations) and, named, two more at 9 and 11."""
    from robomould.master.detective.thickness import diagnose_thickness
    from robomould.master.job.run import run_scenario
    truth = tmp_path / "truth"
    run_scenario(Scenario.load(nominal / "scenario.toml").with_values({"motion.rocking_angle_deg": 11.5}), truth,
                 progress=False, fmu_dir=nominal.parent / "fmus")
    scan = make_scan(truth, tmp_path / "scan.csv", None, seed=7, offset_deg=0.0)
    d = diagnose_thickness(scan, nominal, out=tmp_path / "d", figures=False,
                           candidates=["rocking_angle", "tack_temperature"]).data
    print(json.dumps(d["candidates_tried"], indent=1), d["cost"])
    assert d["cost"]["resimulations"] == 2 + 2 * (d["findings"][0]["effect"] == "rocking_angle")
    assert d["mismatch"] and _named(d, "rocking_angle")


def test_wall_region_keys_set_the_wall_and_refuse_bad_ranges():
    """thermal.wall_region_*: the faces inside get the region's thickness, the others keep
    wall_thickness_m; a reversed range or one covering no face is a named error."""
    from robomould.scenario.build import mould_mesh
    from robomould.scenario.schema import ScenarioError
    from robomould.scenario.thermal import build_shell
    sc = Scenario.load(overrides={"mould.mesh_segments": 16, "thermal.wall_region_axial_m": [0.1, 10.0],
                                  "thermal.wall_region_thickness_m": 0.002})
    m = mould_mesh(sc)
    shell = build_shell(sc, m.vertices, m.faces)
    inside = shell.centroid[:, 2] >= 0.1
    assert inside.any() and (~inside).any()
    assert np.all(shell.thickness[inside] == 0.002) and np.all(shell.thickness[~inside] == 0.003)
    with pytest.raises(ScenarioError, match="wall_region_axial_m.*z0 < z1"):
        Scenario.load(overrides={"thermal.wall_region_axial_m": [0.2, 0.1]})
    far = sc.with_values({"thermal.wall_region_axial_m": [5.0, 6.0]})
    with pytest.raises(ScenarioError, match="covers no face.*wall_region"):
        build_shell(far, m.vertices, m.faces)


def _grid_points():
    """A synthetic scan's points: 5 axial stations over +-0.1 m x every 7.5 deg."""
    from robomould.scenario.thickness import Points
    z, a = np.meshgrid(np.linspace(-0.1, 0.1, 5), np.arange(0, 360, 7.5), indexing="ij")
    return Points(z.ravel(), a.ravel())


def _chaos_trials(R: int, trials: int, with_chaos: bool = True, seed: int = 11):
    """Coverage and median half-width of the value's 95 % CI on a linear model whose runs scatter like a
    chaotic flow: smooth (a few modes carry most of it, the sensitive one among them), independent from
    run to run and from the part; R replicates of the nominal give the scatter's estimate."""
    from types import SimpleNamespace

    from robomould.master.detective.thickness import chaos_modes, fit_variant, smooth_basis
    pts = _grid_points()
    n = pts.axial_m.size
    B = smooth_basis(pts)
    rng = np.random.default_rng(seed)
    th = np.radians(pts.angle_deg)
    J = 0.3 * np.cos(th) * (1 + 4 * pts.axial_m) + 0.05 * np.sin(2 * th)   # thickness per unit value
    sd_modes = 0.02 * np.ones(B.shape[1])
    sd_modes[np.argsort(-np.abs(B.T @ J))[:2]] = 0.08                       # scatter where the value acts
    sigma_e = 0.01
    design = np.array([-1.0, 0.0, 1.0])
    prm = SimpleNamespace(lo=-2.0, hi=2.0)
    eps = lambda: B @ (sd_modes * rng.standard_normal(B.shape[1])) + 0.005 * rng.standard_normal(n)  # noqa: E731
    fit, hold = np.arange(n) % 2 == 0, np.arange(n) % 2 == 1
    cover, halves = 0, []
    for _ in range(trials):
        truth = rng.uniform(-0.8, 0.8)
        Y = np.array([v * J + eps() for v in design])[:, None, :]           # (design, 1 offset, n)
        y = truth * J + eps() + sigma_e * rng.standard_normal(n)
        maps = [Y[1, 0]] + [eps() for _ in range(R)]                         # the nominal run, its replicates
        c, rough, dof = chaos_modes(np.array(maps), B)
        s2 = sigma_e ** 2 + rough + c.sum() / n
        f = fit_variant(prm, design, Y, y, s2, np.array([0.0]), fit, hold, Y[1],
                        (B, c, rough, dof) if with_chaos else None)
        cover += abs(f.value - truth) <= f.half95
        halves.append(f.half95)
    return cover / trials, float(np.median(halves))


def test_in_model_ci_counts_the_simulators_smooth_scatter():
    """The part and the run it is compared with are two realisations of a chaotic flow: a CI from the
    point noise alone (as if the scatter were independent from point to point) misses the truth most of
    the time; the per-mode sandwich with Student's t on the replicates' degrees of freedom covers it at
    about its nominal 95 %, and more replicates make it narrower."""
    cov1, half1 = _chaos_trials(R=1, trials=300)
    cov4, half4 = _chaos_trials(R=4, trials=300)
    cov_pts, _ = _chaos_trials(R=1, trials=300, with_chaos=False)
    assert cov1 >= 0.9 and cov4 >= 0.9, (cov1, cov4)
    assert cov4 <= 0.995, cov4                 # not a CI made so wide that it cannot miss
    assert half4 < 0.8 * half1, (half1, half4)
    assert cov_pts < 0.75, cov_pts


def test_a_design_that_does_not_resolve_its_key_is_told_apart_from_scatter_and_from_a_smooth_bend():
    """design_check: the middle run of a 3-value design against the line through its neighbours.  A
    response that bends back within the spacing (the middle map unlike either end, beyond the scatter)
    is unresolved; a smooth response with a mild bend, and a middle run that departs only by the
    runs' scatter, are resolved."""
    from robomould.master.detective.thickness import chaos_modes, design_check, smooth_basis
    pts = _grid_points()
    B = smooth_basis(pts)
    th = np.radians(pts.angle_deg)
    rng = np.random.default_rng(3)
    design = np.array([0.8, 1.0, 1.2])
    eps = lambda sd: B @ (sd * rng.standard_normal(B.shape[1]))  # noqa: E731
    chaos = (B,) + tuple(chaos_modes(np.array([eps(0.05) for _ in range(4)]), B))
    smooth = np.array([(v - 1) * np.cos(th) + 0.3 * (v - 1) ** 2 * np.cos(2 * th) for v in design])
    bent = np.array([np.cos(th), -np.cos(th) + np.sin(3 * th), np.cos(th)])   # the middle unlike both ends
    noisy_flat = np.array([0.1 * (v - 1) * np.cos(th) + eps(0.05) for v in design])
    assert design_check(design, smooth[:, None], 0, chaos)["resolved"]
    assert design_check(design, noisy_flat[:, None], 0, chaos)["resolved"]
    bad = design_check(design, bent[:, None], 0, chaos)
    assert not bad["resolved"] and bad["at_value"] == 1.0 and bad["departure_rms"] > bad["change_rms"]
    # the rule's edge (departure over half the change), both sides beyond the scatter: a middle run off
    # the line by 0.75 of the change (the response turns back inside the spacing) and by 0.25 of it
    ends = np.array([-0.2 * np.cos(th), 0.2 * np.cos(th)])
    for b_mid, resolved in ((0.3, False), (0.1, True)):
        Y = np.array([ends[0], b_mid * np.cos(2 * th), ends[1]])[:, None]
        assert design_check(design, Y, 0, chaos)["resolved"] is resolved, b_mid
    # without replicates only the bend-back rule judges
    assert design_check(design, smooth[:, None], 0, None)["resolved"]
    assert not design_check(design, bent[:, None], 0, None)["resolved"]


def _curved_trials(curvature: float, trials: int = 120, seed: int = 7):
    """Coverage of the value's 95 % CI with and without the surrogate's interpolation term, and the
    median interpolation half-width, on a response that saturates in the value (thickness ~ (1 -
    exp(-curvature v)) times a fixed pattern), three design values -1, 0, 1, the truth between the
    two upper ones, the runs' smooth scatter known from two replicates.  Returns (coverage, coverage of
    the statistical half-width alone, median interpolation half-width, median error)."""
    from types import SimpleNamespace

    from robomould.master.detective.thickness import chaos_modes, fit_variant, smooth_basis
    pts = _grid_points()
    n = pts.axial_m.size
    B = smooth_basis(pts)
    rng = np.random.default_rng(seed)
    th = np.radians(pts.angle_deg)
    J = 0.3 * np.cos(th) * (1 + 4 * pts.axial_m) + 0.05 * np.sin(2 * th)
    g = lambda v: (1 - np.exp(-curvature * v)) / curvature if curvature else v  # noqa: E731  (slope 1 at 0)
    eps = lambda: B @ (0.01 * rng.standard_normal(B.shape[1])) + 0.003 * rng.standard_normal(n)  # noqa: E731
    design = np.array([-1.0, 0.0, 1.0])
    prm = SimpleNamespace(lo=-2.0, hi=2.0)
    fit, hold = np.arange(n) % 2 == 0, np.arange(n) % 2 == 1
    both = stat = 0
    interp, err = [], []
    for _ in range(trials):
        truth = rng.uniform(0.15, 0.85)
        Y = np.array([g(v) * J + eps() for v in design])[:, None, :]
        y = g(truth) * J + eps() + 0.005 * rng.standard_normal(n)
        c, rough, dof = chaos_modes(np.array([Y[1, 0], eps(), eps()]), B)
        f = fit_variant(prm, design, Y, y, 0.005 ** 2 + rough + c.sum() / n, np.array([0.0]), fit, hold, Y[1],
                        (B, c, rough, dof))
        both += abs(f.value - truth) <= f.half95
        stat += abs(f.value - truth) <= f.extra["half95_statistical"]
        interp.append(f.extra["half95_interpolation"])
        err.append(abs(f.value - truth))
    return both / trials, stat / trials, float(np.median(interp)), float(np.median(err))


def test_in_model_ci_counts_the_surrogates_interpolation_error():
    """Three re-simulated values and a cubic spline through them: where the response bends, the spline
    misses the value between the design points by more than the scatter allows, and a CI of the
    scatter alone rarely holds the truth.  The CI's interpolation term (the fit's shift when the maps
    are interpolated linearly instead) restores most of the coverage; on a straight response it is
    only the scatter's share and leaves the CI as it was."""
    cov, cov_stat, half_interp, err = _curved_trials(curvature=1.0)
    assert cov_stat < 0.5, cov_stat
    assert cov >= 0.85, (cov, cov_stat)
    assert half_interp < 0.25 and err < half_interp    # within a quarter of the design spacing (1): not a blanket
    cov0, cov0_stat, half0, _ = _curved_trials(curvature=0.0)
    assert cov0_stat >= 0.85 and cov0 == cov0_stat
    assert half0 < 0.05 * half_interp, (half0, half_interp)


def test_a_dense_re_simulated_design_is_smoothed_not_interpolated():
    """Five re-simulated values whose maps scatter run to run: the least-squares quadratic per point
    (Surrogate kind "smooth", the re-simulated candidates' surrogate) recovers a quadratic response
    exactly without scatter, and with scatter misses the truth by less than the cubic through the
    same maps, which follows each run's scatter."""
    from types import SimpleNamespace

    from robomould.master.detective.thickness import _best, fit_variant, smooth_basis
    pts = _grid_points()
    n = pts.axial_m.size
    B = smooth_basis(pts)
    J = 0.3 * np.cos(np.radians(pts.angle_deg)) * (1 + 4 * pts.axial_m)
    g = lambda v: v + 0.3 * v ** 2  # noqa: E731
    design = np.linspace(-1.0, 1.0, 5)
    prm = SimpleNamespace(lo=-2.0, hi=2.0, dem=True)
    from robomould.master.detective.thickness import Surrogate
    Y = np.array([g(v) * J for v in design])[:, None, :]
    v, _, _, _ = _best(Surrogate(design, Y, kind="smooth"), g(0.37) * J, np.ones(n, bool), -2.0, 2.0, n_grid=401)
    assert abs(v - 0.37) < 1e-3
    rng = np.random.default_rng(2)
    fit, hold = np.arange(n) % 2 == 0, np.arange(n) % 2 == 1
    err = {"smooth": [], "cubic": []}
    for _ in range(60):
        truth = rng.uniform(-0.7, 0.7)
        Yn = np.array([g(x) * J + B @ (0.15 * rng.standard_normal(B.shape[1])) for x in design])[:, None, :]
        y = g(truth) * J + 0.005 * rng.standard_normal(n)
        err["smooth"].append(abs(fit_variant(prm, design, Yn, y, 0.005 ** 2, np.array([0.0]), fit, hold, Yn[2]).value
                                 - truth))
        err["cubic"].append(abs(fit_variant(SimpleNamespace(lo=-2.0, hi=2.0, dem=False), design, Yn, y, 0.005 ** 2,
                                            np.array([0.0]), fit, hold, Yn[2]).value - truth))
    assert np.median(err["smooth"]) < 0.8 * np.median(err["cubic"]), {k: np.median(e) for k, e in err.items()}


def test_the_interpolation_term_takes_the_scatter_off_re_simulated_designs_only():
    """A thermal design's maps share one DEM run, so their bend is all curvature; a re-simulated
    design's bend is partly the runs' scatter, which the statistical half-width already counts."""
    from types import SimpleNamespace

    from robomould.master.detective.thickness import Surrogate, interpolation_half, smooth_basis
    pts = _grid_points()
    B = smooth_basis(pts)
    J = np.cos(np.radians(pts.angle_deg))
    design = np.array([-1.0, 0.0, 1.0])
    Y = np.array([(1 - np.exp(-v)) * J for v in design])[:, None, :]
    y = (1 - np.exp(-0.5)) * J
    s = Surrogate(design, Y)
    v = 0.5
    chaos = (B, np.full(B.shape[1], 1.0), 1e-3, 3)          # a scatter near the bend's size
    args = (s, design, Y, y)
    thermal = interpolation_half(*args, SimpleNamespace(lo=-2.0, hi=2.0, dem=False), v, 0, chaos)
    resim = interpolation_half(*args, SimpleNamespace(lo=-2.0, hi=2.0, dem=True), v, 0, chaos)
    assert thermal == interpolation_half(*args, SimpleNamespace(lo=-2.0, hi=2.0, dem=True), v, 0, None) > 0.05
    assert resim < 0.9 * thermal, (resim, thermal)


def _null_alarms(R: int, trials: int, effect: float = 0.0, seed: int = 5) -> float:
    """Share of scans flagged by detect when scan - run is the flow's smooth scatter (two realisations,
    a few modes carrying most of it) plus point noise, the scatter known from R replicates; ``effect``
    adds a smooth change of that size on one mode the scatter leaves quiet."""
    from robomould.master.detective.thickness import chaos_modes, detect, smooth_basis
    pts = _grid_points()
    n = pts.axial_m.size
    B = smooth_basis(pts)
    rng = np.random.default_rng(seed)
    sd = np.full(B.shape[1], 0.01)
    sd[:4] = 0.1
    real = lambda: B @ (sd * rng.standard_normal(sd.size))  # noqa: E731
    sigma = 0.02
    flagged = 0
    for _ in range(trials):
        nominal = real()
        r = real() - nominal + sigma * rng.standard_normal(n) + effect * B[:, -1]
        c, _, dof = chaos_modes(np.array([nominal] + [real() for _ in range(R)]), B)
        flagged += detect(r, B, sigma, 0.5 * n, c, scatter_dof=dof)[0]
    return flagged / trials


def test_detection_counts_the_spread_of_a_scatter_estimated_from_few_replicates():
    """Modes studentised by noise + scatter, the null redrawing both estimates: with two replicates the
    false-alarm rate stays near its 5 %, and a change where the flow is quiet is still found."""
    assert _null_alarms(R=2, trials=200) <= 0.09
    assert _null_alarms(R=2, trials=100, effect=0.3) >= 0.8
