"""One pinned number for the FEM stage, in the way scikit-fem's test_examples pins one number per example.

The fingertip and fingerpad sensor-pressure gains (kPa/N, unilateral contact, TPU 95A) of the default design,
solved on a stored coarse tet mesh of the default contact body (``data/default_body_3mm.npz``, ~2 000 tets).
The mesh is stored because fTetWild is not bit-reproducible (two runs with the same settings give a few percent
different tet counts); with it fixed, everything after meshing (patch transfer, P2 assembly, factorisation,
mortar contact, pressure recovery) is deterministic, so the tolerance is tight.

What changes these numbers: the FEM formulation or quadrature, the contact algorithm, the pressure recovery,
the material preset, the load definition (traction along the inward mean patch normal) -- and the default CAD
geometry or patch tagging (then patch transfer onto the stored mesh changes or fails: regenerate the mesh with
``python tests/fem/test_fem_regression.py`` and re-pin, saying why in the commit).
"""

from pathlib import Path

import numpy as np
import pytest

from fem.load_study import StudyConfig, run_study
from fem.surface_model import load_cad_directory
from fem.tet_mesher import MeshSettings, TetMesh
from fem.tet_quality import radius_ratio

MESH = Path(__file__).parent / "data" / "default_body_3mm.npz"
CONFIG = StudyConfig(edge_length_mm=3.0, sensor_edge_length_mm=1.0, mesh_envelope_rel=3e-3)
# measured on the stored mesh (scikit-fem 10, SuperLU); the unilateral fingertip gain is set by how much of the
# distal load the clamped root carries in bending, the fingerpad gain by the column under the pad
PINNED_GAIN_KPA_PER_N = {"fingertip": 27.953958, "fingerpad": 77.072111}


def _stored_tet() -> TetMesh:
    data = np.load(MESH)
    points, tets = data["points_mm"], data["tets"]
    return TetMesh(points, tets, radius_ratio(points, tets), MeshSettings(edge_length_mm=CONFIG.edge_length_mm), 0.0)


@pytest.fixture(scope="module")
def default_surface(tmp_path_factory):
    from fem.report import build_default_cad

    return load_cad_directory(build_default_cad(tmp_path_factory.mktemp("cad")))


def test_default_design_gains_are_pinned(default_surface):
    res = run_study(default_surface, CONFIG, progress=False, keep_fields=False, contact_modes=("unilateral",),
                    tet=_stored_tet())
    gains = {lm: res.series[(lm, "unilateral")].fit()[0] for lm in PINNED_GAIN_KPA_PER_N}
    for lm, pinned in PINNED_GAIN_KPA_PER_N.items():
        assert gains[lm] == pytest.approx(pinned, rel=1e-6), (lm, gains[lm])


def _regenerate() -> None:
    """Mesh the default body at CONFIG and store it (run by hand when the default CAD changes)."""
    import tempfile

    from fem.load_study import mesh_settings
    from fem.report import build_default_cad
    from fem.tet_mesher import tetrahedralize

    with tempfile.TemporaryDirectory() as tmp:
        surface = load_cad_directory(build_default_cad(Path(tmp)))
    tet = tetrahedralize(surface.vertices_mm, surface.faces, mesh_settings(surface, CONFIG))
    MESH.parent.mkdir(exist_ok=True)
    np.savez_compressed(MESH, points_mm=tet.points_mm, tets=tet.tets.astype(np.int32))
    res = run_study(surface, CONFIG, progress=False, keep_fields=False, contact_modes=("unilateral",), tet=tet)
    print(MESH, len(tet.tets), "tets;", {lm: res.series[(lm, "unilateral")].fit()[0] for lm in ("fingertip",
                                                                                             "fingerpad")})


if __name__ == "__main__":
    _regenerate()
