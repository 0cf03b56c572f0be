"""Bad input: named errors for non-watertight geometry, missing patches, bad materials; CLI exit 2."""

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from fem.errors import GeometryError, MaterialError, PatchError
from fem.materials import PRESETS, Material, material_preset
from fem.surface_model import load_cad_directory, validated_surface


def _box():
    return trimesh.creation.box([4.0, 4.0, 4.0])


def test_non_watertight_surface_is_rejected():
    b = _box()
    with pytest.raises(GeometryError, match="not watertight"):
        validated_surface(b.vertices, b.faces[:-1], {})


def test_inward_surface_is_rejected():
    b = _box()
    with pytest.raises(GeometryError, match="not positive"):
        validated_surface(b.vertices, b.faces[:, ::-1], {})


def test_missing_and_empty_patches_are_named():
    b = _box()
    with pytest.raises(PatchError, match="'fingerpad' is missing"):
        validated_surface(b.vertices, b.faces, {"fingertip": [0]}, required=("fingertip", "fingerpad"))
    with pytest.raises(PatchError, match="'fingertip' has no triangles"):
        validated_surface(b.vertices, b.faces, {"fingertip": []}, required=("fingertip",))
    with pytest.raises(PatchError, match="outside"):
        validated_surface(b.vertices, b.faces, {"fingertip": [999]})


def test_cad_directory_errors_name_the_file(tmp_path):
    with pytest.raises(GeometryError, match="contact_body.stl"):
        load_cad_directory(tmp_path)
    b = _box()
    b.export(tmp_path / "contact_body.stl")
    (tmp_path / "contact_body_patches.json").write_text(json.dumps({"fingertip": [0], "sensor_face": [1]}))
    with pytest.raises(PatchError, match="'fingerpad' is missing"):
        load_cad_directory(tmp_path)
    (tmp_path / "contact_body_patches.json").write_text("{bad json")
    with pytest.raises(PatchError, match="line 1"):
        load_cad_directory(tmp_path)


def test_cad_directory_keeps_triangle_order(tmp_path):
    b = _box()
    b.export(tmp_path / "contact_body.stl")
    top = np.flatnonzero(b.face_normals[:, 2] > 0.9).tolist()
    (tmp_path / "contact_body_patches.json").write_text(json.dumps(
        {"fingertip": top, "fingerpad": top, "sensor_face": [0]}))
    s = load_cad_directory(tmp_path)
    assert s.trimesh.face_normals[s.patches["fingertip"], 2] == pytest.approx([1.0, 1.0])


@pytest.mark.parametrize("E,nu,match", [(0.0, 0.3, "E_MPa"), (-1.0, 0.3, "E_MPa"), (1.0, 0.5, "nu"),
                                        (1.0, 0.7, "nu"), (float("nan"), 0.3, "E_MPa"), (1.0, -1.0, "nu")])
def test_bad_material_raises(E, nu, match):
    with pytest.raises(MaterialError, match=match):
        Material("x", E, nu)


def test_presets_and_formulation_switch():
    assert material_preset("ecoflex_00_30").needs_mixed_formulation
    assert not material_preset("tpu_95a").needs_mixed_formulation
    assert all(m.source for m in PRESETS.values())
    with pytest.raises(MaterialError, match="unknown material preset"):
        material_preset("steel")


def test_cli_bad_cad_dir_exits_2_without_traceback(tmp_path):
    r = subprocess.run([sys.executable, "-m", "fem", "report", "--cad", str(tmp_path), "--out",
                        str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.startswith("error:") and "Traceback" not in r.stderr
    assert "contact_body.stl" in r.stderr
