"""Dual-clamp mount: two printed plates squeeze the gripper jaw between matching grooves.

clamp_a (inner plate) carries the sensor seat on its top face (peg holes and seat-screw pilot holes)
and hexagonal nut traps on its jaw side; clamp_b (outer plate) has through clearance holes with
counterbores for the socket heads. The plates stop ``clamp_gap_mm`` apart so the bolt preload goes
into the jaw, not into plate-on-plate contact. Swapping the ``GripperJaw`` preset re-sizes grooves,
bolt spacing and plate width for another parallel gripper.
"""

from __future__ import annotations

import manifold3d as m3d

from .fasteners import screw
from .layout import Layout
from .params import PRINTED_MIN_WALL_MM, FingertipDesign
from .primitives import box, zcyl, zhex


def build_clamp_a(d: FingertipDesign, L: Layout) -> tuple[m3d.Manifold, int]:
    """clamp_a (under the seat: jaw groove, nut traps, peg holes; mm, frame of ``params``) and its expected genus."""
    c, se = d.clamp, d.seat
    allow = c.print_hole_allowance_mm
    hw = L.clamp_half_width
    plate = box(-hw, hw, L.seat_back_y, L.seat_front_y, L.clamp_a_bottom_z, L.seat_bottom_z)
    cuts = [box(-L.groove_half_width, L.groove_half_width, L.seat_back_y - 1, L.seat_front_y + 1,
                L.clamp_a_bottom_z - 1, L.jaw_top_z)]
    bolt_d = screw(c.bolt).clearance_diameter_mm + allow
    for x, y in L.bolts_xy:
        z_trap = L.clamp_a_bottom_z + L.nut_trap_depth
        cuts.append(zhex(x, y, L.clamp_a_bottom_z - 1, z_trap, L.nut_trap_across_flats))
        cuts.append(zcyl(x, y, L.clamp_a_bottom_z, L.bolt_blind_top_z, bolt_d))
    peg_hole = se.peg_diameter_mm + 2 * se.peg_clearance_mm
    for x, y in L.pegs_xy:
        cuts.append(zcyl(x, y, L.seat_bottom_z - se.peg_height_mm - 0.2, L.seat_bottom_z + 1, peg_hole))
    pilot = screw(se.seat_screw).pilot_diameter_mm + allow
    pilot_depth = 2.5 * screw(se.seat_screw).nominal_diameter_mm
    pilot_floor = max(L.jaw_top_z + PRINTED_MIN_WALL_MM, L.seat_bottom_z - pilot_depth)
    for x, y in L.seat_screws_xy:
        cuts.append(zcyl(x, y, pilot_floor, L.seat_bottom_z + 1, pilot))
    return m3d.Manifold.batch_boolean([plate, *cuts], m3d.OpType.Subtract), 0


def build_clamp_b(d: FingertipDesign, L: Layout) -> tuple[m3d.Manifold, int]:
    """clamp_b (outer plate: jaw groove, counterbored bolt holes; mm) and its expected genus."""
    c = d.clamp
    allow = c.print_hole_allowance_mm
    hw = L.clamp_half_width
    plate = box(-hw, hw, L.seat_back_y, L.seat_front_y, L.clamp_b_bottom_z, L.clamp_b_top_z)
    cuts = [box(-L.groove_half_width, L.groove_half_width, L.seat_back_y - 1, L.seat_front_y + 1,
                L.jaw_bottom_z, L.clamp_b_top_z + 1)]
    bolt_d = screw(c.bolt).clearance_diameter_mm + allow
    for x, y in L.bolts_xy:
        cuts.append(zcyl(x, y, L.clamp_b_bottom_z - 1, L.clamp_b_top_z + 1, bolt_d))
        z_cb = L.clamp_b_bottom_z + L.counterbore_depth
        cuts.append(zcyl(x, y, L.clamp_b_bottom_z - 1, z_cb, L.counterbore_diameter))
    return m3d.Manifold.batch_boolean([plate, *cuts], m3d.OpType.Subtract), len(L.bolts_xy)
