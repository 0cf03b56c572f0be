"""Error types of the FEM stage; the CLI prints each as one ``error: ...`` line, exit code 3."""

from tacbase.errors import ToolkitError


class FemError(ToolkitError):
    """Base class of every error the FEM stage raises on purpose."""


class GeometryError(FemError):
    """The input surface cannot be meshed (not watertight, not a volume, unreadable file)."""


class ContractError(FemError):
    """A CAD directory written under another CAD->FEM contract version (or before versions existed)."""


class PatchError(FemError):
    """A named surface patch is missing, empty, out of range or did not reach the tet mesh."""


class MaterialError(FemError):
    """Material constants outside the range linear elasticity allows (E <= 0, nu outside (-1, 0.5))."""


class ConfigError(FemError):
    """A configuration value is outside its allowed range."""


class SizeLimitError(ConfigError):
    """A mesh (or grid) the settings ask for would exceed a documented size limit; checked before allocating."""


class MesherError(FemError):
    """The tetrahedral mesher failed, crashed or produced an unusable mesh."""


class MesherTimeoutError(MesherError):
    """The mesher child process exceeded its hard time limit and was killed (``pid``: the child's)."""

    def __init__(self, message: str, pid: int | None = None):
        super().__init__(message)
        self.pid = pid


class SolverError(FemError):
    """The linear solve or the contact active set did not converge, or a result is not finite."""


class SensorLiftOffError(SolverError):
    """Under unilateral contact the load lifts the whole sensor face off the sensor: the sensor reads nothing.

    A property of the design and load (a sweep records it as infeasible), not a numerical failure.
    """
