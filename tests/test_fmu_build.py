"""FMU build infrastructure (fmus/build.py, fmus/base.py) on the oscillator FMUs:
validity, units, feedthrough, state round-trips, error statuses, version pinning."""
import math
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from robomould.fmus import oscillator
from robomould.fmus.build import build_fmu, unit_base
from robomould.scenario.errors import UserError
from robomould.master.cosim.slave import FMUError, FMUSlave, StepDiscarded


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    return oscillator.build(tmp_path_factory.getbasetemp() / "oscillator_fmus")


def test_fmus_pass_fmpy_validation(fmus):
    for p in fmus:
        assert validate_fmu(str(p)) == []


def test_model_description_has_units_dependencies_state_and_version(fmus):
    m1, m2 = (read_model_description(str(p)) for p in fmus)
    units1 = {v.name: v.unit for v in m1.modelVariables}
    assert units1["x1"] == "m" and units1["v1"] == "m/s" and units1["Fc"] == "N" and units1["k1"] == "N/m"
    assert {u.name for u in m1.unitDefinitions} >= {"m", "m/s", "N", "N/m", "J"}
    n = {u.name: u.baseUnit for u in m2.unitDefinitions}["N.s/m"]
    assert (n.kg, n.m, n.s) == (1, 0, -1)
    assert all(v.description for v in m1.modelVariables)
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in m2.outputs}
    assert deps["Fc"] == ["v1", "x1"] and deps["x2"] == []   # Fc feeds through x1, v1
    for md in (m1, m2):
        assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    with zipfile.ZipFile(fmus[0]) as z:
        assert z.read("resources/slavemodule.txt").decode().strip() == "robomould_fmu_mass1"
        assert "robomould_version" in z.read("resources/robomould_build.json").decode()
    with zipfile.ZipFile(fmus[1]) as z:
        assert z.read("resources/slavemodule.txt").decode().strip() == "robomould_fmu_mass2"


def test_unit_parser():
    assert unit_base("N.m") == {"kg": 1, "m": 2, "s": -2}
    assert unit_base("m/s2") == {"m": 1, "s": -2}
    assert unit_base("kg.m2") == {"kg": 1, "m": 2}
    with pytest.raises(UserError, match="furlong"):
        unit_base("furlong/s")


def test_standalone_fmpy_run_is_the_exact_free_oscillation(fmus):
    # Mass1 alone with Fc = 0: x1 = cos(sqrt(k1/m1) t), exactly (the FMU integrates exactly)
    res = simulate_fmu(str(fmus[0]), stop_time=1.0, output_interval=0.01, output=["x1", "v1", "W1"])
    w = math.sqrt(oscillator.DEFAULT["k1"])
    assert np.max(np.abs(res["x1"] - np.cos(w * res["time"]))) < 1e-12
    assert np.max(np.abs(res["v1"] + w * np.sin(w * res["time"]))) < 1e-10
    assert np.all(res["W1"] == 0.0)  # no coupling force, no interface work


def test_constant_force_response_and_interface_work(fmus):
    # x'' = -k x + F: x = F/k + (x0 - F/k) cos(w t); work of the constant F: F (x - x0)
    s = FMUSlave(fmus[0], "m1")
    s.setup(0.0, {"x1_0": 0.2})
    force, k = 7.0, oscillator.DEFAULT["k1"]
    s.set(["Fc"], [force])
    for i in range(50):
        s.do_step(i * 0.02, 0.02)
    x, w1 = s.get(["x1", "W1"])
    t = 1.0
    assert x == pytest.approx(force / k + (0.2 - force / k) * math.cos(math.sqrt(k) * t), abs=1e-12)
    assert w1 == pytest.approx(force * (x - 0.2), abs=1e-10)
    s.terminate()


def test_nan_input_is_a_discarded_step_with_a_readable_log_line(fmus):
    s = FMUSlave(fmus[0], "nan_m1")
    s.setup(0.0)
    s.set(["Fc"], [float("nan")])
    with pytest.raises(StepDiscarded) as e:
        s.do_step(0.0, 0.01)
    assert "Fc = nan is not finite" in str(e.value)
    assert any("refused: bad input: Fc = nan" in ln for ln in s.log_lines)
    s.set(["Fc"], [0.0])   # the host survives, the instance keeps working
    s.do_step(0.0, 0.01)
    s.terminate()


def test_bad_parameter_fails_initialisation_naming_it(fmus):
    s = FMUSlave(fmus[0], "bad_m1")
    with pytest.raises(FMUError, match=r"m1 = -1.0 kg out of range"):
        s.setup(0.0, {"m1": -1.0})
    s.terminate()


def _outputs_after(s, t0, n, h=0.01):
    out = []
    for i in range(n):
        s.set(["Fc"], [math.sin(3.0 * (t0 + i * h))])
        s.do_step(t0 + i * h, h)
        out.append(s.get(["x1", "v1", "W1"]))
    return np.array(out)


def test_get_set_and_serialized_state_round_trip_bit_identical(fmus):
    s = FMUSlave(fmus[0], "state_m1")
    s.setup(0.0)
    _outputs_after(s, 0.0, 10)
    st = s.get_state()
    blob = s.serialize_state(st)
    a = _outputs_after(s, 0.1, 20)
    s.set_state(st)
    b = _outputs_after(s, 0.1, 20)
    s.set_state(st)            # a state can be restored again: it is a copy, not a reference
    c = _outputs_after(s, 0.1, 20)
    s.set_state(s.deserialize_state(blob))
    d = _outputs_after(s, 0.1, 20)
    assert np.array_equal(a, b) and np.array_equal(a, c) and np.array_equal(a, d)
    assert not np.array_equal(a[0], a[-1])  # the test actually moved the model
    s.free_state(st)
    s.terminate()


def test_version_mismatch_is_refused_with_a_log_message(fmus, tmp_path):
    old = build_fmu("robomould.fmus.oscillator:Mass1", tmp_path, model_name="Mass1Old", robomould_version="0.0.0-old")
    s = FMUSlave(old, "old_m1")
    with pytest.raises(FMUError, match=r"built with robomould 0.0.0-old but robomould .* is installed"):
        s.setup(0.0)


def test_same_fmu_instantiated_many_times_in_one_process(fmus):
    # pythonfmu 0.7 over-releases the module dict per instantiation (worked around in fmus.base)
    xs = []
    for i in range(5):
        s = FMUSlave(fmus[0], f"many_{i}")
        s.setup(0.0)
        s.do_step(0.0, 0.25)
        xs.append(s.get(["x1"])[0])
        s.terminate()
    assert xs == [pytest.approx(0.0, abs=1e-12)] * 5  # cos(2 pi * 0.25)
