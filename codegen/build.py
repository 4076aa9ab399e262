"""Build the model FMUs: manifest -> C glue + modelDescription.xml -> shared library -> zip.

For every ``fmus/models/<Model>/manifest.toml`` (or the models named), :func:`build_fmus`
writes ``<out>/gen/<Model>/model_vars.[hc]``, compiles one shared library per FMI version
with the system C compiler (:mod:`codegen.cbuild`, profile ``FMU``) and zips
``<out>/fmus/fmi2/<Model>.fmu`` and ``<out>/fmus/fmi3/<Model>.fmu``. A model whose inputs
(manifest and its included files, C sources and headers, runtime, codegen itself, compiler and
flags) are unchanged is not rebuilt: the hash of its inputs is stored beside each FMU
(``<Model>.fmu.inputs``). ``<out>/fmus/index.json`` lists every FMU with its sha256.
"""

from __future__ import annotations

import hashlib
import html
import json
import logging
import os
import shutil
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import fmpy

from codegen import cbuild, cglue
from codegen.manifest import Manifest, load_manifest
from codegen.model_description import (
    FmiVersion,
    fmi2_model_description,
    fmi3_build_description,
    fmi3_model_description,
    initial_of,
)

log = logging.getLogger(__name__)

REPO_ROOT = Path(__file__).resolve().parents[1]
CODEGEN_DIR = Path(__file__).resolve().parent

CFLAGS: tuple[str, ...] = cbuild.FMU.library_flags
"""The flags of every FMU binary (codegen/cbuild.py, profile ``FMU``)."""
LDLIBS: tuple[str, ...] = cbuild.BASE_LDLIBS
FMI_HEADERS_DIR = Path(os.path.dirname(fmpy.__file__)) / "c-code"

PLATFORM_DIR: dict[FmiVersion, str] = {"2.0": "linux64", "3.0": "x86_64-linux"}
VERSION_DIR: dict[FmiVersion, str] = {"2.0": "fmi2", "3.0": "fmi3"}
RUNTIME_ENTRY: dict[FmiVersion, str] = {"2.0": "fmi2.c", "3.0": "fmi3.c"}

# Fixed timestamp of every zip entry, so that equal inputs give byte-equal FMUs.
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


class BuildError(Exception):
    """A model could not be built (compiler errors carry the compiler's stderr)."""


@dataclass(frozen=True)
class Layout:
    """Where the inputs of a build live (the repository by default)."""

    root: Path = REPO_ROOT

    @property
    def models_dir(self) -> Path:
        return self.root / "fmus" / "models"

    @property
    def runtime_dir(self) -> Path:
        return self.root / "fmus" / "runtime"

    @property
    def physics_dir(self) -> Path:
        return self.root / "fmus" / "physics"

    @property
    def controllers_dir(self) -> Path:
        """Controller FMU manifests (firmware/controllers/<Name>/manifest.toml)."""
        return self.root / "firmware" / "controllers"

    def all_manifests(self) -> list[Path]:
        """Every model manifest, then every controller manifest."""
        return [*sorted(self.models_dir.glob("*/manifest.toml")),
                *sorted(self.controllers_dir.glob("*/manifest.toml"))]


compiler = cbuild.compiler


def find_manifests(models: Sequence[str] | None, layout: Layout = Layout()) -> list[Path]:
    """Manifest paths of the named models (a model or controller name, a directory or a
    manifest file); all ``fmus/models/*/manifest.toml`` and
    ``firmware/controllers/*/manifest.toml`` when ``models`` is None or empty."""
    if not models:
        return layout.all_manifests()
    paths: list[Path] = []
    for item in models:
        candidate = Path(item)
        if candidate.is_file():
            paths.append(candidate.resolve())
        elif (candidate / "manifest.toml").is_file():
            paths.append((candidate / "manifest.toml").resolve())
        elif (layout.models_dir / item / "manifest.toml").is_file():
            paths.append(layout.models_dir / item / "manifest.toml")
        elif (layout.controllers_dir / item / "manifest.toml").is_file():
            paths.append(layout.controllers_dir / item / "manifest.toml")
        else:
            found = layout.all_manifests()
            known = ", ".join(p.parent.name for p in found) or "none"
            raise BuildError(f"no model {item!r} (no {layout.models_dir / item / 'manifest.toml'});"
                             f" known models: {known}")
    return paths


def runtime_sources(version: FmiVersion, layout: Layout = Layout()) -> list[Path]:
    """fmi2.c (or fmi3.c) and every other runtime C file except the other version's."""
    entry = layout.runtime_dir / RUNTIME_ENTRY[version]
    if not entry.is_file():
        raise BuildError(f"the FMI {version} runtime {entry} does not exist (yet)")
    others = set(RUNTIME_ENTRY.values())
    rest = sorted(p for p in layout.runtime_dir.glob("*.c") if p.name not in others)
    return [entry, *rest]


