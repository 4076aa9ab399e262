"""The co-simulation master: configures the native inner loop and reads its results.

:func:`simulate` takes a checked :class:`~orchestrator.cosim.system.System`, extracts its FMUs,
builds (on demand) and loads ``build/native/master.so`` (``orchestrator/cosim/native/master.c``,
SUNDIALS CVODE linked statically from ``build/sundials``), hands it the FMU binaries, start
values, the value slots and input ports, the continuous schedule, the signal and noise tables
and the time events, runs it and returns the recorded time series as a :class:`Result`.
No Python runs inside the loop.

A run that an FMU ends early (it asks to terminate) returns its results up to that time with
``Result.status == "terminated"`` and the reason in ``Result.stop_reason``; a run that fails
raises :class:`MasterError`, which carries the results computed before the failure
(``MasterError.result``, status ``"failed"``) and the time of the failing FMI call.
"""

from __future__ import annotations

import ctypes
import math
import os
import shutil
import subprocess
import tempfile
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import fmpy
import numpy as np

from codegen import cbuild
from codegen.cbuild import SharedLibrary
from orchestrator.common.errors import ExoError
from orchestrator.common.paths import BUILD_DIR, REPO_ROOT
from orchestrator.cosim.system import Ref, System

NATIVE_SRC = Path(__file__).resolve().parent / "native" / "master.c"
NATIVE_SOURCES = (NATIVE_SRC, NATIVE_SRC.with_name("rosw.c"), NATIVE_SRC.with_name("rosw.h"),
                  NATIVE_SRC.with_name("fmi3_adapter.c"), NATIVE_SRC.with_name("fmi_api.h"))
NATIVE_DIR = BUILD_DIR / "native"
SUNDIALS_DIR = BUILD_DIR / "sundials" / "usr"
SUNDIALS_LIB = SUNDIALS_DIR / "lib" / "x86_64-linux-gnu" / "libsundials_cvode.a"
FMI_HEADERS = Path(os.path.dirname(fmpy.__file__)) / "c-code"
CFLAGS = cbuild.NATIVE.library_flags
"""The flags of the native master (codegen/cbuild.py, profile ``NATIVE``)."""

_TYPE_CODE = {"Real": 0, "Integer": 1, "Boolean": 2}
_ELEMENT_CODE = 3
"""The type code of a Float64 array element (native/master.c, TYPE_REAL_ELEMENT)."""
_MODE_CODE = {"zoh": 0, "linear": 1}
STAT_NAMES = ("rows", "rhs_evaluations", "steps", "state_events", "step_events", "time_events",
              "cs_steps", "solver_restarts", "root_evaluations", "final_time",
              "jacobian_evaluations", "jacobian_reuses", "event_iterations", "parameter_changes",
              "error_test_failures", "convergence_failures", "skipped_event_iterations")
OPTIONS = {"state_slots": 1, "cache": 2, "merge_events": 4, "jacobian_cache": 8,
           "initial_step": 16, "continuous_inputs": 32, "sampled_reads": 64}
"""Speed options of the native loop (orchestrator/cosim/native/master.c, OPT_*); all on by
default, ``simulate(..., options=0)`` runs the plain path (kept to measure against)."""
ALL_OPTIONS = sum(OPTIONS.values())


class MasterError(ExoError, RuntimeError):
    """The native loop stopped with an error (its message names the FMU, the FMI function and
    the time). ``result``: what was computed before the failure (the rows up to it, status
    "failed"; None when the run did not start); ``time``: the time of the failure (None when
    it happened before the run); ``written``: the metrics.json of the failed run, once
    :func:`run_system` wrote its results."""

    def __init__(self, message: str, result: Result | None = None,
                 time: float | None = None) -> None:
        super().__init__(message)
        self.result = result
        self.time = time
        self.written: Path | None = None


