"""The watertight boundary surface of a solid plus its named patches, read from a CAD build directory.

The CAD -> FEM contract (file names, patch names and roles, version) is :mod:`fingertip_cad.fem_contract`;
:func:`load_cad_directory` checks the version recorded in the build's ``summary.json`` first.
``contact_body_patches.json`` maps patch name -> list of triangle indices of ``contact_body.stl``.
STL stores every triangle with its own three vertices, so the mesh is loaded with
``process=False`` (which keeps the triangle order the patch indices refer to) and vertices are then
merged, which never reorders or drops faces.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from fingertip_cad.fem_contract import (
    FEM_REQUIRED_PATCHES,
    MESH_FILE,
    PATCHES_FILE,
    SUMMARY_FILE,
    contract_version_problem,
)

from .errors import ContractError, GeometryError, PatchError

# the patches the fingertip study needs (the contract's; the clamp/panel patches are optional extras)
REQUIRED_PATCHES = FEM_REQUIRED_PATCHES
# a contact-body STL is ~0.2 MB; a file far beyond this is not one (and would be read whole into memory)
MAX_SURFACE_FILE_BYTES = 200 << 20


@dataclass(frozen=True, eq=False)
class SurfaceModel:
    """Closed triangle surface with named patches.

    Attributes:
        vertices_mm: (n_vertices, 3) float64 coordinates in mm.
        faces: (n_faces, 3) int64 vertex indices, outward (counter-clockwise) orientation.
        patches: name -> sorted int64 array of face indices.
        source: file or label the surface came from, used in error messages.
    """

    vertices_mm: np.ndarray
    faces: np.ndarray
    patches: Mapping[str, np.ndarray] = field(default_factory=dict)
    source: str = "<memory>"

    @property
    def trimesh(self) -> trimesh.Trimesh:
        """The surface as a (new, unprocessed) trimesh in mm; face order kept."""
        return trimesh.Trimesh(self.vertices_mm, self.faces, process=False)

    @property
    def volume_mm3(self) -> float:
        """Enclosed volume in mm^3 (> 0 for a validated surface)."""
        return float(self.trimesh.volume)

    def patch_area_mm2(self, name: str) -> float:
        """Area of patch `name` in mm^2."""
        return float(self.trimesh.area_faces[self.patches[name]].sum())


def validated_surface(
    vertices_mm: np.ndarray,
    faces: np.ndarray,
    patches: Mapping[str, object],
    source: str = "<memory>",
    required: tuple[str, ...] = (),
) -> SurfaceModel:
    """Check watertightness, orientation and patch indices; return a :class:`SurfaceModel`.

    Raises:
        GeometryError: the surface is not a closed, consistently oriented, positive volume.
        PatchError: a required patch is missing or empty, or an index is out of range.
    """
    vertices_mm = np.asarray(vertices_mm, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if vertices_mm.ndim != 2 or vertices_mm.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise GeometryError(f"{source}: expected (n,3) vertices and (m,3) faces, got "
                            f"{vertices_mm.shape} and {faces.shape}")
    if not np.all(np.isfinite(vertices_mm)):
        raise GeometryError(f"{source}: vertex coordinates contain NaN or inf")
    mesh = trimesh.Trimesh(vertices_mm, faces, process=False)
    mesh.merge_vertices()
    if len(mesh.faces) != len(faces):  # merge_vertices must not drop faces: patch indices refer to them
        raise GeometryError(f"{source}: merging duplicate vertices changed the face count")
    if not mesh.is_watertight:
        edges = mesh.edges_sorted
        _, counts = np.unique(edges, axis=0, return_counts=True)
        n_open = int(np.sum(counts != 2))
        raise GeometryError(
            f"{source}: surface is not watertight ({n_open} edges are not shared by exactly two "
            f"triangles); the FEM needs a closed solid"
        )
    if not mesh.is_winding_consistent:
        raise GeometryError(f"{source}: triangle winding is inconsistent (surface is not orientable)")
    if mesh.volume <= 0:
        raise GeometryError(f"{source}: enclosed volume {mesh.volume:.4g} mm^3 is not positive "
                            "(faces oriented inwards?)")
    checked: dict[str, np.ndarray] = {}
    for name, idx in patches.items():
        arr = np.asarray(idx, dtype=np.int64).ravel()
        if arr.size and (arr.min() < 0 or arr.max() >= len(faces)):
            raise PatchError(f"{source}: patch {name!r} has triangle index {int(arr.max())} outside "
                             f"[0, {len(faces) - 1}]")
        checked[str(name)] = np.unique(arr)
    for name in required:
        if name not in checked:
            raise PatchError(f"{source}: required patch {name!r} is missing (have {sorted(checked)})")
        if checked[name].size == 0:
            raise PatchError(f"{source}: required patch {name!r} has no triangles")
    return SurfaceModel(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64),
                        checked, source)


def check_cad_contract(cad_dir: str | Path) -> dict:
    """Read ``cad_dir/summary.json`` and check its CAD->FEM contract version; returns the parsed summary.

    Raises:
        ContractError: no summary, an unreadable one, no contract version (an older build) or another version.
    """
    path = Path(cad_dir) / SUMMARY_FILE
    if not path.is_file():
        raise ContractError(f"{path}: file not found; {cad_dir} is not a `python -m fingertip_cad build` output "
                            "(rebuild the CAD with `python -m fingertip_cad build --out DIR`)")
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ContractError(f"{path}: not a CAD summary ({exc}); rebuild the CAD with "
                            "`python -m fingertip_cad build`") from None
    problem = contract_version_problem(summary)
    if problem:
        raise ContractError(f"{path}: {problem}")
    return summary


def load_cad_directory(cad_dir: str | Path, required: tuple[str, ...] = REQUIRED_PATCHES) -> SurfaceModel:
    """Load ``contact_body.stl`` and ``contact_body_patches.json`` written by ``fingertip_cad build``.

    The contract version in ``summary.json`` is checked first (:func:`check_cad_contract`). Returns the
    surface in mm with its patches (face indices into the STL's triangle order).
    """
    cad_dir = Path(cad_dir)
    if not cad_dir.is_dir():
        raise GeometryError(f"--cad {cad_dir}: not a directory (expected output of `python -m fingertip_cad build`)")
    check_cad_contract(cad_dir)
    stl = cad_dir / MESH_FILE
    pj = cad_dir / PATCHES_FILE
    for f in (stl, pj):
        if not f.is_file():
            raise GeometryError(f"{f}: file not found (expected output of `python -m fingertip_cad build`)")
        if f.stat().st_size > MAX_SURFACE_FILE_BYTES:
            raise GeometryError(f"{f}: {f.stat().st_size} bytes exceeds the {MAX_SURFACE_FILE_BYTES} byte limit "
                                "of a contact-body file")
    try:
        mesh = trimesh.load_mesh(stl, process=False)
    except Exception as exc:  # trimesh raises many types on corrupt files
        raise GeometryError(f"{stl}: cannot read STL: {exc}") from exc
    try:
        raw = json.loads(pj.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise PatchError(f"{pj}: not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise PatchError(f"{pj}: invalid JSON at line {exc.lineno}: {exc.msg}") from exc
    if not isinstance(raw, dict):
        raise PatchError(f"{pj}: expected an object mapping patch name -> triangle index list")
    patches = {}
    for name, val in raw.items():
        # accept either a bare index list or {"triangles": [...]} / {"faces": [...]}
        if isinstance(val, dict):
            val = val.get("triangles", val.get("faces", val.get("triangle_indices")))
        if not isinstance(val, list):
            raise PatchError(f"{pj}: patch {name!r} is not a list of triangle indices")
        patches[name] = val
    return validated_surface(mesh.vertices, mesh.faces, patches, str(stl), required)
