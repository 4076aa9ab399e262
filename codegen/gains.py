"""Gain sets of the gain-scheduled LQR: TOML data -> generated C headers.

A gain set (schema ``exo-gainset/1``, see firmware/control/README.md) is a TOML file in
``firmware/control/gainsets/``.  :func:`generate` writes, for every set, the const struct
``build/gen/control/gainset_<name>.h`` (type ``gainsched_set`` of firmware/control/gainsched.h) and
the index ``gainsets_all.h`` that firmware/control/gainsets.c includes.

    python -m codegen.gains [--out build/gen/control] [--gainsets DIR]
"""

from __future__ import annotations

import argparse
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
GAINSETS_DIR = REPO_ROOT / "firmware" / "control" / "gainsets"
DEFAULT_OUT = REPO_ROOT / "build" / "gen" / "control"

SCHEMA = "exo-gainset/1"
STATE_ORDER = ("omega_p", "theta_p", "omega_m", "theta_m")
GAIN_NAMES = ("K1", "K2", "K3", "K4")
OUTPUTS = {"current": "GAINSCHED_OUTPUT_CURRENT", "motor_torque": "GAINSCHED_OUTPUT_MOTOR_TORQUE"}
FEEDFORWARDS = {"none": "GAINSCHED_FF_NONE", "appendix_c": "GAINSCHED_FF_APPENDIX_C"}
MAX_POWER = 7   # powers 0..7 of x and of y (GAINSCHED_MAX_POWER - 1 in gainsched.h)
_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


class GainSetError(ValueError):
    """A gain-set file does not follow the schema; the message names the file and the field."""


@dataclass(frozen=True)
class Gain:
    name: str
    state: str
    unit: str
    terms: tuple[tuple[int, int], ...]  # (power of x, power of y) per coefficient
    coefficients: tuple[float, ...]

    def evaluate(self, x: float, y: float) -> float:
        """The polynomial in double precision (reference for checks and design scripts)."""
        return math.fsum(c * x**px * y**py for c, (px, py) in zip(self.coefficients, self.terms))


@dataclass(frozen=True)
class GainSet:
    path: Path
    name: str
    id: int
    description: str
    output: str
    feedforward: str
    x_min: float
    x_max: float
    y_min: float
    y_max: float
    gains: tuple[Gain, ...]

    def evaluate(self, x: float, y: float, clamp: bool = True) -> list[float]:
        if clamp:
            x = min(max(x, self.x_min), self.x_max)
            y = min(max(y, self.y_min), self.y_max)
        return [g.evaluate(x, y) for g in self.gains]


def monomials(x_degree: int, y_degree: int) -> list[tuple[int, int]]:
    """Appendix B / MATLAB ``polyXY`` order: by total degree, then falling power of x."""
    out: list[tuple[int, int]] = []
    for d in range(max(x_degree, y_degree) + 1):
        for px in range(d, -1, -1):
            py = d - px
            if px <= x_degree and py <= y_degree:
                out.append((px, py))
    return out


def _get(table: dict, key: str, kind: type | tuple[type, ...], where: str):
    if key not in table:
        raise GainSetError(f"{where}: missing field '{key}'")
    value = table[key]
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        raise GainSetError(f"{where}: field '{key}' must be {getattr(kind, '__name__', kind)}, "
                           f"got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise GainSetError(f"{where}: field '{key}' is not finite ({value!r})")
    return value


def _parse_gain(t: dict, index: int, where: str) -> Gain:
    w = f"{where} [[gain]] #{index + 1}"
    name = _get(t, "name", str, w)
    if name != GAIN_NAMES[index]:
        raise GainSetError(f"{w}: expected gain '{GAIN_NAMES[index]}' here (order K1..K4), got '{name}'")
    state = _get(t, "state", str, w)
    if state != STATE_ORDER[index]:
        raise GainSetError(f"{w}: gain {name} multiplies '{STATE_ORDER[index]}', not '{state}'")
    unit = _get(t, "unit", str, w)
    coeffs = _get(t, "coefficients", list, w)
    if "terms" in t:
        raw = _get(t, "terms", list, w)
        try:
            terms = [(int(a), int(b)) for a, b in raw]
        except (TypeError, ValueError) as exc:
            raise GainSetError(f"{w}: 'terms' must be a list of [power_x, power_y] pairs") from exc
        if "x_degree" in t or "y_degree" in t:
            raise GainSetError(f"{w}: give either 'terms' or 'x_degree'/'y_degree', not both")
    else:
        xd = _get(t, "x_degree", int, w)
        yd = _get(t, "y_degree", int, w)
        if xd < 0 or yd < 0:
            raise GainSetError(f"{w}: degrees must be >= 0")
        terms = monomials(xd, yd)
    for px, py in terms:
        if not (0 <= px <= MAX_POWER and 0 <= py <= MAX_POWER):
            raise GainSetError(f"{w}: power ({px}, {py}) outside 0..{MAX_POWER}")
    if len(set(terms)) != len(terms):
        raise GainSetError(f"{w}: repeated monomial in 'terms'")
    values: list[float] = []
    for i, c in enumerate(coeffs):
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c):
            raise GainSetError(f"{w}: coefficient #{i} is not a finite number ({c!r})")
        values.append(float(c))
    if len(values) != len(terms):
        raise GainSetError(f"{w}: {len(values)} coefficients for {len(terms)} monomials")
    return Gain(name, state, unit, tuple(terms), tuple(values))


