"""EncoderConfig validation and JSON round trip; checkpoint round trip, corruption and mismatch errors; CLI."""

import subprocess
import sys

import pytest
import torch

from tacmamba import ConfigError, EncoderConfig, TacMambaEncoder
from tacmamba.checkpoint import CheckpointError, load_checkpoint, save_checkpoint


@pytest.mark.parametrize("field,value,needle", [
    ("d_model", 0, "d_model = 0"),
    ("n_layers", 2.5, "n_layers = 2.5"),
    ("revin", "batch", "revin = 'batch'"),
    ("dt_min", -1e-3, "dt_min = -0.001"),
    ("sample_rate_hz", float("nan"), "sample_rate_hz = nan"),
    ("dt_rank", -2, "dt_rank = -2"),
])
def test_config_errors_name_field_and_value(field, value, needle):
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(").replace(".", r"\.")):
        EncoderConfig(**{field: value})


def test_dt_range_must_be_ordered():
    with pytest.raises(ConfigError, match="dt_min"):
        EncoderConfig(dt_min=0.2, dt_max=0.1)


def test_config_json_round_trip_and_unknown_fields():
    cfg = EncoderConfig(d_model=24, n_channels=3, revin="none")
    assert EncoderConfig.from_json(cfg.to_json()) == cfg
    with pytest.raises(ConfigError, match="unknown field"):
        EncoderConfig.from_dict({"d_model": 8, "width": 3})
    with pytest.raises(ConfigError, match="not valid JSON"):
        EncoderConfig.from_json("{d_model: 8", source="cfg.json")


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    enc = TacMambaEncoder(EncoderConfig(d_model=8, n_layers=1))
    head = torch.nn.Linear(8, 3)
    path = tmp_path / "enc.ckpt"
    save_checkpoint(path, enc, extra={"task": "button"}, modules={"readout": head})
    loaded, extra = load_checkpoint(path)
    assert loaded.config == enc.config
    assert extra["task"] == "button"
    assert torch.equal(extra["state_dicts"]["readout"]["weight"], head.weight)
    x = torch.randn(1, 50, 1)
    with torch.no_grad():
        assert torch.equal(loaded(x), enc(x))
    assert not list(tmp_path.glob(".*.tmp")), "no temporary file left behind"


def test_corrupted_truncated_and_mismatched_checkpoints_are_named(tmp_path):
    enc = TacMambaEncoder(EncoderConfig(d_model=8, n_layers=1))
    path = tmp_path / "enc.ckpt"
    save_checkpoint(path, enc)
    blob = bytearray(path.read_bytes())
    flipped = tmp_path / "flipped.ckpt"
    blob[-20] ^= 0xFF
    flipped.write_bytes(bytes(blob))
    with pytest.raises(CheckpointError, match="SHA-256"):
        load_checkpoint(flipped)
    truncated = tmp_path / "truncated.ckpt"
    truncated.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(CheckpointError, match="truncated"):
        load_checkpoint(truncated)
    junk = tmp_path / "junk.ckpt"
    junk.write_bytes(b"hello world, not a checkpoint")
    with pytest.raises(CheckpointError, match="magic"):
        load_checkpoint(junk)
    with pytest.raises(CheckpointError, match="d_model"):
        load_checkpoint(path, expected_config=EncoderConfig(d_model=16, n_layers=1))
    with pytest.raises(CheckpointError, match="cannot read"):
        load_checkpoint(tmp_path / "missing.ckpt")


def test_info_cli_prints_costs_and_names_bad_config(tmp_path):
    out = subprocess.run([sys.executable, "-m", "tacmamba", "info"], capture_output=True, text=True, check=True)
    assert "MACs per tick" in out.stdout and "slowest decay mode" in out.stdout
    bad = tmp_path / "bad.json"
    bad.write_text('{"d_model": -4}')
    res = subprocess.run([sys.executable, "-m", "tacmamba", "info", "--config", str(bad)],
                         capture_output=True, text=True)
    assert res.returncode == 2
    assert "d_model = -4" in res.stderr and "Traceback" not in res.stderr
