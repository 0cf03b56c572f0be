"""The one way every ``python -m <package>`` entry runs: parse, dispatch, and turn errors into exit codes.

Each package keeps its parser in ``cli.py`` (a ``build_parser()`` whose sub-commands set ``func``) and a
three-line ``__main__.py`` that calls :func:`run`. Exit codes (:mod:`tacbase.errors`):

====  ==========================================================================================
0     ok
1     the command ran and a check it makes failed (a budget, a parity, a verification)
2     usage: argparse rejected the command line
3     bad input or a runtime problem: one line ``error: <message>`` on stderr, no traceback
130   interrupted (Ctrl-C): one line, earlier outputs intact
====  ==========================================================================================

Only :class:`~tacbase.errors.ToolkitError` (every package's own error classes derive from it), the extra
classes a package names, and ``OSError`` become one-line messages. Anything else is a bug and keeps its
traceback, so it gets reported rather than mistaken for bad input.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence

from .errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED, ToolkitError


def run(build_parser: Callable[[], argparse.ArgumentParser], argv: Sequence[str] | None = None,
        error_types: tuple[type[BaseException], ...] = ()) -> int:
    """Parse `argv` with `build_parser()`, call ``args.func(args)`` and map the outcome to an exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2): argparse has printed it already
        return int(exc.code or 0)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted: earlier outputs are unchanged", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (ToolkitError, *error_types) as exc:
        print(f"error: {one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


def one_line(exc: BaseException) -> str:
    """The exception's message on one line (the CLI contract: one line on stderr)."""
    text = str(exc) or type(exc).__name__
    return " ".join(text.split())


def add_quiet(parser: argparse.ArgumentParser, *, no_progress_alias: bool = False) -> None:
    """``--quiet``: no progress bars and no per-step chatter (bars are off anyway when stderr is not a terminal)."""
    names = ["--quiet", "-q"] + (["--no-progress"] if no_progress_alias else [])
    parser.add_argument(*names, dest="quiet", action="store_true",
                        help="no progress bars or per-step output (bars are off when stderr is not a terminal)")


def add_out(parser: argparse.ArgumentParser, *, what: str = "output directory", required: bool = True,
            overwrite: bool = True) -> None:
    """``--out DIR`` (required by default: nothing writes into the committed reports/ unless told to)."""
    parser.add_argument("--out", required=required, metavar="DIR", help=what)
    if overwrite:
        parser.add_argument("--overwrite", action="store_true",
                            help="replace an earlier output of this same command in --out")


def bounded_int(lo: int, hi: int, name: str = "value") -> Callable[[str], int]:
    """An argparse type: an integer in [lo, hi]; outside it is a usage error naming the limit."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: {text!r} is not an integer") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{name}: {v} is outside [{lo}, {hi}]")
        return v

    parse.__name__ = name
    return parse


def bounded_float(lo: float, hi: float, name: str = "value", *, lo_open: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite float in [lo, hi] (or (lo, hi] with `lo_open`); NaN is refused, never a default."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: {text!r} is not a number") from None
        if not math.isfinite(v) or v > hi or v < lo or (lo_open and v == lo):
            interval = f"{'(' if lo_open else '['}{lo}, {hi}]"
            raise argparse.ArgumentTypeError(f"{name}: {text} is outside {interval}")
        return v

    parse.__name__ = name
    return parse