def load_gainset(path: Path) -> GainSet:
    """Reads and checks one gain-set file; raises GainSetError naming the problem."""
    where = str(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise GainSetError(f"{where}: not valid TOML: {exc}") from exc
    schema = _get(data, "schema", str, where)
    if schema != SCHEMA:
        raise GainSetError(f"{where}: schema '{schema}' unsupported, expected '{SCHEMA}'")
    name = _get(data, "name", str, where)
    if not _NAME.match(name):
        raise GainSetError(f"{where}: name '{name}' must match {_NAME.pattern}")
    if path.stem != name:
        raise GainSetError(f"{where}: file name must be '{name}.toml'")
    gid = _get(data, "id", int, where)
    if gid < 1:
        raise GainSetError(f"{where}: id must be >= 1")
    output = _get(data, "output", str, where)
    if output not in OUTPUTS:
        raise GainSetError(f"{where}: output '{output}' not one of {sorted(OUTPUTS)}")
    ff = _get(data, "feedforward", str, where)
    if ff not in FEEDFORWARDS:
        raise GainSetError(f"{where}: feedforward '{ff}' not one of {sorted(FEEDFORWARDS)}")
    order = _get(data, "state_order", list, where)
    if tuple(order) != STATE_ORDER:
        raise GainSetError(f"{where}: state_order must be {list(STATE_ORDER)}")
    sched = _get(data, "scheduling", dict, where)
    ws = f"{where} [scheduling]"
    if _get(sched, "x", str, ws) != "tau_pay_hat" or _get(sched, "y", str, ws) != "k_vsm_hat":
        raise GainSetError(f"{ws}: x must be 'tau_pay_hat' and y 'k_vsm_hat'")
    x_min, x_max = _get(sched, "x_min", float, ws), _get(sched, "x_max", float, ws)
    y_min, y_max = _get(sched, "y_min", float, ws), _get(sched, "y_max", float, ws)
    if not (x_min < x_max and y_min < y_max):
        raise GainSetError(f"{ws}: need x_min < x_max and y_min < y_max")
    if y_min <= 0.0:
        raise GainSetError(f"{ws}: y_min must be > 0 (the feed-forward divides by K_vsm)")
    gains_raw = _get(data, "gain", list, where)
    if len(gains_raw) != 4:
        raise GainSetError(f"{where}: need exactly 4 [[gain]] tables (K1..K4), got {len(gains_raw)}")
    gains = tuple(_parse_gain(t, i, where) for i, t in enumerate(gains_raw))
    return GainSet(path, name, gid, str(data.get("description", "")), output, ff,
                   x_min, x_max, y_min, y_max, gains)


def load_all(directory: Path = GAINSETS_DIR) -> list[GainSet]:
    sets = [load_gainset(p) for p in sorted(directory.glob("*.toml"))]
    if not sets:
        raise GainSetError(f"{directory}: no gain-set files")
    ids: dict[int, str] = {}
    for s in sets:
        if s.id in ids:
            raise GainSetError(f"{s.path}: id {s.id} already used by '{ids[s.id]}'")
        ids[s.id] = s.name
    return sorted(sets, key=lambda s: s.id)


def _c_float(v: float) -> str:
    text = repr(float(v))
    if "e" not in text and "." not in text and "inf" not in text:
        text += ".0"
    return text + "f"


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def horner_layout(g: Gain) -> tuple[int, list[int], list[list[float]]]:
    """The gain in gainsched_poly's layout: highest power of x, highest power of y per power of
    x (-1: none), and the dense rows c[i][j] (coefficient of x^i y^j, 0 where absent) up to the
    highest power of x."""
    c = [[0.0] * (MAX_POWER + 1) for _ in range(MAX_POWER + 1)]
    top_y = [-1] * (MAX_POWER + 1)
    for coeff, (px, py) in zip(g.coefficients, g.terms):   # monomials are unique (parser)
        c[px][py] = coeff
        top_y[px] = max(top_y[px], py)
    top_x = max((px for px, _ in g.terms), default=-1)
    return top_x, top_y, c[:top_x + 1]


def render_header(s: GainSet) -> str:
    guard = f"GAINSET_{s.name.upper()}_H"
    lines = [
        f"/* Generated by codegen/gains.py from {s.path.relative_to(REPO_ROOT) if s.path.is_relative_to(REPO_ROOT) else s.path}.",
        " * Do not edit: change the TOML and regenerate. */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        '#include "gainsched.h"',
        "",
        f"static const gainsched_set gainset_{s.name} = {{",
        f"    {s.id}, {_c_string(s.name)}, {OUTPUTS[s.output]}, {FEEDFORWARDS[s.feedforward]},",
        f"    {_c_float(s.x_min)}, {_c_float(s.x_max)}, {_c_float(s.y_min)}, {_c_float(s.y_max)},",
        "    {",
    ]
    for g in s.gains:
        top_x, top_y, rows = horner_layout(g)
        lines += [
            f"        /* {g.name}: multiplies {g.state}, unit {g.unit}; c[i][j] of x^i y^j */",
            f"        {{ {top_x}, {{ {', '.join(str(b) for b in top_y)} }},",
            "          {",
        ]
        lines += [f"            {{ {', '.join(_c_float(c) for c in row[:max(1, top + 1)])} }},"
                  for row, top in zip(rows, top_y)]          # C fills the rest with 0
        lines += ["          } },"]
    lines += ["    }", "};", "", f"#endif /* {guard} */", ""]
    return "\n".join(lines)


def render_index(sets: list[GainSet]) -> str:
    lines = ["/* Generated by codegen/gains.py: every gain set of firmware/control/gainsets. */",
             "#ifndef GAINSETS_ALL_H", "#define GAINSETS_ALL_H", ""]
    lines += [f'#include "gainset_{s.name}.h"' for s in sets]
    lines += ["", f"#define GAINSETS_COUNT {len(sets)}",
              "static const gainsched_set *const gainsets_table[GAINSETS_COUNT] = {"]
    lines += [f"    &gainset_{s.name}," for s in sets]
    lines += ["};", "", "#endif /* GAINSETS_ALL_H */", ""]
    return "\n".join(lines)


def _write_if_changed(path: Path, text: str) -> None:
    if path.exists() and path.read_text() == text:
        return
    tmp = path.with_name(f".{path.name}.{id(text)}.tmp")
    tmp.write_text(text)
    tmp.replace(path)


def generate(out_dir: Path = DEFAULT_OUT, gainsets_dir: Path = GAINSETS_DIR) -> Path:
    """Writes gainset_<name>.h for every set and gainsets_all.h; returns the include directory."""
    sets = load_all(gainsets_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for s in sets:
        _write_if_changed(out_dir / f"gainset_{s.name}.h", render_header(s))
    _write_if_changed(out_dir / "gainsets_all.h", render_index(sets))
    return out_dir


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m codegen.gains", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output directory")
    ap.add_argument("--gainsets", type=Path, default=GAINSETS_DIR, help="directory of gain-set TOML")
    args = ap.parse_args(argv)
    try:
        out = generate(args.out, args.gainsets)
    except GainSetError as exc:
        ap.exit(2, f"error: {exc}\n")
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