def native_library() -> SharedLibrary:
    """The native master as a :class:`~codegen.cbuild.SharedLibrary`: profile ``NATIVE``,
    SUNDIALS CVODE linked statically (its symbols kept out of the export table)."""
    return SharedLibrary(
        sources=tuple(p for p in NATIVE_SOURCES if p.suffix == ".c"),
        profile=cbuild.NATIVE,
        include_dirs=(SUNDIALS_DIR / "include", FMI_HEADERS),
        libraries=(str(SUNDIALS_LIB), "-Wl,--exclude-libs,ALL", "-ldl"),
        headers=tuple(p for p in NATIVE_SOURCES if p.suffix == ".h"),
        what="the native master",
    )


def build_native(force: bool = False) -> Path:
    """Compile ``build/native/master.so`` when its inputs changed (or ``force``)."""
    if not SUNDIALS_LIB.is_file():
        script = REPO_ROOT / "tools" / "fetch_sundials.sh"
        proc = subprocess.run(["bash", str(script)], capture_output=True, text=True, check=False)
        if proc.returncode != 0 or not SUNDIALS_LIB.is_file():
            raise MasterError(f"SUNDIALS is missing ({SUNDIALS_LIB}) and {script} failed:\n"
                              f"{proc.stderr}")
    try:
        return native_library().stamped(NATIVE_DIR / "master.so", force=force)
    except cbuild.CompileError as exc:
        raise MasterError(str(exc)) from exc


_LIB: ctypes.CDLL | None = None


def _lib() -> ctypes.CDLL:
    global _LIB
    if _LIB is None:
        lib = ctypes.CDLL(str(build_native()))
        P, D, I, U, S = (ctypes.c_void_p, ctypes.c_double, ctypes.c_int, ctypes.c_uint,
                         ctypes.c_size_t)
        C = ctypes.c_char_p
        DP, IP = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
        sig = {
            "exo_master_new": (P, []),
            "exo_master_error": (C, [P]),
            "exo_master_error_time": (D, [P]),
            "exo_master_stop_reason": (C, [P]),
            "exo_master_set_cs_outputs": (I, [P, I, I]),
            "exo_master_add_array": (I, [P, I, U, S, DP]),
            "exo_master_add_fmu": (I, [P, C, C, C, C, C, I, S, S, D]),
            "exo_master_set_fmi_version": (I, [P, I, I]),
            "exo_master_set_start": (I, [P, I, I, U, D]),
            "exo_master_add_table": (I, [P, DP, DP, S, I]),
            "exo_master_add_slot": (I, [P, I, I, U, I]),
            "exo_master_add_param_event": (I, [P, D, I, I, U, D]),
            "exo_master_set_options": (None, [P, I]),
            "exo_master_set_solver": (I, [P, I]),
            "exo_master_set_port_discrete": (I, [P, I]),
            "exo_master_add_port": (I, [P, I, I, U, I, I, I]),
            "exo_master_set_schedule": (I, [P, IP, S]),
            "exo_master_add_record": (I, [P, I, I, U]),
            "exo_master_set_event_times": (I, [P, DP, S]),
            "exo_master_run": (I, [P, D, D, D, D, D, D, DP, S, DP]),
            "exo_master_free": (None, [P]),
        }
        for name, (res, args) in sig.items():
            fn = getattr(lib, name)
            fn.restype = res
            fn.argtypes = args
        _LIB = lib
    return _LIB


RUN_STATUSES = ("completed", "terminated", "stopped_early", "failed")
"""How a run ended: at its stop time; where an FMU asked to terminate; at the last
communication point before the stop time of an FMU that cannot shorten its step; with an
error (:class:`MasterError`)."""


@dataclass
class Result:
    """Recorded time series (``time`` and one column per recorded variable) and run data."""

    time: np.ndarray
    values: dict[str, np.ndarray]
    stats: dict[str, float]
    wall_time: float
    config: dict[str, Any] = field(default_factory=dict)
    status: str = "completed"
    """One of :data:`RUN_STATUSES`."""
    stop_reason: str = ""
    """Why the run ended before its stop time ("" when it did not), or the error."""
    end_time: float = math.nan
    """Where the run ended: the stop time, the time of the termination or failure."""

    def __getitem__(self, name: str) -> np.ndarray:
        return self.time if name == "time" else self.values[name]

    @property
    def real_time_factor(self) -> float:
        span = float(self.time[-1] - self.time[0]) if len(self.time) > 1 else 0.0
        return span / self.wall_time if self.wall_time > 0 else float("inf")


