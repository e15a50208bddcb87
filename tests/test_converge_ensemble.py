"""The ensemble convergence study's statistics on synthetic metrics of known trend and noise:
Welch intervals that cover at their nominal rate, the profile noise threshold at its nominal false
rate on independent and correlated points, the order of a planted first-order error, the verdict's
interval, pure noise never resolved, an error that grows as h shrinks flagged; and the study's runs
(ensemble at every interval, engine steps held fixed, finished runs reused)."""
import math

import h5py
import numpy as np
import pytest

from robomould.master.studies.converge import (ConvergenceStudy, check_plan, dividing_step, fixed_steps,
                                               format_table, plot, profile_difference, study, welch_difference,
                                               write_json, write_table)
from robomould.master.analysis.thickness import write_points_csv
from robomould.scenario.schema import Scenario
from robomould.scenario.thickness import ring_points

H = [0.032, 0.016, 0.008, 0.004, 0.002, 0.001, 0.0005]


def synthetic(rng, error, sigma=1.0, n=8, intervals=H, profile_points=0):
    """Samples m(h) = error(h) + N(0, sigma^2) per seed (independent at every interval, as a chaotic
    flow decorrelates), a scalar 'force_mean_N' and, with profile_points, a 'ring_profile'."""
    out = []
    for h in intervals:
        s = {"force_mean_N": error(h) + sigma * rng.standard_normal(n)}
        if profile_points:
            s["ring_profile"] = error(h) + sigma * rng.standard_normal((n, profile_points))
        out.append(s)
    return ConvergenceStudy.from_samples(intervals, out, reference=0.002)


def test_welch_interval_covers_at_its_nominal_rate_with_the_standard_error():
    """95 % of the intervals cover the true difference (4 seeds a side, unequal spreads): an SD in
    place of the SE (coverage ~1) or a normal quantile in place of Student's t (~0.90) fails."""
    rng = np.random.default_rng(11)
    cover = 0
    n_rep = 4000
    for _ in range(n_rep):
        a = 0.3 + 1.0 * rng.standard_normal(4)
        b = 0.0 + 2.0 * rng.standard_normal(4)
        d = welch_difference(a, b)
        cover += d.lo <= 0.3 <= d.hi
    assert 0.935 <= cover / n_rep <= 0.965, cover / n_rep


@pytest.mark.parametrize("kind", ["independent", "smoothed", "random_walk"])
def test_profile_noise_threshold_has_its_nominal_false_rate(kind):
    """Two ensembles of 8 profiles (36 points) with the same mean: D above its threshold in about 5 %
    of repeats whether the points are independent or strongly correlated (a threshold for P
    independent points claims ~20 % on the smoothed and random-walk ones, the bootstrap over seeds
    ~0.5 % on independent ones)."""
    rng = np.random.default_rng({"independent": 1, "smoothed": 2, "random_walk": 3}[kind])

    def draw():
        x = rng.standard_normal((8, 36))
        if kind == "smoothed":
            x = np.array([np.convolve(np.r_[r[-4:], r, r[:4]], np.ones(9) / 3.0, "valid") for r in x])
        elif kind == "random_walk":
            x = np.cumsum(x, axis=1)
        return x
    n_rep = 600
    false = sum(profile_difference(draw(), draw()).resolved for _ in range(n_rep)) / n_rep
    assert 0.025 <= false <= 0.085, false


def test_profile_difference_resolves_a_planted_offset_and_estimates_it():
    """An offset of 1 sigma (2 standard errors of the difference) at every point (8 seeds, 36 points):
    resolved every time, and the noise-corrected RMS (what the order fit uses) within 10 % of 1; the
    raw RMS carries the noise on top."""
    rng = np.random.default_rng(5)
    sig = []
    for _ in range(50):
        d = profile_difference(rng.standard_normal((8, 36)) + 1.0, rng.standard_normal((8, 36)))
        assert d.resolved and d.value > d.signal
        sig.append(d.signal)
    assert np.mean(sig) == pytest.approx(1.0, rel=0.1)


def test_planted_first_order_error_gives_order_one_and_the_verdict_where_it_meets_the_noise():
    """m(h) = c h + N(0, 1), 8 seeds: D(h) = c (h - h_f); the order fit finds 1 inside its CI, and h*
    is the interval below which c (h - h_f) is under the CI half-width (~t sqrt(2/8) = 1.07)."""
    c = 1.0e3  # 1 per ms
    half = 2.145 * math.sqrt(2.0 / 8.0)
    # the last interval whose true difference is resolved, going finer: D(2 ms) = 1.5 > 1.07 > D(1 ms) = 0.5
    predicted = max(h for h in H[:-1] if c * (h - H[-1]) < half)
    assert predicted == 0.001
    rng = np.random.default_rng(7)
    found, inside = [], 0
    for _ in range(100):
        res = synthetic(rng, lambda h: c * h)
        v = res.verdicts()["force_mean_N"]
        assert not v.growing
        p, err = v.order
        inside += abs(p - 1.0) <= err
        assert err < 0.2
        found.append(v.converged_from)
    assert inside >= 85, inside                       # the order's 95 % interval holds 1
    # h* is the predicted interval in most repeats; where not, it is off by one halving (the noise
    # decides whether D(2 ms) = 1.4 sigma_D is resolved and whether D(1 ms) = 0.5 sigma_D is)
    assert found.count(predicted) >= 50, found
    assert all(h is None or h in (predicted / 2, predicted, predicted * 2) for h in found), found
    assert sum(h == 0.032 for h in found) == 0


