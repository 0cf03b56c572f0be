"""The monitor's error type: a one-line message (exit 3) in ``python -m vla_adapter monitor``."""

from __future__ import annotations

from vla_adapter.errors import VlaAdapterError


class MonitorError(VlaAdapterError):
    """A stream that cannot be opened or read, a checkpoint that does not fit it, or an HTTP port that cannot be
    bound; the message names the file, port or parameter, the value and what was expected."""
