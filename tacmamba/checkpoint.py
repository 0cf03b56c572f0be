"""Encoder checkpoints: weights + config + format version in one self-checking file, written atomically.

Layout (little-endian):

    bytes 0-7    magic b"TACMCKPT"
    bytes 8-11   uint32 format version (FORMAT_VERSION)
    bytes 12-15  uint32 header length H
    bytes 16-    H bytes of UTF-8 JSON: {"config": {...}, "extra": {...}, "payload_bytes": n, "payload_sha256": hex}
    then         n bytes: torch.save({"encoder": state_dict, "modules": {name: state_dict}})

The SHA-256 of the payload catches truncation and bit rot before torch unpickles anything, and the
payload is loaded with weights_only=True, so a checkpoint cannot run code.
"""

from __future__ import annotations

import hashlib
import io
import json
import struct
from pathlib import Path

import torch

from tacbase.atomic_output import atomic_write_bytes
from tacbase.errors import ToolkitError

from .config import ConfigError, EncoderConfig
from .encoder import TacMambaEncoder

MAGIC = b"TACMCKPT"
FORMAT_VERSION = 1


class CheckpointError(ToolkitError, RuntimeError):
    """The file is not a readable TacMamba checkpoint of this version; the message names the file and why."""


def save_checkpoint(path, encoder: TacMambaEncoder, extra: dict | None = None,
                    modules: dict | None = None) -> None:
    """Save `encoder` (config + weights), a JSON-able `extra` dict and optional named modules or state_dicts."""
    module_states = {}
    for name, m in (modules or {}).items():
        module_states[name] = m.state_dict() if isinstance(m, torch.nn.Module) else m
    buf = io.BytesIO()
    torch.save({"encoder": encoder.state_dict(), "modules": module_states}, buf)
    payload = buf.getvalue()
    header = json.dumps({
        "config": encoder.config.to_dict(),
        "extra": extra or {},
        "payload_bytes": len(payload),
        "payload_sha256": hashlib.sha256(payload).hexdigest(),
    }, sort_keys=True).encode("utf-8")
    atomic_write_bytes(path, MAGIC + struct.pack("<II", FORMAT_VERSION, len(header)) + header + payload)


def read_checkpoint(path) -> tuple[EncoderConfig, dict, dict]:
    """Validate the file and return (config, extra, payload dict) without building a model."""
    path = Path(path)
    try:
        blob = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"cannot read checkpoint {path}: {exc.strerror}") from exc
    if len(blob) < 16 or blob[:8] != MAGIC:
        raise CheckpointError(f"{path}: not a TacMamba checkpoint (bad magic {blob[:8]!r})")
    version, hlen = struct.unpack("<II", blob[8:16])
    if version != FORMAT_VERSION:
        raise CheckpointError(f"{path}: checkpoint format version {version}, this toolkit reads {FORMAT_VERSION}")
    try:
        header = json.loads(blob[16:16 + hlen].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: corrupted checkpoint header ({exc})") from exc
    payload = blob[16 + hlen:]
    if len(payload) != header.get("payload_bytes"):
        raise CheckpointError(f"{path}: truncated or padded checkpoint: payload has {len(payload)} bytes, "
                              f"header says {header.get('payload_bytes')}")
    if hashlib.sha256(payload).hexdigest() != header.get("payload_sha256"):
        raise CheckpointError(f"{path}: corrupted checkpoint: payload SHA-256 does not match the header")
    try:
        config = EncoderConfig.from_dict(header["config"])
    except (ConfigError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{path}: checkpoint config is invalid: {exc}") from exc
    data = torch.load(io.BytesIO(payload), map_location="cpu", weights_only=True)
    return config, header.get("extra", {}), data


def load_checkpoint(path, expected_config: EncoderConfig | None = None) -> tuple[TacMambaEncoder, dict]:
    """Return (encoder in eval mode, extra). extra["state_dicts"] holds the saved named modules' state_dicts.

    expected_config: if given, a checkpoint with a different config is an error (names the differing fields).
    """
    config, extra, data = read_checkpoint(path)
    if expected_config is not None and expected_config != config:
        diff = {k: (v, getattr(config, k)) for k, v in expected_config.to_dict().items()
                if getattr(config, k) != v}
        raise CheckpointError(f"{path}: checkpoint config differs from the expected one in "
                              + ", ".join(f"{k} (expected {a!r}, file has {b!r})" for k, (a, b) in diff.items()))
    encoder = TacMambaEncoder(config)
    try:
        encoder.load_state_dict(data["encoder"], strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"{path}: weights do not match the checkpoint's config: {exc}") from exc
    encoder.eval()
    extra = dict(extra)
    extra["state_dicts"] = data.get("modules", {})
    return encoder, extra
