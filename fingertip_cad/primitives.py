"""Axis-aligned solid primitives placed by their extents (mm), on top of manifold3d constructors."""

from __future__ import annotations

import math

import manifold3d as m3d


def box(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> m3d.Manifold:
    """Axis-aligned box spanning [x0, x1] x [y0, y1] x [z0, z1] (mm)."""
    return m3d.Manifold.cube((x1 - x0, y1 - y0, z1 - z0)).translate((x0, y0, z0))


def zcyl(x: float, y: float, z0: float, z1: float, d: float, segments: int = 32) -> m3d.Manifold:
    """Cylinder along z from z0 to z1 with diameter d, axis through (x, y)."""
    return m3d.Manifold.cylinder(z1 - z0, d / 2, d / 2, segments).translate((x, y, z0))


def xcyl(x0: float, x1: float, y: float, z: float, d: float, segments: int = 32) -> m3d.Manifold:
    """Cylinder along x from x0 to x1 with diameter d, axis through (y, z)."""
    c = m3d.Manifold.cylinder(x1 - x0, d / 2, d / 2, segments).rotate((0.0, 90.0, 0.0))
    return c.translate((x0, y, z))


def zhex(x: float, y: float, z0: float, z1: float, across_flats: float) -> m3d.Manifold:
    """Hexagonal prism along z (a nut trap) with flats facing +-x."""
    r = across_flats / 2 / math.cos(math.pi / 6)
    return m3d.Manifold.cylinder(z1 - z0, r, r, 6).rotate((0.0, 0.0, 30.0)).translate((x, y, z0))