def _extract_runtime(fmu: Path, dest: Path) -> None:
    """Unpack what running the FMU needs: ``binaries/`` (the shared library and any library
    next to it) and ``resources/`` (its resource URI). Sources, documentation and the XML
    (already read by the system loader) stay in the archive: unpacking the whole FMU was
    most of a short run's set-up time. One copy per instance, so FMUs that keep globals run
    as separate instances."""
    with zipfile.ZipFile(fmu) as zf:
        members = [n for n in zf.namelist() if n.startswith(("binaries/", "resources/"))]
        zf.extractall(dest, members)
    (dest / "resources").mkdir(parents=True, exist_ok=True)


_PLATFORM = {"2": "linux64", "3": "x86_64-linux"}   # binaries/<platform>/ of FMI 2.0 / 3.0


def _binary(unzipdir: Path, identifier: str, version: str = "2") -> Path:
    path = unzipdir / "binaries" / _PLATFORM[version] / f"{identifier}.so"
    if not path.is_file():
        raise MasterError(f"{path} does not exist (the FMU has no {_PLATFORM[version]} "
                          "binary)")
    return path


def _ptr(a: np.ndarray) -> Any:
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


SOLVER_CODES = {"cvode": 0, "ros34pw2": 1, "ros23": 2}
SOLVER_METHODS = {
    "cvode": "SUNDIALS CVODE BDF, Newton, dense direct, restarted at events",
    "ros34pw2": "Rosenbrock-W ROS34PW2 (Rang & Angermann 2005, order 3(2)), lagged "
                "difference-quotient Jacobian, dense LU with partial pivoting",
    "ros23": "Rosenbrock-W pair of MATLAB's ode23s (Shampine & Reichelt 1997, order 2(3)), "
             "lagged difference-quotient Jacobian, dense LU with partial pivoting",
}


def simulate(system: System, record: list[Ref] | None = None,
             options: int = ALL_OPTIONS, solver: str | None = None) -> Result:
    """Run ``system`` from its start to its stop time; record ``record`` (default: the
    system's ``[record]`` list) every ``output_interval``. ``options``: the native loop's
    speed options (:data:`OPTIONS`, bits; 0 = the plain path); ``solver``: "cvode" or
    "rosw" instead of the system's :attr:`~orchestrator.cosim.system.System.integrator`."""
    integrator = _integrator(system, solver)
    lib = _lib()
    refs = list(record if record is not None else system.record)
    run = _NativeRun(lib, system, options, integrator)
    try:
        run.add_fmus()
        slots = run.add_slots()
        ports, breakpoints = run.add_ports(slots)
        run.set_schedule(slots, ports)
        run.set_event_times(breakpoints)
        run.add_parameter_events()
        run.add_records(refs)
        result = run.run(refs)
    finally:
        run.free()
    result.config["solver"] = integrator
    return result


def _integrator(system: System, solver: str | None) -> str:
    """The integrator that runs: ``solver`` if given, else the system's; checked."""
    integrator = solver or system.integrator
    if integrator not in SOLVER_CODES:
        raise MasterError(f"unknown solver {integrator!r} (one of {', '.join(SOLVER_CODES)})")
    return integrator


