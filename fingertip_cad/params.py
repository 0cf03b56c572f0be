"""Design parameters of the fingertip module: frozen dataclasses in millimetres, validated on construction.

Coordinate frame used by every part (and by the FEM that consumes ``contact_body_patches.json``):

* origin: centre of the sensor face, i.e. where the transmission column of the contact body rests on
  the load button of the force sensor;
* ``+z``: the sensor's measuring axis, pointing out of the sensor into the contact body and on towards
  the grasped object (the fingerpad's outward normal is ``+z``; a fingerpad press pushes along ``-z``);
* ``+y``: distal, along the gripper finger towards its free end (the fingertip sits at the largest y);
* ``x``: lateral, across the finger; the side panels sit at ``-x`` (left) and ``+x`` (right).

All lengths are millimetres, angles degrees, forces newtons.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from . import presets
from .bought_parts import GripperJaw, SensorSpec
from .errors import ConfigFileError, ParameterError
from .fasteners import SCREWS, screw
from .param_checks import check_choice, check_field_types, check_range, check_rule

# Thinnest walls we allow. FDM/SLA printing of PLA/PETG/resin holds 0.8 mm;
# cast silicone (Ecoflex / Dragon Skin class, poured into a printed mould) tears on demoulding
# below about 1.5 mm, which is our stated minimum for cast parts.
PRINTED_MIN_WALL_MM = 0.8
CAST_SILICONE_MIN_WALL_MM = 1.5
PROCESSES = {"printed": PRINTED_MIN_WALL_MM, "cast_silicone": CAST_SILICONE_MIN_WALL_MM}
# Surface triangles the contact body may be refined to (its bounding-box area over the area of an equilateral
# triangle of edge mesh_edge_mm; the default body estimates ~1 800). Every triangle is ray-cast for the wall
# check and carried into the STL and the FEM mesher, so this bounds build time and memory before any geometry.
MAX_BODY_TRIANGLES = 300_000


@dataclass(frozen=True)
class ContactBodyParams:
    """Compliant contact body: a pad (fingerpad on top, rounded fingertip at the distal end), a proximal
    root that rests on the sensor seat, and a tapered transmission column down onto the sensor button."""

    process: str = "cast_silicone"  # or "printed" (TPU); sets the minimum wall
    width_mm: float = 16.0  # x
    pad_thickness_mm: float = 6.0  # z extent of the pad
    column_height_mm: float = 5.0  # sensor face (z=0) to the pad's underside
    column_top_diameter_mm: float = 7.0
    # column foot; 0 = as wide as the sensor's load button (the default), else must not exceed it
    sensor_face_diameter_mm: float = 0.0
    distal_length_mm: float = 14.0  # column axis to the fingertip's front face (y)
    proximal_length_mm: float = 11.5  # column axis to the body's back face (-y)
    root_length_mm: float = 4.0  # y length of the root block under the back of the pad
    tip_radius_mm: float = 5.0  # rounding of the distal top edge
    tip_segments: int = 8  # facets on the tip rounding
    column_segments: int = 32
    fingerpad_length_mm: float = 10.0  # y length of the fingerpad load patch on the top face
    fingerpad_center_mm: float = 0.0  # y of the fingerpad patch centre (0 = over the column)
    fingertip_min_angle_deg: float = 45.0  # tip facets whose normal is at least this far from +z
    mesh_edge_mm: float = 1.5  # refine the surface to about this edge length (FEM-friendly)

    def __post_init__(self) -> None:
        check_field_types(self)
        check_choice(self, "process", PROCESSES)
        w = PROCESSES[self.process]
        check_range(self, "width_mm", 4.0, 60.0)
        check_range(self, "pad_thickness_mm", max(w, 1.0), 30.0)
        check_range(self, "column_height_mm", 1.0, 30.0)
        if self.sensor_face_diameter_mm != 0.0:
            check_range(self, "sensor_face_diameter_mm", max(w, 1.0), 30.0)
        check_range(self, "column_top_diameter_mm", max(w, 1.0, self.sensor_face_diameter_mm), self.width_mm - 2 * w)
        check_range(self, "distal_length_mm", self.column_top_diameter_mm / 2 + self.tip_radius_mm, 80.0)
        check_range(self, "root_length_mm", max(w, 1.0), 40.0)
        check_range(self, "proximal_length_mm", self.column_top_diameter_mm / 2 + self.root_length_mm + 0.5, 80.0)
        check_range(self, "tip_radius_mm", 0.5, self.pad_thickness_mm)
        check_range(self, "tip_segments", 2, 64, "facets")
        check_range(self, "column_segments", 8, 128, "facets")
        check_range(self, "fingertip_min_angle_deg", 0.0, 89.0, "deg")
        check_range(self, "mesh_edge_mm", 0.3, 10.0)
        length = self.distal_length_mm + self.proximal_length_mm
        height = self.column_height_mm + self.pad_thickness_mm
        area = 2.0 * (self.width_mm * length + self.width_mm * height + length * height)
        n_tri = area / (math.sqrt(3.0) / 4.0 * self.mesh_edge_mm**2)
        check_rule(n_tri <= MAX_BODY_TRIANGLES, "ContactBodyParams", "mesh_edge_mm", self.mesh_edge_mm,
                   f"refining a {self.width_mm:g} x {length:g} x {height:g} mm body to it needs ~{n_tri:,.0f} "
                   f"triangles, more than the limit of {MAX_BODY_TRIANGLES:,} (fingertip_cad.params."
                   "MAX_BODY_TRIANGLES); use a larger mesh_edge_mm")
        flat_lo = -self.proximal_length_mm
        flat_hi = self.distal_length_mm - self.tip_radius_mm
        check_range(self, "fingerpad_length_mm", 1.0, flat_hi - flat_lo)
        half = self.fingerpad_length_mm / 2
        check_range(self, "fingerpad_center_mm", flat_lo + half, flat_hi - half)

    @property
    def min_wall_mm(self) -> float:
        """Thinnest wall the body's process allows, mm."""
        return PROCESSES[self.process]


