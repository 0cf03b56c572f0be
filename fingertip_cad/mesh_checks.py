"""Checks run on every built part: watertightness, volume, genus, measured wall thickness, interference.

Wall thickness is *measured on the mesh*: from sample points on every triangle a ray is cast inwards
along the triangle's inward normal (manifold3d ``ray_cast``, BVH-accelerated) and the distance to the
first exit is the local thickness. The part's minimum wall is the smallest such distance. This is the
"ray" thickness of the shape-diameter family: exact for plates and ribs, and it never over-reports a
thin wall that lies along a surface normal.
"""

from __future__ import annotations

from dataclasses import dataclass

import manifold3d as m3d
import numpy as np
import trimesh

from .face_tags import triangle_geometry

_EPS_MM = 1e-4


@dataclass(frozen=True)
class PartReport:
    """Check results of one part (units mm, mm^3)."""

    volume_mm3: float
    trimesh_volume_mm3: float
    watertight: bool
    winding_consistent: bool
    genus: int
    expected_genus: int
    min_wall_mm: float
    min_wall_at_mm: tuple[float, float, float]
    bbox_mm: tuple[tuple[float, float, float], tuple[float, float, float]]
    n_triangles: int
    min_triangle_area_mm2: float


def to_trimesh(solid: m3d.Manifold) -> trimesh.Trimesh:
    """Trimesh view of a manifold, built with ``process=False`` so no triangle is merged or reordered."""
    mesh = solid.to_mesh64()
    v = np.array(mesh.vert_properties, dtype=np.float64)[:, :3]
    f = np.array(mesh.tri_verts, dtype=np.int64)
    return trimesh.Trimesh(v, f, process=False)


def measured_min_wall(solid: m3d.Manifold, tm: trimesh.Trimesh, max_depth_mm: float = 200.0,
                      samples_per_tri: int = 1, seed: int = 0) -> tuple[float, np.ndarray]:
    """Minimum inward ray thickness over all triangles (centroid plus ``samples_per_tri - 1`` random
    points each). Returns (thickness mm, sample point (3,) mm where it occurs)."""
    v = np.asarray(tm.vertices)
    f = np.asarray(tm.faces)
    cen, nrm = triangle_geometry(v, f)
    pts = [cen]
    norms = [nrm]
    if samples_per_tri > 1:
        rng = np.random.default_rng(seed)
        for _ in range(samples_per_tri - 1):
            r = rng.random((len(f), 2))
            flip = r.sum(1) > 1
            r[flip] = 1 - r[flip]
            a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
            pts.append(a + r[:, :1] * (b - a) + r[:, 1:] * (c - a))
            norms.append(nrm)
    pts = np.concatenate(pts)
    norms = np.concatenate(norms)
    best = np.inf
    where = pts[0]
    for p, n in zip(pts, norms):
        start = p - _EPS_MM * n
        end = p - max_depth_mm * n
        hits = solid.ray_cast(tuple(start), tuple(end))
        if not hits:
            continue
        d = hits[0].distance * (max_depth_mm - _EPS_MM) + _EPS_MM
        if d < best:
            best = d
            where = p
    return float(best), where


def check_part(
    solid: m3d.Manifold, expected_genus: int, samples_per_tri: int = 1
) -> tuple[PartReport, trimesh.Trimesh]:
    """Measured report of one part (volume mm^3, watertight, genus vs `expected_genus`, min wall mm) and its mesh."""
    tm = to_trimesh(solid)
    mw, at = measured_min_wall(solid, tm, samples_per_tri=samples_per_tri)
    lo, hi = np.asarray(tm.bounds)
    return (
        PartReport(
            volume_mm3=float(solid.volume()),
            trimesh_volume_mm3=float(tm.volume),
            watertight=bool(tm.is_watertight),
            winding_consistent=bool(tm.is_winding_consistent),
            genus=int(solid.genus()),
            expected_genus=int(expected_genus),
            min_wall_mm=mw,
            min_wall_at_mm=tuple(float(x) for x in at),
            bbox_mm=(tuple(float(x) for x in lo), tuple(float(x) for x in hi)),
            n_triangles=len(tm.faces),
            min_triangle_area_mm2=float(tm.area_faces.min()),
        ),
        tm,
    )


def intersection_volume(a: m3d.Manifold, b: m3d.Manifold) -> float:
    """Volume (mm^3) of the boolean intersection of two parts; ~0 means no interference."""
    return float((a ^ b).volume())


def gap(a: m3d.Manifold, b: m3d.Manifold, search_mm: float = 10.0) -> float:
    """Smallest distance between two parts (mm), capped at ``search_mm``; 0 for touching parts."""
    return float(a.min_gap(b, search_mm))
