"""The two bought parts the fingertip module is fitted to: the button load cell and the gripper jaw (mm, N).

They sit below both the presets (which instantiate them with provenance notes) and the design parameters (which
default to a preset), so neither of those two modules has to import the other back.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .param_checks import check_field_types, check_range


@dataclass(frozen=True)
class SensorSpec:
    """Single-axis button load cell: cylindrical body with a raised load button on top (mm, N)."""

    name: str = "button10"
    description: str = ""
    body_diameter_mm: float = 10.0
    body_height_mm: float = 4.0
    button_diameter_mm: float = 4.0
    button_height_mm: float = 0.8
    cable_diameter_mm: float = 1.6
    cable_axis_height_mm: float = 2.0  # cable axis above the sensor's bottom face
    rated_force_n: float = 50.0
    sources: dict[str, str] = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        check_field_types(self)
        check_range(self, "body_diameter_mm", 4.0, 40.0)
        check_range(self, "body_height_mm", 1.0, 20.0)
        check_range(self, "button_diameter_mm", 1.0, self.body_diameter_mm)
        check_range(self, "button_height_mm", 0.2, 5.0)
        check_range(self, "cable_diameter_mm", 0.5, 5.0)
        check_range(self, "cable_axis_height_mm", self.cable_diameter_mm / 2, self.body_height_mm)
        check_range(self, "rated_force_n", 0.1, 10000.0, "N")


@dataclass(frozen=True)
class GripperJaw:
    """The parallel-gripper finger the clamps grip, modelled as a rectangular bar (mm)."""

    name: str = "piper"
    description: str = ""
    jaw_width_mm: float = 16.0  # across the finger (x)
    jaw_thickness_mm: float = 8.0  # along the closing direction (z)
    jaw_length_mm: float = 30.0  # usable straight length (y)
    stroke_mm: float = 70.0  # total opening range of the gripper, used only for reporting
    sources: dict[str, str] = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        check_field_types(self)
        check_range(self, "jaw_width_mm", 4.0, 60.0)
        check_range(self, "jaw_thickness_mm", 2.0, 30.0)
        check_range(self, "jaw_length_mm", 8.0, 120.0)
        check_range(self, "stroke_mm", 1.0, 400.0)