class _NativeRun:
    """One instance of the native loop (``exo_master_*``) being configured for ``system``:
    the stages of :func:`simulate`, the FMUs' unpacked copies (a temporary directory) and
    the arrays the loop reads while it runs."""

    def __init__(self, lib: ctypes.CDLL, system: System, options: int, integrator: str
                 ) -> None:
        self.lib = lib
        self.system = system
        self.index = {n: k for k, n in enumerate(system.fmus)}
        self.tmp = Path(tempfile.mkdtemp(prefix="exo-master-"))
        self.m = lib.exo_master_new()
        lib.exo_master_set_options(self.m, int(options))
        lib.exo_master_set_solver(self.m, SOLVER_CODES[integrator])
        self.keep: list[Any] = []
        self.first_element: dict[tuple[str, str], int] = {}
        """(FMU, array) -> the loop's number of its first element (exo_master_add_array)."""

    def free(self) -> None:
        self.lib.exo_master_free(self.m)
        shutil.rmtree(self.tmp, ignore_errors=True)

    def check(self, rc: int, what: str) -> int:
        """``rc``, or MasterError with the loop's message when it is negative."""
        if rc < 0:
            raise MasterError(f"{what}: {self._error()}")
        return rc

    def _error(self) -> str:
        return self.lib.exo_master_error(self.m).decode(errors="replace")

    def var(self, ref: Ref) -> tuple[int, int, int]:
        """(FMU index, type code, value reference) of a variable; an array element's "value
        reference" is the loop's element number."""
        v = self.system.fmus[ref.fmu].variables[ref.var]
        return (self.index[ref.fmu], *self._code(ref.fmu, v))

    def _code(self, fmu: str, v: Any) -> tuple[int, int]:
        if v.array is not None:
            return _ELEMENT_CODE, self.first_element[(fmu, v.array)] + v.index
        return _TYPE_CODE[v.type], v.vr

    def add_fmus(self) -> None:
        """Unpack and load every FMU (binary, resources, kind, sizes, period) and set its
        start values."""
        lib, m = self.lib, self.m
        for name, inst in self.system.fmus.items():
            unzip = self.tmp / name
            _extract_runtime(inst.path, unzip)
            so = _binary(unzip, inst.identifier, inst.fmi_version)
            resources = (unzip / "resources").resolve()
            # FMI 2.0 takes the resources as a file URI, FMI 3.0 as a directory path
            uri = resources.as_uri() if inst.fmi_version == "2" else f"{resources}{os.sep}"
            k = self.check(lib.exo_master_add_fmu(
                m, name.encode(), str(so).encode(), inst.identifier.encode(), inst.guid.encode(),
                uri.encode(), 0 if inst.kind == "ME" else 1, inst.n_states,
                inst.n_event_indicators, float(inst.period or 0.0)), f"FMU {name}")
            self.check(lib.exo_master_set_fmi_version(m, k, int(inst.fmi_version)), f"FMU {name}")
            if inst.kind == "CS":
                self.check(lib.exo_master_set_cs_outputs(m, k, int(inst.cs_outputs == "step_end")),
                           f"FMU {name}")
            for array in inst.arrays.values():
                start = np.ascontiguousarray(array.start if array.start is not None
                                             else np.zeros(array.size), dtype=float)
                self.first_element[(name, array.name)] = self.check(lib.exo_master_add_array(
                    m, k, array.vr, array.size, _ptr(start)), f"array {name}.{array.name}")
            for v, value in inst.start_values():
                self.check(lib.exo_master_set_start(m, k, *self._code(name, v), float(value)),
                           f"start value {name}.{v.name}")

    def add_slots(self) -> dict[Ref, int]:
        """A value slot for every connection source (an output that is a state, or an alias
        of one, is read from the state vector); returns output -> slot."""
        slot: dict[Ref, int] = {}
        for src, _ in self.system.connections:
            if src not in slot:
                slot[src] = self.check(self.lib.exo_master_add_slot(
                    self.m, *self.var(src), self._state_index(src)), f"slot {src}")
        return slot

    def _state_index(self, src: Ref) -> int:
        """Index of ``src`` in its FMU's state vector (itself or an alias: same value
        reference), -1 when it is not a state."""
        inst = self.system.fmus[src.fmu]
        states = inst.states
        if inst.variables[src.var].array is not None:
            return -1                  # array elements are read with fmi3GetFloat64
        if src.var in states:
            return states.index(src.var)
        vrs = [inst.variables[n].vr for n in states]
        vr = inst.variables[src.var].vr
        return vrs.index(vr) if vr in vrs else -1

    def add_table(self, tb: Any) -> int:
        """Hand a signal or noise table to the loop (kept alive while it runs)."""
        t = np.ascontiguousarray(tb.t, dtype=float)
        v = np.ascontiguousarray(tb.v, dtype=float)
        self.keep.extend((t, v))
        return self.check(self.lib.exo_master_add_table(self.m, _ptr(t), _ptr(v), len(t),
                                                        _MODE_CODE[tb.mode]), "signal table")

    def add_ports(self, slot: dict[Ref, int]) -> tuple[dict[Ref, int], list[np.ndarray]]:
        """An input port for every driven input (its connection's slot, signal table, noise
        table; discrete inputs marked); returns input -> port and the breakpoints of the
        signals that drive ME FMUs (time events)."""
        system, lib, m = self.system, self.lib, self.m
        src_of = {dst: src for src, dst in system.connections}
        sig_of = {ref: tb for ref, tb, _ in system.signals}
        noise_of = {ref: tb for ref, tb, _ in system.noise}
        port: dict[Ref, int] = {}
        events: list[np.ndarray] = []
        for ref in sorted(set(src_of) | set(sig_of) | set(noise_of), key=str):
            s = slot[src_of[ref]] if ref in src_of else -1
            ts = self.add_table(sig_of[ref]) if ref in sig_of else -1
            tn = self.add_table(noise_of[ref]) if ref in noise_of else -1
            if ref in sig_of and system.fmus[ref.fmu].kind == "ME":
                events.append(sig_of[ref].breakpoints)
            port[ref] = self.check(lib.exo_master_add_port(m, *self.var(ref), s, ts, tn),
                                   f"port {ref}")
            if system.fmus[ref.fmu].variables[ref.var].variability == "discrete":
                self.check(lib.exo_master_set_port_discrete(m, port[ref]), f"port {ref}")
        return port, events

    def set_schedule(self, slot: dict[Ref, int], port: dict[Ref, int]) -> None:
        """The continuous-phase order of reads (slots) and writes (ports, as -port - 1)."""
        ops = [slot[ref] if kind == "get" else -port[ref] - 1
               for kind, ref in self.system.schedule]
        ops_arr = (ctypes.c_int * max(1, len(ops)))(*ops)
        self.check(self.lib.exo_master_set_schedule(self.m, ops_arr, len(ops)), "schedule")

    def set_event_times(self, breakpoints: list[np.ndarray]) -> None:
        """The signal breakpoints strictly inside (start, stop), sorted, each once."""
        system = self.system
        ev = np.unique(np.concatenate(breakpoints)) if breakpoints else np.zeros(0)
        ev = np.ascontiguousarray(ev[(ev > system.start) & (ev < system.stop)], dtype=float)
        self.keep.append(ev)
        self.check(self.lib.exo_master_set_event_times(self.m, _ptr(ev), len(ev)), "event times")

    def add_parameter_events(self) -> None:
        """The scheduled parameter changes ([[events]])."""
        for when, ref, value in self.system.events:
            self.check(self.lib.exo_master_add_param_event(self.m, when, *self.var(ref),
                                                           float(value)),
                       f"event {ref} at t = {when}")

    def add_records(self, refs: list[Ref]) -> None:
        """The recorded variables, in column order."""
        for ref in refs:
            self.check(self.lib.exo_master_add_record(self.m, *self.var(ref)), f"record {ref}")

    def run(self, refs: list[Ref]) -> Result:
        """Run the loop from start to stop (earlier: :func:`reachable_stop`) and return the
        recorded rows; MasterError with the rows before the failure when it fails."""
        system = self.system
        stop, early = reachable_stop(system)
        span = stop - system.start
        rows = int(np.floor(span / system.output_interval + 1e-9)) + 1
        out = np.zeros((rows, max(1, len(refs))))
        stats = np.zeros(len(STAT_NAMES))
        t0 = time.perf_counter()
        rc = self.lib.exo_master_run(self.m, system.start, stop, system.output_interval,
                                     system.rtol, system.atol, system.max_step, _ptr(out), rows,
                                     _ptr(stats))
        wall = time.perf_counter() - t0
        n = int(stats[0])
        tgrid = system.start + np.arange(n) * system.output_interval
        values = {str(r): out[:n, k].copy() for k, r in enumerate(refs)}
        result = Result(tgrid, values, dict(zip(STAT_NAMES, stats.tolist())), wall,
                        end_time=float(stats[9]))
        if rc < 0:
            message = f"system {system.name!r}: {self._error()}"
            when = float(self.lib.exo_master_error_time(self.m))
            when = float(stats[9]) if math.isnan(when) else when
            result.status, result.stop_reason, result.end_time = "failed", message, when
            raise MasterError(message, result=result, time=when)
        reason = self.lib.exo_master_stop_reason(self.m).decode(errors="replace")
        if reason:
            result.status, result.stop_reason = "terminated", reason
        elif early:
            result.status, result.stop_reason = "stopped_early", early
        return result


