"""Parameter validation, config files and CLI error handling of fingertip_cad."""

from __future__ import annotations

import dataclasses
import json

import pytest

from fingertip_cad import presets
from fingertip_cad.cli import main
from fingertip_cad.config_io import load_design, save_design
from fingertip_cad.errors import ConfigFileError, ParameterError
from fingertip_cad.params import (
    ClampParams,
    ContactBodyParams,
    FingertipDesign,
    GripperJaw,
    PanelParams,
    SeatParams,
    SensorSpec,
)


@pytest.mark.parametrize(
    "cls, field, value, range_text",
    [
        (ContactBodyParams, "width_mm", -3.0, "4.0 <= width_mm <= 60.0"),
        (ContactBodyParams, "pad_thickness_mm", 1.0, "1.5 <= pad_thickness_mm"),  # cast silicone minimum
        (ContactBodyParams, "tip_radius_mm", 9.0, "tip_radius_mm <= 6.0"),
        (PanelParams, "clearance_gap_mm", 5.0, "0.2 <= clearance_gap_mm <= 2.0"),
        (PanelParams, "thickness_mm", 0.5, "0.8 <= thickness_mm"),  # printed minimum wall
        (SeatParams, "floor_thickness_mm", 0.3, "0.8 <= floor_thickness_mm"),
        (ClampParams, "clamp_gap_mm", 0.0, "0.3 <= clamp_gap_mm"),
        (GripperJaw, "jaw_width_mm", float("nan"), "jaw_width_mm"),
        (SensorSpec, "button_diameter_mm", 20.0, "button_diameter_mm <= 10.0"),
    ],
)
def test_out_of_range_names_parameter_value_and_range(cls, field, value, range_text):
    with pytest.raises(ParameterError) as exc:
        cls(**{field: value})
    msg = str(exc.value)
    assert f"{cls.__name__}.{field}=" in msg
    assert repr(value) in msg
    assert range_text in msg


def test_printed_body_allows_thinner_walls_than_cast():
    ContactBodyParams(process="printed", pad_thickness_mm=1.0, tip_radius_mm=0.8)  # 0.8 mm printed minimum
    with pytest.raises(ParameterError, match="pad_thickness_mm=1.0"):
        ContactBodyParams(process="cast_silicone", pad_thickness_mm=1.0, tip_radius_mm=0.8)  # 1.5 mm cast
    with pytest.raises(ParameterError, match="process"):
        ContactBodyParams(process="injection_moulded")


def test_non_number_rejected():
    with pytest.raises(ParameterError, match="not a number"):
        PanelParams(thickness_mm="2")


def test_cross_part_rule_sensor_face_larger_than_button():
    with pytest.raises(ParameterError, match=r"sensor_face_diameter_mm=5\.0.*button"):
        FingertipDesign(body=ContactBodyParams(sensor_face_diameter_mm=5.0))


def test_hole_breaking_through_wall_is_rejected():
    # an M3 nut trap in a 3 mm plate would leave less than the 0.8 mm printed wall
    with pytest.raises(ParameterError, match="plate_thickness_mm"):
        FingertipDesign(clamp=ClampParams(bolt="M3", plate_thickness_mm=3.0))
    with pytest.raises(ParameterError, match="bolt_edge_margin_mm"):
        from fingertip_cad.layout import compute_layout

        compute_layout(FingertipDesign(clamp=ClampParams(bolt_edge_margin_mm=2.5)))


def test_unknown_screw_and_preset():
    with pytest.raises(ParameterError, match="M5"):
        ClampParams(bolt="M5")
    with pytest.raises(ParameterError, match="allowed"):
        presets.gripper("nope")


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_config_round_trip(tmp_path, suffix):
    d = FingertipDesign(
        gripper=presets.GRIPPERS["franka_hand"],
        panels=PanelParams(clearance_gap_mm=0.8),
        body=ContactBodyParams(width_mm=18.0, column_top_diameter_mm=8.0),
    )
    p = tmp_path / f"design{suffix}"
    save_design(d, p)
    back = load_design(p)
    assert back == d
    assert back.gripper.sources == d.gripper.sources  # sources are excluded from ==, check them too


def test_partial_config_with_preset_override(tmp_path):
    p = tmp_path / "d.toml"
    p.write_text('[gripper]\npreset = "robotiq_2f85"\njaw_width_mm = 21.0\n\n[panels]\nclearance_gap_mm = 1.0\n')
    d = load_design(p)
    assert d.gripper.name == "robotiq_2f85" and d.gripper.jaw_width_mm == 21.0
    assert d.panels.clearance_gap_mm == 1.0
    assert d.body == ContactBodyParams()


