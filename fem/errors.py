"""Error types of the FEM stage; the CLI turns each into ``error: ...`` and exit code 2."""


from tacbase.errors import ToolkitError


class FemError(ToolkitError):
    """Base class of every error the FEM stage raises on purpose."""


class GeometryError(FemError):
    """The input surface cannot be meshed (not watertight, not a volume, unreadable file)."""


class PatchError(FemError):
    """A named surface patch is missing, empty, out of range or did not reach the tet mesh."""


class MaterialError(FemError):
    """Material constants outside the range linear elasticity allows (E <= 0, nu outside (-1, 0.5))."""


class ConfigError(FemError):
    """A configuration value is outside its allowed range."""


class MesherError(FemError):
    """The tetrahedral mesher failed, crashed or produced an unusable mesh."""


class MesherTimeoutError(MesherError):
    """The mesher child process exceeded its hard time limit and was killed."""


class SolverError(FemError):
    """The linear solve or the contact active set did not converge, or a result is not finite."""
