"""Progress bars for long work that switch themselves off when nobody is watching.

A bar is drawn only when stderr is a terminal and the command was not run with ``--quiet``: a ``make demo`` log
or a CI run would otherwise fill with thousands of carriage-return updates.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable


def progress_enabled(quiet: bool = False) -> bool:
    """True when a progress bar should be drawn: not quiet, and stderr is an interactive terminal."""
    if quiet:
        return False
    isatty = getattr(sys.stderr, "isatty", None)
    return bool(isatty and isatty())


def progress(iterable: Iterable | None = None, *, desc: str | None = None, total: int | None = None,
             quiet: bool = False, leave: bool = False, **kwargs):
    """A tqdm bar over `iterable` (or a manual one when `iterable` is None), disabled as :func:`progress_enabled`."""
    from tqdm import tqdm

    return tqdm(iterable, desc=desc, total=total, disable=not progress_enabled(quiet), leave=leave,
                dynamic_ncols=True, **kwargs)
