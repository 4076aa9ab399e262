"""The errors the toolchain reports to its user, and how the ``exo`` command prints them.

Every error that means "the input is wrong" or "the run failed for a reason the user can act
on" derives from :class:`ExoError` (system descriptions, signals, the master, scenarios,
sweeps, grids, SSP export, telemetry, the stability engine, FMPy runs). The FMU builder
(:mod:`codegen`) sits below this package and cannot derive from it; its errors
(:data:`FOREIGN_USER_ERRORS`) are mapped to the same treatment by :func:`explain`.

``exo`` (orchestrator/cli.py) catches every exception of a command, prints
``exo <command>: <message>`` on stderr and exits with :attr:`ExoError.exit_code`: 2 for a
usage error (:class:`UsageError`: options that do not fit together), 1 for any other failure.
It never shows a Python traceback unless asked (``exo --traceback ...``); an exception that is
none of the above is a bug, reported as an internal error with that hint.
"""

from __future__ import annotations

import errno
import os

from codegen.build import BuildError
from codegen.cbuild import CompileError
from codegen.gains import GainSetError
from codegen.manifest import ManifestError
from codegen.units import UnitError

EXIT_FAILURE = 1
EXIT_USAGE = 2


class ExoError(Exception):
    """An error with a message meant for the user (it names the file, option or variable and
    says what to do). ``exit_code``: what ``exo`` exits with."""

    exit_code = EXIT_FAILURE


class UsageError(ExoError):
    """Options or arguments that do not fit together (``exo`` exits 2, as for argparse's own
    usage errors)."""

    exit_code = EXIT_USAGE


class ResourceLimitError(ExoError):
    """A run that would need more memory than the machine has (refused before allocating)."""


def not_utf8(exc: UnicodeDecodeError) -> str:
    """The problem of a TOML file that is not UTF-8 text (TOML files are UTF-8): where the
    first byte that is not, and what it may be."""
    text = exc.object[:exc.start]
    line = text.count(b"\n") + 1
    col = exc.start - (text.rfind(b"\n") + 1) + 1
    return (f"not UTF-8 text: byte {exc.object[exc.start]:#04x} at line {line}, column {col} "
            "(TOML files are UTF-8; saved in another encoding, e.g. Latin-1 or UTF-16?)")


FOREIGN_USER_ERRORS: tuple[type[BaseException], ...] = (
    BuildError, CompileError, GainSetError, ManifestError, UnitError)
"""The FMU builder's errors: messages written for the user, but below :class:`ExoError` in the
package order (docs/architecture.md, "Layout")."""


def _os_message(exc: OSError) -> str:
    """``path: reason`` for an OSError (FileNotFoundError, PermissionError, ...)."""
    reason = exc.strerror or (os.strerror(exc.errno) if exc.errno else str(exc))
    names = [str(n) for n in (exc.filename, exc.filename2) if n is not None]
    if not names:
        return str(exc)
    hint = ""
    if exc.errno == errno.ENOENT:
        hint = " (check the path; relative paths are taken from the current directory)"
    return f"{' -> '.join(names)}: {reason}{hint}"


def explain(exc: BaseException) -> tuple[str, int, bool]:
    """(message, exit code, expected) for an exception raised by an ``exo`` command.
    ``expected`` is False for an exception the toolchain does not raise on purpose (a bug:
    the message says so)."""
    if isinstance(exc, ExoError):
        return str(exc), exc.exit_code, True
    if isinstance(exc, FOREIGN_USER_ERRORS):
        return str(exc), EXIT_FAILURE, True
    if isinstance(exc, OSError) and (exc.filename is not None or exc.strerror):
        return _os_message(exc), EXIT_FAILURE, True
    if isinstance(exc, MemoryError):
        msg = (f"out of memory ({exc or 'an allocation failed'}); shorten the run or raise "
               "its output interval")
        return msg, EXIT_FAILURE, True
    if isinstance(exc, (FileNotFoundError, ValueError, RuntimeError)):
        # the errors the command line always reported as plain messages
        return str(exc), EXIT_FAILURE, True
    text = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    msg = (f"internal error ({text}); run again with `exo --traceback ...` to see where, "
           "and report it")
    return msg, EXIT_FAILURE, False
