"""Bad input: named errors for non-watertight geometry, missing patches, contract versions, bad materials,
mesh-size limits; CLI exit 3 with one line."""

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from fem.cli import main
from fem.errors import ContractError, GeometryError, MaterialError, PatchError, SizeLimitError
from fem.materials import PRESETS, Material, material_preset
from fem.surface_model import load_cad_directory, validated_surface
from fem.tet_mesher import MAX_ESTIMATED_TETS, MeshSettings, check_mesh_size
from fingertip_cad.fem_contract import CONTRACT_VERSION, SUMMARY_KEY, contract_block


def _write_summary(cad_dir, block=None):
    (cad_dir / "summary.json").write_text(json.dumps({SUMMARY_KEY: contract_block() if block is None else block}))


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
    _write_summary(tmp_path)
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


def test_contract_version_is_checked_with_a_rebuild_hint(tmp_path):
    b = _box()
    b.export(tmp_path / "contact_body.stl")
    (tmp_path / "contact_body_patches.json").write_text(json.dumps({"fingertip": [0], "fingerpad": [1],
                                                                    "sensor_face": [2]}))
    with pytest.raises(ContractError, match="summary.json: file not found.*rebuild"):
        load_cad_directory(tmp_path)
    (tmp_path / "summary.json").write_text(json.dumps({"parameters": {}}))  # a build from before versions
    with pytest.raises(ContractError, match=f"no {SUMMARY_KEY}.version.*rebuild the CAD"):
        load_cad_directory(tmp_path)
    _write_summary(tmp_path, {"version": CONTRACT_VERSION + 1})
    with pytest.raises(ContractError, match=f"version = {CONTRACT_VERSION + 1}.*reads contract version "
                                            f"{CONTRACT_VERSION}; rebuild"):
        load_cad_directory(tmp_path)
    (tmp_path / "summary.json").write_text("{not json")
    with pytest.raises(ContractError, match="not a CAD summary"):
        load_cad_directory(tmp_path)
    _write_summary(tmp_path)
    assert set(load_cad_directory(tmp_path).patches) == {"fingertip", "fingerpad", "sensor_face"}


def test_mesh_size_limit_is_checked_before_meshing():
    b = trimesh.creation.box([20.0, 20.0, 20.0])  # 8000 mm^3: ~68 000 tets at 1 mm, ~540 000 at 0.5 mm
    check_mesh_size(b.vertices, b.faces, MeshSettings(edge_length_mm=1.0))
    with pytest.raises(SizeLimitError, match=f"0.5 mm needs about .* tets, more than the limit of "
                                             f"{MAX_ESTIMATED_TETS:,}"):
        check_mesh_size(b.vertices, b.faces, MeshSettings(edge_length_mm=0.5))


def test_cad_directory_keeps_triangle_order(tmp_path):
    _write_summary(tmp_path)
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


def test_cli_bad_cad_dir_exits_3_without_traceback(tmp_path):
    # the one subprocess smoke test of the fem entry point
    r = subprocess.run([sys.executable, "-m", "fem", "report", "--cad", str(tmp_path), "--out",
                        str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 3
    assert r.stderr.startswith("error:") and "Traceback" not in r.stderr and len(r.stderr.splitlines()) == 1
    assert "summary.json" in r.stderr and "rebuild" in r.stderr
    assert not (tmp_path / "out").exists()
    assert [p.name for p in tmp_path.iterdir()] == []  # no staging directory left behind


def test_cli_refuses_out_it_must_not_touch(tmp_path, capsys):
    afile = tmp_path / "f.txt"
    afile.write_text("keep\n")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "data.csv").write_text("1,2\n")
    for out, match in [(afile, "not a directory"), (mine, "no toolkit command wrote"),
                       ("/proc/fem_out", "cannot create")]:
        assert main(["report", "--cad", str(tmp_path), "--out", str(out), "--quiet"]) == 3
        assert match in capsys.readouterr().err
    assert afile.read_text() == "keep\n" and [p.name for p in mine.iterdir()] == ["data.csv"]


@pytest.mark.parametrize("argv", [["--edge-length-mm", "-1"], ["--edge-length-mm", "nan"], ["--steps", "5"],
                                  ["--max-load-n", "0"], ["--material", "steel"]])
def test_cli_hostile_numbers_are_usage_errors(tmp_path, argv, capsys):
    assert main(["report", "--out", str(tmp_path / "o"), *argv]) == 2
    assert not (tmp_path / "o").exists()