def test_config_errors_name_the_file(tmp_path):
    bad_key = tmp_path / "k.json"
    bad_key.write_text(json.dumps({"panels": {"gap": 1.0}}))
    with pytest.raises(ConfigFileError, match=r"k\.json.*unknown key.*gap"):
        load_design(bad_key)
    bad_val = tmp_path / "v.toml"
    bad_val.write_text("[panels]\nclearance_gap_mm = 9.0\n")
    with pytest.raises(ParameterError, match=r"v\.toml: panels\.clearance_gap_mm = 9\.0: out of range; allowed 0\.2"):
        load_design(bad_val)
    broken = tmp_path / "b.json"
    broken.write_text('{"panels": {\n "x": }')
    with pytest.raises(ConfigFileError, match=r"b\.json: invalid JSON at line 2"):
        load_design(broken)
    with pytest.raises(ConfigFileError, match="cannot read"):
        load_design(tmp_path / "missing.toml")


@pytest.mark.parametrize("text, match", [
    ("[body]\ntip_segments = 2.5\n", r"body\.tip_segments = 2\.5: is not an integer"),
    ("[body]\nwidth_mm = \"16\"\n", r"body\.width_mm = '16': is not a number"),
    ("[body]\ntip_radius_mm = [1, 2]\n", r"body\.tip_radius_mm = \[1, 2\]: is not a number"),
    ("[body]\nprocess = 3\n", r"body\.process = 3: is not a string"),
    ("[body]\nwidth_mm = nan\n", r"body\.width_mm = nan: out of range"),
    ("[body]\nwidth = 16.0\n", r"unknown key\(s\) \['width'\] in \[body\]"),
    ("[bodyy]\nwidth_mm = 16.0\n", r"unknown section\(s\) \['bodyy'\]"),
    ("body = 3\n", r"section \[body\] must be a table"),
    ("[gripper]\npreset = [1]\n", r"gripper\.preset = \[1\] unknown"),
    ("[sensor]\nsources = 1\n", r"sensor\.sources = 1: is not a table of strings"),
    ("[body]\nsensor_face_diameter_mm = 5.0\n", r"body\.sensor_face_diameter_mm = 5\.0: violates a design rule"),
])
def test_design_file_errors_name_file_field_value_and_expected(tmp_path, text, match):
    p = tmp_path / "d.toml"
    p.write_text(text)
    with pytest.raises((ConfigFileError, ParameterError), match=r"d\.toml: .*" + match):
        load_design(p)


def test_design_file_that_is_not_text_or_too_large(tmp_path):
    p = tmp_path / "d.toml"
    p.write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(ConfigFileError, match="not a UTF-8 text file"):
        load_design(p)
    p.write_bytes(b"#" * (2 << 20))
    with pytest.raises(ConfigFileError, match="limit"):
        load_design(p)


def test_cli_bad_input_exits_3_with_one_line_and_writes_nothing(tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[body]\nwidth_mm = -1\n")
    assert main(["build", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 3
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "body.width_mm = -1" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()  # nothing half-written
    assert main(["build", "--gripper", "nope", "--out", str(tmp_path / "o")]) == 3
    assert "gripper preset 'nope'" in capsys.readouterr().err
    assert main(["build", "--frobnicate", "--out", str(tmp_path / "o")]) == 2  # usage


def test_cli_refuses_out_it_must_not_touch(tmp_path, capsys):
    afile = tmp_path / "f.txt"
    afile.write_text("keep me\n")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine\n")
    for out, match in [(afile, "not a directory"), (mine, "no toolkit command wrote"),
                       ("/proc/fingertip_cad_out", "cannot create")]:
        assert main(["build", "--no-preview", "--quiet", "--out", str(out)]) == 3
        assert match in capsys.readouterr().err
    assert afile.read_text() == "keep me\n"
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.txt", "mine"]  # no staging left behind


def test_cli_presets_lists_all(capsys):
    assert main(["presets"]) == 0
    out = capsys.readouterr().out
    for name in [*presets.GRIPPERS, *presets.SENSORS]:
        assert name in out
    assert "estimate" in out


def test_every_gripper_dimension_has_a_source():
    for g in presets.GRIPPERS.values():
        dims = {f.name for f in dataclasses.fields(g) if f.name.endswith("_mm")}
        assert dims <= set(g.sources), g.name
    assert len(presets.GRIPPERS) >= 3 and "piper" in presets.GRIPPERS


def test_surface_refinement_is_bounded_before_any_geometry():
    from fingertip_cad.params import MAX_BODY_TRIANGLES

    ContactBodyParams(mesh_edge_mm=0.3)  # the default body at the finest edge is well inside the limit
    with pytest.raises(ParameterError, match=f"more than the limit of {MAX_BODY_TRIANGLES:,}"):
        ContactBodyParams(width_mm=60.0, distal_length_mm=80.0, proximal_length_mm=80.0, column_height_mm=30.0,
                          pad_thickness_mm=30.0, mesh_edge_mm=0.3)
