"""The narrow interface the master drives, and its two implementations.

``Slave``: ``setup(t0, start_values)`` -> ``do_step(t, h)`` ... -> ``terminate()``, values
by variable name (``get`` / ``set``), and the FMU state (``get_state`` / ``set_state`` /
``free_state``, ``serialize_state`` / ``deserialize_state``) for rollback and checkpoints.

- :class:`FMUSlave` loads an FMI 2.0 co-simulation FMU with fmpy (any FMU, not only ours);
  value references are resolved once per name list and the ctypes buffers cached; every
  non-OK status becomes :class:`FMUError` (or :class:`StepDiscarded` for a refused step)
  carrying the FMU's own log lines.
- :class:`PythonSlave` runs a pythonfmu slave class in-process, without FMI (tests,
  overhead benchmarks): the same model, the same interface.
"""
from __future__ import annotations

import atexit
import ctypes
import logging
import shutil
import tempfile
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from robomould.scenario.errors import UserError

__all__ = ["Slave", "FMUSlave", "PythonSlave", "VariableInfo", "FMUError", "StepDiscarded"]

log = logging.getLogger("robomould.fmu")
_STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]


class FMUError(UserError):
    """An FMU call returned a non-OK status; the message names the FMU, the call and its log."""


class StepDiscarded(FMUError):
    """fmi2DoStep returned fmi2Discard: the FMU refused the step (e.g. a NaN input)."""


class _Status(Exception):
    """A non-OK status of an FMI call made without fmpy's wrapper (FMUSlave._checked)."""

    def __init__(self, status: int):
        super().__init__(f"status {status}")
        self.status = status


@dataclass(frozen=True)
class VariableInfo:
    name: str
    vr: int
    type: str  # Real, Integer, Boolean, String
    causality: str
    variability: str
    unit: str
    description: str
    start: Any = None


class Slave(ABC):
    """One co-simulation slave, driven by the master (see module docstring)."""

    name: str
    variables: dict[str, VariableInfo]
    #: True when some output depends directly on an input (the master then re-reads
    #: outputs after updating inputs at a communication point)
    feedthrough: bool = True
    can_save_state: bool = False
    log_lines: list[str]

    def var(self, name: str) -> VariableInfo:
        try:
            return self.variables[name]
        except KeyError:
            close = [n for n in self.variables if name.split(".")[-1] in n][:5]
            raise UserError(f"{self.name} has no variable {name!r}"
                            + (f"; similar: {', '.join(close)}" if close else "")) from None

    def unit(self, name: str) -> str:
        return self.var(name).unit

    def setup(self, t0: float, start_values: dict[str, Any] | None = None) -> None:
        """Instantiate, set start values, initialise (enter and exit initialisation mode)."""
        self.enter_init(t0, start_values)
        self.exit_init()

    @abstractmethod
    def enter_init(self, t0: float, start_values: dict[str, Any] | None = None) -> None:
        """Instantiate, set up the experiment at t0, set start values, enter initialisation mode."""

    @abstractmethod
    def exit_init(self) -> None:
        """Leave initialisation mode (the model builds its initial state from parameters and inputs)."""

    @abstractmethod
    def do_step(self, t: float, h: float) -> None: ...

    @abstractmethod
    def get(self, names: Sequence[str]) -> np.ndarray: ...

    @abstractmethod
    def set(self, names: Sequence[str], values: Iterable[float]) -> None: ...

    def get_value(self, name: str) -> Any:
        return self.get([name])[0]

    def get_values(self, names: Sequence[str]) -> list[Any]:
        """The values of ``names`` of any one type (:meth:`get_value` each; FMUSlave: one call)."""
        return [self.get_value(n) for n in names]

    @abstractmethod
    def get_state(self) -> Any: ...

    @abstractmethod
    def set_state(self, state: Any) -> None: ...

    def free_state(self, state: Any) -> None:
        pass

    @abstractmethod
    def serialize_state(self, state: Any) -> bytes: ...

    @abstractmethod
    def deserialize_state(self, data: bytes) -> Any: ...

    @abstractmethod
    def terminate(self) -> None: ...


