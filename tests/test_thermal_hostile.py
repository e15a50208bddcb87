"""Bad thermal input through the command line (issue 15's list, tests/test_hostile_inputs.py's
rule): heater zones that overlap or cover no face, schedules out of order, temperatures below
absolute zero, a tack temperature above the melting point.  Each is refused before any work as
one line on stderr naming the key and the value, exit status 2, no traceback, no file changed."""
from __future__ import annotations

import pytest

from tests.test_hostile_inputs import folder, no_work, refused  # noqa: F401 (fixtures)

RUN = ["run", "--out", "{d}/o"]


def s(*pairs: str) -> list[str]:
    return RUN + [x for p in pairs for x in ("--set", p)]


BAD = [
    # zones against the mould's mesh (frame M)
    (s("thermal.zone1_axial_m=[-0.5,0.05]", "thermal.zone2_setpoint_degC=[240.0]", "thermal.zone2_axial_m=[0.0,0.5]"),
     ["'thermal.zone1' and 'thermal.zone2' overlap", "a face belongs to one zone at most"]),
    (s("thermal.zone1_axial_m=[5.0,6.0]"), ["'thermal.zone1' covers no face", "thermal.zone<k>_axial_m"]),
    (s("thermal.zone1_axial_m=[0.0,0.2]", "thermal.zone1_angle_deg=[6.0,9.0]"),  # between face centroids
     ["'thermal.zone1' covers no face"]),
    (s("thermal.zone1_axial_m=[0.3,0.1]"), ["thermal.zone1_axial_m", "z0 < z1"]),
    # schedules out of order
    (s("thermal.schedule_times_s=[0,600,300]", "thermal.fan_level=[0,0.5,1]"),
     ["thermal.schedule_times_s", "out of order at point 3"]),
    (s("thermal.schedule_times_s=[0,600,600]", "thermal.fan_level=[0,0.5,1]"),
     ["thermal.schedule_times_s", "out of order at point 3"]),
    (s("thermal.map_times_s=[60.0,30.0]"), ["thermal.map_times_s", "out of order"]),
    # below absolute zero (every temperature the user gives)
    (s("thermal.initial_degC=-280"), ["thermal.initial_degC", "-280", "-273.15"]),
    (s("thermal.ambient_degC=-273.15"), ["thermal.ambient_degC", "-273.15"]),
    (s("thermal.zone1_setpoint_degC=[-300.0]"), ["thermal.zone1_setpoint_degC", "-300", "-273.15"]),
    (s("thermal.heating='oven'", "thermal.oven_air_degC=[-500.0]"), ["thermal.oven_air_degC", "-500", "-273.15"]),
    (s("thermal.tack_degC=-300", "thermal.melt_degC=130"), ["thermal.tack_degC", "-300", "-273.15"]),
    (s("thermal.melt_degC=-274"), ["thermal.melt_degC", "-274", "-273.15"]),
    # tack above melting
    (s("thermal.tack_degC=140"), ["thermal.tack_degC = 140", "thermal.melt_degC = 130"]),
    (s("thermal.tack_degC=125", "thermal.melt_degC=120"), ["thermal.tack_degC = 125", "thermal.melt_degC = 120"]),
]


@pytest.mark.parametrize("argv, words", BAD)
def test_bad_thermal_input_is_one_clear_line_before_any_work(folder, capsys, no_work, argv, words):  # noqa: F811
    refused(folder, capsys, argv, words)
