"""Error types of the integer step. Every message names the file, section or field, the value and what was expected."""

from __future__ import annotations

from tacbase.errors import ToolkitError


class IntegerStepError(ToolkitError, RuntimeError):
    """Base class of the integer-step family (the CLIs report it as one `error: ...` line, exit code 3)."""


class ImageFormatError(IntegerStepError):
    """A firmware image is not valid: bad magic, unknown version, CRC mismatch, truncated, or a header config
    that disagrees with a section's dtype or shape."""


class QuantizationError(IntegerStepError):
    """A quantization parameter falls outside the integer ranges the spec guarantees (overflow, shift range)."""


class KernelInputError(IntegerStepError):
    """A tick input the kernel cannot take: wrong shape or dtype, a Q12 sample outside 21 bits, NaN force."""
