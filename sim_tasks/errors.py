"""Error type of the simulated tasks: a task configuration or a demonstration request out of range."""

from __future__ import annotations

from tacbase.errors import ToolkitError


class SimTaskError(ToolkitError, ValueError):
    """A simulated-task parameter out of range; the message names the field, the value and the allowed range."""
