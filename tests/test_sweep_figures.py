"""Sweep summaries and figures on finished runs whose thickness maps contain zeros (a wall zone
the powder never reached: a hole in the part), as a short co-simulation gives."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from robomould.master.analysis.thickness import write_points_csv
from robomould.scenario.thickness import grid_points, ring_points
from robomould.master.studies.sweep import (RunOutcome, make_figures, plan_sweep, run_thickness_metrics,
                                            summarise)
from robomould.scenario.schema import Scenario


def _bed(angle_deg, thick_side_deg):
    """Relative thickness of a bed that covers only the half of the wall about its thick side
    (0 elsewhere), normalised to mean 1."""
    c = np.cos(np.radians(angle_deg - thick_side_deg))
    v = np.where(c > 0, c, 0.0)
    return v / v.mean()


def _outcomes(tmp_path, seeds=2):
    specs = plan_sweep(Scenario(), [("motion.rocking_angle_deg", [40.0, 80.0])], seeds=seeds)
    out = tmp_path / "sweep"
    outcomes = []
    for s in specs:
        d = out / "runs" / s.dir_name
        d.mkdir(parents=True)
        side = 2.0 * s.params["motion.rocking_angle_deg"] + 3.0 * s.params["powder.seed"]
        g, r = grid_points(0.80), ring_points()
        write_points_csv(d / "thickness.csv", g, _bed(g.angle_deg, side))
        write_points_csv(d / "ring.csv", r, _bed(r.angle_deg, side))
        outcomes.append(RunOutcome(s, status="done", metrics=run_thickness_metrics(d)))
    return out, outcomes, list(specs[0].params)


def test_figures_and_summary_with_zero_thickness_points(tmp_path):
    out, outcomes, keys = _outcomes(tmp_path)
    assert all(o.metrics["min_max_ratio"] == 0.0 for o in outcomes)  # the zeros reached the metrics
    figs = make_figures(outcomes, keys, True, out)
    assert [f.name for f in figs] == ["sweep_heatmaps.png", "sweep_rings.png"]
    assert all(f.stat().st_size > 5000 for f in figs)
    with open(summarise(outcomes, keys, True, out / "sweep_summary.csv"), newline="") as fh:
        rows = {float(r["motion.rocking_angle_deg"]): r for r in csv.DictReader(fh)}
    assert float(rows[40.0]["min_max_ratio_mean"]) == 0.0 and rows[40.0]["n_seeds"] == "2"
    # thick side of seeds 1 and 2 at 2 x 40 + 3 s deg: circular mean 84.5 deg
    assert float(rows[40.0]["thick_side_deg_mean"]) == pytest.approx(84.5, abs=5.0)


def test_figures_refuse_a_negative_thickness(tmp_path):
    """Zero is a valid relative thickness, a negative one is not: still a clear error."""
    from robomould.scenario.errors import UserError
    out, outcomes, keys = _outcomes(tmp_path, seeds=1)
    d = out / "runs" / outcomes[0].spec.dir_name
    g = grid_points(0.80)
    v = _bed(g.angle_deg, 0.0)
    v[5] = -0.1
    write_points_csv(d / "thickness.csv", g, v)
    with pytest.raises(UserError, match="relative_thickness"):
        make_figures(outcomes, keys, False, out)