# --------------------------------------------------------------------------- FMU slave
_EXTRACTED: dict[tuple[str, float], str] = {}


def _extract(path: Path) -> str:
    from fmpy import extract
    key = (str(path.resolve()), path.stat().st_mtime)
    if key not in _EXTRACTED:
        d = tempfile.mkdtemp(prefix=f"robomould_{path.stem}_")
        _EXTRACTED[key] = extract(str(path), unzipdir=d)
        atexit.register(shutil.rmtree, d, True)
    return _EXTRACTED[key]


_LIVE: dict[str, "FMUSlave"] = {}
_CALLBACKS: list = []


def _shared_callbacks():
    """One fmi2CallbackFunctions for every FMU: its logger routes a message to the slave
    whose instance name it carries (fmpy's native formatting proxy is process-global)."""
    if not _CALLBACKS:
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

        def logger(env, instance, status, category, message):
            name = instance.decode("utf-8", "replace") if instance else "?"
            text = message.decode("utf-8", "replace") if message else ""
            slave = _LIVE.get(name)
            if slave is not None:
                slave._log(status, text)
            else:
                log.warning("FMU instance %s: [%s] %s", name, status, text)

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy
            addLoggerProxy(ctypes.byref(cb))
        except Exception:  # the proxy only formats variadic messages; plain ones still arrive
            pass
        _CALLBACKS.append(cb)
    return _CALLBACKS[0]


