"""FMI 2.0 co-simulation call sequences (the state machine of FMI 2.0 §4.2.4, the doStep time
rule, the variability rules of §2.2.7) on every FMU robomould builds, in fmpy (raw FMU2Slave
calls, statuses checked) and in libcosim.

pythonfmu 0.7 (the FMUs' binary) answers a call with fmi2OK, fmi2Discard (doStep only) or
fmi2Fatal, never fmi2Error (docs/fmus.md, "FMI statuses"): a refused call is asserted to be
exactly fmi2Fatal here, and the instance keeps working after it (the calls that follow prove
it did not crash).  The single hostile calls of issue 17 (a bad parameter, a fixed parameter
set, an unknown reference, a garbage state, simulate_fmu with a bad start value, ...) are the
class-2 table of tests/test_hostile_inputs.py, which uses the FMUs and the Raw driver of this
module."""
from __future__ import annotations

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from robomould.fmus.build import build_fmu

OK, DISCARD, FATAL = 0, 2, 4   # fmi2Status (fmi2Error = 3 is never returned: see the docstring)
H = 0.005

#: every FMU the project builds, with a start that builds it and a parameter value it refuses
FMUS = {
    "RobotArm": ("robomould.fmus.robot_arm:RobotArm", {}, ("robot.drive", "turbo")),
    "PowderDEM": ("robomould.fmus.powder_dem:PowderDEM", None, ("interpolation", "linear")),
    "LumpedLoad": ("robomould.fmus.lumped_load:LumpedLoad", {}, ("load.mass", -1.0)),
    "Mass1": ("robomould.fmus.oscillator:Mass1", {}, ("m1", -1.0)),
    "Mass2": ("robomould.fmus.oscillator:Mass2", {}, ("m2", -1.0)),
    "MouldThermal": ("robomould.fmus.mould_thermal:MouldThermal", {}, ("scenario.file", "/no/such/scenario.toml")),
}


def _powder_start(tmp):
    from tests.test_fmu_powder import POSE_IN, TINY, at_rest
    return dict(TINY, **dict(zip(POSE_IN, map(float, at_rest()))), **{"results.file": str(tmp / "powder.h5")})


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("conformance_fmus")
    res = {}
    for name, (spec, start, bad) in FMUS.items():
        res[name] = (build_fmu(spec, out), start, bad)
    return res


