"""Scans of concealed thickness effects, for tests/test_detective_thickness.py and
bench/detective_thickness.py: a tiny nominal scenario (TINY) and ``make_scan``, which makes a part's
scan from a run's contact fractions with the project's thermal model (scenario/thermal.run_cycle and
master/job/thermal.thickness_mm -- not the diagnosis's own sampler) at scattered points off the run's
grid, with scan noise and a registration error of the mark."""
from __future__ import annotations

import numpy as np

from robomould.scenario.schema import Scenario

#: 10 spheres of 30 mm, a 0.3 m liner of 16 segments, one full turn of the mould in 2.4 s, three
#: axial heater zones under power control
TINY = {"powder.particle_radius_m": 0.03, "powder.mass_kg": 1.0, "powder.restitution": 0.3,
        "powder.rolling_model": "epsd2", "powder.rolling_friction": 0.1, "cosim.settle_time_s": 0.1,
        "mould.liner_length_m": 0.3, "mould.mesh_segments": 16, "powder.time_step_s": 2.5e-4,
        "motion.roll_speed_rpm": 25.0, "motion.rotations_per_half_rock": 1.0, "cosim.end_time_s": 2.4,
        "motion.rocking_angle_deg": 10.0, "motion.blend_time_s": 0.3, "cosim.output_interval_s": 0.02,
        "thermal.time_step_s": 60.0, "thermal.zone_control": "power",
        "thermal.zone1_power_W": [400.0], "thermal.zone1_axial_m": [-1.0, -0.05],
        "thermal.zone2_power_W": [400.0], "thermal.zone2_axial_m": [-0.0499, 0.0499],
        "thermal.zone3_power_W": [400.0], "thermal.zone3_axial_m": [0.05, 1.0]}


def make_scan(run_dir, path, overrides=None, seed=0, offset_deg=3.0, rel_noise=0.04, abs_noise_mm=0.05,
              n=180, min_mm=0.5, gauge_scale=1.0):
    """A scan of the part the scenario + ``overrides`` makes on the run's contact map: scattered points,
    measured from a mark ``offset_deg`` off (the part's angle a lies at a + offset in M), by a gauge
    that reads every wall x ``gauge_scale``."""
    import h5py

    from robomould.master.job.thermal import thickness_mm
    from robomould.scenario.thermal import ScaledContact, build_shell, run_cycle
    from robomould.scenario.thickness import Points
    sc = Scenario.load(run_dir / "scenario.toml")
    sc = sc.with_values(overrides) if overrides else sc
    with h5py.File(run_dir / "results.h5", "r") as f:
        v, fa, phi = f["wall_contact/vertices"][()], f["wall_contact/faces"][()], f["thermal/contact_fraction"][()]
    cycle = run_cycle(sc, build_shell(sc, v, fa), ScaledContact(phi, sc.thermal.pool_contact_exponent))
    rng = np.random.default_rng(seed)
    half = 0.5 * sc.mould.liner_length_m
    z = rng.uniform(-0.95 * half, 0.95 * half, 3 * n)
    a = rng.uniform(0.0, 360.0, 3 * n)
    mm = thickness_mm(cycle, (v, fa), Points(z, a + offset_deg), sc.mould.liner_radius_m)
    keep = np.flatnonzero(mm > min_mm)[:n]     # the scanned part of the wall: where there is a layer
    z, a, mm = z[keep], a[keep], mm[keep]
    mm = gauge_scale * mm * (1 + rel_noise * rng.standard_normal(mm.size)) + abs_noise_mm * rng.standard_normal(mm.size)
    path.write_text("axial_m,angle_deg,thickness_mm\n" + "".join(f"{p:.5f},{q:.3f},{x:.5f}\n"
                                                                  for p, q, x in zip(z, a, np.abs(mm))))
    return path


def finished_copy(run_dir, dest):
    """``run_dir`` copied to ``dest`` with a heating cycle long enough to exhaust the pool (a finished
    part: TINY's own hour leaves 11 % of the powder loose, so every thermal change there also changes
    the mass on the wall).  The thermal model does not act back on the DEM: the copy with a longer cap
    is a consistent run.  Returns ``dest``."""
    import shutil
    from pathlib import Path
    dest = Path(dest)
    shutil.copytree(run_dir, dest)
    sc = Scenario.load(dest / "scenario.toml").with_values({"thermal.max_cycle_s": 14400.0})
    (dest / "scenario.toml").write_text(sc.to_toml())
    return dest