@dataclass(frozen=True)
class SeatParams:
    """Printed sensor seat: sensor pocket, cable channel, locating pegs into clamp_a (mm)."""

    pocket_clearance_mm: float = 0.15  # radial
    floor_thickness_mm: float = 1.5  # under the sensor
    wall_mm: float = 1.6  # around the pocket, towards the distal end
    back_extension_mm: float = 8.0  # seat continues behind the body for the seat screws
    cable_clearance_mm: float = 0.3  # added to the cable diameter for the channel width
    peg_diameter_mm: float = 2.0
    peg_height_mm: float = 1.5
    peg_clearance_mm: float = 0.15  # radial, in clamp_a's peg holes
    seat_screw: str = "M2"  # two screws seat -> clamp_a
    push_out_hole_diameter_mm: float = 2.0  # through the floor, to push the sensor out

    def __post_init__(self) -> None:
        check_field_types(self)
        check_range(self, "pocket_clearance_mm", 0.0, 1.0)
        check_range(self, "floor_thickness_mm", PRINTED_MIN_WALL_MM, 10.0)
        check_range(self, "wall_mm", PRINTED_MIN_WALL_MM, 10.0)
        check_range(self, "back_extension_mm", 3.0, 40.0)
        check_range(self, "cable_clearance_mm", 0.0, 2.0)
        check_range(self, "peg_diameter_mm", 1.0, 6.0)
        check_range(self, "peg_height_mm", 0.5, 5.0)
        check_range(self, "peg_clearance_mm", 0.0, 0.5)
        check_range(self, "push_out_hole_diameter_mm", 0.0, 6.0)
        check_choice(self, "seat_screw", SCREWS)


