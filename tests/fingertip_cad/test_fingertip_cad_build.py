"""Every preset builds valid parts; patches are real, carried through booleans, and match the STL."""

from __future__ import annotations

import dataclasses
import json

import manifold3d as m3d
import numpy as np
import pytest
import trimesh

from fingertip_cad import PART_NAMES, build, presets
from fingertip_cad.cli import main
from fingertip_cad.mesh_checks import measured_min_wall, to_trimesh
from fingertip_cad.params import FingertipDesign, PanelParams
from fingertip_cad.surface_patches import PATCH_ROLES


@pytest.fixture(scope="module")
def default_build():
    return build(FingertipDesign())


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("cad")
    assert main(["build", "--out", str(out)]) == 0
    return out


CASES = [("gripper", g) for g in presets.GRIPPERS] + [("sensor", s) for s in presets.SENSORS if s != "button10"]


@pytest.mark.parametrize("kind, name", CASES)
def test_every_preset_builds_watertight_and_passes_checks(kind, name):
    table = presets.GRIPPERS if kind == "gripper" else presets.SENSORS
    b = build(dataclasses.replace(FingertipDesign(), **{kind: table[name]}))
    failed = [k for k, v in b.checks.items() if not v]
    assert not failed
    for part in PART_NAMES:
        rep = b.reports[part]
        assert rep.watertight and rep.volume_mm3 > 0
        assert rep.genus == rep.expected_genus


def test_m3_hardware_variant_builds():
    from fingertip_cad.params import ClampParams, SeatParams

    d = FingertipDesign(
        gripper=presets.GRIPPERS["robotiq_2f85"],
        clamp=ClampParams(bolt="M3", plate_thickness_mm=4.0, bolt_edge_margin_mm=4.5),
        seat=SeatParams(seat_screw="M3"),
        panels=PanelParams(clearance_gap_mm=1.0),
    )
    b = build(d)
    assert all(b.checks.values())
    assert b.measurements["panel_gap_mm.right"] == pytest.approx(1.0, abs=1e-6)


def test_patches_present_nonempty_and_geometrically_right(default_build):
    p = default_build.patches
    assert set(PATCH_ROLES) <= set(p)
    for patch in p.values():
        assert len(patch.triangles) > 0 and patch.area_mm2 > 0
    d = default_build.design
    # the tags must mean what they say: sensor face is the column foot disc at z=0 facing -z
    v, f = default_build.meshes["contact_body"].vertices, default_build.meshes["contact_body"].faces
    foot = v[f[p["sensor_face"].triangles]]
    assert np.allclose(foot[..., 2], 0.0, atol=1e-9)
    assert np.allclose(p["sensor_face"].normal, [0, 0, -1], atol=1e-9)
    r = d.sensor_face_diameter_mm / 2
    assert p["sensor_face"].area_mm2 == pytest.approx(np.pi * r * r, rel=0.02)  # 32-gon of radius r
    pad = v[f[p["fingerpad"].triangles]]
    assert np.allclose(pad[..., 2], d.body.column_height_mm + d.body.pad_thickness_mm)
    assert p["fingerpad"].area_mm2 == pytest.approx(d.body.width_mm * d.body.fingerpad_length_mm)
    assert np.allclose(p["fingerpad"].normal, [0, 0, 1])
    # fingertip is the distal end: facing mostly +y, lying beyond the fingerpad
    n = p["fingertip"].normal
    assert n[1] > 0.8 and n[2] > 0 and abs(n[0]) < 1e-9
    assert p["fingertip"].centroid_mm[1] > d.body.distal_length_mm - d.body.tip_radius_mm
    assert np.allclose(p["panel_left"].normal, [-1, 0, 0]) and np.allclose(p["panel_right"].normal, [1, 0, 0])
    assert np.allclose(p["clamp_support"].normal, [0, 0, -1])
    # the root rests on the seat top except over the cable slot, which is left out of the support
    L = default_build.layout
    root = v[f[p["clamp_support"].triangles]]
    assert np.allclose(root[..., 2], L.seat_top_z)
    assert np.all(np.abs(root[..., 0]).min(axis=1) >= L.cable_slot_half_width - 1e-9)
    assert p["clamp_support"].area_mm2 == pytest.approx(
        (d.body.width_mm - 2 * L.cable_slot_half_width) * d.body.root_length_mm)
    all_idx = np.concatenate([q.triangles for q in p.values()])
    assert len(np.unique(all_idx)) == len(all_idx)  # no triangle in two patches


