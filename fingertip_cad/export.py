"""File writers of a build (STL, 3MF, JSON, text), each written atomically through :mod:`tacbase.atomic_output`,
so an interrupted build never leaves a half-written file behind."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import trimesh

from tacbase.atomic_output import atomic_write_bytes, json_text


def write_stl(mesh: trimesh.Trimesh, path: Path) -> None:
    """Binary STL (mm) in the mesh's triangle order (patch indices refer to that order)."""
    atomic_write_bytes(Path(path), trimesh.exchange.stl.export_stl(mesh))


def write_3mf(parts: Mapping[str, trimesh.Trimesh], path: Path) -> None:
    """One 3MF holding every part as a separate named object (needs lxml)."""
    scene = trimesh.Scene()
    for name, mesh in parts.items():
        scene.add_geometry(mesh, geom_name=name, node_name=name)
    atomic_write_bytes(Path(path), trimesh.exchange.threemf.export_3MF(scene))


def write_json(obj: object, path: Path) -> None:
    """`obj` as JSON (one-space indent); NaN and infinities are refused, they are not JSON."""
    json_text(obj)  # refuses NaN/inf with the key path named
    atomic_write_bytes(Path(path), (json.dumps(obj, indent=1, allow_nan=False) + "\n").encode())


def write_text(text: str, path: Path) -> None:
    """UTF-8 text, atomically."""
    atomic_write_bytes(Path(path), text.encode("utf-8"))
