"""Error types of the export stage. Every message names the file, field or tensor and the offending value.

Image and quantization errors belong to the integer-step family below this package
(`integer_step.errors.ImageFormatError`, `QuantizationError`); all derive from tacbase's ToolkitError, so the CLI
reports each as one `error:` line.
"""

from __future__ import annotations

from tacbase.errors import ToolkitError


class ExportError(ToolkitError, RuntimeError):
    """Base class of the export stage's own errors (the CLI reports them as `error: ...`, exit code 3)."""


class ProfileError(ExportError):
    """The encoder config does not fit the firmware profile (sizes, RevIN mode, memory)."""
