"""The tests' one wrapper of an FMU instance through FMPy's low-level classes.

Independent of the project's runtime: it drives the FMI C API exactly as any importer
would (FMPy's ctypes bindings), by variable name: ``Instance`` (FMI 2.0 and 3.0, Model
Exchange and Co-Simulation, a project model by name or any .fmu by path), ``instance`` (the
same as a context manager) and ``evaluate`` (outputs at t = 0).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from ctypes import POINTER, byref, c_bool, c_double, c_int, c_void_p
from typing import Any

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2EventInfo,
)
from fmpy.fmi3 import FMU3Model, FMU3Slave
from fmpy.logging import addLoggerProxy

from orchestrator.common.paths import fmu_path

# FMI 2.0 logging.  FMPy's native proxy (which formats the C varargs) keeps ONE Python target
# for the whole process, re-pointed by every addLoggerProxy call, so a target that is freed
# later (e.g. with the instance that registered it) crashes the next FMU that logs through
# any proxy.  The one target here lives as long as the process and dispatches each message
# to the sink registered for its componentEnvironment; messages of other instances (FMPy's
# default callbacks) are printed as FMPy does.
_SINKS: dict[int, list[str]] = {}
_KEEP: list[fmi2CallbackFunctions] = []   # an FMU may keep the pointer to its callbacks


def _dispatch2(env: Any, inst: bytes, status: int, cat: bytes, msg: bytes) -> None:
    text = msg.decode("utf-8", "replace")
    sink = _SINKS.get(int(env or 0))
    if sink is None:
        print(f"[{status}] {text}")
    else:
        sink.append(text)


_LOGGER2 = fmi2CallbackLoggerTYPE(_dispatch2)


def fmi2_callbacks(sink: list[str]) -> fmi2CallbackFunctions:
    """FMI 2.0 callbacks whose logger appends every message to ``sink``."""
    key = len(_KEEP) + 1
    cb = fmi2CallbackFunctions()
    cb.logger = _LOGGER2
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    cb.componentEnvironment = key
    addLoggerProxy(byref(cb))   # the process-wide target becomes _LOGGER2 (never freed)
    _SINKS[key] = sink
    _KEEP.append(cb)
    return cb


class Instance:
    """One FMU instance addressed by variable names (FMI 2.0 or 3.0, ME or CS).

    ``model`` is a project model name (``build/fmus``, orchestrator.common.paths.fmu_path) or the
    path of an .fmu file (e.g. a test model built in a temporary directory).  Every message the
    FMU passes to its logger is appended to ``messages``.  ``initialized`` becomes true once
    initialization mode has been left; only then does ``close`` call Terminate (so an instance
    whose initialization failed is just freed).
    """

    def __init__(self, model: str | os.PathLike[str], fmi_version: str = "2", kind: str = "ME",
                 name: str = "inst", unzipdir: str | None = None) -> None:
        path = str(model if _is_fmu_file(model) else fmu_path(str(model), fmi_version))
        self.md = read_model_description(path)
        self._own_dir = unzipdir is None
        self.unzipdir = unzipdir or extract(path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.fmi_version = fmi_version
        self.kind = kind
        self.initialized = False
        ident = (self.md.modelExchange if kind == "ME" else self.md.coSimulation).modelIdentifier
        args = {"guid": self.md.guid, "unzipDirectory": self.unzipdir,
                "modelIdentifier": ident, "instanceName": name}
        self.messages: list[str] = []   # everything the FMU passed to its logger
        if fmi_version == "2":
            self.fmu = (FMU2Model if kind == "ME" else FMU2Slave)(**args)
            self.fmu.instantiate(loggingOn=False, callbacks=fmi2_callbacks(self.messages))
            self._real = (self.fmu.setReal, self.fmu.getReal)
            self._int = (self.fmu.setInteger, self.fmu.getInteger)
        else:
            def log3(env: Any, status: int, cat: bytes, msg: bytes) -> None:
                self.messages.append(msg.decode("utf-8", "replace"))

            # FMI 3.0 has no process-wide slot: FMPy keeps the callback on the FMU object
            self.fmu = (FMU3Model if kind == "ME" else FMU3Slave)(**args)
            self.fmu.instantiate(loggingOn=False, logMessage=log3)
            self._real = (self.fmu.setFloat64, self.fmu.getFloat64)
            self._int = (self.fmu.setInt32, self.fmu.getInt32)

    def vr(self, name: str) -> int:
        return int(self.vars[name].valueReference)

    def set(self, values: Mapping[str, float | int | bool] | None = None, /,
            **named: float | bool) -> None:
        """Sets variables by name, from a mapping and/or keywords, one call per variable."""
        for name, value in {**(values or {}), **named}.items():
            v = self.vars[name]
            if v.type in ("Real", "Float64"):
                self._real[0]([v.valueReference], [float(value)])
            elif v.type in ("Integer", "Int32"):
                self._int[0]([v.valueReference], [int(value)])
            else:
                self.fmu.setBoolean([v.valueReference], [bool(value)])

    def get(self, name: str) -> float:
        v = self.vars[name]
        if v.type in ("Real", "Float64"):
            return float(self._real[1]([v.valueReference])[0])
        if v.type in ("Integer", "Int32"):
            return float(self._int[1]([v.valueReference])[0])
        return float(self.fmu.getBoolean([v.valueReference])[0])

    def set_reals(self, names: Sequence[str], values: Sequence[float]) -> None:
        """Real variables set in one call (the order of ``names``)."""
        self._real[0]([self.vars[n].valueReference for n in names], list(values))

    def reals(self, *names: str) -> list[float]:
        """Real variables read in one call."""
        return list(self._real[1]([self.vars[n].valueReference for n in names]))

    def initialize(self, start_time: float = 0.0, /, **params: float | bool) -> None:
        """Initialization with ``params`` set first (FMI 2.0: after SetupExperiment); Model
        Exchange continues to continuous-time mode."""
        if self.fmi_version == "2":
            self.fmu.setupExperiment(startTime=start_time)
            self.set(params)
            self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()
            self.initialized = True
            if self.kind == "ME":
                self.fmu.newDiscreteStates()
                self.fmu.enterContinuousTimeMode()
        else:
            self.set(params)
            self.fmu.enterInitializationMode(startTime=start_time)
            self.fmu.exitInitializationMode()
            self.initialized = True
            if self.kind == "ME":
                self.fmu.updateDiscreteStates()
                self.fmu.enterContinuousTimeMode()

    def step(self, t: float, h: float) -> None:
        """Co-Simulation: DoStep from t over h."""
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def reset(self) -> None:
        """Reset: back to the instantiated state with the start values."""
        self.fmu.reset()
        self.initialized = False

    def close(self) -> None:
        try:
            if self.initialized:   # Terminate is not allowed before initialization
                self.fmu.terminate()
        finally:
            self.fmu.freeInstance()
            if self._own_dir:
                shutil.rmtree(self.unzipdir, ignore_errors=True)


def _is_fmu_file(model: str | os.PathLike[str]) -> bool:
    return isinstance(model, os.PathLike) or str(model).endswith(".fmu")


def fmu_file(model: str, fmi_version: str = "2") -> str:
    """The built project FMU of a model as a string path (for FMPy, libcosim, zipfile)."""
    return str(fmu_path(model, fmi_version))


@contextmanager
def instance(model: str | os.PathLike[str], fmi_version: str = "2", kind: str = "ME",
             params: Mapping[str, Any] | None = None, initialize: bool = True,
             **kwargs: Any) -> Iterator[Instance]:
    inst = Instance(model, fmi_version, kind, **kwargs)
    try:
        if params:
            inst.set(params)
        if initialize:
            inst.initialize()
        yield inst
    finally:
        inst.close()


def evaluate(model: str, values: Mapping[str, Any], outputs: list[str],
             fmi_version: str = "2") -> dict[str, float]:
    """Outputs of a model at t = 0 for the given parameters/inputs/start values."""
    with instance(model, fmi_version, "ME", params=values) as inst:
        return {name: inst.get(name) for name in outputs}



def raw_do_step(inst: Instance) -> Callable[[float, float], int]:
    """``step(t, h) -> status``: the FMU's fmi2DoStep / fmi3DoStep called directly through
    ctypes (no FMPy wrapper, logging or exception per call), for tight loops of 10^6 steps.
    The status is the C return value (0: OK, 3: error)."""
    dll, c = inst.fmu.dll, inst.fmu.component
    if inst.fmi_version == "2":
        f2 = dll.fmi2DoStep
        f2.argtypes = [c_void_p, c_double, c_double, c_int]
        f2.restype = c_int
        return lambda t, h: f2(c, t, h, 1)
    f3 = dll.fmi3DoStep
    f3.argtypes = [c_void_p, c_double, c_double, c_bool, *[POINTER(c_bool)] * 3,
                   POINTER(c_double)]
    f3.restype = c_int
    flags = [byref(c_bool()) for _ in range(3)]
    last = byref(c_double())
    return lambda t, h: f3(c, t, h, True, *flags, last)


def raw_time_event(inst: Instance) -> Callable[[float], tuple[int, float]]:
    """Model Exchange: ``event(t) -> (status, nextEventTime)`` makes one event iteration at
    time t as a fixed-step importer does (SetTime(t), EnterEventMode, NewDiscreteStates /
    UpdateDiscreteStates, EnterContinuousTimeMode), the C functions called through ctypes;
    the status is the first non-zero one (0: all OK); nextEventTime is NaN when undefined."""
    dll, c = inst.fmu.dll, inst.fmu.component
    v = inst.fmi_version
    set_time, enter_event, enter_cont = (getattr(dll, f"fmi{v}{n}") for n in
                                         ("SetTime", "EnterEventMode", "EnterContinuousTimeMode"))
    set_time.argtypes = [c_void_p, c_double]
    for f in (set_time, enter_event, enter_cont):
        f.restype = c_int
    enter_event.argtypes = enter_cont.argtypes = [c_void_p]
    if v == "2":
        info = fmi2EventInfo()
        update = dll.fmi2NewDiscreteStates
        update.argtypes = [c_void_p, POINTER(fmi2EventInfo)]
        update.restype = c_int
        ref = byref(info)

        def event2(t: float) -> tuple[int, float]:
            status = (set_time(c, t) or enter_event(c) or update(c, ref) or enter_cont(c))
            return status, info.nextEventTime if info.nextEventTimeDefined else float("nan")
        return event2
    flags = [c_bool() for _ in range(5)]
    next_time = c_double()
    update3 = dll.fmi3UpdateDiscreteStates
    update3.argtypes = [c_void_p, *[POINTER(c_bool)] * 5, POINTER(c_double)]
    update3.restype = c_int
    refs = [byref(f) for f in flags] + [byref(next_time)]

    def event3(t: float) -> tuple[int, float]:
        status = (set_time(c, t) or enter_event(c) or update3(c, *refs) or enter_cont(c))
        return status, next_time.value if flags[4].value else float("nan")
    return event3
