"""Base adapter for robomould's pythonfmu slaves (FMI 2.0 co-simulation).

A subclass declares its variables in ``__init__`` with :meth:`RobomouldSlave.real` /
:meth:`RobomouldSlave.vector` (unit, causality, variability, start, allowed range,
feedthrough) and implements

- ``model_setup(t0)``       — build the model from the parameters (after initialisation),
- ``model_step(t, h)``      — advance the model over one communication step,
- ``model_state()`` / ``set_model_state(s)`` — the FULL internal state (numpy arrays,
  RNG state, ...); the base deep-copies it on get and on set, so a saved FMU state is
  never aliased by the running model and can be restored any number of times.

FMI status contract (FMI 2.0 co-simulation, §4.2.4 state machine).  pythonfmu 0.7 gives a
Python slave three answers only: a normal return is fmi2OK, ``do_step`` returning False is
fmi2Discard, and ANY exception is fmi2Fatal -- its C wrapper has no path to fmi2Error, and on an
exception it Py_XDECREFs the slave's class, instance and log queue, which would leave later
calls on freed memory.  So the base answers every rule violation with :class:`FmiRefusal`,
raised only after :meth:`RobomouldSlave._refuse` has handed those three references back (the
instance stays valid: later calls, fmi2Terminate and fmi2FreeInstance work):

- a bad parameter or a failing ``model_setup``: ``fmi2ExitInitializationMode`` refuses, and
  so does every later call but fmi2Terminate/fmi2FreeInstance (the failure is sticky);
- ``fmi2DoStep`` refuses a ``currentCommunicationPoint`` other than the FMU's own time (within
  one 1 ns tick, scenario/ticks.py), a step size that is not positive and finite, a step
  before initialisation or after fmi2Terminate; a model failure (an exception in
  ``model_step``) refuses the step and is sticky;
- setting a fixed parameter after initialisation (FMI 2.0 §2.2.7), a constant, or anything
  after fmi2Terminate; an unknown value reference or one of another type;
- ``fmi2SetFMUstate`` with a state that is not this model's (garbage bytes, another model or
  version, a damaged tree).
A NaN / out-of-range input (or ``StepRefused`` from the model) refuses the step with
**fmi2Discard**: the master may retry with other inputs.  The log says what, where and when.
Construction may raise (then ``fmi2Instantiate`` returns NULL) -- used to refuse a robomould
version mismatch.

FMU states are data (scenario/statefile.py): ``fmi2SerializeFMUstate`` writes the values,
the model's state and the model's name and version; ``fmi2DeSerializeFMUstate`` reads them
back without pickle and never executes anything.

Version pinning: the build (fmus/build.py) writes ``resources/robomould_build.json``;
at instantiation the slave compares its ``robomould_version`` with the installed one
(``master.provenance.robomould_version()``) and refuses to run on a mismatch.
"""
from __future__ import annotations

import copy
import ctypes
import json
import math
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, String

from robomould.scenario.ticks import TICKS_PER_SECOND as _TPS

__all__ = ["RobomouldSlave", "StepRefused", "FmiRefusal", "VarMeta", "BUILD_INFO_FILE", "building"]

BUILD_INFO_FILE = "robomould_build.json"

# Set by fmus/build.py while pythonfmu instantiates the class to write the model
# description: the version check is skipped only then (the FMU is not built yet).
_BUILDING = [False]


class building:
    """Context manager marking 'an FMU build is in progress' (see module doc)."""

    def __enter__(self):
        _BUILDING[0] = True

    def __exit__(self, *exc):
        _BUILDING[0] = False


class StepRefused(Exception):
    """Raised by ``model_step`` to refuse a step with a readable reason (-> fmi2Discard)."""


class FmiRefusal(Exception):
    """An FMI call refused (the host sees pythonfmu's non-OK status; see the module doc)."""


_CAUS = {c.name: c for c in Fmi2Causality}
_VARI = {v.name: v for v in Fmi2Variability}
_INIT = {i.name: i for i in Fmi2Initial}