def reachable_stop(system: System) -> tuple[float, str]:
    """The time the run can end at, and why it is before the stop time ("" if it is not):
    a Co-Simulation FMU that cannot change its communication step size
    (canHandleVariableCommunicationStepSize = false) cannot take a shorter last step to a
    stop time off its grid, so the run ends at its last communication point before it."""
    stop, why = system.stop, ""
    for inst in system.fmus.values():
        if inst.kind != "CS" or inst.variable_step or not inst.period:
            continue
        steps = math.floor((system.stop - system.start) / inst.period + 1e-9)
        last = system.start + steps * inst.period
        if system.stop - last > 1e-9 * inst.period and last < stop:
            stop = last
            why = (f"FMU '{inst.name}' steps only by its fixed communication step of "
                   f"{inst.period:g} s (canHandleVariableCommunicationStepSize = false) and "
                   f"cannot take a shorter last step to the stop time {system.stop:g} s: the "
                   f"run ends at t = {last:.9g}, its last communication point before it")
    if not stop > system.start:
        raise MasterError(why.replace("the run ends at", "the run would end at")
                          + ", which is not after the start time")
    return stop, why


def run_config(system: System, result: Result | None = None) -> dict[str, Any]:
    """The full configuration of a run: FMU files and checksums, parameters, connections,
    signals, noise (with seeds), solver settings, tool versions, native loop statistics."""
    from orchestrator.common.results import sha256_file, tool_versions

    cfg: dict[str, Any] = {
        "system": system.name,
        "description": system.description,
        "source": str(system.source) if system.source else None,
        "start": system.start, "stop": system.stop,
        "output_interval": system.output_interval, "signal_step": system.signal_step,
        "solver": {"method": SOLVER_METHODS[system.integrator], "setting": system.solver,
                   "rtol": system.rtol, "atol": system.atol, "max_step": system.max_step},
        "seed": system.seed,
        "fmus": {n: {"path": str(f.path), "sha256": sha256_file(f.path), "kind": f.kind,
                     "fmi_version": f.fmi_version, "period": f.period,
                     "parameters": f.parameters,
                     **({"cs_outputs": f.cs_outputs} if f.kind == "CS" else {})}
                 for n, f in system.fmus.items()},
        "connections": [[str(a), str(b)] for a, b in system.connections],
        "signals": [{"to": str(r), **{k: v for k, v in s.items() if k != "to"}}
                    for r, _, s in system.signals],
        "noise": [{"to": str(r), "variance": n.variance, "cutoff_hz": n.cutoff, "seed": n.seed,
                   "oversample": n.oversample} for r, _, n in system.noise],
        "events": [{"time": t, "set": str(r), "value": v} for t, r, v in system.events],
        "tools": {**tool_versions(), "sundials": _sundials_version()},
    }
    if result is not None:
        cfg["native_stats"] = result.stats
        cfg["wall_time_s"] = result.wall_time
        cfg["run"] = run_status(result)
    return cfg


