"""One range rule per FMU parameter: a scenario key's range is the schema's (open bounds and
all, the message naming the scenario key and the FMU parameter), an FMU's own parameter is
checked by the adapter base."""
import pytest

from robomould.fmus.params import start_values
from robomould.fmus.powder_dem import PowderDEM
from robomould.fmus.robot_arm import RobotArm
from robomould.master.cosim.slave import FMUError, PythonSlave
from robomould.scenario.schema import Scenario


@pytest.mark.parametrize("value, rng", [(0.0, "(0.0, 1000.0]"), (2000.0, "(0.0, 1000.0]")])
def test_a_scenario_parameter_is_refused_by_the_schema_rule(value, rng):
    """mould.mass_kg is (0, 1000] kg: 0 lies on the open bound, which only the schema knows."""
    s = PythonSlave(RobotArm, "robot")
    values = dict(start_values(Scenario(), "RobotArm"), **{"mould.mass": value})
    with pytest.raises(FMUError) as e:
        s.setup(0.0, values)
    msg = str(e.value)
    assert "mould.mass_kg" in msg and rng in msg and "FMU parameter mould.mass" in msg


def test_an_fmu_parameter_of_its_own_is_checked_by_the_base():
    s = PythonSlave(PowderDEM, "powder")
    values = dict(start_values(Scenario(), "PowderDEM"), **{"ring.kernel_radius": 5.0})
    with pytest.raises(FMUError, match=r"ring.kernel_radius = 5.0 m out of range, allowed \[0.0001, 1.0\]"):
        s.setup(0.0, values)