@dataclass(frozen=True)
class PanelParams:
    """Two printed side panels screwed to the seat's flanks (mm)."""

    clearance_gap_mm: float = 0.6  # panel inner face to contact body side; also the lateral travel limit
    thickness_mm: float = 2.0
    tip_exposure_mm: float = 4.0  # the fingertip sticks out this far beyond the panels (y)
    pad_exposure_mm: float = 1.5  # the fingerpad stands this far above the panels (z)
    panel_screw: str = "M2"

    def __post_init__(self) -> None:
        check_field_types(self)
        check_range(self, "clearance_gap_mm", 0.2, 2.0)
        check_range(self, "thickness_mm", PRINTED_MIN_WALL_MM, 10.0)
        check_range(self, "tip_exposure_mm", 0.0, 30.0)
        check_range(self, "pad_exposure_mm", 0.5, 20.0)
        check_choice(self, "panel_screw", SCREWS)


@dataclass(frozen=True)
class ClampParams:
    """Dual-clamp interface: clamp_a (under the seat, nut traps on its jaw side) and clamp_b (outer plate,
    counterbored bolt heads) squeeze the gripper jaw between two grooves (mm)."""

    bolt: str = "M2"
    plate_thickness_mm: float = 3.0  # material of each plate outside its jaw groove
    jaw_fit_clearance_mm: float = 0.2  # per side, groove width minus jaw width over two
    clamp_gap_mm: float = 1.0  # gap between the plates, so the bolt load goes into the jaw
    hole_wall_mm: float = 1.2  # material between a bolt hole and the groove or the plate edge
    bolt_edge_margin_mm: float = 3.5  # bolt axis to the plate's front/back edge (y)
    print_hole_allowance_mm: float = 0.1  # added to printed hole diameters
    nut_clearance_mm: float = 0.15  # added to the nut's across-flats size in the trap

    def __post_init__(self) -> None:
        check_field_types(self)
        check_choice(self, "bolt", SCREWS)
        check_range(self, "plate_thickness_mm", 2.0, 15.0)
        check_range(self, "jaw_fit_clearance_mm", 0.0, 1.0)
        check_range(self, "clamp_gap_mm", 0.3, 5.0)
        check_range(self, "hole_wall_mm", PRINTED_MIN_WALL_MM, 10.0)
        check_range(self, "bolt_edge_margin_mm", screw(self.bolt).clearance_diameter_mm / 2 + PRINTED_MIN_WALL_MM, 20.0)
        check_range(self, "print_hole_allowance_mm", 0.0, 0.5)
        check_range(self, "nut_clearance_mm", 0.0, 0.5)