class Raw:
    """One FMU instance driven by raw FMI calls; ``call`` returns the status (no exception)."""

    def __init__(self, path, name, logging=False):
        self.path, self.name = path, name
        self.md = read_model_description(str(path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(str(path)),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.log: list[str] = []  # with logging: the FMU's log lines, "[ERROR] text"
        callbacks = None
        if logging:  # fmpy's logger proxy is process-wide: join the master's dispatcher (by instance name)
            from robomould.master.cosim.slave import _LIVE, _shared_callbacks
            _LIVE[name] = self
            callbacks = _shared_callbacks()
        self.fmu.instantiate(loggingOn=logging, callbacks=callbacks)

    def _log(self, status: int, text: str) -> None:
        self.log.append(f"[{('OK', 'WARNING', 'DISCARD', 'ERROR', 'FATAL', 'PENDING')[status]}] {text}")

    def call(self, fn, *args):
        try:
            fn(*args)
            return OK
        except FMICallException as e:
            return e.status

    def set(self, name, value):
        v = self.vars[name]
        f = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean,
             "String": self.fmu.setString, "Enumeration": self.fmu.setInteger}[v.type]
        return self.call(f, [v.valueReference], [value])

    def get_real(self, name):
        return self.fmu.getReal([self.vars[name].valueReference])[0]

    def initialise(self, start):
        assert self.call(self.fmu.setupExperiment, None, 0.0) == OK
        for k, v in start.items():
            assert self.set(k, v) == OK, k
        assert self.call(self.fmu.enterInitializationMode) == OK
        return self.call(self.fmu.exitInitializationMode)

    def step(self, t, h=H):
        return self.call(self.fmu.doStep, t, h)

    def close(self):
        self.fmu.fmi2FreeInstance(self.fmu.component)
        from robomould.master.cosim.slave import _LIVE
        if _LIVE.get(self.name) is self:
            del _LIVE[self.name]

    def output(self):
        return next(v.name for v in self.md.modelVariables if v.causality == "output" and v.type == "Real")

    def fixed_real_parameter(self):
        return fixed_real_parameter(self.md)


def fixed_real_parameter(md):
    return next(v for v in md.modelVariables if v.causality == "parameter" and v.variability == "fixed"
                and v.type == "Real")


@pytest.fixture(params=list(FMUS))
def fmu(request, built, tmp_path):
    path, start, bad = built[request.param]
    start = _powder_start(tmp_path) if start is None else start  # a results file of its own
    return request.param, path, start, bad


def test_normal_sequence_is_all_ok(fmu):
    name, path, start, _ = fmu
    r = Raw(path, f"{name}_ok")
    assert r.initialise(start) == OK
    for k in range(3):
        assert r.step(k * H) == OK
    assert np.isfinite(r.get_real(r.output()))
    assert r.call(r.fmu.terminate) == OK
    r.close()


def test_do_step_time_rule(fmu):
    """currentCommunicationPoint must be the FMU's own time (within one 1 ns tick)."""
    name, path, start, _ = fmu
    r = Raw(path, f"{name}_time")
    assert r.initialise(start) == OK
    assert r.step(0.0) == OK
    assert r.step(0.0) == FATAL            # backwards: the FMU is at H
    assert r.step(3 * H) == FATAL          # a jump forwards
    assert r.step(H, 0.0) == FATAL         # a step size that is not positive
    assert r.step(H + 1e-9) == OK                   # within a tick of the FMU's time: accepted
    assert r.step(2 * H) == OK                      # and the instance goes on after the refusals
    assert r.call(r.fmu.terminate) == OK
    assert r.step(3 * H) == FATAL          # after terminate
    assert np.isfinite(r.get_real(r.output()))      # getting values stays allowed
    assert r.call(r.fmu.terminate) == FATAL
    r.close()


def test_step_before_initialisation_is_refused(fmu):
    name, path, start, _ = fmu
    r = Raw(path, f"{name}_early")
    assert r.call(r.fmu.setupExperiment, None, 0.0) == OK
    assert r.step(0.0) == FATAL
    assert r.call(r.fmu.enterInitializationMode) == OK
    assert r.step(0.0) == FATAL
    r.close()


# ------------------------------------------------------------------ libcosim
# libcosim runs in a child process: it answers a failed initialisation of any FMU by throwing
# cosim::error from a worker thread, which ends the process (std::terminate, SIGABRT) -- a
# refusal as well, but not one a test process survives.  Nothing on the FMU's side avoids it:
# libcosim throws for fmi2Error exactly as for fmi2Fatal.  A libcosim that instead reports a
# failed first step (RESULT False 0) passes too; then update docs/using_fmus.md.
_LIBCOSIM = """
import json, sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimSlave import CosimLocalSlave
log_output_level(CosimLogLevel.WARNING)
path, start, override = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3])
ex = CosimExecution.from_step_size(step_size=%d)
idx = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=path, instance_name="lc"))
info = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
for k, v in start.items():
    if isinstance(v, bool):
        ex.boolean_initial_value(idx, info[k], v)
    elif isinstance(v, str):
        ex.string_initial_value(idx, info[k], v)
    else:
        ex.real_initial_value(idx, info[k], float(v))
manip = CosimManipulator.create_override()
ex.add_manipulator(manipulator=manip)
def steps(n):
    try:
        return bool(ex.step(step_count=n))
    except Exception as e:
        print("step raised", e, file=sys.stderr)
        return False
ok = steps(2)
if ok and override:
    (name, value), = override.items()
    manip.slave_real_values(idx, [info[name]], [value])
    ok = steps(2)
print("RESULT", ok, ex.status().current_time, flush=True)
""" % int(H * 1e9)


def _libcosim(path, start, override=None):
    pytest.importorskip("libcosimpy")
    import json
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-c", _LIBCOSIM, str(path), json.dumps(start), json.dumps(override or {})],
                          capture_output=True, text=True, timeout=300)
    return proc.returncode, proc.stdout, proc.stderr


def test_libcosim_runs_every_fmu(fmu):
    name, path, start, _ = fmu
    code, out, err = _libcosim(path, start)
    assert code == 0 and f"RESULT True {2 * int(H * 1e9)}" in out, err[-2000:]


def test_libcosim_stops_on_a_failed_initialisation(fmu):
    name, path, start, (key, value) = fmu
    code, out, err = _libcosim(path, dict(start, **{key: value}))
    assert "RESULT True" not in out
    assert code != 0 or "RESULT False 0" in out
    if code != 0:  # libcosimpy 0.0.6 (today): the host process is aborted -- docs/using_fmus.md
        import signal
        assert code == -signal.SIGABRT, code
        assert "terminate called after throwing an instance of 'cosim::error'" in err, err[-2000:]
    log = out + err                                   # libcosim logs to stdout
    assert key in log and "initialisation" in log     # the FMU's own message reached libcosim's log


def test_libcosim_stops_on_a_fixed_parameter_changed_mid_run(fmu):
    name, path, start, _ = fmu
    p = fixed_real_parameter(read_model_description(str(path)))
    code, out, err = _libcosim(path, start, {p.name: 1.0 + float(p.start or 0.0)})
    assert f"RESULT False {2 * int(H * 1e9)}" in out, (out + err)[-2000:]   # stopped at the refused set
    assert "is fixed" in out + err
