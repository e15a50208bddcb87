"""Recordings as real controllers write them, with nuisances the concealment generator does not
make: gaps (dropped samples, a paused logger), timestamps rounded by a coarse clock, duplicated
rows.  The detective keeps gaps out of the analysis, takes rounded stamps of a regular clock as
that clock, and refuses duplicated stamps with a message that says so."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import detective_gen as G  # noqa: E402

from robomould.master.detective import diagnose  # noqa: E402
from robomould.master.detective import stages  # noqa: E402
from robomould.master.detective.recording import Recording  # noqa: E402
from robomould.scenario.build import make_model  # noqa: E402
from robomould.scenario.errors import UserError  # noqa: E402
from robomould.scenario.schema import Scenario  # noqa: E402


def test_rounded_stamps_of_a_regular_clock_are_that_clock():
    true = 123.4567 + np.arange(3000) / 300.0          # 300 Hz: 3.333 ms, not a multiple of 1 ms
    stamps = np.round(true * 1000.0) / 1000.0           # a logger with 1 ms stamps
    got = stages.regular_clock(stamps)
    # the rounding (up to 0.5 ms) is gone: what is left is the line fit's own error, ~ r / sqrt(12 N)
    assert np.max(np.abs(got - (true - true[0]))) < 2e-5
    rng = np.random.default_rng(1)
    jittered = true + rng.uniform(-0.3, 0.3, true.size) / 300.0  # exact stamps of irregular samples
    np.testing.assert_array_equal(stages.regular_clock(jittered), jittered - jittered[0])


def test_no_analysis_sample_lies_in_a_gap_or_within_the_filters_reach():
    rng = np.random.default_rng(2)
    t = np.arange(5000) / 250.0
    keep = np.ones(t.size, bool)
    keep[2000:2125] = False                            # 0.5 s dropped
    t = t[keep]
    q = np.sin(np.outer(t, [0.5, 0.7]))
    tau = q + rng.normal(0, 0.01, q.shape)
    data = stages.condition(t, q, tau)
    a, b = 2000 / 250.0 - 1 / 250.0, 2125 / 250.0      # the gap's edges (last kept, first kept), from 0
    margin = stages.gap_margin(data.fs, stages.WIDTH_S)
    ta = data.t[data.idx]
    assert not np.any((ta > a - margin) & (ta < b + margin))
    assert np.any(ta < a - margin) and np.any(ta > b + margin)  # both sides are used
    # mutation guard: without the mask some analysis samples sit inside the gap
    assert margin > 0.5 * stages.SG_WINDOW_S


@pytest.mark.parametrize("gap", [False, True])
def test_a_gap_does_not_hide_or_invent_friction(gap):
    """The same friction recording with and without a 0.5 s gap: friction is named both times;
    the null recording with the gap claims nothing (before, a gap hid friction on one seed)."""
    model = make_model(Scenario(), warn=False)
    rng = np.random.default_rng(100)
    effects = {"joint_friction": G.random_params("joint_friction", rng, model, "excitation")}
    for eff, want in ((effects, "joint_friction"), ({}, None)):
        t, q, tau, _ = G.make_case(eff, "pinocchio", "excitation", duration=20.0, rate=250.0, snr=2.0, seed=0)
        if gap:
            k = np.ones(t.size, bool)
            k[t.size // 2: t.size // 2 + 125] = False
            t, q, tau = t[k], q[k], tau[k]
        v = diagnose(Recording(t, q, tau), figures=False)
        assert v.top == want, (gap, eff.keys(), v.data["findings"][:1], v.data["unexplained"])


def test_a_duplicated_row_is_named_as_such():
    t = np.arange(2000) / 250.0
    t = np.insert(t, 700, t[699])
    q = np.zeros((t.size, 6))
    with pytest.raises(UserError, match=r"row 702 .*repeats the time of the row before"):
        Recording(t, q, q.copy()).check()


def test_torque_filter_response_is_the_exact_first_order_lowpass():
    """TorqueFilter.lowpass against the continuous filter T y' + y = u with u linear between
    samples, integrated by scipy (lsim): the same numbers, and a ramp comes out T late."""
    from scipy.signal import lsim
    from robomould.master.detective.candidates import TorqueFilter
    h, T = 0.004, 0.0053
    t = np.arange(0, 2, h)
    u = np.c_[np.sin(2 * np.pi * 3 * t) + 0.5 * np.sin(2 * np.pi * 17 * t), 2 * t]
    y = TorqueFilter.lowpass(u, h, T)
    for j in range(2):
        _, ref, _ = lsim(([1.0], [T, 1.0]), u[:, j], t, X0=[u[0, j] / 1.0 * T])
        # lsim's state x has y = x / T for this realisation; compare outputs after scaling
        assert np.max(np.abs(y[:, j] - ref)) < 1e-6 * max(1.0, np.max(np.abs(u[:, j])))
    assert abs((2 * t[-1] - y[-1, 1]) / 2 - T) < 1e-9


@pytest.mark.parametrize("effect", [None, "joint_friction"])
def test_a_drive_torque_filter_is_named_as_the_recording_not_the_robot(tmp_path, effect):
    """Torques low-passed by a drive's current filter (first order, T = 8 ms, applied to signal and
    noise by scipy's lsim): the null recording is named ``torque_filter`` and nothing else (before,
    it claimed joint friction), the friction recording keeps its friction, T is recovered, and
    improved.toml carries no recording key."""
    from scipy.signal import lsim
    T = 0.008
    model = make_model(Scenario(), warn=False)
    rng = np.random.default_rng(7)
    effects = {} if effect is None else {effect: G.random_params(effect, rng, model, "excitation")}
    t, q, tau, _ = G.make_case(effects, "pinocchio", "excitation", duration=20.0, rate=250.0, snr=2.0, seed=3,
                               irregular=False)
    tau_f = np.column_stack([lsim(([1.0], [T, 1.0]), tau[:, j], t, X0=[tau[0, j] * T])[1]
                             for j in range(tau.shape[1])])
    v = diagnose(Recording(t, q, tau_f), figures=False, out=tmp_path)
    names = [f["effect"] for f in v.data["findings"]]
    assert "torque_filter" in names, (names, v.data["unexplained"])
    if effect is None:
        assert names == ["torque_filter"], names
    else:
        assert names[0] == effect or names[1] == effect, names
    got = v.data["recording_channel"]["recording.torque_filter_s"]
    assert abs(got - T) < 0.1 * T, got
    text = (tmp_path / "improved.toml").read_text() if (tmp_path / "improved.toml").exists() else ""
    assert "torque_filter" not in text and "recording" not in text
