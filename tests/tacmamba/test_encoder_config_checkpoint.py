"""EncoderConfig validation and bounds; checkpoint round trip and the one validation layer of checkpoint files."""

import hashlib
import json
import struct

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tacmamba import ConfigError, EncoderConfig, TacMambaEncoder
from tacmamba.checkpoint import MAGIC, CheckpointError, load_checkpoint, save_checkpoint
from tacmamba.model_cost import step_cost
from tests.byte_corruption import corrupt


@pytest.mark.parametrize("field,value,needle", [
    ("d_model", 0, "d_model = 0"),
    ("n_layers", 2.5, "n_layers = 2.5"),
    ("n_layers", 10 ** 7, "n_layers = 10000000"),
    ("d_state", 100_000, "d_state = 100000"),
    ("revin", "batch", "revin = 'batch'"),
    ("dt_min", -1e-3, "dt_min = -0.001"),
    ("sample_rate_hz", float("nan"), "sample_rate_hz = nan"),
    ("dt_rank", -2, "dt_rank = -2"),
])
def test_config_errors_name_field_and_value(field, value, needle):
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(").replace(".", r"\.")):
        EncoderConfig(**{field: value})


def test_parameter_bound_is_checked_before_building():
    with pytest.raises(ConfigError, match="MAX_PARAMETERS"):
        EncoderConfig(d_model=4096, n_layers=64)
    for cfg in (EncoderConfig(), EncoderConfig(d_model=24, n_layers=3, d_state=8, n_channels=2)):
        assert cfg.parameter_estimate == step_cost(cfg).parameters
        assert cfg.parameter_estimate == sum(p.numel() for p in TacMambaEncoder(cfg).parameters())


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


@pytest.fixture(scope="module")
def saved(tmp_path_factory, tiny_encoder):
    path = tmp_path_factory.mktemp("ckpt") / "enc.ckpt"
    save_checkpoint(path, tiny_encoder, extra={"task": "button"}, modules={"readout": torch.nn.Linear(8, 3)})
    return path


def test_checkpoint_round_trip(saved, tiny_encoder):
    loaded, extra = load_checkpoint(saved)
    assert loaded.config == tiny_encoder.config and extra["task"] == "button"
    assert extra["state_dicts"]["readout"]["weight"].shape == (3, 8)
    x = torch.randn(1, 50, 1)
    with torch.no_grad():
        assert torch.equal(loaded(x), tiny_encoder(x))
    assert not list(saved.parent.glob(".*.tmp")), "no temporary file left behind"


def _forge(path, header, payload: bytes) -> None:
    h = json.dumps(header).encode()
    path.write_bytes(MAGIC + struct.pack("<II", 1, len(h)) + h + payload)


def _payload(obj) -> bytes:
    import io
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def test_corrupted_truncated_and_mismatched_checkpoints_are_named(saved, tmp_path):
    blob = bytearray(saved.read_bytes())
    cases = {
        "flipped": (bytes(blob[:-20]) + bytes([blob[-20] ^ 0xFF]) + bytes(blob[-19:]), "SHA-256"),
        "truncated": (bytes(blob[:-100]), "truncated"),
        "magic only": (MAGIC + b"\x01\x00", "truncated checkpoint: 10 bytes"),
        "header cut": (bytes(blob[:40]), "truncated checkpoint: header"),
        "junk": (b"hello world, not a checkpoint", "magic"),
        "empty": (b"", "magic"),
    }
    for name, (data, needle) in cases.items():
        p = tmp_path / f"{name}.ckpt"
        p.write_bytes(data)
        with pytest.raises(CheckpointError, match=needle):
            load_checkpoint(p)
    with pytest.raises(CheckpointError, match="d_model"):
        load_checkpoint(saved, expected_config=EncoderConfig(d_model=16, n_layers=1))
    with pytest.raises(CheckpointError, match="cannot read"):
        load_checkpoint(tmp_path / "missing.ckpt")


def test_structurally_wrong_checkpoints_are_named(tmp_path, tiny_encoder):
    sd = tiny_encoder.state_dict()
    good_payload = _payload({"encoder": sd, "modules": {}})

    def header(payload, **kw):
        return {"config": tiny_encoder.config.to_dict(), "extra": {}, "payload_bytes": len(payload),
                "payload_sha256": hashlib.sha256(payload).hexdigest(), **kw}

    p = tmp_path / "x.ckpt"
    _forge(p, [1, 2, 3], good_payload)
    with pytest.raises(CheckpointError, match="header is a JSON list"):
        load_checkpoint(p)
    h = header(good_payload)
    del h["payload_sha256"]
    _forge(p, h, good_payload)
    with pytest.raises(CheckpointError, match="lacks 'payload_sha256'"):
        load_checkpoint(p)
    _forge(p, header(good_payload, config={**tiny_encoder.config.to_dict(), "n_layers": 10 ** 7}), good_payload)
    with pytest.raises(CheckpointError, match="n_layers = 10000000"):
        load_checkpoint(p)
    _forge(p, header(good_payload, config={**tiny_encoder.config.to_dict(), "d_model": 16}), good_payload)
    with pytest.raises(CheckpointError, match="do not match"):
        load_checkpoint(p)
    nan = {k: (torch.full_like(v, float("nan")) if k.endswith("out_proj.weight") else v) for k, v in sd.items()}
    bad = _payload({"encoder": nan, "modules": {}})
    _forge(p, header(bad), bad)
    with pytest.raises(CheckpointError, match="NaN or inf"):
        load_checkpoint(p)
    bad = _payload({"weights": sd})
    _forge(p, header(bad), bad)
    with pytest.raises(CheckpointError, match="lacks the encoder"):
        load_checkpoint(p)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzzed_checkpoint_bytes_give_checkpoint_errors_only(saved, tmp_path, data):
    blob = bytearray(saved.read_bytes())
    blob = corrupt(data, blob)
    p = tmp_path / "fuzz.ckpt"
    p.write_bytes(bytes(blob))
    try:
        load_checkpoint(p)
    except CheckpointError:
        pass


def test_train_config_switch_warp_field():
    from tacmamba.train_config import TrainConfig
    assert TrainConfig().switch_warp_fraction == 0.0
    assert TrainConfig.from_dict({**TrainConfig().to_dict(), "switch_warp_fraction": 0.75}).switch_warp_fraction == 0.75
    with pytest.raises(ConfigError, match="switch_warp_fraction"):
        TrainConfig(switch_warp_fraction=2.0)