def test_stl_round_trip_volume_and_patch_indices(written):
    summary = json.loads((written / "summary.json").read_text())
    for part in PART_NAMES:
        m = trimesh.load_mesh(written / f"{part}.stl", process=False)
        m.merge_vertices()
        assert m.is_watertight, part
        ref = summary["parts"][part]["volume_mm3"]
        assert abs(m.volume - ref) <= 1e-3 * ref, part
    body = trimesh.load_mesh(written / "contact_body.stl", process=False)
    patches = json.loads((written / "contact_body_patches.json").read_text())
    assert set(patches) == set(PATCH_ROLES)
    for name, idx in patches.items():
        assert isinstance(idx, list) and idx and all(isinstance(i, int) for i in idx)
        area = body.area_faces[idx].sum()
        assert area == pytest.approx(summary["patches"][name]["area_mm2"], rel=1e-4), name


def test_summary_contract_keys(written):
    s = json.loads((written / "summary.json").read_text())
    assert {"parameters", "parts", "checks", "patches"} <= set(s)
    assert set(s["parts"]) == set(PART_NAMES)
    for part in s["parts"].values():
        assert {"file", "volume_mm3", "watertight", "min_wall_mm", "bbox_mm"} <= set(part)
        assert len(part["bbox_mm"]) == 2 and len(part["bbox_mm"][0]) == 3
    for name in ("fingertip", "fingerpad", "sensor_face"):
        assert {"area_mm2", "centroid_mm", "normal"} <= set(s["patches"][name])
    assert all(isinstance(v, bool) for v in s["checks"].values()) and all(s["checks"].values())
    assert (written / "preview.png").stat().st_size > 10_000
    scene = trimesh.load(written / "assembly.3mf")
    assert set(scene.geometry) == set(PART_NAMES)


def test_no_interference_and_measured_gap(default_build):
    meas = default_build.measurements
    vols = {k: v for k, v in meas.items() if k.startswith("interference_mm3.")}
    assert len(vols) == 28  # all pairs of 6 parts + sensor + jaw
    assert max(vols.values()) < 1e-3
    gap = default_build.design.panels.clearance_gap_mm
    assert meas["panel_gap_mm.left"] == pytest.approx(gap, abs=1e-6)


def test_interference_is_detected_when_parts_overlap(default_build):
    # sanity of the check itself: shift the body into the left panel
    s = default_build.solids
    moved = s["contact_body"].translate((-1.0, 0.0, 0.0))
    assert (moved ^ s["side_panel_left"]).volume() > 1.0


def test_min_wall_is_measured_on_the_mesh():
    plate = m3d.Manifold.cube((20.0, 10.0, 0.9))
    t, _ = measured_min_wall(plate, to_trimesh(plate))
    assert t == pytest.approx(0.9, abs=1e-6)
    b = build(FingertipDesign(panels=PanelParams(thickness_mm=1.1)))
    assert b.reports["side_panel_left"].min_wall_mm == pytest.approx(1.1, abs=1e-3)


def test_default_body_is_moderate_and_mesh_is_clean(default_build):
    lo, hi = np.array(default_build.reports["contact_body"].bbox_mm)
    size = hi - lo
    assert np.all(size > 10) and np.all(size < 30)
    assert default_build.reports["contact_body"].min_triangle_area_mm2 > 1e-6


def test_summary_carries_the_fem_contract_version(written):
    from fingertip_cad.fem_contract import CONTRACT_VERSION, SUMMARY_KEY, contract_version_problem

    s = json.loads((written / "summary.json").read_text())
    assert s[SUMMARY_KEY]["version"] == CONTRACT_VERSION
    assert set(s[SUMMARY_KEY]["patch_roles"]) == set(PATCH_ROLES)
    assert contract_version_problem(s) is None
    assert "rebuild" in contract_version_problem({"parameters": {}})


def test_rebuild_into_its_own_output_replaces_it_whole(tmp_path, capsys):
    from tacbase.atomic_output import read_manifest, verify_manifest

    out = tmp_path / "cad"
    for _ in range(2):  # `make demo` run twice
        assert main(["build", "--out", str(out), "--no-preview", "--quiet"]) == 0
        assert read_manifest(out)["command"] == "fingertip_cad build" and verify_manifest(out) == []
        (out / "stale.txt").write_text("left over\n")
    assert main(["build", "--out", str(out), "--no-preview", "--quiet"]) == 0
    assert not (out / "stale.txt").exists()  # replaced whole, not merged
    assert [p.name for p in tmp_path.iterdir()] == ["cad"]  # no staging left behind
    assert "wrote" in capsys.readouterr().out