def include_dirs(gen_dir: Path, layout: Layout = Layout(),
                 m: Manifest | None = None) -> list[Path]:
    """-I directories: runtime, generated glue, physics, FMI headers, then (for ``m``) the
    manifest's directory and those of its sources (a controller's firmware/control)."""
    dirs = [layout.runtime_dir, gen_dir, layout.physics_dir, FMI_HEADERS_DIR]
    if m is not None:
        for d in (m.path.parent, *(s.parent for s in m.sources), *generated_dirs(m, gen_dir)):
            if d not in dirs:
                dirs.append(d)
    return dirs


def generated_dirs(m: Manifest, gen_dir: Path) -> list[Path]:
    """Generated headers a model compiles besides its glue: the gain-set headers of
    codegen/gains.py (``<out>/gen/control``) for models built from source lists (the
    firmware/control library)."""
    return [gen_dir.parent / "control"] if m.source_lists else []


def _headers(dirs: Iterable[Path]) -> list[Path]:
    out: list[Path] = []
    for d in dirs:
        if d.is_dir():
            out += sorted(p for p in d.glob("*.h") if p not in out)
    return out


def fmu_library(m: Manifest, version: FmiVersion, gen_dir: Path, layout: Layout,
                cc: str) -> cbuild.SharedLibrary:
    """The shared library of an FMU: runtime, generated glue and model sources with the
    ``FMU`` flags; its key also covers the manifest, its included files and source lists,
    the FMI version and codegen itself (they make the rest of the FMU)."""
    return cbuild.SharedLibrary(
        sources=(*runtime_sources(version, layout), gen_dir / cglue.SOURCE_NAME, *m.sources),
        profile=cbuild.FMU,
        include_dirs=tuple(include_dirs(gen_dir, layout, m)),
        inputs=(m.path, *m.includes, *m.source_lists, *sorted(CODEGEN_DIR.glob("*.py"))),
        extra=(("version", version.encode()),),
        what=f"{m.name} (FMI {version})",
        cc=cc,
    )


def input_hash(m: Manifest, version: FmiVersion, gen_dir: Path, layout: Layout, cc: str) -> str:
    """Hash of everything an FMU is built from."""
    return _key(fmu_library(m, version, gen_dir, layout, cc))


def _key(lib: cbuild.SharedLibrary) -> str:
    try:
        return lib.key()
    except cbuild.CompileError as exc:
        raise BuildError(str(exc)) from exc


def _compile(lib: cbuild.SharedLibrary, out_so: Path) -> None:
    try:
        lib.build(out_so)
    except cbuild.CompileError as exc:
        raise BuildError(str(exc)) from exc


def _source_payload(m: Manifest, sources: list[Path], gen_dir: Path,
                    layout: Layout) -> dict[str, Path] | None:
    """The files of the FMU's sources/ folder (flat: name -> path), or None when two of
    them share a name (the FMU is then shipped without sources)."""
    dirs = [layout.runtime_dir, gen_dir, layout.physics_dir, m.path.parent,
            *(s.parent for s in m.sources), *generated_dirs(m, gen_dir)]
    payload: dict[str, Path] = {}
    for path in [*sources, *_headers(dirs)]:
        other = payload.get(path.name)
        if other is not None and other != path:
            log.warning("%s: %s and %s share a file name; the FMU ships no sources/",
                        m.name, other, path)
            return None
        payload[path.name] = path
    return payload


def documentation_html(m: Manifest, version: FmiVersion) -> str:
    """documentation/index.html: the model's description and its variables."""
    rows = []
    for v in m.variables:
        initial, _ = initial_of(v)
        cells = [
            v.name, str(v.vr), v.type, v.causality, v.variability, initial or "",
            v.unit or "", "" if v.start is None else str(v.start),
            "" if v.min is None else str(v.min), "" if v.max is None else str(v.max),
            " ".join(filter(None, [
                "state" if v.state else "",
                f"der({v.derivative_of})" if v.derivative_of else "",
                "event indicator" if v.event_indicator else "",
            ])),
            v.description,
        ]
        rows.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
    head = ["name", "vr", "type", "causality", "variability", "initial", "unit", "start",
            "min", "max", "role", "description"]
    return (
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\">"
        f"<title>{html.escape(m.name)}</title>"
        "<style>table{border-collapse:collapse}td,th{border:1px solid #999;padding:2px 6px}"
        "</style></head><body>\n"
        f"<h1>{html.escape(m.name)} (FMI {version})</h1>\n"
        f"<p>{html.escape(m.description)}</p>\n"
        f"<p>Instantiation token {html.escape(m.instantiation_token)}. Value reference 0 is "
        "<code>time</code>. Generated by codegen from the model's manifest.toml.</p>\n"
        "<table><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>\n"
        + "\n".join(rows) + "\n</table>\n</body></html>\n"
    )