@dataclass(frozen=True)
class FingertipDesign:
    """Complete parameter set of one fingertip module; cross-part design rules are checked here."""

    sensor: SensorSpec = field(default_factory=lambda: presets.SENSORS["button10"])
    gripper: GripperJaw = field(default_factory=lambda: presets.GRIPPERS["piper"])
    body: ContactBodyParams = field(default_factory=ContactBodyParams)
    seat: SeatParams = field(default_factory=SeatParams)
    panels: PanelParams = field(default_factory=PanelParams)
    clamp: ClampParams = field(default_factory=ClampParams)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            klass = SECTIONS[f.name][0]
            if not isinstance(getattr(self, f.name), klass):
                raise ParameterError(f"FingertipDesign.{f.name}={getattr(self, f.name)!r} is not a {klass.__name__}",
                                     cls="FingertipDesign", field=f.name, value=getattr(self, f.name),
                                     expected=f"a {klass.__name__}")
        b, s, c, g = self.body, self.sensor, self.clamp, self.gripper
        check_rule(
            b.sensor_face_diameter_mm <= s.button_diameter_mm,  # 0 (= button) always passes
            "ContactBodyParams",
            "sensor_face_diameter_mm",
            b.sensor_face_diameter_mm,
            f"the column foot must sit on the sensor button (<= {s.button_diameter_mm} mm)",
        )
        pocket_r = s.body_diameter_mm / 2 + self.seat.pocket_clearance_mm
        check_rule(
            2 * pocket_r + 2 * self.seat.wall_mm <= b.width_mm + 2 * self.panels.clearance_gap_mm,
            "SensorSpec",
            "body_diameter_mm",
            s.body_diameter_mm,
            f"pocket plus walls ({2 * pocket_r + 2 * self.seat.wall_mm:.2f} mm) must fit the seat width "
            f"(body width + 2 gaps = {b.width_mm + 2 * self.panels.clearance_gap_mm:.2f} mm)",
        )
        root_front = -b.proximal_length_mm + b.root_length_mm
        check_rule(
            root_front <= -pocket_r - 0.5,
            "ContactBodyParams",
            "proximal_length_mm",
            b.proximal_length_mm,
            f"the root must rest on the seat behind the sensor pocket (root front y={root_front:.2f} "
            f"must be <= {-pocket_r - 0.5:.2f})",
        )
        bolt = screw(c.bolt)
        # The bolts pass beside the jaw: groove + wall + hole must leave a wall to the nut trap's flats.
        check_rule(
            bolt.nut_width_across_flats_mm + 2 * c.nut_clearance_mm < g.jaw_length_mm + 2 * c.bolt_edge_margin_mm,
            "ClampParams",
            "bolt",
            c.bolt,
            "nut trap does not fit the clamp length",
        )
        check_rule(
            c.plate_thickness_mm >= bolt.nut_height_mm + 0.2 + PRINTED_MIN_WALL_MM,
            "ClampParams",
            "plate_thickness_mm",
            c.plate_thickness_mm,
            f"a {c.bolt} nut trap ({bolt.nut_height_mm + 0.2:.1f} mm deep) needs >= "
            f"{bolt.nut_height_mm + 0.2 + PRINTED_MIN_WALL_MM:.1f} mm of plate to leave a "
            f"{PRINTED_MIN_WALL_MM} mm wall",
        )
        check_rule(
            c.plate_thickness_mm >= bolt.head_height_mm + 0.2 + PRINTED_MIN_WALL_MM,
            "ClampParams",
            "plate_thickness_mm",
            c.plate_thickness_mm,
            f"a {c.bolt} head counterbore ({bolt.head_height_mm + 0.2:.1f} mm deep) needs >= "
            f"{bolt.head_height_mm + 0.2 + PRINTED_MIN_WALL_MM:.1f} mm of plate",
        )
        check_rule(
            c.clamp_gap_mm < g.jaw_thickness_mm,
            "ClampParams",
            "clamp_gap_mm",
            c.clamp_gap_mm,
            f"must be smaller than the jaw thickness ({g.jaw_thickness_mm} mm) so both plates touch the jaw",
        )
        seat_h = s.body_height_mm + self.seat.floor_thickness_mm
        check_rule(
            self.seat.peg_height_mm + PRINTED_MIN_WALL_MM <= c.plate_thickness_mm,
            "SeatParams",
            "peg_height_mm",
            self.seat.peg_height_mm,
            f"peg holes in clamp_a must leave {PRINTED_MIN_WALL_MM} mm under them "
            f"(clamp plate {c.plate_thickness_mm} mm)",
        )
        check_rule(
            screw(self.panels.panel_screw).pilot_diameter_mm + 2 * PRINTED_MIN_WALL_MM <= seat_h,
            "PanelParams",
            "panel_screw",
            self.panels.panel_screw,
            f"pilot hole needs a seat at least {screw(self.panels.panel_screw).pilot_diameter_mm + 1.6:.1f} mm"
            f" high (seat is {seat_h:.2f} mm)",
        )

        check_rule(
            self.sensor_face_diameter_mm <= b.column_top_diameter_mm and self.sensor_face_diameter_mm >= b.min_wall_mm,
            "SensorSpec",
            "button_diameter_mm",
            s.button_diameter_mm,
            f"the column foot (= button, {self.sensor_face_diameter_mm} mm) must lie between the minimum wall "
            f"{b.min_wall_mm} mm and column_top_diameter_mm={b.column_top_diameter_mm}",
        )

    @property
    def sensor_face_diameter_mm(self) -> float:
        """Diameter of the column foot = sensor face (mm), resolving 0 to the button diameter."""
        return self.body.sensor_face_diameter_mm or self.sensor.button_diameter_mm

    # ----------------------------------------------------------------- serialisation
    def to_dict(self) -> dict[str, Any]:
        """Nested dict of every section and field (mm, N, deg); :meth:`from_dict` reads it back."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], origin: str = "<dict>") -> FingertipDesign:
        """Build from a nested dict (as written by :meth:`to_dict`): the one validation layer of a design file.

        ``sensor`` and ``gripper`` may also be a preset name, or a table with a ``preset`` key whose other keys
        override the preset's fields. Sections left out keep their defaults. Every problem -- an unknown
        section or key, a section that is not a table, a value of the wrong type (a float where a count
        belongs), a value out of range, a broken cross-part rule -- raises :class:`ConfigFileError` or
        :class:`ParameterError` naming `origin`, ``section.field``, the value and what was expected.
        """
        if not isinstance(data, dict):
            raise ConfigFileError(f"{origin}: top level must be a table/object, got {type(data).__name__}")
        unknown = set(data) - set(SECTIONS)
        if unknown:
            raise ConfigFileError(f"{origin}: unknown section(s) {sorted(unknown)}; allowed: {sorted(SECTIONS)}")
        kwargs = {key: _section_from_dict(key, value, origin) for key, value in data.items()}
        try:
            return cls(**kwargs)
        except ParameterError as exc:
            raise _located(exc, origin) from None

    def replace_gripper(self, jaw: GripperJaw) -> FingertipDesign:
        """The same design fitted to gripper jaw `jaw`."""
        return dataclasses.replace(self, gripper=jaw)


# section name in a design file -> (its dataclass, its preset table or None)
SECTIONS: dict[str, tuple[type, dict | None]] = {
    "sensor": (SensorSpec, presets.SENSORS),
    "gripper": (GripperJaw, presets.GRIPPERS),
    "body": (ContactBodyParams, None),
    "seat": (SeatParams, None),
    "panels": (PanelParams, None),
    "clamp": (ClampParams, None),
}
_SECTION_OF_CLASS = {klass.__name__: key for key, (klass, _) in SECTIONS.items()}


def _section_from_dict(key: str, value: Any, origin: str):
    """One section of a design file -> its dataclass; errors name `origin` and ``key.field``."""
    klass, table = SECTIONS[key]
    base: dict[str, Any] = {}
    if isinstance(value, str):
        value = {"preset": value}
    if not isinstance(value, dict):
        raise ConfigFileError(f"{origin}: section [{key}] must be a table, got {type(value).__name__}")
    value = dict(value)
    if "preset" in value:
        if table is None:
            raise ConfigFileError(f"{origin}: section [{key}] takes no 'preset'")
        name = value.pop("preset")
        if not isinstance(name, str) or name not in table:
            raise ConfigFileError(f"{origin}: {key}.preset = {name!r} unknown; allowed: {sorted(table)}")
        base = dataclasses.asdict(table[name])
    names = {f.name for f in dataclasses.fields(klass)}
    bad = set(value) - names
    if bad:
        raise ConfigFileError(f"{origin}: unknown key(s) {sorted(bad)} in [{key}]; allowed: {sorted(names)}")
    base.update(value)
    try:
        return klass(**base)
    except ParameterError as exc:
        raise _located(exc, origin) from None


def _located(exc: ParameterError, origin: str) -> ParameterError:
    """`exc` re-worded for a file: ``origin: section.field = value: reason``."""
    section = _SECTION_OF_CLASS.get(exc.cls or "")
    if section is None or exc.field is None:
        return ParameterError(f"{origin}: {exc}", cls=exc.cls, field=exc.field, value=exc.value,
                              expected=exc.expected)
    head = f"{exc.cls}.{exc.field}={exc.value!r} "
    reason = str(exc)[len(head):] if str(exc).startswith(head) else str(exc)
    return ParameterError(f"{origin}: {section}.{exc.field} = {exc.value!r}: {reason}", cls=exc.cls,
                          field=exc.field, value=exc.value, expected=exc.expected)
