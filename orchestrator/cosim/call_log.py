"""FMI call logging: ``exo simulate MODEL.fmu --log-fmi-calls FILE``.

The native master (orchestrator/cosim/native/master.c) loads an FMU's binary with ``dlopen``
and its functions with ``dlsym``. To log every call without touching the master, the run uses
a copy of the FMU whose binary is a logging shim: a shared library generated here that exports
the same FMI functions, forwards each call to the FMU's own binary (kept beside it in the copy
as ``<identifier>.exo-real.so``) and writes one line per call to the log file, in the style of
fmusim's ``--log-fmi-calls``::

    fmi2SetReal(c=0x55d0c6a0, vr={0, 1}, nvr=2, value={1, 0.5}) -> OK
    fmi2GetDerivatives(c=0x55d0c6a0, derivatives={-1}, nx=1) -> OK

The shim's functions are generated from the FMI headers FMPy ships (``fmi2FunctionTypes.h``,
``fmi3FunctionTypes.h``: every ``fmi*TYPE`` typedef), for exactly the functions the FMU's binary
exports (read from its dynamic symbol table), so the master finds the same functions it would
find in the FMU itself. Arrays are printed with the length the FMI signature gives them (the
next ``size_t`` parameter after them, else the one before), at most :data:`MAX_ITEMS` items;
output arguments (non-const arrays and pointers) are printed only after a call that returned
OK or Warning. The shim reads where the real binary and the log file are from
``<identifier>.so.exo-log`` beside itself, appends to the log and flushes every line (the calls up to a
crash are in it). Builds are cached (``build/native/call_log/``, keyed like every C build,
codegen/cbuild.py).
"""

from __future__ import annotations

import hashlib
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path

from codegen import cbuild
from orchestrator.common.errors import ExoError
from orchestrator.common.paths import BUILD_DIR
from orchestrator.cosim.master import FMI_HEADERS

MAX_ITEMS = 32
"""Array items printed per argument (then ``...``)."""
OUT_DIR = BUILD_DIR / "native" / "call_log"
CONFIG_SUFFIX = ".exo-log"
REAL_SUFFIX = ".exo-real.so"
_PLATFORM = {"2": "linux64", "3": "x86_64-linux"}


class CallLogError(ExoError, RuntimeError):
    """The FMU cannot be prepared for FMI call logging (names the FMU and why)."""


@dataclass(frozen=True)
class Param:
    ctype: str        # without the array brackets, e.g. "const fmi2Real"
    name: str
    array: bool

    @property
    def base(self) -> str:
        """The element type without const and pointer stars."""
        return " ".join(t for t in re.findall(r"\w+", self.ctype) if t != "const")

    @property
    def pointer(self) -> bool:
        return "*" in self.ctype and not self.array

    @property
    def output(self) -> bool:
        """Written by the FMU (a non-const array or a pointer to a value)."""
        return (self.array or self.pointer) and "const" not in self.ctype.split()


@dataclass(frozen=True)
class Function:
    name: str
    ret: str
    params: tuple[Param, ...]


def _strip_comments(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.DOTALL)
    return re.sub(r"//[^\n]*", " ", text)


def _param(text: str, k: int) -> Param:
    text = " ".join(text.split())
    array = text.endswith("[]")
    if array:
        text = text[:-2].strip()
    tokens = re.findall(r"\w+|\*", text)
    words = [t for t in tokens if t not in ("const", "*")]
    if len(words) == 1:                  # unnamed, e.g. "fmi2Byte[]"
        return Param(text, f"arg{k}", array)
    name = words[-1]
    ctype = text[:text.rindex(name)].strip()
    return Param(ctype, name, array)


def functions(version: str) -> list[Function]:
    """Every ``fmi<version>...TYPE`` function typedef of FMPy's FMI headers."""
    text = _strip_comments((FMI_HEADERS / f"fmi{version}FunctionTypes.h").read_text())
    found = []
    pattern = (r"typedef\s+(?P<ret>[\w\s\*]+?)\s*(?P<name>fmi" + version
               + r"\w+?)TYPE\s*\((?P<params>[^)]*)\)\s*;")
    for m in re.finditer(pattern, text):
        raw = m["params"].strip()
        parts = [] if raw in ("", "void") else [p for p in raw.split(",")]
        params = tuple(_param(p, k) for k, p in enumerate(parts))
        found.append(Function(m["name"], " ".join(m["ret"].split()), params))
    return found


