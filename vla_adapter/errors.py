"""Error types of the host adapter; both are one-line messages (exit 3) in ``python -m vla_adapter``."""

from __future__ import annotations

from tacbase.errors import ToolkitError


class VlaAdapterError(ToolkitError, ValueError):
    """A host-side parameter out of range, an unreadable input, or a link that cannot be opened; the message
    names the file or parameter, the value and what was expected."""


class LeRobotExportError(VlaAdapterError):
    """Inconsistent episodes, or a dataset on disk that does not match its meta/info.json."""
