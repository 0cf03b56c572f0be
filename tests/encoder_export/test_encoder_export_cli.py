"""fp32 ONNX export contract and parity, and the `python -m encoder_export` CLI (tiny encoder, short runs)."""

import json
import subprocess
import sys

import onnx
import pytest
import torch

from encoder_export.calibration import tactile_streams
from encoder_export.cli import main
from encoder_export.onnx_fp32 import export_fp32, input_names, output_names
from encoder_export.parity import fp32_parity, ort_session
from tacbase.atomic_output import MANIFEST_NAME, verify_manifest, write_manifest
from tacmamba import EncoderConfig, TacMambaEncoder
from tacmamba.checkpoint import save_checkpoint
from tacmamba.readout import Readout

TINY = EncoderConfig(d_model=8, n_layers=2, d_state=4, expand=2)
SHORT = ["--ticks", "200", "--calib-streams", "1", "--calib-ticks", "600", "--quiet"]


def _run(*args):
    return subprocess.run([sys.executable, "-m", "encoder_export", *args], capture_output=True, text=True,
                          timeout=600)


def test_fp32_export_signature_and_parity(tmp_path):
    torch.manual_seed(0)
    enc = TacMambaEncoder(TINY).eval()
    model = export_fp32(enc, tmp_path / "step.onnx")
    onnx.checker.check_model(str(tmp_path / "step.onnx"), full_check=True)
    assert [i.name for i in model.graph.input] == input_names(2) == ["x", "revin_state", "conv_state_0",
                                                                      "ssm_state_0", "conv_state_1", "ssm_state_1"]
    assert [o.name for o in model.graph.output] == output_names(2)
    assert output_names(2)[0] == "feature"
    dims = [[d.dim_value for d in i.type.tensor_type.shape.dim] for i in model.graph.input]
    assert dims[0] == [1, 1] and dims[1] == [1, 1, 4] and dims[2] == [1, 16, 3] and dims[3] == [1, 16, 4]
    assert model.graph.input[1].type.tensor_type.elem_type == onnx.TensorProto.DOUBLE
    assert all(t.data_location != onnx.TensorProto.EXTERNAL for t in model.graph.initializer)
    assert [p.name for p in tmp_path.iterdir()] == ["step.onnx"]         # no .onnx.data beside it
    x = tactile_streams(1, 400, 1, seed=3)[0]
    res, _ = fp32_parity(ort_session(tmp_path / "step.onnx"), enc, x)
    assert res["max_rel_state_err"] <= 1e-5


def test_cli_writes_contract_files(tmp_path, capsys):
    cfg = tmp_path / "cfg.json"
    cfg.write_text(TINY.to_json())
    out = tmp_path / "out"
    r = _run("--config", str(cfg), "--out", str(out), *SHORT)         # the one subprocess smoke test
    assert r.returncode == 0, r.stderr
    assert {p.name for p in out.iterdir()} == {"export_report.json", "step_fp32.onnx", "step_int8.onnx",
                                                "tacmamba.fwimg", "tacmamba_weights.h",
                                                "export_report.md", "state_error.png",
                                                "step_qdq_float.onnx", MANIFEST_NAME}
    assert verify_manifest(out) == []
    rep = json.loads((out / "export_report.json").read_text())
    for k in ("config", "onnx", "firmware_image", "macs_per_tick", "state_bytes_int16", "weight_bytes_int8",
              "accuracy_drop_points"):
        assert k in rep
    assert set(rep["onnx"]["fp32"]) >= {"file", "bytes", "ops", "max_rel_state_err_5000"}
    assert set(rep["onnx"]["int8"]) >= {"file", "bytes", "ops", "state_rel_err_5000", "state_cosine_5000",
                                        "ssm_state_bits"}
    assert set(rep["firmware_image"]) >= {"file", "bytes", "crc32"}
    assert rep["accuracy_drop_points"] is None
    assert rep["onnx"]["fp32"]["max_rel_state_err_5000"] <= 1e-5
    assert rep["onnx"]["int8"]["state_rel_err_5000"] < 0.02
    assert "DequantizeLinear" in rep["onnx"]["int8"]["ops"] and "Sigmoid" not in rep["onnx"]["int8"]["ops"]
    lsb = rep["onnx"]["int8"]["vs_integer_kernel_lsb"]
    assert lsb["feature_lsb"]["max"] == 0 and lsb["state_lsb"]["max"] == 0       # bit-exact with the firmware
    assert rep["verification"] == {"integer_onnx_bit_exact": True, "fp32_parity": True, "fp32_within_target": True,
                                   "ok": True}
    choice = rep["onnx"]["int8"]["ssm_state_bits_choice"]                     # the default width is "auto"
    assert choice["requested"] == "auto" and choice["chosen"] == rep["onnx"]["int8"]["ssm_state_bits"] in (16, 32)
    assert "int16 state rel. error" in choice["reason"]
    assert "QuantizeLinear" in rep["onnx"]["qdq_float"]["ops"]
    int(rep["firmware_image"]["crc32"], 16)
    assert rep["firmware_image"]["bytes"] == (out / "tacmamba.fwimg").stat().st_size
    assert rep["config"] == TINY.to_dict()
    assert "#define TMW_D_MODEL 8" in (out / "tacmamba_weights.h").read_text()

    assert main(["--verify-image", str(out / "tacmamba.fwimg")]) == 0
    assert "header config consistent" in capsys.readouterr().out
    blob = bytearray((out / "tacmamba.fwimg").read_bytes())
    blob[100] ^= 1
    (tmp_path / "bad.fwimg").write_bytes(bytes(blob))
    assert main(["--verify-image", str(tmp_path / "bad.fwimg")]) == 1          # a failed verification
    assert "CRC-32 mismatch" in capsys.readouterr().err
    assert main(["--verify-image", str(tmp_path / "missing.fwimg")]) == 3      # unreadable input
    assert capsys.readouterr().err.startswith("error:")

    # an earlier export is replaced only with --overwrite; the refusal comes before any work
    before = (out / "tacmamba.fwimg").read_bytes()
    assert main(["--config", str(cfg), "--out", str(out), *SHORT]) == 3
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "tacmamba.fwimg").read_bytes() == before


