"""Shared placement of every part in the module frame (see ``params`` for the frame).

One place computes the z levels, y extents and hole positions that several parts must agree on
(the seat's flank carries the panel screws, clamp_a's top carries the seat's pegs and screws...),
and checks the hole layout against the walls it must not break through.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ParameterError
from .fasteners import screw
from .params import PRINTED_MIN_WALL_MM, FingertipDesign


@dataclass(frozen=True)
class Layout:
    """Derived coordinates, all in mm in the module frame."""

    # z levels, top to bottom
    pad_top_z: float
    pad_bottom_z: float
    seat_top_z: float  # = sensor body top; the sensor button rises to z = 0
    sensor_bottom_z: float
    seat_bottom_z: float  # = clamp_a top
    clamp_a_bottom_z: float
    jaw_top_z: float
    jaw_bottom_z: float
    clamp_b_top_z: float
    clamp_b_bottom_z: float
    groove_depth: float  # each plate's jaw groove depth
    # x extents
    body_half_width: float
    seat_half_width: float  # = panel inner face
    panel_outer_x: float
    clamp_half_width: float
    groove_half_width: float
    bolt_x: float
    # y extents
    body_back_y: float
    body_front_y: float
    seat_back_y: float
    seat_front_y: float
    panel_front_y: float
    pocket_radius: float
    cable_slot_half_width: float
    cable_slot_bottom_z: float
    # hole positions (x, y) or (y, z)
    seat_screws_xy: tuple[tuple[float, float], ...]
    pegs_xy: tuple[tuple[float, float], ...]
    panel_screws_yz: tuple[tuple[float, float], ...]
    panel_pilot_depth: float
    bolts_xy: tuple[tuple[float, float], ...]
    nut_trap_depth: float
    counterbore_depth: float
    counterbore_diameter: float
    nut_trap_across_flats: float
    bolt_blind_top_z: float
    recommended_bolt_length_mm: float


def _wall(ok_value: float, needed: float, param: str, value: object, what: str) -> None:
    if ok_value < needed - 1e-9:
        raise ParameterError(
            f"{param}={value!r} makes a hole break through a wall: {what} is {ok_value:.2f} mm, "
            f"needs >= {needed:.2f} mm"
        )


def compute_layout(d: FingertipDesign) -> Layout:
    """Positions (mm, frame of ``params``) shared by every part; ParameterError if a hole would break a wall."""
    b, s, se, p, c, g = d.body, d.sensor, d.seat, d.panels, d.clamp, d.gripper
    allow = c.print_hole_allowance_mm
    seat_top = -s.button_height_mm
    sensor_bottom = seat_top - s.body_height_mm
    seat_bottom = sensor_bottom - se.floor_thickness_mm
    gdepth = (g.jaw_thickness_mm - c.clamp_gap_mm) / 2
    clamp_a_bottom = seat_bottom - c.plate_thickness_mm - gdepth
    jaw_top = clamp_a_bottom + gdepth
    jaw_bottom = jaw_top - g.jaw_thickness_mm
    clamp_b_top = clamp_a_bottom - c.clamp_gap_mm
    clamp_b_bottom = clamp_b_top - gdepth - c.plate_thickness_mm

    half_w = b.width_mm / 2
    seat_hw = half_w + p.clearance_gap_mm
    pocket_r = s.body_diameter_mm / 2 + se.pocket_clearance_mm
    body_back = -b.proximal_length_mm
    seat_back = body_back - se.back_extension_mm
    seat_front = pocket_r + se.wall_mm

    # Seat screws sit behind the body's root, clear of the cable slot and of the panel pilot holes.
    ss = screw(se.seat_screw)
    ss_r = (ss.clearance_diameter_mm + allow) / 2
    slot_hw = (s.cable_diameter_mm + se.cable_clearance_mm) / 2
    ps = screw(p.panel_screw)
    pilot_r = (ps.pilot_diameter_mm + allow) / 2
    pilot_depth = min(2.5 * ps.nominal_diameter_mm, seat_hw - slot_hw - PRINTED_MIN_WALL_MM)
    ss_y = seat_back + se.back_extension_mm / 2  # centre of the back extension
    ss_x = max(slot_hw + PRINTED_MIN_WALL_MM + ss_r, 0.5 * seat_hw)
    _wall(ss_x - ss_r - slot_hw, PRINTED_MIN_WALL_MM, "SeatParams.seat_screw", se.seat_screw,
          "wall between seat screw hole and cable slot")
    _wall(seat_hw - ss_x - ss_r, PRINTED_MIN_WALL_MM, "SeatParams.seat_screw", se.seat_screw,
          "wall between seat screw hole and the seat flank")
    _wall(se.back_extension_mm / 2 - ss_r, PRINTED_MIN_WALL_MM, "SeatParams.back_extension_mm",
          se.back_extension_mm, "wall behind the seat screw holes")
    _wall(body_back - (ss_y + ss_r), 0.0, "SeatParams.back_extension_mm", se.back_extension_mm,
          "distance from seat screw hole to the contact body's root")
    # Panel screws go in under the root, between the seat screws and the sensor pocket, where the
    # seat is solid except for the cable slot at x ~ 0 (pilot depth keeps a wall to it).
    # the panel's clearance hole is wider than the seat's pilot, so space the screws by it
    pc_r = (ps.clearance_diameter_mm + allow) / 2
    y_hi = -pocket_r - PRINTED_MIN_WALL_MM - pilot_r
    y_lo = ss_y + ss_r + PRINTED_MIN_WALL_MM + pilot_r
    _wall(y_hi - y_lo, 0.0, "SeatParams.back_extension_mm", se.back_extension_mm,
          "room behind the sensor pocket for the panel screws")
    if y_hi - y_lo >= 2 * pc_r + PRINTED_MIN_WALL_MM:
        panel_ys = (y_lo, y_hi)
    else:
        panel_ys = (0.5 * (y_lo + y_hi),)
    z_mid = 0.5 * (seat_top + seat_bottom)
    _wall(min(seat_top - z_mid, z_mid - seat_bottom) - pilot_r, PRINTED_MIN_WALL_MM, "PanelParams.panel_screw",
          p.panel_screw, "seat material above/below the panel pilot hole")
    peg_r = se.peg_diameter_mm / 2
    pegs = ((-(seat_hw - peg_r - 1.5), seat_front - peg_r - 1.5), (seat_hw - peg_r - 1.5, seat_front - peg_r - 1.5))

    # Clamp bolts pass beside the jaw; nut traps (clamp_a underside) and counterbores (clamp_b outer face).
    bs = screw(c.bolt)
    bolt_r = (bs.clearance_diameter_mm + allow) / 2
    af = bs.nut_width_across_flats_mm + 2 * c.nut_clearance_mm
    cb_d = bs.head_diameter_mm + 0.4
    groove_hw = g.jaw_width_mm / 2 + c.jaw_fit_clearance_mm
    bolt_x = groove_hw + c.hole_wall_mm + max(bolt_r, af / 2)
    clamp_hw = max(bolt_x + max(af / 2, cb_d / 2, bolt_r) + c.hole_wall_mm,
                   p.clearance_gap_mm + half_w + p.thickness_mm)
    bolt_ys = (seat_back + c.bolt_edge_margin_mm, seat_front - c.bolt_edge_margin_mm)
    _wall(bolt_ys[1] - bolt_ys[0], 2 * (af / 2 / math.cos(math.pi / 6)) + PRINTED_MIN_WALL_MM,
          "ClampParams.bolt_edge_margin_mm", c.bolt_edge_margin_mm, "distance between front and back nut traps")
    _wall(c.bolt_edge_margin_mm - af / 2 / math.cos(math.pi / 6), PRINTED_MIN_WALL_MM,
          "ClampParams.bolt_edge_margin_mm", c.bolt_edge_margin_mm, "wall between nut trap and plate end")
    if seat_front - seat_back > g.jaw_length_mm:
        raise ParameterError(
            f"GripperJaw.jaw_length_mm={g.jaw_length_mm!r} out of range: the clamps are "
            f"{seat_front - seat_back:.2f} mm long and need at least that much straight jaw"
        )
    nut_depth = bs.nut_height_mm + 0.2
    cb_depth = bs.head_height_mm + 0.2
    _wall(gdepth + c.plate_thickness_mm - nut_depth, PRINTED_MIN_WALL_MM, "ClampParams.plate_thickness_mm",
          c.plate_thickness_mm, "clamp_a material above the nut trap")
    blind_top = seat_bottom - PRINTED_MIN_WALL_MM - 0.2
    # bolt: from the counterbore floor, through clamp_b, the gap and the nut, ending below blind_top
    grip = (gdepth + c.plate_thickness_mm - cb_depth) + c.clamp_gap_mm + bs.nut_height_mm
    room = (gdepth + c.plate_thickness_mm - cb_depth) + c.clamp_gap_mm + (blind_top - clamp_a_bottom)
    standard = [4, 5, 6, 8, 10, 12, 14, 16, 20, 25, 30]
    fits = [L for L in standard if grip <= L <= room]
    if not fits:
        raise ParameterError(
            f"ClampParams.bolt={c.bolt!r}: no standard bolt length fits between the grip ({grip:.1f} mm) "
            f"and the blind hole ({room:.1f} mm); change plate_thickness_mm or the jaw"
        )
    return Layout(
        pad_top_z=b.column_height_mm + b.pad_thickness_mm,
        pad_bottom_z=b.column_height_mm,
        seat_top_z=seat_top,
        sensor_bottom_z=sensor_bottom,
        seat_bottom_z=seat_bottom,
        clamp_a_bottom_z=clamp_a_bottom,
        jaw_top_z=jaw_top,
        jaw_bottom_z=jaw_bottom,
        clamp_b_top_z=clamp_b_top,
        clamp_b_bottom_z=clamp_b_bottom,
        groove_depth=gdepth,
        body_half_width=half_w,
        seat_half_width=seat_hw,
        panel_outer_x=seat_hw + p.thickness_mm,
        clamp_half_width=clamp_hw,
        groove_half_width=groove_hw,
        bolt_x=bolt_x,
        body_back_y=body_back,
        body_front_y=b.distal_length_mm,
        seat_back_y=seat_back,
        seat_front_y=seat_front,
        panel_front_y=b.distal_length_mm - p.tip_exposure_mm,
        pocket_radius=pocket_r,
        cable_slot_half_width=slot_hw,
        cable_slot_bottom_z=sensor_bottom + s.cable_axis_height_mm - slot_hw,
        seat_screws_xy=((-ss_x, ss_y), (ss_x, ss_y)),
        pegs_xy=pegs,
        panel_screws_yz=tuple((y, z_mid) for y in panel_ys),
        panel_pilot_depth=pilot_depth,
        bolts_xy=tuple((sx * bolt_x, y) for y in bolt_ys for sx in (-1, 1)),
        nut_trap_depth=nut_depth,
        counterbore_depth=cb_depth,
        counterbore_diameter=cb_d,
        nut_trap_across_flats=af,
        bolt_blind_top_z=blind_top,
        recommended_bolt_length_mm=float(min(fits)),
    )
