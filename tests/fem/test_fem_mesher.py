"""Tet mesher: fTetWild in a killable child, quality/volume, hang -> named error."""

import os
import signal
import threading

import numpy as np
import pytest
import trimesh

from fem.errors import ConfigError, MesherError, MesherTimeoutError
from fem.tet_mesher import MeshSettings, run_in_child, tetrahedralize, tetrahedralize_many
from fem.tet_quality import radius_ratio, signed_volumes


def _hang_ignoring_sigterm():
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    threading.Event().wait()  # blocks forever, like a native loop that never returns


def _raise_value_error():
    raise ValueError("bad surface at triangle 7")


def test_box_mesh_is_positive_and_conserves_volume():
    box = trimesh.creation.box([20.0, 10.0, 5.0])
    coarse = tetrahedralize(box.vertices, box.faces, MeshSettings(edge_length_mm=2.5))
    fine = tetrahedralize(box.vertices, box.faces, MeshSettings(edge_length_mm=1.25))
    for m in (coarse, fine):
        vol = signed_volumes(m.points_mm, m.tets)
        assert (vol > 0).all()
        assert abs(vol.sum() - 1000.0) / 1000.0 < 2e-3  # fTetWild envelope 1e-3 of the diagonal
        assert m.min_quality > 0.05
    assert fine.tets.shape[0] > 1.8 * coarse.tets.shape[0]  # mesh size parameter acts


def test_a_seeded_mesh_is_reproducible():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=8.0)
    settings = MeshSettings(edge_length_mm=2.0, envelope_rel=3e-3, seed=3)
    a, b = tetrahedralize_many(sphere.vertices, sphere.faces, [settings, settings])  # two fresh child processes
    if not (a.seeded and b.seeded):
        pytest.skip("no C compiler for the mesher seed shim: meshes are unseeded")
    assert np.array_equal(a.tets, b.tets) and np.array_equal(a.points_mm, b.points_mm)


def test_radius_ratio_of_regular_tet_is_one():
    p = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
    assert radius_ratio(p, np.array([[0, 1, 2, 3]]))[0] == pytest.approx(1.0, abs=1e-12)
    flat = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.3, 0.3, 1e-9]])
    assert radius_ratio(flat, np.array([[0, 1, 2, 3]]))[0] < 1e-6


def test_hang_that_ignores_sigterm_becomes_timeout_error():
    # the 2 s limit counts from the child's own "started" message, so a slow spawn on a loaded machine is not
    # mistaken for a hang; the pid comes with the error, and the child has been reaped by then
    with pytest.raises(MesherTimeoutError, match="hard limit of 2 s") as exc:
        run_in_child(_hang_ignoring_sigterm, (), timeout_s=2.0)
    assert exc.value.pid is not None
    with pytest.raises(ProcessLookupError):  # the child was really killed (SIGKILL) and joined
        os.kill(exc.value.pid, 0)


def test_child_exception_is_forwarded_with_message():
    with pytest.raises(MesherError, match="triangle 7"):
        run_in_child(_raise_value_error, (), timeout_s=30)


@pytest.mark.parametrize("field,value", [("edge_length_mm", 0.0), ("timeout_s", -1.0), ("backend", "qhull"),
                                         ("envelope_rel", 0.5), ("threads", 0)])
def test_mesh_settings_validation_names_parameter(field, value):
    with pytest.raises(ConfigError, match=field):
        MeshSettings(**{field: value})


def test_missing_optional_backend_is_named():
    # tetgen (AGPL) is an optional extra; only check the error when it is absent
    try:
        import tetgen  # noqa: F401
    except ImportError:
        box = trimesh.creation.box([2.0, 2.0, 2.0])
        with pytest.raises(MesherError, match="tetgen"):
            tetrahedralize(box.vertices, box.faces, MeshSettings(edge_length_mm=1.0, backend="tetgen"))
