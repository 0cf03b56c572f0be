"""Write one build to a directory: per-part STL, assembly 3MF, patch contract, summary and preview.

:func:`write_build` fills a directory; the CLI calls it inside :func:`tacbase.atomic_output.staged_output_dir`, so
``--out`` gets the whole set of files or none, with a manifest naming :data:`BUILD_COMMAND`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .assembly import DESIGNED_CONTACTS, PART_NAMES, Build
from .export import write_3mf, write_json, write_stl
from .fem_contract import MESH_FILE, PATCH_ROLES, PATCHES_FILE, SUMMARY_FILE, SUMMARY_KEY, contract_block

BUILD_COMMAND = "fingertip_cad build"  # the command name in the output directory's manifest

FRAME_NOTE = {
    "units": "mm",
    "origin": "centre of the sensor face (column foot on the load button)",
    "z": "sensor measuring axis, from the sensor into the contact body; fingerpad outward normal is +z",
    "y": "distal, along the gripper finger towards its free end (fingertip at max y)",
    "x": "lateral; side_panel_left at -x, side_panel_right at +x",
    "triangle_order": f"{PATCHES_FILE} indexes {MESH_FILE} triangles; load with process=False",
}


def summary_dict(b: Build) -> dict:
    """The ``summary.json`` of a build: parameters, per-part reports (mm, mm^3), checks, patches, the FEM
    contract block (version), frame, measurements, hardware list and timings (s)."""
    parts = {}
    for name in PART_NAMES:
        r = b.reports[name]
        parts[name] = {
            "file": f"{name}.stl",
            "volume_mm3": round(r.volume_mm3, 6),
            "watertight": bool(r.watertight),
            "min_wall_mm": round(r.min_wall_mm, 6),
            "bbox_mm": [[round(x, 6) for x in r.bbox_mm[0]], [round(x, 6) for x in r.bbox_mm[1]]],
            "genus": r.genus,
            "expected_genus": r.expected_genus,
            "n_triangles": r.n_triangles,
            "min_wall_at_mm": list(r.min_wall_at_mm),
            "min_triangle_area_mm2": r.min_triangle_area_mm2,
        }
    L = b.layout
    return {
        "parameters": b.design.to_dict(),
        "parts": parts,
        "checks": {k: bool(v) for k, v in b.checks.items()},
        "all_checks_pass": bool(all(b.checks.values())),
        "patches": {name: p.summary() for name, p in b.patches.items()},
        SUMMARY_KEY: contract_block(),
        "frame": FRAME_NOTE,
        "measurements": {k: float(v) for k, v in b.measurements.items()},
        "designed_contacts": {f"{a}.{c}": why for (a, c), why in DESIGNED_CONTACTS.items()},
        "hardware": {
            "clamp_bolts": f"4x {b.design.clamp.bolt} x {L.recommended_bolt_length_mm:g} mm socket head + hex nut",
            "seat_screws": f"2x {b.design.seat.seat_screw} (self-tapping into clamp_a)",
            "panel_screws": f"{2 * len(L.panel_screws_yz)}x {b.design.panels.panel_screw} (self-tapping into the seat)",
            "sensor": f"{b.design.sensor.name}: {b.design.sensor.description}",
        },
        "timings_s": {k: round(v, 4) for k, v in b.timings_s.items()},
    }


def write_build(b: Build, out: Path, preview: bool = True) -> dict[str, Path]:
    """Write every output file of `b` into `out`; returns name -> path. Each file is replaced atomically."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    for name in PART_NAMES:
        files[name] = out / f"{name}.stl"
        write_stl(b.meshes[name], files[name])
    files["assembly"] = out / "assembly.3mf"
    write_3mf({n: b.meshes[n] for n in PART_NAMES}, files["assembly"])
    files["patches"] = out / PATCHES_FILE
    write_json({name: [int(i) for i in np.sort(p.triangles)] for name, p in b.patches.items()
                if name in PATCH_ROLES}, files["patches"])
    if preview:
        from .preview import render_preview

        files["preview"] = out / "preview.png"
        render_preview(b, files["preview"])
    files["summary"] = out / SUMMARY_FILE
    write_json(summary_dict(b), files["summary"])
    return files
