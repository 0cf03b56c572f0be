"""The root of every package's error classes, and the exit codes all command lines share.

A :class:`ToolkitError` is a problem the user can fix: a malformed file, a parameter out of range, a missing
optional dependency. Command lines print it as one line (``error: <message>``, exit 3); anything else escaping a
command is a bug and keeps its traceback. Messages name the file, line or field, the value and what was expected.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_CHECK_FAILED = 1  # the command ran, and a check it makes failed: a budget, a parity, a verification
EXIT_USAGE = 2  # argparse's own code for a malformed command line
EXIT_BAD_INPUT = 3  # bad input file, bad parameter value, or a runtime problem outside the program
EXIT_INTERRUPTED = 130  # Ctrl-C, as a shell reports SIGINT (128 + 2)


class ToolkitError(Exception):
    """Base class of every package's error types: bad input, bad parameters, or an environment problem."""


class MissingDependencyError(ToolkitError):
    """An optional package or system tool is not installed; the message names what to install."""

    def __init__(self, what: str, install_hint: str):
        super().__init__(f"{what} is not available; install it with: {install_hint}")
        self.what = what
        self.install_hint = install_hint


def require_module(module: str, install_hint: str):
    """Import an optional dependency or raise :class:`MissingDependencyError` naming how to install it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingDependencyError(f"Python package {module!r} ({exc})", install_hint) from None
