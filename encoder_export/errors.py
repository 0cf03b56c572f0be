"""Error types of the export stage. Every message names the file, field or tensor and the offending value."""

from __future__ import annotations

from tacbase.errors import ToolkitError


class ExportError(ToolkitError, RuntimeError):
    """Base class: anything the export CLI reports as `error: ...` (exit code 2)."""


class ImageFormatError(ExportError):
    """A firmware image is not readable: bad magic, unknown version, CRC mismatch, truncated, bad section."""


class ProfileError(ExportError):
    """The encoder config does not fit the firmware profile (sizes, RevIN mode, memory)."""


class QuantizationError(ExportError):
    """A quantization parameter falls outside the integer ranges the spec guarantees (overflow, shift range)."""
