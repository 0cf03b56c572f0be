"""Error type of Stage 2: a bench parameter out of range, or an earlier report that cannot be merged."""

from __future__ import annotations

from tacbase.errors import ToolkitError


class Stage2Error(ToolkitError, ValueError):
    """The message names the file or parameter, the field, the value and what was expected."""
