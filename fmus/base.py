"""Base adapter for robomould's pythonfmu slaves (FMI 2.0 co-simulation).

A subclass declares its variables in ``__init__`` with :meth:`RobomouldSlave.real` /
:meth:`RobomouldSlave.vector` (unit, causality, variability, start, allowed range,
feedthrough) and implements

- ``model_setup(t0)``       — build the model from the parameters (after initialisation),
- ``model_step(t, h)``      — advance the model over one communication step,
- ``model_state()`` / ``set_model_state(s)`` — the FULL internal state (numpy arrays,
  RNG state, ...); the base deep-copies it on get and on set, so a saved FMU state is
  never aliased by the running model and can be restored any number of times.

Robustness contract (pythonfmu 0.7 turns any Python exception into fmi2Fatal and then
releases the Python instance, so a later call would touch freed memory): no callback of
this class ever raises after construction.  Instead:

- a NaN / out-of-range input or a model failure refuses the step: ``fmi2DoStep`` returns
  **fmi2Discard** (the only non-OK status pythonfmu lets a step return) and the log says
  what, where and when (status Error for a failure, Discard for a refused input);
- a bad parameter or a failing ``model_setup`` is logged with status Error at
  initialisation and every later step is refused (Discard) with the same message;
- only construction may raise (then ``fmi2Instantiate`` returns NULL and the host's
  logger gets the message) — used to refuse a robomould version mismatch.

Version pinning: the build (fmus/build.py) writes ``resources/robomould_build.json``;
at instantiation the slave compares its ``robomould_version`` with the installed one
(``master.provenance.robomould_version()``) and refuses to run on a mismatch.
"""
from __future__ import annotations

import copy
import ctypes
import json
import math
import pickle
import sys
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, String