def test_pure_noise_is_not_resolved():
    """No trend, only seed noise (scalar and a 36-point profile): in >= 90 % of repeats neither metric
    has a resolved order nor a growing flag, and h* is the coarsest interval in most."""
    rng = np.random.default_rng(9)
    claimed = {"force_mean_N": 0, "ring_profile": 0}
    coarsest = 0
    n_rep = 100
    for _ in range(n_rep):
        ver = synthetic(rng, lambda h: 0.0, profile_points=36).verdicts()
        for k, v in ver.items():
            claimed[k] += v.order is not None or v.growing
        coarsest += ver["force_mean_N"].converged_from == H[0]
    assert all(x <= 0.1 * n_rep for x in claimed.values()), claimed
    assert coarsest >= 0.6 * n_rep, coarsest


def test_an_error_growing_as_the_interval_shrinks_is_flagged_not_converged():
    """m(h) = c / h (a difference that grows as h shrinks, e.g. a time step changing with h): flagged
    growing -- and the verdict's text says so -- while c h is not."""
    rng = np.random.default_rng(3)
    res = synthetic(rng, lambda h: 0.01 / h)          # 0.3 ... 20 against a noise of 1
    v = res.verdicts()["force_mean_N"]
    assert v.growing and v.text().startswith("growing")
    assert res.in_converged_range(0.002)["force_mean_N"] is False
    assert not synthetic(rng, lambda h: 1e3 * h).verdicts()["force_mean_N"].growing


def test_outputs_name_every_metric_and_the_verdict(tmp_path):
    rng = np.random.default_rng(4)
    res = synthetic(rng, lambda h: 1e3 * h, profile_points=36)
    rows = write_table(res, tmp_path / "converge.csv").read_text().splitlines()
    assert rows[0].startswith("interval_s,force_mean_N,force_mean_N_se,force_mean_N_diff_finest")
    assert [r.split(",")[0] for r in rows[len(H) + 1:]] == ["order", "converged_from_s", "growing", "noise_floor"]
    assert "order 1.0" in format_table(res) and "ring_profile" in format_table(res)
    assert '"verdict"' in write_json(res, tmp_path / "converge.json").read_text()
    assert plot(res, tmp_path / "converge.png").is_file()


# --------------------------------------------------------------------------- the study's runs
def test_engine_steps_divide_the_finest_interval_and_are_held_fixed():
    """The default scenario's DEM step (auto, 1.482e-4 s) becomes 0.5 ms / 4 for a finest 0.5 ms and
    its robot step 0.5 ms stays; with free steps nothing is set."""
    sc = Scenario.load()
    assert dividing_step(0.0005, 1.482e-4) == pytest.approx(1.25e-4, abs=0)
    assert dividing_step(0.001, 3e-4) == 2.5e-4 and dividing_step(0.0005, 1e-3) == 0.0005
    steps = fixed_steps(sc, 0.0005)
    assert steps == {"powder.time_step_s": 1.25e-4, "robot.internal_step_s": 0.0005}
    assert check_plan(sc, H, seeds=2) == steps
    assert check_plan(sc, H, seeds=2, fix_steps=False) == {}


def counting_run(calls):
    def run(sc, out, progress=False, one_way=False):
        calls.append((sc.cosim.coupling_interval_s, sc.powder.seed, one_way, sc.powder.time_step_s))
        h = sc.cosim.coupling_interval_s
        rng = np.random.default_rng(sc.powder.seed * 1000 + int(h * 1e6))
        level = 10.0 + 50.0 * h + 1e-3 * rng.standard_normal()
        n = 40
        out.mkdir(parents=True, exist_ok=True)
        with h5py.File(out / "results.h5", "w") as f:
            f["time"] = np.arange(n) * sc.cosim.output_interval_s
            f["powder/wrench"] = np.tile([0, 0, -level, 0, 0, 0], (n, 1))
            f["robot/tau"] = np.full((n, 6), level)
            f["interface/work_robot"] = np.linspace(0, 1, n)[:, None]
            f["interface/work_powder"] = -np.linspace(0, 1 - 10 * h, n)[:, None]
        write_points_csv(out / "ring.csv", ring_points(), np.ones(36) * level)
    return run


def test_every_interval_gets_its_ensemble_and_a_rerun_reuses_the_finished_runs(tmp_path):
    sc = Scenario.load()
    calls = []
    res = study(sc, [0.008, 0.004, 0.002], tmp_path, seeds=3, run=counting_run(calls))
    assert sorted(c[:3] for c in calls) == sorted([(h, 1 + s, False) for h in (0.008, 0.004, 0.002)
                                                   for s in range(3)] + [(0.002, 1, True)])
    # the DEM step: the largest <= the auto 1.482e-4 s dividing 2 ms into whole ns ticks (1/14 does not)
    assert {c[3] for c in calls} == {0.002 / 16}
    assert res.seeds == [1, 2, 3] and all(len(s["force_mean_N"]) == 3 for s in res.samples)
    assert set(res.ensemble_metrics()) >= {"energy_residual_J", "tau5_mean_Nm", "ring_profile"}
    # the planted 10 h energy residual and 50 h level are resolved with order 1
    assert res.verdicts()["energy_residual_J"].order[0] == pytest.approx(1.0, abs=0.01)
    again = study(sc, [0.008, 0.004, 0.002], tmp_path, seeds=4, run=counting_run(calls))
    assert len(calls) == 10 + 3                       # only the fourth seed's runs were new
    assert np.array_equal(again.samples[0]["force_mean_N"][:3], res.samples[0]["force_mean_N"])
