"""``results.vtu`` (ParaView): the study's mesh with one point/cell field per load case."""

from __future__ import annotations

import tempfile
from pathlib import Path

import meshio
import numpy as np

from tacbase.atomic_output import atomic_write_bytes

from .load_study import StudyResult


def write_vtu(result: StudyResult, path: Path) -> int:
    """Write the linear-tet VTU of `result`; returns the file size in bytes.

    Point data: ``patch_id`` (int32, 0 = interior, i = i-th boundary patch in name order),
    ``displacement_mm_<case>`` (n_points, 3) float32 and ``sensor_pressure_kPa_<case>`` (n_points,) float32;
    cell data: ``von_mises_kPa_<case>`` (n_tets,) float32, the element mean. ``<case>`` is
    ``<load patch>_<contact>_<load>N``.
    """
    mesh = result.patched.mesh
    point_data: dict[str, np.ndarray] = {}
    cell_data: dict[str, list[np.ndarray]] = {}
    patch_id = np.zeros(mesh.p.shape[1], dtype=np.int32)
    for i, name in enumerate(sorted(mesh.boundaries or {}), start=1):
        patch_id[np.unique(mesh.facets[:, mesh.boundaries[name]])] = i
    point_data["patch_id"] = patch_id
    for (lm, cm, F), f in result.fields.items():
        tag = f"{lm}_{cm}_{F:g}N"
        point_data[f"displacement_mm_{tag}"] = f["displacement_mm"]
        point_data[f"sensor_pressure_kPa_{tag}"] = f["sensor_pressure_kPa"]
        cell_data[f"von_mises_kPa_{tag}"] = [f["von_mises_kPa"]]
    m = meshio.Mesh(mesh.p.T, [("tetra", mesh.t.T)], point_data=point_data, cell_data=cell_data)
    path = Path(path)
    with tempfile.TemporaryDirectory(prefix="fem_vtu_") as tmp:  # meshio's VTU writer takes a name, not a file
        meshio.write(Path(tmp) / "results.vtu", m, file_format="vtu", binary=True, compression="zlib")
        data = (Path(tmp) / "results.vtu").read_bytes()
    atomic_write_bytes(path, data)
    return len(data)
