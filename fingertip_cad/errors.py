"""Error types of the fingertip CAD stage (caught by the CLI and reported as ``error: ...``)."""


from tacbase.errors import ToolkitError


class CadError(ToolkitError):
    """Base class for every error this package raises on bad input or a failed build."""


class ParameterError(CadError, ValueError):
    """A design parameter is out of its allowed range; the message names parameter, value and range."""


class ConfigFileError(CadError):
    """A config file could not be read or holds unknown keys; the message names the file."""


class BuildError(CadError):
    """A boolean or export step produced an invalid solid (should not happen for validated parameters)."""
