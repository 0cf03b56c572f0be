"""Error type raised by the tactile data stage (generator configs, recordings, real-data loading).

Command lines print a :class:`TactileDataError` as one line ``error: <message>`` (exit code 3) instead of a
traceback, so every message names the offending parameter / file / line / value and what was expected.
"""

from __future__ import annotations

from tacbase.errors import ToolkitError


class TactileDataError(ToolkitError, ValueError):
    """Bad tactile data or configuration; the message names file, line, parameter and value."""