class FMUSlave(Slave):
    """An FMI 2.0 co-simulation FMU loaded with fmpy."""

    def __init__(self, path: str | Path, name: str, logging_on: bool = True):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        path = Path(path)
        if not path.is_file():
            raise UserError(f"FMU {str(path)!r} (slave {name!r}) does not exist")
        self.name, self.path = name, path
        self.md = md = read_model_description(str(path))
        if md.coSimulation is None:
            raise UserError(f"FMU {str(path)!r} has no co-simulation interface")
        self.variables = {v.name: VariableInfo(v.name, v.valueReference, v.type, v.causality, v.variability,
                                               (v.unit or (v.declaredType.unit if v.declaredType else None)) or "",
                                               v.description or "", v.start) for v in md.modelVariables}
        self.feedthrough = any(u.dependencies is None or any(d.causality == "input" for d in u.dependencies)
                               for u in md.outputs)
        self.can_save_state = bool(md.coSimulation.canGetAndSetFMUstate)
        self.can_serialize = bool(md.coSimulation.canSerializeFMUstate)
        self.log_lines: list[str] = []
        self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=_extract(path),
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self._callbacks = self._make_callbacks(logging_on)
        self._bufs: dict[tuple[str, ...], tuple[Any, Any, int, np.ndarray]] = {}
        self._vbufs: dict[tuple[str, ...], tuple] = {}  # get_values' buffers (Integer / Boolean names)
        self._raw_get = self._raw_set = self._raw_step = None
        self._instantiated = False
        self._terminated = False

    def _make_callbacks(self, logging_on: bool):
        self._logging_on = logging_on
        _LIVE[self.name] = self  # fmpy's logger proxy keeps ONE Python logger: dispatch by instance name
        return _shared_callbacks()

    def _log(self, status: int, text: str) -> None:
        line = f"[{_STATUS[status] if 0 <= status < 6 else status}] {text}"
        self.log_lines.append(line)
        del self.log_lines[:-200]  # bounded memory on chatty FMUs
        log.log(logging.WARNING if status >= 1 else logging.DEBUG, "%s: %s", self.name, line)

    def _error(self, what: str, exc: Exception, n_log_before: int) -> FMUError:
        status = getattr(exc, "status", None)
        lines = self.log_lines[n_log_before:] or self.log_lines[-3:]
        msg = (f"FMU {self.name} ({self.path.name}): {what} failed"
               + (f" with fmi2{_STATUS[status]}" if isinstance(status, int) and status < 6 else f": {exc}")
               + (": " + " | ".join(lines) if lines else ""))
        return (StepDiscarded if status == 2 else FMUError)(msg)

    def _call(self, what, fn, *args):
        """``what``: the call's description for an error message, a string or a function giving
        it (built only on error: the per-step calls would spend microseconds formatting it)."""
        if self._terminated:  # the instance is freed: a call would touch freed memory (segfault)
            what = what() if callable(what) else what
            raise FMUError(f"FMU {self.name} ({self.path.name}): {what} after terminate; the instance is freed")
        n = len(self.log_lines)
        try:
            return fn(*args)
        except Exception as e:
            raise self._error(what() if callable(what) else what, e, n) from None

    def enter_init(self, t0: float, start_values: dict[str, Any] | None = None) -> None:
        self._init_log = len(self.log_lines)
        try:
            self._fmu.instantiate(callbacks=self._callbacks, loggingOn=self._logging_on)
        except Exception as e:
            raise self._error("fmi2Instantiate", e, self._init_log) from None
        self._instantiated = True
        self._raw_get, self._raw_set = self._raw("fmi2GetReal"), self._raw("fmi2SetReal")
        self._raw_step = self._raw("fmi2DoStep")
        self._call("fmi2SetupExperiment", self._fmu.setupExperiment, None, t0)
        for name, value in (start_values or {}).items():
            self._set_any(name, value)
        self._call("fmi2EnterInitializationMode", self._fmu.enterInitializationMode)

    def exit_init(self) -> None:
        n = self._init_log
        self._call("fmi2ExitInitializationMode", self._fmu.exitInitializationMode)
        bad = [ln for ln in self.log_lines[n:] if ln.startswith(("[Error]", "[Fatal]"))]
        if bad:  # pythonfmu slaves report a failed initialisation in the log (see fmus/base.py)
            raise FMUError(f"FMU {self.name} ({self.path.name}): initialisation failed: " + " | ".join(bad))

    def _set_any(self, name: str, value: Any) -> None:
        v = self.var(name)
        f = {"Real": self._fmu.setReal, "Integer": self._fmu.setInteger, "Enumeration": self._fmu.setInteger,
             "Boolean": self._fmu.setBoolean, "String": self._fmu.setString}[v.type]
        self._call(f"set {name} = {value!r}", f, [v.vr], [value])

    def _buffers(self, names: Sequence[str]):
        key = tuple(names)
        hit = self._bufs.get(key)
        if hit is None:
            from fmpy.fmi2 import fmi2Real, fmi2ValueReference
            infos = [self.var(n) for n in key]
            for i in infos:
                if i.type != "Real":
                    raise UserError(f"{self.name}.{i.name} is a {i.type}; get/set take Reals (use get_value)")
            vr = (fmi2ValueReference * len(key))(*[i.vr for i in infos])
            buf = (fmi2Real * len(key))()
            hit = (vr, buf, len(key), np.frombuffer(buf, dtype=np.float64, count=len(key)))
            self._bufs[key] = hit
        return hit

    def _raw(self, fname: str):
        """The FMU's C function itself where fmpy would only forward to it (no FMI call logger):
        the per-step calls then skip two Python layers; the status is checked here (_checked)."""
        fns = getattr(self._fmu, "_functions", None)
        if fns is None or getattr(self._fmu, "fmiCallLogger", None) is not None or fname not in fns:
            return None
        return fns[fname]

    def _checked(self, what, fn, raw, *args):
        if raw is None or self._terminated:
            return self._call(what, fn, *args)
        n = len(self.log_lines)
        status = raw(*args)
        if status > 1:  # fmi2Discard, fmi2Error, fmi2Fatal (fmi2Warning is logged, not an error)
            raise self._error(what() if callable(what) else what, _Status(status), n) from None
        return status

    def get(self, names: Sequence[str]) -> np.ndarray:
        vr, buf, n, view = self._buffers(names)
        self._checked(lambda: f"get {', '.join(names)}", self._fmu.fmi2GetReal, self._raw_get, self._fmu.component,
                      vr, n, buf)
        return view.copy()

    def set(self, names: Sequence[str], values: Iterable[float]) -> None:
        vr, buf, n, view = self._buffers(names)
        try:
            view[:] = values if isinstance(values, np.ndarray) else [float(x) for x in values]
        except (TypeError, ValueError) as e:
            raise UserError(f"{self.name}: set {', '.join(names)}: values {values!r} are not {n} numbers "
                            f"({e})") from None
        self._checked(lambda: f"set {', '.join(names)}", self._fmu.fmi2SetReal, self._raw_set, self._fmu.component,
                      vr, n, buf)

    def get_value(self, name: str) -> Any:
        v = self.var(name)
        f = {"Real": self._fmu.getReal, "Integer": self._fmu.getInteger, "Enumeration": self._fmu.getInteger,
             "Boolean": self._fmu.getBoolean, "String": self._fmu.getString}[v.type]
        return self._call(lambda: f"get {name}", f, [v.vr])[0]

    def get_values(self, names: Sequence[str]) -> list[Any]:
        """One fmi2GetInteger / fmi2GetBoolean / fmi2GetReal for ``names`` of one type (an
        observer's Integer observables every record: one call, not one per variable)."""
        key = tuple(names)
        hit = self._vbufs.get(key)
        if hit is None:
            types = {self.var(n).type for n in names}
            kind = types.pop() if len(types) == 1 else None
            if kind not in ("Integer", "Enumeration", "Boolean"):
                return [self.get_value(n) for n in names]
            from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2ValueReference
            ctype = fmi2Boolean if kind == "Boolean" else fmi2Integer
            vr = (fmi2ValueReference * len(names))(*[self.var(n).vr for n in names])
            buf = (ctype * len(names))()
            fn = self._fmu.fmi2GetBoolean if kind == "Boolean" else self._fmu.fmi2GetInteger
            hit = self._vbufs[key] = (vr, buf, len(names), fn, kind == "Boolean")
        vr, buf, n, fn, boolean = hit
        self._call(lambda: f"get {', '.join(names)}", fn, self._fmu.component, vr, n, buf)
        return [bool(x) for x in buf] if boolean else list(buf)

    def do_step(self, t: float, h: float) -> None:
        if self._raw_step is None:
            self._call(lambda: f"fmi2DoStep(t={t:.9g} s, h={h:.3g} s)", self._fmu.doStep, t, h)
        else:
            self._checked(lambda: f"fmi2DoStep(t={t:.9g} s, h={h:.3g} s)", None, self._raw_step,
                          self._fmu.component, t, h, 1)

    def _need_state(self):
        if not self.can_save_state:
            raise UserError(f"FMU {self.name} ({self.path.name}) cannot get/set its state "
                            "(canGetAndSetFMUstate=false): rollback schemes need it")

    def get_state(self) -> Any:
        self._need_state()
        return self._call("fmi2GetFMUstate", self._fmu.getFMUstate)

    def set_state(self, state: Any) -> None:
        self._need_state()
        n = len(self.log_lines)
        self._call("fmi2SetFMUstate", self._fmu.setFMUstate, state)
        bad = [ln for ln in self.log_lines[n:] if ln.startswith(("[Error]", "[Fatal]"))]
        if bad:
            raise FMUError(f"FMU {self.name}: fmi2SetFMUstate: " + " | ".join(bad))

    def free_state(self, state: Any) -> None:
        self._call("fmi2FreeFMUstate", self._fmu.freeFMUstate, state)

    def serialize_state(self, state: Any) -> bytes:
        if not self.can_serialize:
            raise UserError(f"FMU {self.name} cannot serialize its state (canSerializeFMUstate=false)")
        return self._call("fmi2SerializeFMUstate", self._fmu.serializeFMUstate, state)

    def deserialize_state(self, data: bytes) -> Any:
        return self._call("fmi2DeSerializeFMUstate", self._fmu.deSerializeFMUstate, data)

    def terminate(self) -> None:
        if self._terminated or not self._instantiated:
            return
        self._terminated = True
        if _LIVE.get(self.name) is self:
            _LIVE.pop(self.name)
        try:
            self._fmu.terminate()
        except Exception as e:
            log.warning("%s: fmi2Terminate failed: %s", self.name, e)
        try:
            # fmi2FreeInstance only (fmpy's freeInstance also dlcloses the binary): the
            # library stays loaded for the next run's instance of the same FMU
            self._fmu.fmi2FreeInstance(self._fmu.component)
        except Exception as e:
            log.warning("%s: fmi2FreeInstance failed: %s", self.name, e)


