"""Gripper-jaw and force-sensor presets.

Every dimension carries a provenance note. Where we had no drawing to measure from, the value is
marked ``estimate``: measure your own jaw / sensor with calipers and pass a config file
(``python -m fingertip_cad build --config my.toml``) before printing.

The jaw is modelled as a straight bar of rectangular cross-section (``jaw_width_mm`` across the
finger, ``jaw_thickness_mm`` along the closing direction) over ``jaw_length_mm`` of usable straight
length, which is what the two clamp plates grip.
"""

from __future__ import annotations

from .bought_parts import GripperJaw, SensorSpec
from .errors import ParameterError

GRIPPERS: dict[str, GripperJaw] = {
    "piper": GripperJaw(
        name="piper",
        description="AgileX PiPER parallel gripper finger (the paper's platform)",
        jaw_width_mm=16.0,
        jaw_thickness_mm=8.0,
        jaw_length_mm=30.0,
        stroke_mm=70.0,
        sources={
            "jaw_width_mm": "estimate (no public finger drawing found; from product photos)",
            "jaw_thickness_mm": "estimate (from product photos)",
            "jaw_length_mm": "estimate (usable straight length near the finger end)",
            "stroke_mm": "AgileX PiPER spec sheet: gripper range 0-70 mm (quoted from memory, verify)",
        },
    ),
    "robotiq_2f85": GripperJaw(
        name="robotiq_2f85",
        description="Robotiq 2F-85 fingertip link (pad removed)",
        jaw_width_mm=22.0,
        jaw_thickness_mm=10.0,
        jaw_length_mm=32.0,
        stroke_mm=85.0,
        sources={
            "jaw_width_mm": "estimate (2F-85 fingertip pad about 22 mm wide, from memory of the manual drawing)",
            "jaw_thickness_mm": "estimate",
            "jaw_length_mm": "estimate",
            "stroke_mm": "Robotiq 2F-85 name/spec: 85 mm stroke",
        },
    ),
    "franka_hand": GripperJaw(
        name="franka_hand",
        description="Franka Emika Hand finger (standard finger)",
        jaw_width_mm=18.0,
        jaw_thickness_mm=9.0,
        jaw_length_mm=32.0,
        stroke_mm=80.0,
        sources={
            "jaw_width_mm": "estimate (from product photos)",
            "jaw_thickness_mm": "estimate",
            "jaw_length_mm": "estimate",
            "stroke_mm": "Franka Hand spec: 80 mm total travel (40 mm per finger), from memory, verify",
        },
    ),
    "widowx_250": GripperJaw(
        name="widowx_250",
        description="Trossen WidowX 250 / Interbotix X-series gripper finger",
        jaw_width_mm=14.0,
        jaw_thickness_mm=6.0,
        jaw_length_mm=30.0,
        stroke_mm=74.0,
        sources={
            "jaw_width_mm": "estimate",
            "jaw_thickness_mm": "estimate",
            "jaw_length_mm": "estimate",
            "stroke_mm": "estimate",
        },
    ),
}

SENSORS: dict[str, SensorSpec] = {
    "button10": SensorSpec(
        name="button10",
        description="generic 10 mm miniature button (compression) load cell, e.g. 0-5 kgf class",
        body_diameter_mm=10.0,
        body_height_mm=4.0,
        button_diameter_mm=4.0,
        button_height_mm=0.8,
        cable_diameter_mm=1.6,
        cable_axis_height_mm=2.0,
        rated_force_n=50.0,
        sources={
            "all": "estimate: typical dimensions of the widely sold 10 mm button load cells; "
            "not taken from one vendor's drawing -- measure yours",
        },
    ),
    "button13_low": SensorSpec(
        name="button13_low",
        description="low-profile subminiature compression cell, burster 8413-class (3.4 mm high)",
        body_diameter_mm=13.0,
        body_height_mm=3.4,
        button_diameter_mm=3.0,
        button_height_mm=0.6,
        cable_diameter_mm=1.5,
        cable_axis_height_mm=1.7,
        rated_force_n=20.0,
        sources={
            "body_height_mm": "burster 8413 data sheet: 'only 3.4 mm' height",
            "body_diameter_mm": "estimate",
            "button_diameter_mm": "estimate",
            "button_height_mm": "estimate",
            "cable_diameter_mm": "estimate",
            "cable_axis_height_mm": "estimate (cable exits radially at mid height)",
            "rated_force_n": "burster 8413 ranges start at 0-2.5 N; 20 N picked as a mid range",
        },
    ),
}


def gripper(name: str) -> GripperJaw:
    """The gripper-jaw preset `name` (see :data:`GRIPPERS`); ParameterError naming the allowed ones."""
    try:
        return GRIPPERS[name]
    except KeyError:
        raise ParameterError(f"gripper preset {name!r} unknown; allowed: {sorted(GRIPPERS)}") from None


def sensor(name: str) -> SensorSpec:
    """The sensor preset `name` (see :data:`SENSORS`); ParameterError naming the allowed ones."""
    try:
        return SENSORS[name]
    except KeyError:
        raise ParameterError(f"sensor preset {name!r} unknown; allowed: {sorted(SENSORS)}") from None
