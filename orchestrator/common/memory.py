"""How much memory a run may ask for: tables and result arrays are checked against the
machine's memory before they are allocated, so a mistyped stop time or output interval is
refused with the numbers instead of a 70 GiB allocation failing (or the machine swapping)."""

from __future__ import annotations

import os

FRACTION = 0.5
"""Share of the physical memory one table or result may take (results are copied again when
they are written as Parquet and CSV)."""


def physical_memory() -> int | None:
    """Bytes of physical memory of this machine, None when the system does not say."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):
        return None


def limit() -> int:
    """Bytes one table or result may take: :data:`FRACTION` of the physical memory (16 GiB
    when it is unknown)."""
    mem = physical_memory()
    return int(FRACTION * mem) if mem else 16 << 30


def format_bytes(n: float) -> str:
    """``n`` bytes in binary units, e.g. ``74.5 GiB``."""
    size = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if size < 1024.0 or unit == "EiB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.3g} {unit}"
        size /= 1024.0
    raise AssertionError("unreachable")


def too_large(n_values: float, what: str, bytes_per_value: int = 8) -> str | None:
    """None when ``n_values`` values fit in :func:`limit`, else a sentence naming the count
    and the memory (``what``: e.g. "the output grid has 1,000,000,000,001 rows x 3
    columns")."""
    need = float(n_values) * bytes_per_value
    cap = limit()
    if need <= cap:
        return None
    mem = physical_memory()
    of = f" of {format_bytes(mem)}" if mem else ""
    return (f"{what}: {format_bytes(need)}, more than {FRACTION:.0%} of this machine's "
            f"memory ({format_bytes(cap)}{of}); refused before allocating")


def count(n: float) -> str:
    """An integer count with thousands separators (``1,000,001``); huge ones as ``1e+21``."""
    return f"{int(n):,}" if n < 1e18 else f"{n:.3g}"
