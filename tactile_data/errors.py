"""Error type raised by the tactile data stage (generator configs, recordings, real-data loading).

The CLI catches :class:`TactileDataError` and prints ``error: <message>`` (exit code 2) instead of a
traceback, so every message names the offending parameter / file / line / value.
"""

from __future__ import annotations

from tacbase.errors import ToolkitError


class TactileDataError(ToolkitError, ValueError):
    """Bad tactile data or configuration; the message names file, line, parameter and value."""
