"""Results are data (docs/architecture.md, contract 7).

A run writes its time series (Parquet and CSV), its metrics (``metrics.json`` with a
``"metrics"`` object of numbers) and its full configuration (FMU checksums, parameters,
tool versions).  Every file is written to a temporary name and renamed into place, so a
reader never sees a half-written result passed off as complete.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import itertools
import json
import math
import os
import platform
import re
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from orchestrator.common.errors import ExoError
from orchestrator.common.paths import plain_file_name


class OutputPathError(ExoError, ValueError):
    """A file the tool would write outside the output folder the user named."""


class OutputLockedError(ExoError):
    """Another run holds the output folder (not a RuntimeError: a scenario batch must not
    record it as one scenario's failure and write into the folder anyway)."""


LOCK_NAME = ".exo.lock"
_HELD: dict[str, tuple[int, int]] = {}      # folder (real path) -> (lock fd, depth)


@contextlib.contextmanager
def output_lock(out_dir: Path) -> Iterator[Path]:
    """Hold ``<out_dir>/.exo.lock`` (an advisory ``flock``, taken without waiting) while a
    run writes into ``out_dir``: one run at a time per output folder. A second run into the
    folder fails at once with :class:`OutputLockedError` naming the folder and the holder's
    pid. Re-entrant within a process. On taking the lock the temporaries that killed runs
    left in the folder are removed (:func:`clean_stale_temporaries`)."""
    import fcntl

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    key = os.path.realpath(out_dir)
    if key in _HELD:
        fd, depth = _HELD[key]
        _HELD[key] = (fd, depth + 1)
        try:
            yield out_dir / LOCK_NAME
        finally:
            fd, depth = _HELD[key]
            _HELD[key] = (fd, depth - 1)
        return
    lock = out_dir / LOCK_NAME
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise OutputLockedError(
            f"{out_dir}: another exo run (pid {holder}) is writing into this folder (lock "
            f"{lock}); wait until it ends or choose another output folder") from None
    except BaseException:
        os.close(fd)
        raise
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        clean_stale_temporaries(out_dir)
        _HELD[key] = (fd, 1)
        yield lock
    finally:
        _HELD.pop(key, None)
        os.close(fd)           # releases the lock; the file stays (removing it would race)


def output_file(out_dir: Path, file_name: str) -> Path:
    """``out_dir / file_name``, refused (:class:`OutputPathError`) unless it is a file inside
    ``out_dir``: the writers' second line of defence behind the checks at load."""
    if not plain_file_name(file_name):
        raise OutputPathError(f"{out_dir}: refusing to write {file_name!r} there: a result "
                              "file name must not contain '/', '\\' or NUL, nor be '.' or '..'")
    return Path(out_dir) / file_name


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def tool_versions() -> dict[str, str]:
    import fmpy
    import numpy
    import scipy

    from orchestrator import __version__

    return {
        "exo": __version__,
        "fmpy": fmpy.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "pyarrow": pa.__version__,
        "python": platform.python_version(),
    }


def source_revision(root: Path | None = None) -> dict[str, Any]:
    """The git revision of the tool's source tree ``root`` (default: this repository,
    orchestrator.common.paths.REPO_ROOT): ``{"commit": <git rev-parse HEAD>, "dirty": true
    when tracked files differ from that commit}``; ``{"commit": "unknown", "dirty": None}``
    when ``root`` is not the top of a git checkout (an unpacked copy, git not installed)."""
    import subprocess

    from orchestrator.common.paths import REPO_ROOT

    root = Path(root or REPO_ROOT)

    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                              check=True, timeout=20).stdout.strip()

    try:
        if Path(git("rev-parse", "--show-toplevel")).resolve() != root.resolve():
            return {"commit": "unknown", "dirty": None}
        commit = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return {"commit": "unknown", "dirty": None}
    return {"commit": commit, "dirty": dirty}


_TMP_COUNTER = itertools.count()
_TMP_PID = re.compile(r"\.(\d+)(?:-\d+)?\.tmp$")