__all__ = ["RobomouldSlave", "StepRefused", "VarMeta", "BUILD_INFO_FILE", "building"]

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
        if "logger" in kwargs:  # created by the pythonfmu binary, after its findClass
            _return_module_dict_reference(type(self).__module__)
        self.meta: dict[str, VarMeta] = {}
        self._val: dict[str, Any] = {}
        self._failure: _Failure | None = None
        self._initialized = False
        self._t = 0.0
        doc = (type(self).__doc__ or "").strip().split("\n\n")[0]
        if doc:
            self.description = " ".join(doc.split())
        self.build_info = self._read_build_info()
        self.string("robomould_version", causality="local", variability="constant",
                    start=self.build_info.get("robomould_version", "unknown"),
                    description="robomould version that built this FMU (must equal the installed one)")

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
    # The variable objects, not their getters, are kept: a model may replace a getter later.
    def _real_vars(self) -> dict[int, Real]:
        cached = self.__dict__.get("_reals")
        if cached is None or cached[0] != len(self.vars):  # rebuilt if a variable was registered since
            cached = self._reals = (len(self.vars), {vr: v for vr, v in self.vars.items() if isinstance(v, Real)})
        return cached[1]

    def get_real(self, vrs):
        reals = self._real_vars()
        try:
            return [float(reals[vr].getter()) for vr in vrs]
        except KeyError:  # not a Real: pythonfmu's own call names the variable in its error
            return super().get_real(vrs)

    def set_real(self, vrs, values):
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
        try:
            for vr, x in zip(vrs, values):
                reals[vr].setter(x)
        except KeyError:  # as pythonfmu's: the values before the bad reference are set
            super().set_real(vrs, values)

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
            self._fail(f"set {name}", f"parameter {name} is fixed: it cannot change after initialisation "
                       f"(tried {value!r})")
            return
        self._val[name] = value  # range/NaN checked before the step (a setter must not raise)

    # ------------------------------------------------------------------ logging / failure
    def _fail(self, where: str, message: str) -> None:
        self._failure = _Failure(where, message)
        self.log(f"{self.instance_name}: {where}: {message}", status=Fmi2Status.error)

    def _bad_values(self, causalities: tuple[str, ...]) -> list[str]:
        bad = []
        key = (causalities, len(self.meta))
        checked = self.__dict__.setdefault("_checked", {}).get(key)
        if checked is None:  # the numeric variables of these causalities, listed once (checked every step)
            checked = self._checked[key] = [(name, m) for name, m in self.meta.items()
                                            if m.causality in causalities and m.kind in ("Real", "Integer")]
        val = self._val
        for name, m in checked:
            v = val[name]
            if isinstance(v, float) and not math.isfinite(v):
                bad.append(f"{name} = {v!r} is not finite (allowed [{m.lo}, {m.hi}] {m.unit or ''})")
            elif not (m.lo <= v <= m.hi):
                bad.append(f"{name} = {v!r} {m.unit or ''} out of range, allowed [{m.lo}, {m.hi}]")
        return bad

    # ------------------------------------------------------------------ FMI callbacks
    def exit_initialization_mode(self):
        try:
            bad = self._bad_values(("parameter",))
            if bad:
                self._fail("initialisation", "bad parameter: " + "; ".join(bad))
                return
            self.model_setup(self._t)
            self._initialized = True
        except Exception as e:  # never raise into pythonfmu (see module doc)
            self._fail("initialisation", f"{type(e).__name__}: {e} [{_where(e)}]")

    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        self._t = float(start_time)

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._failure is not None:
            self.log(f"{self.instance_name}: step at t={current_time:.9g} s refused: earlier failure in "
                     f"{self._failure.where}: {self._failure.message}", status=Fmi2Status.error)
            return False
        if not self._initialized:
            self.log(f"{self.instance_name}: do_step before initialisation", status=Fmi2Status.error)
            return False
        bad = self._bad_values(("input",))
        if bad:
            self.log(f"{self.instance_name}: step t={current_time:.9g} s, h={step_size:.3g} s refused: bad input: "
                     + "; ".join(bad), status=Fmi2Status.discard)
            return False
        try:
            self.model_step(float(current_time), float(step_size))
        except StepRefused as e:
            self.log(f"{self.instance_name}: step t={current_time:.9g} s refused: {e}", status=Fmi2Status.discard)
            return False
        except Exception as e:
            self._fail(f"step t={current_time:.9g} s h={step_size:.3g} s", f"{type(e).__name__}: {e} [{_where(e)}]")
            return False
        self._t = float(current_time) + float(step_size)
        return True

    def terminate(self):
        try:
            self.model_terminate()
        except Exception as e:
            self.log(f"{self.instance_name}: terminate: {type(e).__name__}: {e}", status=Fmi2Status.error)

    # pythonfmu asks for a state object; ours is a deep copy of every value and of the model
    def _get_fmu_state(self) -> dict[str, Any]:
        try:
            return {"class": type(self).__name__, "values": copy.deepcopy(self._val),
                    "model": copy.deepcopy(self.model_state()), "t": self._t,
                    "initialized": self._initialized, "failure": copy.deepcopy(self._failure)}
        except Exception as e:
            self._fail("get FMU state", f"{type(e).__name__}: {e} [{_where(e)}]")
            return {"invalid": f"state capture failed: {e}"}

    def _set_fmu_state(self, state: dict[str, Any]):
        try:
            if "invalid" in state:
                raise ValueError(state["invalid"])
            if state.get("class") != type(self).__name__:
                raise ValueError(f"state of {state.get('class')!r} given to {type(self).__name__}")
            self._val = copy.deepcopy(state["values"])
            self._t = state["t"]
            self._initialized = state["initialized"]
            self._failure = copy.deepcopy(state["failure"])
            self.set_model_state(copy.deepcopy(state["model"]))
        except Exception as e:
            self._fail("set FMU state", f"{type(e).__name__}: {e} [{_where(e)}]")

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict[str, Any]:
        try:
            state = pickle.loads(data)
            return state if isinstance(state, dict) else {"invalid": "serialized state is not a robomould state"}
        except Exception as e:  # a corrupt buffer is reported at set-state time
            return {"invalid": f"cannot deserialize FMU state: {type(e).__name__}: {e}"}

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


def _where(e: BaseException) -> str:
    tb = traceback.extract_tb(e.__traceback__)
    if not tb:
        return "?"
    fr = tb[-1]
    return f"{Path(fr.filename).name}:{fr.lineno} in {fr.name}"
