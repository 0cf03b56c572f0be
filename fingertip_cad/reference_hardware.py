"""Bought-in hardware as solids, used only for the interference checks and the preview (not exported
as parts): the load cell (body plus load button) and the gripper jaw bar."""

from __future__ import annotations

import manifold3d as m3d

from .layout import Layout
from .params import FingertipDesign
from .primitives import box, zcyl


def sensor_solid(d: FingertipDesign, L: Layout) -> m3d.Manifold:
    """The load cell (body and button, mm) in place, for the interference checks and the preview."""
    s = d.sensor
    body = zcyl(0.0, 0.0, L.sensor_bottom_z, L.seat_top_z, s.body_diameter_mm, 64)
    button = zcyl(0.0, 0.0, L.seat_top_z - 0.01, 0.0, s.button_diameter_mm, 64)
    return body + button


def jaw_solid(d: FingertipDesign, L: Layout) -> m3d.Manifold:
    """The gripper jaw bar (mm) in place, for the interference checks and the preview."""
    g = d.gripper
    return box(-g.jaw_width_mm / 2, g.jaw_width_mm / 2, L.seat_front_y - g.jaw_length_mm, L.seat_front_y,
               L.jaw_bottom_z, L.jaw_top_z)