def temporary_name(path: Path) -> Path:
    """The temporary a writer of ``path`` writes before renaming it into place:
    ``.<name>.<pid>-<n>.tmp`` beside it (the pid lets :func:`clean_stale_temporaries` tell
    the leftovers of a killed process from a write in progress)."""
    return path.with_name(f".{path.name}.{os.getpid()}-{next(_TMP_COUNTER)}.tmp")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def clean_stale_temporaries(folder: Path, hidden_only: bool = True) -> list[Path]:
    """Remove the temporaries (``.<name>.<pid>.tmp``, ``.<name>.<pid>-<n>.tmp``) in
    ``folder`` whose writing process no longer runs (killed mid-write); those of running
    processes stay. ``hidden_only=False`` also takes ``<name>.<pid>.tmp`` (the form older
    sweeps left in ``timeseries/``; only for folders the tool owns). Returns the files
    removed."""
    removed = []
    try:
        entries = list(Path(folder).iterdir())
    except (FileNotFoundError, NotADirectoryError):
        return removed
    for p in entries:
        m = _TMP_PID.search(p.name)
        if hidden_only and not p.name.startswith("."):
            continue
        if m and p.is_file() and not _pid_alive(int(m.group(1))):
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def _atomic_write(path: Path, write: Any) -> None:
    """Write ``path`` through a temporary renamed into place; the file is created with the
    mode of a normal file (0666 less the umask, not tempfile's 0600)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        tmp = temporary_name(path)
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            break
        except FileExistsError:
            continue
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def table_from_result(result: np.ndarray) -> pa.Table:
    """A pyarrow table from an FMPy structured result array (one column per field)."""
    return pa.table({name: np.asarray(result[name]) for name in result.dtype.names})


# Arrow type of an FMI variable type whose values the master carries as doubles
_ARROW_TYPES: dict[str, pa.DataType] = {
    "Integer": pa.int32(), "Int8": pa.int8(), "Int16": pa.int16(), "Int32": pa.int32(),
    "Int64": pa.int64(), "UInt8": pa.uint8(), "UInt16": pa.uint16(), "UInt32": pa.uint32(),
    "UInt64": pa.uint64(), "Boolean": pa.bool_()}


@functools.lru_cache(maxsize=64)
def _variables(path: str, checksum: str | None) -> dict[str, tuple[str, dict[bytes, bytes]]]:
    """{variable name: (FMI type, field metadata)} of the FMU at ``path`` (``checksum``: the
    cache key besides the path)."""
    from fmpy import read_model_description

    md = read_model_description(path, validate=False)
    out = {}
    for v in md.modelVariables:
        kind = v.type
        if kind == "Enumeration":      # FMI 2.0: an Integer, FMI 3.0: an Int64
            kind = "Int64" if md.fmiVersion.startswith("3") else "Integer"
        declared = v.declaredType
        unit = v.unit or (declared.unit if declared is not None else None)
        meta = {"unit": unit, "declaredType": declared.name if declared is not None else None,
                "type": v.type, "causality": v.causality, "variability": v.variability,
                "variable": v.name, "description": v.description}
        out[v.name] = (kind, {k.encode(): str(x).encode() for k, x in meta.items() if x})
    return out


def annotate_columns(table: pa.Table, config: Mapping[str, Any]) -> pa.Table:
    """``table`` with field metadata from the FMUs of its run configuration and the columns of
    Integer and Boolean variables typed (the master carries every value as a double).

    A column ``INSTANCE.VARIABLE`` (``config["fmus"][INSTANCE]["path"]``; a bare ``VARIABLE``
    when the configuration has one FMU, as ``exo simulate MODEL.fmu`` writes) gets the field
    metadata (bytes keys and values, a key only when the model description has a value):
    ``unit`` (the variable's unit, else its declaredType's), ``declaredType``, ``type`` (the
    FMI type: Real, Float64, Integer, Int32, Boolean, Enumeration, ...), ``causality``,
    ``variability``, ``variable``, ``description`` and ``fmu`` (the instance); ``time`` gets
    ``unit = s``.  Integer types become the Arrow integer of their width (FMI 2.0 Integer:
    int32; Enumeration: int32 in FMI 2.0, int64 in FMI 3.0), Boolean becomes bool, when every
    value is an integer in range (else the column stays float64 and only the metadata says
    the type).  The schema metadata is kept; an FMU whose model description cannot be read
    leaves its columns as they are (the results are written regardless) and is named with the
    reason in the schema metadata ``exo.unannotated`` (JSON: {instance: reason})."""
    fmus = config.get("fmus") if isinstance(config, Mapping) else None
    variables: dict[str, dict[str, tuple[str, dict[bytes, bytes]]]] = {}
    unreadable: dict[str, str] = {}
    for inst, fmu in (fmus or {}).items():
        try:
            variables[str(inst)] = _variables(str(fmu["path"]), fmu.get("sha256"))
        except Exception as exc:  # noqa: BLE001 - metadata is an addition, never a reason to fail
            unreadable[str(inst)] = f"{type(exc).__name__}: {exc}"
    only = next(iter(variables.values())) if len(variables) == 1 else {}
    only_name = next(iter(variables)) if len(variables) == 1 else ""
    fields, arrays = [], []
    for field, column in zip(table.schema, table.columns, strict=True):
        meta: dict[bytes, bytes] = {}
        kind = None
        inst, _, var = field.name.partition(".")
        if field.name == "time":            # the master's time grid (also where an FMU has
            meta = {b"unit": b"s"}          # an independent variable "time")
        elif var in variables.get(inst, {}):
            kind, meta = variables[inst][var]
            meta = {**meta, b"fmu": inst.encode()}
        elif field.name in only:
            kind, meta = only[field.name]
            meta = {**meta, b"fmu": only_name.encode()}
        target = _ARROW_TYPES.get(kind or "")
        if target is not None and pa.types.is_floating(field.type):
            column = _as_type(column, target)
        fields.append(pa.field(field.name, column.type, field.nullable,
                               {**(field.metadata or {}), **meta} or None))
        arrays.append(column)
    schema_meta = dict(table.schema.metadata or {})
    if unreadable:
        schema_meta[b"exo.unannotated"] = json.dumps(unreadable, sort_keys=True).encode()
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, schema_meta or None))


def _as_type(column: pa.ChunkedArray, target: pa.DataType) -> pa.ChunkedArray:
    """``column`` (doubles) as ``target`` when that is exact, else unchanged."""
    values = column.to_numpy()
    if not np.all(np.isfinite(values)) or not np.all(values == np.round(values)):
        return column
    if pa.types.is_boolean(target):
        return pa.chunked_array([values != 0.0]) if np.all((values == 0) | (values == 1)) \
            else column
    info = np.iinfo(target.to_pandas_dtype())
    if len(values) and (values.min() < info.min or values.max() > info.max):
        return column
    return pa.chunked_array([values.astype(target.to_pandas_dtype())], type=target)


def write_timeseries(out_dir: Path, name: str, table: pa.Table,
                     config: Mapping[str, Any], run: Mapping[str, Any] | None = None, *,
                     annotate: bool = True) -> tuple[Path, Path]:
    """Write ``<name>.parquet`` (configuration in the schema metadata; ``run``: how the run
    ended, e.g. ``{"status": "failed", "error": ..., "failure_time": ...}``, when given; with
    ``annotate``, the columns' units and types from the FMUs' model descriptions,
    :func:`annotate_columns`) and ``<name>.csv`` (the columns as given)."""
    meta = {b"exo.config": json.dumps(config, sort_keys=True, default=str).encode()}
    if run is not None:
        meta[b"exo.run"] = json.dumps(run, sort_keys=True, default=str).encode()
    table = table.replace_schema_metadata(meta)
    parquet = output_file(out_dir, f"{name}.parquet")
    csv = output_file(out_dir, f"{name}.csv")
    typed = annotate_columns(table, config) if annotate else table
    _atomic_write(parquet, lambda p: pq.write_table(typed, p))
    _atomic_write(csv, lambda p: pacsv.write_csv(table, p))
    return parquet, csv


def read_config(parquet: Path) -> dict[str, Any]:
    """The configuration stored with a time series."""
    meta = pq.read_schema(parquet).metadata or {}
    return json.loads(meta[b"exo.config"])


def read_run(parquet: Path) -> dict[str, Any] | None:
    """How the run of a time series ended (``write_timeseries``' ``run``), None if not
    stored."""
    meta = pq.read_schema(parquet).metadata or {}
    return json.loads(meta[b"exo.run"]) if b"exo.run" in meta else None


def write_metrics(out_dir: Path, metrics: Mapping[str, float],
                  config: Mapping[str, Any], status: Mapping[str, Any] | None = None) -> Path:
    """Write ``metrics.json``: ``{"metrics": {name: number}, "config": {...}}``, and with
    ``status`` its entries beside them (``"status": "completed" | "terminated" |
    "stopped_early" | "failed"``, ``"error"``, ``"failure_time"``, ``"stop_reason"``,
    ``"end_time"``)."""
    clean: dict[str, float | None] = {}
    for key, value in metrics.items():
        v = float(value)
        clean[key] = v if math.isfinite(v) else None
    doc: dict[str, Any] = {"metrics": clean, "config": dict(config)}
    for key, value in (status or {}).items():
        if key not in doc:
            doc[key] = None if isinstance(value, float) and not math.isfinite(value) else value
    path = output_file(out_dir, "metrics.json")
    text = json.dumps(doc, indent=2, sort_keys=True, default=str) + "\n"
    _atomic_write(path, lambda p: p.write_text(text))
    return path
