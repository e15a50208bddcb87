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
