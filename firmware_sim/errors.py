"""Error types of the firmware simulator; the CLI turns them into `error: ...` and exit code 2."""

from __future__ import annotations

from tacbase.errors import ToolkitError


class FirmwareSimError(ToolkitError, RuntimeError):
    """A bad input (file, parameter, image) or a failed build/emulation; the message names what and why."""


class ToolchainMissing(FirmwareSimError):
    """A compiler or emulator needed for this step is not installed; the message says which package brings it."""
