"""Error types of the fingertip CAD stage (the CLI prints each as one ``error: ...`` line, exit 3)."""

from tacbase.errors import ToolkitError


class CadError(ToolkitError):
    """Base class for every error this package raises on bad input or a failed build."""


class ParameterError(CadError, ValueError):
    """A design parameter has the wrong type, is out of its allowed range or breaks a design rule.

    The message names parameter, value and range; ``cls``, ``field``, ``value`` and ``expected`` carry the same
    for a caller (the design-file reader) that adds the file and section.
    """

    def __init__(self, message: str, *, cls: str | None = None, field: str | None = None, value: object = None,
                 expected: str | None = None):
        super().__init__(message)
        self.cls, self.field, self.value, self.expected = cls, field, value, expected


class ConfigFileError(CadError):
    """A design file could not be read, is malformed or holds unknown keys; the message names the file."""


class BuildError(CadError):
    """A boolean or export step produced an invalid solid (should not happen for validated parameters)."""
