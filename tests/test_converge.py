"""The convergence study's analysis: on runs whose metrics follow m(h) = m* + C h^p plus a seed
noise of known size, it recovers the order p, the noise floor and the converged range."""
import os

import h5py
import numpy as np
import pytest

from robomould.master.studies.converge import ConvergenceStudy, sampling_interval, study, write_table
from robomould.scenario.errors import UserError
from robomould.scenario.schema import Scenario
from robomould.master.analysis.thickness import write_points_csv
from robomould.scenario.thickness import ring_points

P, C, NOISE = 2.0, 4.0e2, 1e-3


def fake_run(sc, out, progress=False, one_way=False):
    """A 'run' whose wrench and torques are exact functions of the interval and the seed."""
    h = sc.cosim.coupling_interval_s
    rng = np.random.default_rng(sc.powder.seed)
    level = 10.0 + C * h ** P + NOISE * rng.standard_normal() + (0.5 if one_way else 0.0)
    n = 50
    out.mkdir(parents=True, exist_ok=True)
    with h5py.File(out / "results.h5", "w") as f:
        f["time"] = np.arange(n) * sc.cosim.output_interval_s
        w = np.zeros((n, 6))
        w[:, 2] = -level
        f["powder/wrench"] = w
        f["robot/tau"] = np.full((n, 6), level)
    ring = ring_points()
    write_points_csv(out / "ring.csv", ring, 1.0 + (level - 10.0) * np.cos(np.radians(ring.angle_deg)))
    (out / "pid.txt").write_text(str(os.getpid()))


def test_study_recovers_order_noise_and_converged_range(tmp_path):
    sc = Scenario.load(overrides={"cosim.coupling_interval_s": 0.002})
    res = study(sc, [0.008, 0.004, 0.002, 0.001, 0.0005], tmp_path, seeds=4, run=fake_run)
    orders = res.orders()["force_mean_N"]
    # differences C h^p (1 - 2^-p) shrink by 2^p per halving until they meet the seed noise
    assert orders[0] == pytest.approx(P, abs=0.05)
    assert 0.2 * NOISE < res.noise["force_mean_N"] < 5 * NOISE
    conv = res.converged_from(noise_factor=3.0)["force_mean_N"]
    assert conv is not None and conv <= 0.002
    assert res.one_way["force_mean_N"] - res.metrics[-1]["force_mean_N"] == pytest.approx(0.5, abs=0.05)
    table = write_table(res, tmp_path / "converge.csv").read_text().splitlines()
    assert table[0].startswith("interval_s,force_mean_N") and table[-1].startswith("one_way")


def test_intervals_must_nest_and_suffice(tmp_path):
    with pytest.raises(UserError, match="does not divide"):
        sampling_interval([0.008, 0.003])
    with pytest.raises(UserError, match="at least 3"):
        study(Scenario.load(), [0.004, 0.002], tmp_path, run=fake_run)
    with pytest.raises(UserError, match="reference interval"):
        study(Scenario.load(), [0.008, 0.004, 0.001], tmp_path, run=fake_run)


def test_study_on_dask_workers_matches_the_one_in_this_process(tmp_path):
    """The same study with its runs side by side on two Dask worker processes: every metric, the
    noise floor and the one-way difference are identical, and no run was made in this process."""
    from distributed import Client, LocalCluster

    from robomould.master.studies.runner import Runner
    sc = Scenario.load(overrides={"cosim.coupling_interval_s": 0.002})
    ivals = [0.008, 0.004, 0.002, 0.001]
    seq = study(sc, ivals, tmp_path / "here", seeds=3, run=fake_run)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c, \
            Client(c) as client, Runner(client=client) as runner:
        par = study(sc, ivals, tmp_path / "dask", seeds=3, run=fake_run, runner=runner)
    for a, b in zip(seq.metrics + [seq.one_way], par.metrics + [par.one_way]):
        assert set(a) == set(b) and all(np.array_equal(a[k], b[k]) for k in a)
    assert par.noise == seq.noise and par.noise["force_mean_N"] > 0
    pids = {int(p.read_text()) for p in (tmp_path / "dask").glob("*/pid.txt")}
    assert len(list((tmp_path / "dask").glob("*/pid.txt"))) == 4 * 3 + 1 and os.getpid() not in pids