def test_interrupted_export_leaves_the_earlier_directory(tmp_path, monkeypatch, capsys):
    import encoder_export.export as ex

    out = tmp_path / "out"
    out.mkdir()
    (out / "tacmamba.fwimg").write_bytes(b"earlier")
    write_manifest(out, ex.COMMAND)

    def interrupted(stage, *a, **k):
        (stage / "tacmamba.fwimg").write_bytes(b"half-written")
        raise KeyboardInterrupt

    monkeypatch.setattr(ex, "_export_into", interrupted)
    assert main(["--out", str(out), "--overwrite", *SHORT]) == 130
    assert (out / "tacmamba.fwimg").read_bytes() == b"earlier" and verify_manifest(out) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]                 # no staging directory left
    capsys.readouterr()


@pytest.mark.parametrize("case", ["foreign_dir", "out_is_checkpoint", "out_contains_checkpoint"])
def test_out_that_would_destroy_something_is_refused(tmp_path, case, capsys):
    ckpt = tmp_path / "run" / "enc.ckpt"
    ckpt.parent.mkdir()
    ckpt.write_bytes(b"not read: the output check comes first")
    if case == "foreign_dir":
        out = tmp_path / "mine"
        out.mkdir()
        (out / "notes.txt").write_text("keep me")
        args = ["--out", str(out)]
    else:
        out = ckpt if case == "out_is_checkpoint" else ckpt.parent
        args = ["--checkpoint", str(ckpt), "--out", str(out), "--overwrite"]
    assert main([*args, *SHORT]) == 3
    err = capsys.readouterr().err
    assert err.startswith("error:") and str(out) in err
    assert ckpt.read_bytes().startswith(b"not read")


def test_cli_checkpoint_accuracy_and_config_mismatch(tmp_path, capsys):
    torch.manual_seed(1)
    enc = TacMambaEncoder(TINY).eval()
    ckpt = tmp_path / "enc.ckpt"
    head = Readout(enc.feature_dim, 6)                 # a (random) trained-readout stand-in, as training saves it
    save_checkpoint(ckpt, enc, extra={"train_config": {"task": "button", "button_presses": "diverse"}, "n_count": 6},
                    modules={"readout": head})
    out = tmp_path / "out"
    assert main(["--checkpoint", str(ckpt), "--out", str(out), "--eval-episodes", "2", "--eval-ticks", "800",
                 *SHORT]) == 0
    rep = json.loads((out / "export_report.json").read_text())
    # calibrated and scored on the press process the checkpoint was trained on
    assert rep["calibration"]["button_presses"] == rep["accuracy"]["button_presses"] == "diverse"
    assert isinstance(rep["accuracy_drop_points"], float)
    assert 0.0 <= rep["accuracy"]["accuracy_float"] <= 1.0
    assert rep["accuracy"]["readout"].startswith("trained readout")
    other = tmp_path / "other.json"
    other.write_text(EncoderConfig(d_model=16).to_json())
    capsys.readouterr()
    assert main(["--checkpoint", str(ckpt), "--config", str(other), "--out", str(tmp_path / "o2"), *SHORT]) == 3
    err = capsys.readouterr().err
    assert err.startswith("error:") and "d_model" in err and "Traceback" not in err
    assert not (tmp_path / "o2").exists()                                        # a failed run leaves nothing


@pytest.mark.parametrize("case", ["missing_ckpt", "window", "bad_json", "huge_ticks"])
def test_cli_bad_input_is_a_clear_error(tmp_path, case, capsys):
    rc_expected = 3
    if case == "missing_ckpt":
        args, needle = ["--checkpoint", str(tmp_path / "nope.ckpt")], "cannot read checkpoint"
    elif case == "window":
        p = tmp_path / "w.json"
        p.write_text(EncoderConfig(revin="window").to_json())
        args, needle = ["--config", str(p)], "revin = 'window'"
    elif case == "bad_json":
        p = tmp_path / "b.json"
        p.write_text("{not json")
        args, needle = ["--config", str(p)], "not valid JSON"
    else:
        args, needle, rc_expected = ["--ticks", "1000000000"], "outside [1, 100000]", 2
    rc = main([*args, "--out", str(tmp_path / "o"), *SHORT])        # in-process: the same main() as -m
    err = capsys.readouterr().err
    assert rc == rc_expected
    assert needle in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_a_failed_parity_check_exits_1_after_writing(tmp_path, monkeypatch, capsys):
    import encoder_export.export as ex

    real = ex.onnx_vs_kernel_lsb

    def one_lsb_off(*a, **k):
        res = real(*a, **k)
        res["feature_lsb"]["max"] = 1
        return res

    monkeypatch.setattr(ex, "onnx_vs_kernel_lsb", one_lsb_off)
    cfg = tmp_path / "cfg.json"
    cfg.write_text(TINY.to_json())
    out = tmp_path / "out"
    assert main(["--config", str(cfg), "--out", str(out), "--ssm-state-bits", "16", *SHORT]) == 1
    assert "check failed: integer_onnx_bit_exact" in capsys.readouterr().err
    rep = json.loads((out / "export_report.json").read_text())
    assert rep["verification"]["ok"] is False and rep["onnx"]["int8"]["ssm_state_bits_choice"]["requested"] == 16