def exported_functions(library: Path) -> set[str]:
    """Names of the functions a shared library exports (its dynamic symbol table)."""
    from elftools.common.exceptions import ELFError
    from elftools.elf.elffile import ELFFile
    from elftools.elf.sections import SymbolTableSection

    try:
        with open(library, "rb") as fh:
            elf = ELFFile(fh)
            table = elf.get_section_by_name(".dynsym")
            if not isinstance(table, SymbolTableSection):
                return set()
            return {s.name for s in table.iter_symbols()
                    if s["st_info"]["type"] == "STT_FUNC" and s["st_shndx"] != "SHN_UNDEF"
                    and s["st_info"]["bind"] in ("STB_GLOBAL", "STB_WEAK")}
    except (OSError, ELFError) as exc:
        raise CallLogError(f"{library}: not a shared library that can be read: {exc}") from None


# ---- C generation -------------------------------------------------------------------------

_FLOAT = {"fmi2Real", "fmi3Float64", "fmi3Float32", "double", "float"}
_SIGNED = {"fmi2Integer", "fmi3Int8", "fmi3Int16", "fmi3Int32", "fmi3Int64", "int"}
_UNSIGNED = {"fmi2ValueReference", "fmi3ValueReference", "fmi3UInt8", "fmi3UInt16",
             "fmi3UInt32", "fmi3UInt64", "size_t", "unsigned"}
_BOOL = {"fmi2Boolean", "fmi3Boolean", "fmi3Clock"}
_ENUM = {"fmi2Status", "fmi2StatusKind", "fmi2Type", "fmi3Status", "fmi3DependencyKind",
         "fmi3IntervalQualifier"}
_STRING = {"fmi2String", "fmi3String"}
_BYTES = {"fmi2Byte", "fmi3Byte"}


def _value(base: str, expr: str) -> str | None:
    """A C statement that prints the value ``expr`` of type ``base`` to ``L``; None when the
    type is printed as a pointer."""
    if base in _FLOAT:
        return f'fprintf(L, "%.17g", (double)({expr}));'
    if base in _SIGNED:
        return f'fprintf(L, "%lld", (long long)({expr}));'
    if base in _UNSIGNED:
        return f'fprintf(L, "%llu", (unsigned long long)({expr}));'
    if base in _BOOL or base in _ENUM:
        return f'fprintf(L, "%d", (int)({expr}));'
    if base in _STRING:
        return f"log_string({expr});"
    return None


def _length(fn: Function, k: int) -> str | None:
    """The length of array parameter ``k``: the next scalar size_t after it, else the one
    before (FMI 2.0 GetReal(vr[], nvr, value[]))."""
    params = fn.params
    if fn.name == "fmi2GetDirectionalDerivative" and params[k].name == "dvUnknown":
        return "nUnknown"
    after = [p.name for p in params[k + 1:] if p.base == "size_t" and not p.array and
             not p.pointer]
    before = [p.name for p in params[:k] if p.base == "size_t" and not p.array and
              not p.pointer]
    if after:
        return after[0]
    return before[-1] if before else None


def _print_param(fn: Function, k: int) -> list[str]:
    p = fn.params[k]
    lines = [f'fputs("{", " if k else ""}{p.name}=", L);']
    if p.array:
        n = _length(fn, k)
        if p.base in _BYTES and n:
            return lines + [f'fprintf(L, "<%zu bytes>", (size_t)({n}));']
        item = _value(p.base, f"{p.name}[i_]") or f'fprintf(L, "%p", (const void *){p.name}[i_]);'
        if n is None:
            return lines + [f'fprintf(L, "%p", (const void *){p.name});']
        return lines + [
            f"if ({p.name} == NULL) {{ fputs(\"NULL\", L); }} else {{",
            "    size_t i_; fputc('{', L);",
            f"    for (i_ = 0; i_ < (size_t)({n}) && i_ < {MAX_ITEMS}; ++i_) {{",
            '        if (i_) fputs(", ", L);',
            f"        {item}",
            "    }",
            f'    if ((size_t)({n}) > {MAX_ITEMS}) fputs(", ...", L);',
            "    fputc('}', L);",
            "}",
        ]
    if p.pointer:
        if p.base in ("fmi2EventInfo",):
            return lines + [
                f"if ({p.name} == NULL) {{ fputs(\"NULL\", L); }} else {{",
                (f'    fprintf(L, "{{newDiscreteStatesNeeded=%d, terminateSimulation=%d, '
                f'nominalsOfContinuousStatesChanged=%d, valuesOfContinuousStatesChanged=%d, '
                f'nextEventTimeDefined=%d, nextEventTime=%.17g}}", '
                f"(int){p.name}->newDiscreteStatesNeeded, (int){p.name}->terminateSimulation, "
                f"(int){p.name}->nominalsOfContinuousStatesChanged, "
                f"(int){p.name}->valuesOfContinuousStatesChanged, "
                f"(int){p.name}->nextEventTimeDefined, {p.name}->nextEventTime);"),
                "}",
            ]
        single_star = p.ctype.count("*") == 1
        val = _value(p.base, f"*{p.name}") if single_star else None
        if val is None:
            return lines + [f'fprintf(L, "%p", (const void *){p.name});']
        return lines + [f'if ({p.name} == NULL) fputs("NULL", L); else {{ {val} }}']
    val = _value(p.base, p.name)
    return lines + [val or f'fprintf(L, "%p", (const void *){p.name});']


