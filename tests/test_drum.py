"""The drum experiment driver: steady-state detection, and DAOR trends of the simulated powder
(the paper's Figure 6: DAOR rises with particle friction and with rolling resistance)."""
import csv
import math

import numpy as np
import pytest

from robomould.dem.drum import DrumCell, DrumProtocol, drum_particle_count, is_stationary, run_drum
from robomould.dem.errors import DemInputError
from robomould.dem.params import DemParams


# ---------------------------------------------------------------- steady-state detection
def test_stationarity_detects_end_of_transient():
    """An exponential approach (tau = 20 samples) with noise: steady only once the transient has
    decayed below the noise, never during the rise."""
    rng = np.random.default_rng(0)
    k = np.arange(400)
    y = 30.0 * (1 - np.exp(-k / 20.0)) + rng.normal(0, 0.3, k.size)
    first = next(i for i in range(20, 400) if is_stationary(y[:i], window=15))
    assert 60 <= first <= 200            # after ~3 tau, within ~10 tau
    assert not any(is_stationary(y[:i], window=15) for i in range(30, 50))


def test_stationarity_noise_trend_and_tolerance():
    rng = np.random.default_rng(1)
    noise = rng.normal(5.0, 1.0, 40)
    assert is_stationary(noise, 20)
    ramp = np.linspace(0, 10, 40) + rng.normal(0, 0.1, 40)
    assert not is_stationary(ramp, 20)
    assert is_stationary(np.linspace(0, 0.1, 40), 20, tol=0.2)   # drift below the stated tolerance
    assert not is_stationary(np.ones(10), 20)                     # too short to tell


def test_particle_count_of_half_filled_granudrum():
    # 82 mm x 20 mm cell, r = 1 mm, half filled at solid fraction 0.58: the ~7300 spheres of issue 3
    assert drum_particle_count(DrumCell(), 1e-3) == pytest.approx(7300, rel=0.01)


@pytest.mark.parametrize("make, words", [
    (lambda: DrumCell(diameter_m=-0.08), "diameter_m"),
    (lambda: DrumCell(fill_level=1.2), "fill_level"),
    (lambda: DrumCell(mu_wall=-0.1), "mu_wall"),
    (lambda: DrumProtocol(n_snapshots=0), "n_snapshots"),
    (lambda: DrumProtocol(window=1), "window"),
    (lambda: DrumProtocol(ramp="sideways"), "ramp"),
    (lambda: DrumProtocol(pixel_m=0), "pixel_m"),
    (lambda: DrumProtocol(snapshot_angle_deg=0.0), r"snapshot_angle_deg = 0.0: allowed \(0, 360\]"),
    (lambda: DrumProtocol(snapshot_angle_deg=400.0), "snapshot_angle_deg"),
    (lambda: run_drum(DemParams(), rpm=[-4]), "rpm"),
    (lambda: run_drum(DemParams(), rpm=[]), "rpm"),
    (lambda: run_drum(DemParams(), rpm=["fast"]), "rpm"),
    (lambda: run_drum({"mu_pp": 0.5}, rpm=[4]), "DemParams"),
    (lambda: run_drum(DemParams(gravity=(0.0, 0.0, 0.0)), rpm=[4], cell=DrumCell(0.035, 0.008)), "gravity"),
])
def test_bad_drum_input(make, words):
    with pytest.raises(DemInputError, match=words):
        make()


def test_images_by_drum_rotation_sample_the_same_turn_at_every_speed():
    """With snapshot_angle_deg the image interval is angle / (6 rpm) s: 12 deg at 6.6 rpm is 0.303 s,
    at 57.9 rpm 0.0345 s, i.e. the same 12 deg of drum rotation; without it the interval is fixed."""
    p = DrumProtocol(snapshot_angle_deg=12.0, snapshot_interval_s=0.06)
    for rpm in (6.6, 24.8, 57.9):
        assert p.image_interval_s(rpm) * 2 * np.pi * rpm / 60 == pytest.approx(np.radians(12.0), rel=1e-12)
    assert DrumProtocol(snapshot_interval_s=0.06).image_interval_s(6.6) == 0.06


# ---------------------------------------------------------------- simulated trends (small drum)
SMALL = DrumCell(diameter_m=0.035, width_m=0.008, mu_wall=0.5, fill_level=0.5, segments=48)
FAST = DrumProtocol(n_snapshots=8, snapshot_interval_s=0.06, probe_interval_s=0.04, window=5,
                    daor_tol_deg=1.0, ke_rtol=0.1, max_spinup_s=1.5, pixel_m=0.25e-3)


@pytest.fixture(autouse=True)
def one_numba_thread():
    """A 533-sphere drum gains nothing from threads, and on a shared 2-core CI machine a parallel
    region waiting for a descheduled thread slows every step; run these on one thread."""
    import numba
    n = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(n)


def small_powder(**kw):
    base = dict(radius=1.0e-3, youngs_modulus=1e6, mu_pp=0.5, mu_pw=0.5)
    base.update(kw)
    return DemParams.from_material(**base)


def _daor(params, rpm=20.0, seed=3, tmp=None):
    (row,) = run_drum(params, [rpm], SMALL, FAST, out_dir=tmp, seed=seed)
    return row


def _beyond_noise(lo, hi):
    """hi's DAOR exceeds lo's by more than 2 standard errors of the difference of the means."""
    se = math.sqrt(lo.daor_std_deg ** 2 / len(lo.angles_deg) + hi.daor_std_deg ** 2 / len(hi.angles_deg))
    return hi.daor_deg - lo.daor_deg > 2.0 * se and hi.daor_deg > lo.daor_deg


def test_daor_rises_with_particle_friction(tmp_path):
    lo = _daor(small_powder(mu_pp=0.05))
    hi = _daor(small_powder(mu_pp=0.8), tmp=tmp_path)
    assert lo.steady and hi.steady
    assert _beyond_noise(lo, hi), (lo, hi)
    # the run's files: CSV with the documented columns, one image per speed
    rows = list(csv.DictReader(open(tmp_path / "daor.csv")))
    assert list(rows[0]) == ["rpm", "froude", "daor_deg", "daor_std_deg", "cohesive_index"]
    assert float(rows[0]["daor_deg"]) == pytest.approx(hi.daor_deg, abs=1e-3)
    assert (tmp_path / "daor_20rpm.png").stat().st_size > 0
    assert (tmp_path / "drum.h5").exists()


def test_daor_rises_with_rolling_resistance():
    lo = _daor(small_powder(mu_pp=0.3))
    hi = _daor(small_powder(mu_pp=0.3, rolling_model="epsd2", rolling_friction=0.3))
    assert _beyond_noise(lo, hi), (lo, hi)


@pytest.mark.slow
def test_granudrum_daor_rises_with_friction_at_paper_speeds():
    """The real cell (82 mm x 20 mm, ~7300 spheres of 1 mm) at the paper's 4, 15, 35 rpm, 10 images
    per speed: DAOR of mu_pp = 0.8 above mu_pp = 0.1 at every speed, beyond noise (~30 min CPU)."""
    proto = DrumProtocol(n_snapshots=10)
    lo = run_drum(small_powder(mu_pp=0.1, mu_pw=0.3, youngs_modulus=5e6), [4, 15, 35], DrumCell(), proto)
    hi = run_drum(small_powder(mu_pp=0.8, mu_pw=0.3, youngs_modulus=5e6), [4, 15, 35], DrumCell(), proto)
    for a, b in zip(lo, hi):
        assert a.steady and b.steady
        assert _beyond_noise(a, b), (a, b)