# --------------------------------------------------------------------------- in-process
class PythonSlave(Slave):
    """A pythonfmu ``Fmi2Slave`` subclass run in-process (no FMI, no version pin)."""

    def __init__(self, cls: type, name: str):
        self.name = name
        self._obj = cls(instance_name=name)  # resources=None: no build info to check
        self.variables = {v.name: VariableInfo(v.name, vr, type(v).__name__, v.causality.name,
                                               v.variability.name if v.variability else "continuous",
                                               getattr(getattr(self._obj, "meta", {}).get(v.name), "unit", "")
                                               or "", v.description or "", None)
                          for vr, v in self._obj.vars.items()}
        meta = getattr(self._obj, "meta", None)
        self.feedthrough = True if meta is None else any(m.depends_on for m in meta.values())
        self.can_save_state = True
        self.log_lines: list[str] = []

    def _drain(self) -> list[str]:
        q = self._obj.log_queue
        new = [f"[{_STATUS[int(m.status)]}] {m.msg}" for m in q]
        q.clear()
        self.log_lines.extend(new)
        return new

    def _guard(self, what: str, fn, *args):
        """Call the slave; a refused call (fmus.base.FmiRefusal: a non-OK status through an
        FMU) becomes an FMUError with the slave's log, as FMUSlave reports it."""
        from robomould.fmus.base import FmiRefusal
        try:
            return fn(*args)
        except FmiRefusal as e:
            lines = [ln for ln in self._drain() if not ln.startswith(("[OK]", "[Warning]"))]
            raise FMUError(f"slave {self.name}: {what}: " + (" | ".join(lines) or str(e))) from None

    def _check(self, what: str, discard: bool = False) -> None:
        bad = [ln for ln in self._drain() if not ln.startswith(("[OK]", "[Warning]"))]
        if bad:
            raise (StepDiscarded if discard else FMUError)(f"slave {self.name}: {what}: " + " | ".join(bad))

    def enter_init(self, t0: float, start_values: dict[str, Any] | None = None) -> None:
        for name, value in (start_values or {}).items():
            self._guard(f"set {name}", self._obj.vars[self.var(name).vr].setter, value)
        self._guard("setup experiment", self._obj.setup_experiment, t0)
        self._guard("enter initialisation", self._obj.enter_initialization_mode)

    def exit_init(self) -> None:
        self._guard("initialisation", self._obj.exit_initialization_mode)
        self._check("initialisation")

    def do_step(self, t: float, h: float) -> None:
        ok = self._guard(f"do_step(t={t:.9g}, h={h:.3g})", self._obj.do_step, t, h)
        if not ok:
            self._check(f"do_step(t={t:.9g}, h={h:.3g})", discard=True)
            raise StepDiscarded(f"slave {self.name}: step t={t:.9g} s refused")
        self._drain()

    def get(self, names: Sequence[str]) -> np.ndarray:
        return np.array([float(self._obj.vars[self.var(n).vr].getter()) for n in names])

    def set(self, names: Sequence[str], values: Iterable[float]) -> None:
        for n, x in zip(names, values):
            self._guard(f"set {n}", self._obj.vars[self.var(n).vr].setter, float(x))

    def get_value(self, name: str) -> Any:
        return self._obj.vars[self.var(name).vr].getter()

    def get_state(self) -> Any:
        s = self._guard("get state", self._obj._get_fmu_state)
        self._check("get state")
        return s

    def set_state(self, state: Any) -> None:
        self._guard("set state", self._obj._set_fmu_state, state)
        self._check("set state")

    def serialize_state(self, state: Any) -> bytes:
        return type(self._obj)._fmu_state_to_bytes(state)

    def deserialize_state(self, data: bytes) -> Any:
        return type(self._obj)._fmu_state_from_bytes(data)

    def terminate(self) -> None:
        self._guard("terminate", self._obj.terminate)
        self._drain()