def _wrapper(fn: Function) -> str:
    sig = ", ".join(f"{p.ctype} {p.name}{'[]' if p.array else ''}" for p in fn.params) or "void"
    args = ", ".join(p.name for p in fn.params)
    status = fn.ret in ("fmi2Status", "fmi3Status")
    out = [f"static {fn.name}TYPE *real_{fn.name};", "",
           f"{fn.ret} {fn.name}({sig})", "{"]
    fail = {"fmi2Status": "fmi2Fatal", "fmi3Status": "fmi3Fatal", "void": ""}.get(fn.ret, "NULL")
    out.append(f"    if (real_{fn.name} == NULL) {{ missing(\"{fn.name}\"); "
               f"return{' ' + fail if fail else ''}; }}")
    call = f"real_{fn.name}({args})"
    if fn.ret == "void":
        out += ["    if (L) {", f'        fputs("{fn.name}(", L);']
        out += ["        " + s for k in range(len(fn.params)) for s in _print_param(fn, k)]
        out += ['        fputs(")\\n", L); fflush(L);', "    }", f"    {call};", "}", ""]
        return "\n".join(out)
    out += [f"    {fn.ret} r_ = {call};", "    if (L) {", f'        fputs("{fn.name}(", L);']
    for k, p in enumerate(fn.params):
        lines = _print_param(fn, k)
        if p.output and status:
            out.append("        if ((int)r_ <= 1) {")
            out += ["            " + s for s in lines]
            out.append(f'        }} else {{ fputs("{", " if k else ""}{p.name}=?", L); }}')
        else:
            out += ["        " + s for s in lines]
    if status:
        out.append('        fprintf(L, ") -> %s\\n", status_name((int)r_));')
    elif fn.ret in ("const char*", "const char *"):
        out.append('        fputs(") -> ", L); log_string(r_); fputc(\'\\n\', L);')
    else:
        out.append('        fprintf(L, ") -> %p\\n", (const void *)r_);')
    out += ["        fflush(L);", "    }", "    return r_;", "}", ""]
    return "\n".join(out)