@dataclass
class VarMeta:
    """What the build writes beyond pythonfmu: unit, range, feedthrough."""

    name: str
    kind: str  # "Real", "Integer", "Boolean", "String"
    causality: str
    variability: str
    unit: str | None
    description: str
    lo: float = -math.inf
    hi: float = math.inf
    depends_on: tuple[str, ...] = ()
    start: Any = None


@dataclass
class _Failure:
    where: str
    message: str
    extra: list[str] = field(default_factory=list)


class RobomouldSlave(Fmi2Slave):
    """Base of every robomould FMU slave (see module docstring for the contract)."""

    author = "robomould"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # created by the pythonfmu binary (after its findClass): exceptions reach its C wrapper
        self._native = "logger" in kwargs
        if self._native:
            _return_module_dict_reference(type(self).__module__)
        self.meta: dict[str, VarMeta] = {}
        self._val: dict[str, Any] = {}
        self._plain_getters: dict[str, Any] = {}
        self._failure: _Failure | None = None
        self._initialized = False
        self._terminated = False
        self._t = 0.0     # the FMU's time in seconds (as the model sees it)
        self._tick = 0    # the same in 1 ns ticks: the doStep time rule compares these
        doc = (type(self).__doc__ or "").strip().split("\n\n")[0]
        if doc:
            self.description = " ".join(doc.split())
        self.build_info = self._read_build_info()
        self.model_version = self.build_info.get("robomould_version") or _installed_version()
        self.string("robomould_version", causality="local", variability="constant",
                    start=self.build_info.get("robomould_version", "unknown"),
                    description="robomould version that built this FMU (must equal the installed one)")
        # wall-clock counters (locals named timing.*_s, collected by the master at the end of a run):
        # what a host measures around fmi2DoStep minus this is the FMI layer's cost
        self.real("timing.model_step_s", causality="local", unit="s",
                  description="wall time spent in the model's own step since instantiation")

    # ------------------------------------------------------------------ version pin
    def _read_build_info(self) -> dict[str, Any]:
        res = self.resources
        if res is None:  # run in-process (master.slave.PythonSlave): nothing to pin
            return {}
        path = Path(res) / BUILD_INFO_FILE
        if not path.is_file():
            if _BUILDING[0]:
                return {}
            raise RuntimeError(f"{type(self).__name__}: {path} missing; this FMU was not built by "
                               "robomould's fmus/build.py and cannot be checked; rebuild it")
        info = json.loads(path.read_text())
        if not _BUILDING[0]:
            from robomould.scenario.provenance import robomould_version
            installed = robomould_version()
            built = info.get("robomould_version")
            if built != installed:
                raise RuntimeError(
                    f"{type(self).__name__}: refusing to run: this FMU was built with robomould {built} "
                    f"but robomould {installed} is installed in the host's Python; rebuild the FMU "
                    f"(robomould build-fmus) or install robomould {built}")
        return info

    # ------------------------------------------------------------------ declaration
    def _declare(self, var_cls, kind: str, name: str, *, causality: str, variability: str | None,
                 description: str, start: Any, unit: str | None = None, initial: str | None = None,
                 lo: float = -math.inf, hi: float = math.inf, depends_on: Sequence[str] = ()) -> str:
        if name in self.meta:
            raise ValueError(f"variable {name!r} declared twice")
        if variability is None:
            variability = {"parameter": "fixed", "local": "continuous"}.get(causality, "continuous")
            if kind != "Real" and variability == "continuous":
                variability = "discrete"
        if initial is None and causality == "output":
            initial = "exact" if variability == "constant" else "calculated"
        self._val[name] = start
        self.meta[name] = VarMeta(name, kind, causality, variability, unit, description, lo, hi,
                                  tuple(depends_on), start)
        getter = (lambda n=name: self._val[n])
        self._plain_getters[name] = getter  # (get_real reads these variables' values directly)
        setter = None if variability == "constant" else (lambda v, n=name: self._set_value(n, v))
        var = var_cls(name, causality=_CAUS[causality], variability=_VARI[variability],
                      initial=_INIT[initial] if initial else None, description=description,
                      getter=getter, setter=setter)
        self.register_variable(var, nested=False)
        return name

    def real(self, name: str, *, causality: str, unit: str, description: str, start: float = 0.0,
             variability: str | None = None, initial: str | None = None, lo: float = -math.inf,
             hi: float = math.inf, depends_on: Sequence[str] = ()) -> str:
        """Declare a Real. ``lo``/``hi``: allowed range of an input/parameter (inclusive);
        ``depends_on``: inputs an output depends on directly (feedthrough; default none)."""
        return self._declare(Real, "Real", name, causality=causality, variability=variability,
                             description=description, start=float(start), unit=unit, initial=initial,
                             lo=lo, hi=hi, depends_on=depends_on)

    def vector(self, name: str, components: Sequence[str] = ("x", "y", "z"), *, causality: str,
               unit: str, description: str, start: Sequence[float] | float = 0.0, **kw) -> list[str]:
        """Declare a vector as component scalars ``name.x``, ``name.y``, ... (FMI 2 has no arrays)."""
        starts = np.broadcast_to(np.asarray(start, dtype=float), (len(components),))
        return [self.real(f"{name}.{c}", causality=causality, unit=unit,
                          description=f"{description} ({c} component)", start=float(s), **kw)
                for c, s in zip(components, starts)]

    def integer(self, name: str, *, causality: str, description: str, start: int = 0,
                variability: str | None = None, lo: float = -math.inf, hi: float = math.inf) -> str:
        return self._declare(Integer, "Integer", name, causality=causality, variability=variability,
                             description=description, start=int(start), lo=lo, hi=hi)

    def boolean(self, name: str, *, causality: str, description: str, start: bool = False,
                variability: str | None = None) -> str:
        return self._declare(Boolean, "Boolean", name, causality=causality, variability=variability,
                             description=description, start=bool(start))

    def string(self, name: str, *, causality: str, description: str, start: str = "",
               variability: str | None = None) -> str:
        return self._declare(String, "String", name, causality=causality, variability=variability,
                             description=description, start=str(start))

    # ------------------------------------------------------------------ FMI value calls
    # pythonfmu's get_real/set_real look every variable up and type-check it per call; ours
    # resolve the Real variables once (a Dask worker or a co-simulation calls them every step).
    # The variable objects, not their getters, are kept: a getter the model replaced (in its
    # __init__, before any read: _get_plan sorts the variables once) is called as it is at each read.
    def _real_vars(self) -> dict[int, Real]:
        cached = self.__dict__.get("_reals")
        if cached is None or cached[0] != len(self.vars):  # rebuilt if a variable was registered since
            cached = self._reals = (len(self.vars), {vr: v for vr, v in self.vars.items() if isinstance(v, Real)})
        return cached[1]

    def _check_reference(self, call: str, vr: int, kind: str):
        """The variable of ``vr``; an unknown reference or one of another type is refused."""
        v = self.vars.get(vr)
        if v is None:
            self._refuse(call, f"unknown value reference {vr}")
        if type(v).__name__ != kind:
            self._refuse(call, f"value reference {vr} ({v.name}) is a {type(v).__name__}, not a {kind}")
        return v

    def _bad_reference(self, call: str, vrs, kind: str, exc: Exception) -> None:
        """Refuse a get/set whose value references are unknown or of another type."""
        for vr in vrs:
            self._check_reference(call, vr, kind)
        self._refuse(call, f"{type(exc).__name__}: {exc}")

    def _readable(self, call: str) -> None:
        """After a failed initialisation no value means anything: gets are refused too."""
        if self._failure is not None and not self._initialized:
            self._refuse(call, self._earlier_failure())

    def _get_plan(self, vrs) -> tuple[list[str], list[tuple[int, Real]]]:
        """How to read these value references: the names of those whose getter is the one
        :meth:`_declare` made (their value is read from the value table directly) and the
        (position, variable) of those whose getter the model replaced (called at every read).  Made
        once per reference list: a model replaces getters in its ``__init__``, before any read."""
        key = tuple(vrs)
        plans = self.__dict__.get("_get_plans")
        if plans is None or plans[0] != len(self.vars):  # rebuilt if a variable was registered since
            plans = self._get_plans = (len(self.vars), {})
        plan = plans[1].get(key)
        if plan is None:
            reals, plain = self._real_vars(), self._plain_getters
            vs = [reals[vr] for vr in key]
            plan = plans[1][key] = ([v.name for v in vs],
                                    [(i, v) for i, v in enumerate(vs) if v.getter is not plain.get(v.name)])
        return plan

    def get_real(self, vrs):
        if self._failure is not None:
            self._readable("fmi2GetReal")
        try:
            names, called = self._get_plan(vrs)
            val = self._val
            out = [val[n] for n in names]
            for i, v in called:
                out[i] = v.getter()
            return [float(x) for x in out]
        except FmiRefusal:
            raise
        except Exception as e:
            self._bad_reference("fmi2GetReal", vrs, "Real", e)

    def set_real(self, vrs, values):
        if self._failure is not None or self._terminated:
            self._writable("fmi2SetReal")
        reals = self._real_vars()
        inputs = self.__dict__.get("_real_inputs")
        if inputs is None:  # inputs only store their value (the base setter's checks concern parameters)
            inputs = self._real_inputs = {vr: v.name for vr, v in reals.items()
                                          if self.meta.get(v.name) is not None and self.meta[v.name].causality == "input"}
        val = self._val
        try:
            for vr, x in zip(vrs, values):
                val[inputs[vr]] = x
            return
        except KeyError:  # not all inputs: every value through its variable's setter
            pass
        for vr, x in zip(vrs, values):  # as pythonfmu's: the values before a refused one are set
            v = reals.get(vr)
            if v is None or v.setter is None:
                self._refuse_set("fmi2SetReal", vr, "Real")
            v.setter(x)

    def _refuse_set(self, call: str, vr: int, kind: str) -> None:
        v = self._check_reference(call, vr, kind)
        self._refuse(call, f"{v.name} is a constant: it cannot be set")

    def _get_typed(self, call: str, kind: str, vrs):
        if self._failure is not None:
            self._readable(call)
        try:
            out = []
            for vr in vrs:
                v = self.vars[vr]
                if type(v).__name__ != kind:
                    raise TypeError(kind)
                out.append(v.getter())
            return out
        except FmiRefusal:
            raise
        except Exception as e:
            self._bad_reference(call, vrs, kind, e)

    def _set_typed(self, call: str, kind: str, vrs, values):
        if self._failure is not None or self._terminated:
            self._writable(call)
        for vr, x in zip(vrs, values):
            v = self.vars.get(vr)
            if v is None or type(v).__name__ != kind or v.setter is None:
                self._refuse_set(call, vr, kind)
            v.setter(x)

    def get_integer(self, vrs):
        return [int(x) for x in self._get_typed("fmi2GetInteger", "Integer", vrs)]

    def get_boolean(self, vrs):
        return [bool(x) for x in self._get_typed("fmi2GetBoolean", "Boolean", vrs)]

    def get_string(self, vrs):
        return [str(x) for x in self._get_typed("fmi2GetString", "String", vrs)]

    def set_integer(self, vrs, values):
        self._set_typed("fmi2SetInteger", "Integer", vrs, values)

    def set_boolean(self, vrs, values):
        self._set_typed("fmi2SetBoolean", "Boolean", vrs, values)

    def set_string(self, vrs, values):
        self._set_typed("fmi2SetString", "String", vrs, values)

    def _writable(self, call: str) -> None:
        if self._terminated:
            self._refuse(call, "called after fmi2Terminate")
        if self._failure is not None:
            self._refuse(call, self._earlier_failure())

    # ------------------------------------------------------------------ value access
    def __getitem__(self, name: str) -> Any:
        return self._val[name]

    def __setitem__(self, name: str, value: Any) -> None:
        """Model-side write (outputs, locals); inputs/parameters come from the host."""
        self._val[name] = value

    def vec(self, name: str, components: Sequence[str] = ("x", "y", "z")) -> np.ndarray:
        return np.array([self._val[f"{name}.{c}"] for c in components], dtype=float)

    def set_vec(self, name: str, values: Sequence[float], components: Sequence[str] = ("x", "y", "z")):
        for c, v in zip(components, values):
            self._val[f"{name}.{c}"] = float(v)

    def _set_value(self, name: str, value: Any) -> None:
        m = self.meta[name]
        if self._initialized and m.causality == "parameter" and m.variability == "fixed":
            self._refuse(f"set {name}", f"parameter {name} is fixed: it cannot change after initialisation "
                         f"(tried {str(value)[:40]}; FMI 2.0 section 2.2.7)")
        self._val[name] = value  # range/NaN checked before the step (a setter must not raise)

    # ------------------------------------------------------------------ logging / refusal
    def _fail(self, where: str, message: str) -> None:
        """Record a sticky failure (every later call is refused with it) and log it."""
        self._failure = _Failure(where, message)
        self.log(f"{self.instance_name}: {where}: {message}", status=Fmi2Status.error)

    def _earlier_failure(self) -> str:
        return f"refused: earlier failure in {self._failure.where}: {self._failure.message}"

    def _refuse(self, where: str, message: str, *, sticky: bool = False) -> None:
        """Refuse the current FMI call: log it (status Error) and raise :class:`FmiRefusal`.

        pythonfmu 0.7 answers the exception with fmi2Fatal (it has no fmi2Error path) after
        Py_XDECREF of the slave's class, instance and log queue (its handle_py_exception);
        those three references are given back here first, so the instance stays valid."""
        if sticky:
            self._failure = _Failure(where, message)
        self.log(f"{self.instance_name}: {where}: {message}", status=Fmi2Status.error)
        if self._native:
            for obj in (type(self), self, self.log_queue):
                ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
        raise FmiRefusal(f"{where}: {message}")

    def _bad_values(self, causalities: tuple[str, ...]) -> list[str]:
        bad = []
        key = (causalities, len(self.meta))
        checked = self.__dict__.setdefault("_checked", {}).get(key)
        if checked is None:  # the numeric variables of these causalities, listed once (checked every step)
            # scenario keys are validated by the schema (fmus/params.declare_params), one rule for
            # each range: open bounds, lists and "auto" as the scenario has them
            schema = getattr(self, "schema_parameters", frozenset())
            checked = self._checked[key] = [(name, m) for name, m in self.meta.items()
                                            if m.causality in causalities and m.kind in ("Real", "Integer")
                                            and name not in schema]
        val = self._val
        for name, m in checked:
            v = val[name]
            if isinstance(v, float) and not math.isfinite(v):
                bad.append(f"{name} = {v!r} is not finite (allowed [{m.lo}, {m.hi}] {m.unit or ''})")
            elif not (m.lo <= v <= m.hi):
                bad.append(f"{name} = {v!r} {m.unit or ''} out of range, allowed [{m.lo}, {m.hi}]")
        return bad

    # ------------------------------------------------------------------ FMI callbacks
    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        if self._initialized or self._terminated:
            self._refuse("fmi2SetupExperiment", "only allowed before initialisation")
        if not (isinstance(start_time, (int, float)) and math.isfinite(start_time)):
            self._refuse("fmi2SetupExperiment", f"start time {start_time!r} is not a finite number of seconds")
        self._t = float(start_time)
        self._tick = _ticks(start_time)

    def enter_initialization_mode(self):
        if self._initialized or self._terminated or self._failure is not None:
            self._refuse("fmi2EnterInitializationMode", "only allowed once, after instantiation")

    def exit_initialization_mode(self):
        if self._failure is not None:
            self._refuse("fmi2ExitInitializationMode", self._earlier_failure())
        if self._initialized or self._terminated:
            self._refuse("fmi2ExitInitializationMode", "only allowed once, after fmi2EnterInitializationMode")
        try:
            bad = self._bad_values(("parameter",))
            if bad:
                message = "bad parameter: " + "; ".join(bad)
            else:
                self.model_setup(self._t)
                self._initialized = True
                return
        except Exception as e:  # the model's own message, where it failed
            message = f"{type(e).__name__}: {e} [{_where(e)}]"
        self._refuse("initialisation", message, sticky=True)

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._failure is not None:
            self._refuse(f"fmi2DoStep(t={current_time:.9g} s)", self._earlier_failure())
        if self._terminated:
            self._refuse(f"fmi2DoStep(t={current_time:.9g} s)", "called after fmi2Terminate")
        if not self._initialized:
            self._refuse(f"fmi2DoStep(t={current_time:.9g} s)", "called before initialisation")
        if not (math.isfinite(current_time) and math.isfinite(step_size) and step_size > 0):
            self._refuse(f"fmi2DoStep(t={current_time:.9g} s, h={step_size:.3g} s)",
                         "the communication point must be finite and the step size positive and finite")
        tick = _ticks(current_time)
        if abs(tick - self._tick) > 1:  # FMI 2.0 §4.2.4: currentCommunicationPoint = the FMU's time
            self._refuse(f"fmi2DoStep(t={current_time:.9g} s)",
                         f"the communication point is not the FMU's time {self._tick / _TPS:.9g} s "
                         f"({'backwards' if tick < self._tick else 'a jump forwards'} by "
                         f"{abs(tick - self._tick) / _TPS:.3g} s)")
        bad = self._bad_values(("input",))
        if bad:
            self.log(f"{self.instance_name}: step t={current_time:.9g} s, h={step_size:.3g} s refused: bad input: "
                     + "; ".join(bad), status=Fmi2Status.discard)
            return False
        t_wall = time.perf_counter()
        try:
            self.model_step(float(current_time), float(step_size))
        except StepRefused as e:
            self.log(f"{self.instance_name}: step t={current_time:.9g} s refused: {e}", status=Fmi2Status.discard)
            return False
        except Exception as e:
            self._refuse(f"step t={current_time:.9g} s h={step_size:.3g} s", f"{type(e).__name__}: {e} [{_where(e)}]",
                         sticky=True)
        self["timing.model_step_s"] += time.perf_counter() - t_wall
        self._t = float(current_time) + float(step_size)
        self._tick = tick + _ticks(step_size)
        return True

    def terminate(self):
        if self._terminated:
            self._refuse("fmi2Terminate", "called twice")
        self._terminated = True
        try:
            self.model_terminate()
        except Exception as e:
            self._refuse("fmi2Terminate", f"{type(e).__name__}: {e} [{_where(e)}]")

    # pythonfmu asks for a state object; ours is a deep copy of every value and of the model
    def _get_fmu_state(self) -> dict[str, Any]:
        if self._failure is not None and not self._initialized:
            self._refuse("fmi2GetFMUstate", self._earlier_failure())
        try:
            return {"class": type(self).__name__, "version": self.model_version,
                    "values": copy.deepcopy(self._val), "model": copy.deepcopy(self.model_state()),
                    "t": self._t, "tick": self._tick, "initialized": self._initialized,
                    "terminated": self._terminated,
                    "failure": None if self._failure is None else [self._failure.where, self._failure.message]}
        except Exception as e:
            self._refuse("fmi2GetFMUstate", f"state capture failed: {type(e).__name__}: {e} [{_where(e)}]",
                         sticky=True)

    def _check_state(self, state: Any) -> str | None:
        """Why ``state`` is not a state of this model (None when it is one)."""
        if not isinstance(state, dict):
            return f"not a robomould FMU state ({type(state).__name__})"
        if "invalid" in state:
            return str(state["invalid"])
        if state.get("class") != type(self).__name__:
            return f"a state of model {str(state.get('class'))[:60]!r}, this FMU is {type(self).__name__}"
        if state.get("version") != self.model_version:
            return (f"a state of {type(self).__name__} {str(state.get('version'))[:40]}, this FMU is version "
                    f"{self.model_version}")
        missing = sorted({"values", "model", "t", "tick", "initialized", "terminated", "failure"} - set(state))
        if missing:
            return f"not a robomould FMU state (no {', '.join(missing)})"
        values = state["values"]
        if not isinstance(values, dict) or set(values) != set(self._val):
            return "its variables are not this FMU's"
        if not (isinstance(state["tick"], int) and isinstance(state["t"], float)
                and isinstance(state["initialized"], bool) and isinstance(state["terminated"], bool)):
            return "its time or mode fields are damaged"
        f = state["failure"]
        if f is not None and not (isinstance(f, (list, tuple)) and len(f) == 2 and all(isinstance(x, str) for x in f)):
            return "its failure field is damaged"
        return None

    def _set_fmu_state(self, state: dict[str, Any]):
        why = self._check_state(state)
        if why is not None:
            self._refuse("fmi2SetFMUstate", why)
        if self._failure is not None and not self._initialized:
            self._refuse("fmi2SetFMUstate", self._earlier_failure())
        self._val = copy.deepcopy(state["values"])
        self._t, self._tick = state["t"], state["tick"]
        self._initialized, self._terminated = state["initialized"], state["terminated"]
        self._failure = None if state["failure"] is None else _Failure(*state["failure"])
        try:
            self.set_model_state(copy.deepcopy(state["model"]))
        except Exception as e:  # the model may be half restored: nothing after this can be trusted
            self._refuse("fmi2SetFMUstate", f"the model refused the state: {type(e).__name__}: {e} [{_where(e)}]",
                         sticky=True)

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        """The FMU state as a state file (scenario/statefile.py); never raises (pythonfmu calls
        it on the class, where a refusal could not keep the instance alive): a state that
        cannot be written becomes a file that every fmi2SetFMUstate refuses, saying why."""
        from robomould.scenario import statefile
        meta = {"model": state.get("class"), "version": state.get("version")} if isinstance(state, dict) else {}
        try:
            return statefile.dumps(state, kind="fmu-state", meta=meta)
        except Exception as e:
            return statefile.dumps({"invalid": f"the state could not be serialized: {type(e).__name__}: {e}"},
                                   kind="fmu-state", meta=meta)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict[str, Any]:
        """Read a state file; never raises and never executes anything: a bad buffer becomes
        an ``{"invalid": why}`` state that fmi2SetFMUstate refuses."""
        from robomould.scenario import statefile
        try:
            meta, state = statefile.loads(data, kind="fmu-state", what="FMU state")
        except Exception as e:
            return {"invalid": str(e)}
        if not isinstance(state, dict):
            return {"invalid": "FMU state: the tree is not a robomould FMU state"}
        if isinstance(meta, dict) and ("model" in state and meta.get("model") != state.get("class")):
            return {"invalid": "FMU state: header and tree name different models"}
        return state

    # ------------------------------------------------------------------ subclass hooks
    def model_setup(self, t0: float) -> None:
        """Build the model from parameters (values in ``self[...]``); raise ValueError on bad ones."""

    def model_step(self, t: float, h: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def model_state(self) -> Any:
        """Full internal state beyond the registered variables (deep-copied by the base)."""
        return None

    def set_model_state(self, state: Any) -> None:
        """Restore what :meth:`model_state` returned (already a private copy)."""

    def model_terminate(self) -> None:
        """Close files etc."""

    # ------------------------------------------------------------------ build support
    def variable_meta(self) -> dict[str, VarMeta]:
        return dict(self.meta)


def _return_module_dict_reference(module_name: str) -> None:
    """Work around pythonfmu 0.7's findClass, which Py_DECREFs the borrowed dict of the FMU's
    module at every instantiation: a second instance of the same FMU in one process would
    otherwise find a freed dict (crash).  The generated module holds a few extra references
    (``_PYTHONFMU_DICT_BIAS``) so the count never reaches zero; here we give one back."""
    mod = sys.modules.get(module_name)
    if mod is not None and hasattr(mod, "_PYTHONFMU_DICT_BIAS"):
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(mod.__dict__))


def _ticks(seconds: float) -> int:
    """Nearest 1 ns tick (scenario.ticks.to_ticks without its argument checks: a per-step path)."""
    return int(round(seconds * _TPS))


def _installed_version() -> str:
    from robomould.scenario.provenance import robomould_version
    return robomould_version()


def _where(e: BaseException) -> str:
    tb = traceback.extract_tb(e.__traceback__)
    if not tb:
        return "?"
    fr = tb[-1]
    return f"{Path(fr.filename).name}:{fr.lineno} in {fr.name}"
