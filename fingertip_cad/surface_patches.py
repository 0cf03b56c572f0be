"""Named surface patches of the contact body (their names and roles: :mod:`fingertip_cad.fem_contract`).

A patch is the set of contact-body triangles whose build-time tag (``face_tags``) carries its name.
Indices refer to the triangle order of ``contact_body.stl`` (the exported mesh is written in exactly
the order computed here; load it with ``trimesh.load_mesh(..., process=False)`` to keep it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import BuildError
from .face_tags import triangle_geometry
from .fem_contract import CAD_REQUIRED_PATCHES, PATCH_ROLES


@dataclass(frozen=True)
class Patch:
    """One named patch: triangle indices (n,) into the contact-body mesh, area mm^2, area-weighted
    centroid (3,) mm and area-weighted mean outward unit normal (3,)."""

    name: str
    triangles: np.ndarray
    area_mm2: float
    centroid_mm: np.ndarray
    normal: np.ndarray

    def summary(self) -> dict:
        """JSON-ready summary: area mm^2, centroid (3,) mm, unit normal (3,), triangle count, role."""
        return {
            "area_mm2": round(float(self.area_mm2), 6),
            "centroid_mm": [round(float(c), 6) for c in self.centroid_mm],
            "normal": [round(float(c), 6) for c in self.normal],
            "n_triangles": int(len(self.triangles)),
            "role": PATCH_ROLES.get(self.name, ""),
        }


def extract_patches(vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray) -> dict[str, Patch]:
    """Patches for every name in ``PATCH_ROLES`` from per-triangle labels (F,) str of mesh (V,3) mm / (F,3) int.

    Raises BuildError if a required patch came out empty (a boolean swallowed a tagged face).
    """
    cen, nrm = triangle_geometry(vertices, faces)
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    out = {}
    for name in PATCH_ROLES:
        idx = np.flatnonzero(labels == name)
        if idx.size == 0:
            if name in CAD_REQUIRED_PATCHES:
                raise BuildError(f"patch {name!r} is empty after the booleans")
            continue
        w = area[idx]
        tot = float(w.sum())
        centroid = (cen[idx] * w[:, None]).sum(0) / tot
        n = (nrm[idx] * w[:, None]).sum(0)
        n = n / np.linalg.norm(n)
        out[name] = Patch(name, idx.astype(np.int64), tot, centroid, n)
    return out
