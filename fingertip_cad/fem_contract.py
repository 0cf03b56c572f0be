"""The CAD -> FEM contract, defined once: file names, patch names and roles, and the contract version.

``python -m fingertip_cad build`` writes ``contact_body.stl`` and ``contact_body_patches.json`` (patch name ->
indices into the STL's triangle order) and records :data:`CONTRACT_VERSION` in ``summary.json`` under
:data:`SUMMARY_KEY`. The FEM (``fem.surface_model``) imports this module, checks the version and refuses a
directory written under another version (or before versions existed) with a message to rebuild the CAD.

Bump :data:`CONTRACT_VERSION` whenever a change here (a patch renamed, added as required, or given another
meaning; a file renamed; the index convention changed) would make an FEM read an older build wrongly.
"""

from __future__ import annotations

CONTRACT_VERSION = 1

MESH_FILE = "contact_body.stl"
PATCHES_FILE = "contact_body_patches.json"
SUMMARY_FILE = "summary.json"
SUMMARY_KEY = "fem_contract"  # summary.json[SUMMARY_KEY] = contract_block()

# Patches written to contact_body_patches.json, with what the FEM does with them.
PATCH_ROLES: dict[str, str] = {
    "fingertip": "load: distal tip facets (normal >= fingertip_min_angle_deg from +z) and front face",
    "fingerpad": "load: flat palmar face over the column",
    "sensor_face": "sensor contact: column foot resting on the load button at z=0, outward normal -z",
    "clamp_support": "support: root underside resting on the sensor seat (held by the seat/clamp stack)",
    "panel_left": "lateral limit: body side facing side_panel_left across the clearance gap (-x)",
    "panel_right": "lateral limit: body side facing side_panel_right across the clearance gap (+x)",
}
# every patch the CAD must produce non-empty (a boolean that swallowed a tagged face is a build error)
CAD_REQUIRED_PATCHES: tuple[str, ...] = tuple(PATCH_ROLES)
# the patches without which the FEM study cannot run (the clamp/panel patches are optional extras for it)
LOAD_PATCHES: tuple[str, ...] = ("fingertip", "fingerpad")
SENSOR_PATCH = "sensor_face"
SUPPORT_PATCHES: tuple[str, ...] = ("clamp_support",)
PANEL_PATCHES: tuple[str, ...] = ("panel_left", "panel_right")
FEM_REQUIRED_PATCHES: tuple[str, ...] = (*LOAD_PATCHES, SENSOR_PATCH)


def contract_block() -> dict:
    """The ``summary.json[SUMMARY_KEY]`` block: version, file names and patch roles."""
    return {"version": CONTRACT_VERSION, "mesh_file": MESH_FILE, "patches_file": PATCHES_FILE,
            "triangle_order": f"{PATCHES_FILE} indexes {MESH_FILE} triangles; load with process=False",
            "patch_roles": dict(PATCH_ROLES)}


def contract_version_problem(summary: object) -> str | None:
    """Why a CAD summary (the parsed ``summary.json``) does not meet this contract, or None if it does."""
    block = summary.get(SUMMARY_KEY) if isinstance(summary, dict) else None
    if not isinstance(block, dict) or "version" not in block:
        return (f"has no {SUMMARY_KEY}.version (written before the CAD->FEM contract was versioned); rebuild "
                f"the CAD with `python -m fingertip_cad build` (contract version {CONTRACT_VERSION})")
    if block["version"] != CONTRACT_VERSION:
        return (f"{SUMMARY_KEY}.version = {block['version']!r}, but this FEM reads contract version "
                f"{CONTRACT_VERSION}; rebuild the CAD with this toolkit's `python -m fingertip_cad build`")
    return None
