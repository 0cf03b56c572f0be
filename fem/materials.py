"""Isotropic linear-elastic material presets (units: MPa = N/mm^2, matching the mm/N mesh units).

Sources (datasheet values; Poisson ratios are not on these datasheets and are the usual
literature assumptions stated with each preset):

- Ecoflex 00-30 (Smooth-On technical bulletin): 100 % modulus 10 psi = 0.069 MPa, used as the
  small-strain secant modulus E; nu = 0.499 (nearly incompressible silicone).
- Dragon Skin 30 (Smooth-On technical bulletin): 100 % modulus 86 psi = 0.593 MPa, used as E;
  nu = 0.499.
- TPU 95A (Ultimaker TPU 95A technical data sheet): tensile modulus 26 MPa (ISO 527, printed
  specimen); nu = 0.45 (typical for thermoplastic polyurethane).
- PLA (Ultimaker PLA technical data sheet): tensile modulus 2346.5 MPa (ISO 527, printed
  specimen, XY); nu = 0.36 (typical for PLA).

The 100 % modulus of a silicone is a secant value at large strain; at small strain the
tangent modulus is of the same order, which is all a linear model of a 0-10 N load claims.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import MaterialError

# nu at or above which the displacement-only P2 formulation is replaced by Taylor-Hood P2/P1:
# lambda/mu = 2 nu / (1 - 2 nu) reaches 49 at nu = 0.49, where volumetric locking starts to bite.
MIXED_FORMULATION_NU = 0.49


@dataclass(frozen=True)
class Material:
    """Isotropic linear-elastic material.

    Attributes:
        name: preset or user label.
        E_MPa: Young's modulus in MPa (N/mm^2), > 0.
        nu: Poisson ratio, -1 < nu < 0.5.
        source: where E and nu come from.
        density_g_cm3: mass density in g/cm^3 (for the body mass a sweep reports), or None if unknown.
    """

    name: str
    E_MPa: float
    nu: float
    source: str = "user supplied"
    density_g_cm3: float | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.E_MPa, (int, float)) and math.isfinite(self.E_MPa)) or self.E_MPa <= 0:
            raise MaterialError(
                f"material {self.name!r}: E_MPa = {self.E_MPa!r} is not allowed; need a finite E_MPa > 0"
            )
        if not (isinstance(self.nu, (int, float)) and math.isfinite(self.nu)) or not (-1.0 < self.nu < 0.5):
            raise MaterialError(
                f"material {self.name!r}: nu = {self.nu!r} is not allowed; need -1 < nu < 0.5 "
                "(nu = 0.5 is exactly incompressible and has no finite Lame lambda)"
            )

    @property
    def lame_lambda_MPa(self) -> float:
        """Lame lambda = E nu / ((1 + nu)(1 - 2 nu)), MPa."""
        return self.E_MPa * self.nu / ((1.0 + self.nu) * (1.0 - 2.0 * self.nu))

    @property
    def shear_modulus_MPa(self) -> float:
        """Shear modulus mu = E / (2 (1 + nu)), MPa."""
        return self.E_MPa / (2.0 * (1.0 + self.nu))

    @property
    def needs_mixed_formulation(self) -> bool:
        """True when nu >= MIXED_FORMULATION_NU: displacement-only P2 would lock, use Taylor-Hood P2/P1."""
        return self.nu >= MIXED_FORMULATION_NU

    def with_modulus(self, E_MPa: float) -> Material:
        """The same material with Young's modulus `E_MPa` (MPa)."""
        return Material(self.name, E_MPa, self.nu, self.source, self.density_g_cm3)


PRESETS: dict[str, Material] = {
    "ecoflex_00_30": Material(
        "ecoflex_00_30", 0.069, 0.499,
        "Smooth-On Ecoflex 00-30 technical bulletin, 100% modulus 10 psi; nu assumed 0.499; specific gravity 1.07",
        1.07,
    ),
    "dragon_skin_30": Material(
        "dragon_skin_30", 0.593, 0.499,
        "Smooth-On Dragon Skin 30 technical bulletin, 100% modulus 86 psi; nu assumed 0.499; specific gravity 1.08",
        1.08,
    ),
    "tpu_95a": Material(
        "tpu_95a", 26.0, 0.45,
        "Ultimaker TPU 95A technical data sheet, tensile modulus 26 MPa; nu assumed 0.45; density 1.22 g/cm^3",
        1.22,
    ),
    "pla": Material(
        "pla", 2346.5, 0.36,
        "Ultimaker PLA technical data sheet, tensile modulus 2346.5 MPa; nu assumed 0.36; density 1.24 g/cm^3",
        1.24,
    ),
}


def material_preset(name: str) -> Material:
    """Return the preset called ``name`` (see :data:`PRESETS`)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise MaterialError(f"unknown material preset {name!r}; choose one of {sorted(PRESETS)}") from None