def run_status(result: Result) -> dict[str, Any]:
    """How the run ended, for the result files: status (:data:`RUN_STATUSES`), the end time,
    and the reason (``stop_reason``) or, for a failed run, ``error`` and ``failure_time``."""
    end = None if math.isnan(result.end_time) else result.end_time
    doc: dict[str, Any] = {"status": result.status, "end_time": end}
    if result.status == "failed":
        doc["error"] = result.stop_reason
        doc["failure_time"] = end
    elif result.stop_reason:
        doc["stop_reason"] = result.stop_reason
    return doc


def _sundials_version() -> str:
    cfg = SUNDIALS_DIR / "include" / "sundials" / "sundials_config.h"
    try:
        for line in cfg.read_text().splitlines():
            if line.startswith("#define SUNDIALS_VERSION "):
                return line.split()[-1].strip('"')
    except OSError:
        pass
    return "unknown"


def run_system(path: str | Path, out: Path, overrides: list[str] | None = None
               ) -> tuple[Result, Path]:
    """``exo simulate``: load and check a system file, run it, write the time series
    (Parquet and CSV, configuration in the Parquet metadata) and ``metrics.json``. A run
    that fails writes what it computed before the failure the same way (status "failed",
    the error and the failure time under ``run`` in the configuration and in
    ``metrics.json``) and raises the MasterError again."""
    from orchestrator.common.results import output_lock
    from orchestrator.cosim.system import load_system

    system = load_system(path, overrides or [])
    with output_lock(out):
        try:
            result = simulate(system)
        except MasterError as exc:
            exc.written = write_run(system, failed_result(system, exc), out)[1]
            raise
        return result, write_run(system, result, out)[1]


