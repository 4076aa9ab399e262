"""The units codegen knows, with their SI base-unit exponents (FMI ``UnitDefinitions``).

A unit name is written the FMI/Modelica way: factors joined by ``.``, at most one ``/``,
an integer exponent directly after a symbol (``kg.m2``, ``N.m.s/rad``, ``m/s2``). Only the
names listed in :data:`KNOWN_UNITS` are accepted in a manifest; their exponents are derived
from the symbols below so that no exponent is typed by hand. ``rad`` is kept as its own
base unit (the FMI ``rad`` exponent), so ``N.m`` (torque) and ``N.m/rad`` (stiffness) stay
distinct.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

#: FMI base units, in the order of the FMI ``BaseUnit`` attributes.
BASE_UNITS: tuple[str, ...] = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

# Exponents of the symbols a unit name may be built from (SI base and derived units).
_SYMBOLS: dict[str, dict[str, int]] = {
    "kg": {"kg": 1},
    "m": {"m": 1},
    "s": {"s": 1},
    "A": {"A": 1},
    "K": {"K": 1},
    "mol": {"mol": 1},
    "cd": {"cd": 1},
    "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "Hz": {"s": -1},
    "C": {"s": 1, "A": 1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2},
    "Wb": {"kg": 1, "m": 2, "s": -2, "A": -1},
    "T": {"kg": 1, "s": -2, "A": -1},
}

#: Every unit a manifest may use. Add a name here when a model needs it.
KNOWN_UNITS: tuple[str, ...] = (
    "1",
    # time, frequency
    "s", "Hz", "1/s",
    # angles and their rates
    "rad", "rad/s", "rad/s2", "rad/s3",
    # length and its rates
    "m", "m/s", "m/s2", "m2", "m3",
    # mass, inertia, density
    "kg", "kg.m", "kg.m2", "kg/m3", "kg/s",
    # force, stiffness, damping
    "N", "N/m", "N.s/m", "N/rad", "N/A",
    # torque, rotational stiffness and damping, motor constants
    "N.m", "N.m/rad", "N.m.s/rad", "N.m.s2/rad", "N.m/A", "N.m/(rad/s)", "N.m.s",
    # electrical
    "A", "V", "Ohm", "H", "C", "V.s/rad", "A/s", "V/A", "A/rad", "A.s/rad", "V/rad", "A/(rad.s)",
    # power, energy, pressure, magnetism, temperature
    "W", "J", "Pa", "T", "Wb", "A/m", "K",
    # per-unit gains used by controllers
    "1/rad", "1/m", "1/N", "1/(N.m)", "rad/(N.m)", "rad/m", "m/rad",
)

_FACTOR = re.compile(r"^([A-Za-z]+)(-?[0-9]+)?$")


@dataclass(frozen=True)
class DisplayUnit:
    """An FMI display unit: ``display = factor * value + offset``."""

    name: str
    factor: float
    offset: float = 0.0


@dataclass(frozen=True)
class UnitDefinition:
    """One FMI ``<Unit>``: its name and non-zero base-unit exponents."""

    name: str
    exponents: dict[str, int]
    display_units: tuple[DisplayUnit, ...] = ()


class UnitError(ValueError):
    """A unit name that codegen does not know (raised as ManifestError by the manifest)."""


_DEG = 180.0 / 3.141592653589793

_DISPLAY_UNITS: dict[str, tuple[DisplayUnit, ...]] = {
    "rad": (DisplayUnit("deg", _DEG),),
    "rad/s": (DisplayUnit("deg/s", _DEG), DisplayUnit("rpm", 30.0 / 3.141592653589793)),
    "rad/s2": (DisplayUnit("deg/s2", _DEG),),
    "m": (DisplayUnit("mm", 1e3),),
    "N/m": (DisplayUnit("N/mm", 1e-3),),
    "N.m/rad": (DisplayUnit("N.m/deg", 1.0 / _DEG),),
}


def _add(into: dict[str, int], exps: dict[str, int], sign: int) -> None:
    for base, e in exps.items():
        into[base] = into.get(base, 0) + sign * e


def _parse_product(text: str, unit: str) -> dict[str, int]:
    """Exponents of ``a.b2.c`` or of ``(a.b/c)`` (one level of parentheses)."""
    if text.startswith("(") and text.endswith(")"):
        return _parse_quotient(text[1:-1], unit)
    out: dict[str, int] = {}
    if text == "1":
        return out
    for factor in text.split("."):
        match = _FACTOR.match(factor)
        if match is None or match.group(1) not in _SYMBOLS:
            raise UnitError(f"cannot parse unit {unit!r} (factor {factor!r})")
        power = int(match.group(2) or "1")
        _add(out, _SYMBOLS[match.group(1)], power)
    return out


def _parse_quotient(text: str, unit: str) -> dict[str, int]:
    depth = 0
    split = -1
    for pos, char in enumerate(text):
        depth += {"(": 1, ")": -1}.get(char, 0)
        if char == "/" and depth == 0:
            if split >= 0:
                raise UnitError(f"cannot parse unit {unit!r} (more than one '/')")
            split = pos
    if split < 0:
        return _parse_product(text, unit)
    out = _parse_product(text[:split], unit)
    _add(out, _parse_product(text[split + 1:], unit), -1)
    return out


def base_exponents(unit: str) -> dict[str, int]:
    """Non-zero SI base-unit exponents of a known unit, in :data:`BASE_UNITS` order."""
    if unit not in KNOWN_UNITS:
        raise UnitError(
            f"unknown unit {unit!r} (known units are listed in codegen/units.py: "
            + ", ".join(KNOWN_UNITS) + ")"
        )
    exps = _parse_quotient(unit, unit)
    return {b: exps[b] for b in BASE_UNITS if exps.get(b, 0) != 0}


def unit_definition(unit: str) -> UnitDefinition:
    """The FMI unit definition of a known unit; :class:`UnitError` for an unknown one."""
    return UnitDefinition(unit, base_exponents(unit), _DISPLAY_UNITS.get(unit, ()))


def is_known(unit: str) -> bool:
    """Whether ``unit`` may be used in a manifest."""
    return unit in KNOWN_UNITS