_PRELUDE = r"""/* Generated by orchestrator/cosim/call_log.py: an FMI call logger in front of an FMU's
 * binary (exo simulate MODEL.fmu --log-fmi-calls FILE). Do not edit. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi@V@Functions.h"

static FILE *L;
static void *real_lib;

static const char *status_name(int s)
{
    static const char *names[] = {"OK", "Warning", "Discard", "Error", "Fatal", "Pending"};
    return s >= 0 && s < 6 ? names[s] : "unknown status";
}

static void log_string(const char *s)
{
    if (s == NULL) { fputs("NULL", L); return; }
    fputc('"', L);
    for (; *s; ++s) {
        if (*s == '"' || *s == '\\') fputc('\\', L);
        if (*s == '\n') { fputs("\\n", L); continue; }
        fputc(*s, L);
    }
    fputc('"', L);
}

static void missing(const char *name)
{
    fprintf(L ? L : stderr, "%s: the FMU's binary could not be loaded or has no such "
            "function (exo call logger)\n", name);
    if (L) fflush(L);
}

static void resolve(void);

__attribute__((constructor)) static void exo_call_log_init(void)
{
    Dl_info info;
    char dir[4096], path[8192 + 64], real[4096], log[4096];
    char *slash;
    FILE *cfg;
    if (!dladdr((void *)&exo_call_log_init, &info) || info.dli_fname == NULL) return;
    snprintf(dir, sizeof dir, "%s", info.dli_fname);
    slash = strrchr(dir, '/');
    if (slash) *slash = '\0'; else snprintf(dir, sizeof dir, ".");
    snprintf(path, sizeof path, "%s@CFG@", info.dli_fname);
    cfg = fopen(path, "r");
    if (cfg == NULL) { fprintf(stderr, "exo call logger: cannot open %s\n", path); return; }
    if (!fgets(real, sizeof real, cfg) || !fgets(log, sizeof log, cfg)) {
        fclose(cfg);
        fprintf(stderr, "exo call logger: %s needs two lines\n", path);
        return;
    }
    fclose(cfg);
    real[strcspn(real, "\n")] = '\0';
    log[strcspn(log, "\n")] = '\0';
    L = fopen(log, "a");
    if (L == NULL) fprintf(stderr, "exo call logger: cannot open the log file %s\n", log);
    snprintf(path, sizeof path, "%s/%s", dir, real);
    real_lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (real_lib == NULL) {
        fprintf(L ? L : stderr, "exo call logger: cannot load %s: %s\n", path, dlerror());
        if (L) fflush(L);
        return;
    }
    resolve();
}

__attribute__((destructor)) static void exo_call_log_fini(void)
{
    if (L) fclose(L);
    L = NULL;
}

"""


def shim_source(version: str, names: set[str]) -> str:
    """The C source of the logging shim for the FMI ``version`` functions in ``names``."""
    fns = [f for f in functions(version) if f.name in names]
    body = [_PRELUDE.replace("@V@", version).replace("@CFG@", CONFIG_SUFFIX)]
    body += [_wrapper(f) for f in fns]
    body.append("static void resolve(void)\n{")
    body += [f'    *(void **)(&real_{f.name}) = dlsym(real_lib, "{f.name}");' for f in fns]
    body.append("}\n")
    return "\n".join(body)


def shim_library(version: str, names: set[str]) -> Path:
    """The compiled shim (cached by its source, compiler and flags)."""
    text = shim_source(version, names)
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    src = OUT_DIR / f"fmi{version}_call_log_{digest}.c"
    src.parent.mkdir(parents=True, exist_ok=True)
    if not src.is_file() or src.read_text() != text:
        tmp = src.with_suffix(f".{digest}.tmp")
        tmp.write_text(text)
        tmp.replace(src)
    lib = cbuild.SharedLibrary(sources=(src,), profile=cbuild.NATIVE,
                               include_dirs=(FMI_HEADERS,), libraries=("-ldl",),
                               what=f"the FMI {version} call logger")
    return lib.cached(OUT_DIR, f"fmi{version}_call_log")


def logged_copy(fmu: Path, log: Path, work: Path) -> Path:
    """A copy of ``fmu`` in ``work`` whose binary logs every FMI call to ``log`` (created
    empty now, so an unwritable path fails before the run)."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    version = "3" if md.fmiVersion.startswith("3") else "2"
    plat = _PLATFORM[version]
    identifiers = {i.modelIdentifier for i in (md.modelExchange, md.coSimulation) if i}
    log = log.resolve()
    try:
        log.parent.mkdir(parents=True, exist_ok=True)
        log.write_text("")
    except OSError as exc:
        raise CallLogError(f"--log-fmi-calls {log}: cannot write the log file: "
                           f"{exc.strerror or exc}") from None
    copy = work / f"logged_{fmu.name}"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(copy, "w") as dst:
        members = set(src.namelist())
        for ident in identifiers:
            if f"binaries/{plat}/{ident}.so" not in members:
                raise CallLogError(f"{fmu}: no binaries/{plat}/{ident}.so to log the calls of")
        for item in src.infolist():
            data = src.read(item)
            path = item.filename
            stem = path.removeprefix(f"binaries/{plat}/").removesuffix(".so")
            if path.startswith(f"binaries/{plat}/") and stem in identifiers:
                real = work / f"{stem}{REAL_SUFFIX}"
                real.write_bytes(data)
                dst.writestr(f"binaries/{plat}/{stem}{REAL_SUFFIX}", data)
                shim = shim_library(version, exported_functions(real))
                dst.writestr(path, shim.read_bytes())
                dst.writestr(path + CONFIG_SUFFIX, f"{stem}{REAL_SUFFIX}\n{log}\n")
            else:
                dst.writestr(item, data)
    return copy