def failed_result(system: System, exc: MasterError) -> Result:
    """What a failed run computed (``exc.result``), or an empty result with status
    "failed" when it failed before its first row."""
    if exc.result is not None:
        return exc.result
    return Result(np.zeros(0), {str(r): np.zeros(0) for r in system.record}, {}, 0.0,
                  status="failed", stop_reason=str(exc),
                  end_time=math.nan if exc.time is None else exc.time)


def write_run(system: System, result: Result, out: Path, strip: str = "",
              config: Callable[[dict[str, Any]], None] | None = None) -> tuple[Path, Path]:
    """The time series (Parquet + CSV), the configuration and metrics.json of a run,
    completed or not (how it ended under ``run``); returns (Parquet, metrics.json).
    ``strip``: a prefix removed from the column names (``"inst."`` for one FMU run alone);
    ``config``: edits the configuration before it is written. The folder is held
    (``.exo.lock``, :func:`orchestrator.common.results.output_lock`) while it is written."""
    from orchestrator.common.results import output_lock

    with output_lock(out):
        return _write_run(system, result, out, strip, config)


def _write_run(system: System, result: Result, out: Path, strip: str,
               config: Callable[[dict[str, Any]], None] | None) -> tuple[Path, Path]:
    import pyarrow as pa

    from orchestrator.common.results import write_metrics, write_timeseries

    cfg = run_config(system, result)
    if config is not None:
        config(cfg)
    values = {k.removeprefix(strip): v for k, v in result.values.items()}
    parquet, _ = write_timeseries(out, system.name, pa.table({"time": result.time, **values}),
                                  cfg, run=cfg["run"])
    metrics: dict[str, float] = {
        "wall_time_s": result.wall_time,
        "real_time_factor": result.real_time_factor,
        **{f"native_{k}": float(v) for k, v in result.stats.items()},
        **{f"final.{k}": float(v[-1]) for k, v in values.items() if len(v)},
    }
    return parquet, write_metrics(out, metrics, cfg, status=cfg["run"])