def _zip_add(zf: zipfile.ZipFile, name: str, data: bytes, mode: int = 0o644) -> None:
    info = zipfile.ZipInfo(name, date_time=_ZIP_TIME)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = (0o100000 | mode) << 16
    zf.writestr(info, data)


def _write_atomic(path: Path, write: Callable[[BinaryIO], object]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        tmp.chmod(0o644)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def fmu_path(out: Path, name: str, version: FmiVersion) -> Path:
    return out / "fmus" / VERSION_DIR[version] / f"{name}.fmu"


def _build_one(m: Manifest, version: FmiVersion, out: Path, layout: Layout, cc: str,
               force: bool) -> Path:
    gen_dir = out / "gen" / m.name
    fmu = fmu_path(out, m.name, version)
    lib = fmu_library(m, version, gen_dir, layout, cc)
    digest = _key(lib)
    if not force and cbuild.up_to_date(fmu, digest):
        log.info("%s (FMI %s): up to date", m.name, version)
        return fmu
    sources = list(lib.sources)
    payload = _source_payload(m, sources, gen_dir, layout)
    c_names = [p.name for p in sources]
    if version == "2.0":
        md = fmi2_model_description(m, c_names if payload is not None else ())
    else:
        md = fmi3_model_description(m)
    with tempfile.TemporaryDirectory(prefix=f"exo-{m.name}-") as tmp:
        so = Path(tmp) / f"{m.name}.so"
        log.info("%s (FMI %s): compiling", m.name, version)
        _compile(lib, so)
        binary = so.read_bytes()

    def write(fh: BinaryIO) -> None:
        with zipfile.ZipFile(fh, "w") as zf:
            _zip_add(zf, "modelDescription.xml", md)
            _zip_add(zf, f"binaries/{PLATFORM_DIR[version]}/{m.name}.so", binary, 0o755)
            _zip_add(zf, "documentation/index.html",
                     documentation_html(m, version).encode("utf-8"))
            if payload is not None:
                for name in sorted(payload):
                    _zip_add(zf, f"sources/{name}", payload[name].read_bytes())
                if version == "3.0":
                    _zip_add(zf, "sources/buildDescription.xml",
                             fmi3_build_description(m, c_names))

    _write_atomic(fmu, write)
    cbuild.record_key(fmu, digest)
    log.info("%s (FMI %s): wrote %s", m.name, version, fmu)
    return fmu


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_index(out: Path) -> Path:
    """Write ``<out>/fmus/index.json`` listing every FMU under ``<out>/fmus`` with its sha256."""
    entries = []
    for version, sub in sorted(VERSION_DIR.items()):
        for fmu in sorted((out / "fmus" / sub).glob("*.fmu")):
            entries.append({
                "model": fmu.stem,
                "fmi_version": version,
                "path": fmu.relative_to(out / "fmus").as_posix(),
                "sha256": sha256_file(fmu),
                "size": fmu.stat().st_size,
            })
    index = out / "fmus" / "index.json"
    text = json.dumps({"fmus": entries}, indent=2) + "\n"
    _write_atomic(index, lambda fh: fh.write(text.encode()))
    return index


def build_fmus(models: list[str] | None = None, out: Path = REPO_ROOT / "build", jobs: int = 2,
               *, force: bool = False, layout: Layout = Layout()) -> list[Path]:
    """Build the FMI 2.0 and 3.0 FMUs of the named models (names, model directories or
    manifest paths; all of fmus/models when None) into ``out``; return the FMU paths
    (fmi2 then fmi3 per model). Raises ManifestError or BuildError."""
    out = Path(out).resolve()
    manifests = [load_manifest(p) for p in find_manifests(models, layout)]
    names: dict[str, Path] = {}
    for m in manifests:
        if m.name in names:
            raise BuildError(f"model name {m.name!r} is declared by both {names[m.name]} and "
                             f"{m.path}")
        names[m.name] = m.path
    cc = compiler()
    if shutil.which(cc) is None:
        raise BuildError(f"C compiler {cc!r} not found")
    for m in manifests:
        cglue.write_glue(m, out / "gen" / m.name)
    if any(m.source_lists for m in manifests):
        # the gain-set headers firmware/control compiles
        from codegen import gains

        gains.generate(out / "gen" / "control")
    tasks = [(m, v) for m in manifests for v in ("2.0", "3.0")]
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = [pool.submit(_build_one, m, v, out, layout, cc, force) for m, v in tasks]
        errors: list[str] = []
        paths: list[Path] = []
        for future in futures:
            try:
                paths.append(future.result())
            except BuildError as exc:
                errors.append(str(exc))
    write_index(out)
    if errors:
        raise BuildError("\n\n".join(errors))
    return paths
