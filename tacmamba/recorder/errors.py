"""The recorder's error type: a port that cannot be opened, a device that did not come back, a bad setting."""

from __future__ import annotations

from tacbase.errors import ToolkitError


class RecorderError(ToolkitError):
    """A recording problem the user can fix; the message names the port, the setting or the value."""
