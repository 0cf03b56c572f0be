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
import pickle
import struct
import zipfile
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


MAX_CHECKPOINT_BYTES = 1 << 30     # 1 GiB: a 50 M-parameter model (EncoderConfig's limit) in float32 is 200 MB
MAX_HEADER_BYTES = 16 << 20        # the JSON header: config + extra (a training log of 10^5 steps is ~4 MB)
HEADER_KEYS = {"config": dict, "extra": dict, "payload_bytes": int, "payload_sha256": str}


def _read_header(path: Path, blob: bytes) -> dict:
    """The JSON header of a checkpoint file's bytes, structure checked (magic, version, length, keys, types)."""
    if blob[:8] != MAGIC[:len(blob[:8])] or not blob:
        raise CheckpointError(f"{path}: not a TacMamba checkpoint (bad magic {blob[:8]!r}, expected {MAGIC!r})")
    if len(blob) < 16:
        raise CheckpointError(f"{path}: truncated checkpoint: {len(blob)} bytes, the fixed header alone is 16")
    version, hlen = struct.unpack("<II", blob[8:16])
    if version != FORMAT_VERSION:
        raise CheckpointError(f"{path}: checkpoint format version {version}, this toolkit reads {FORMAT_VERSION}")
    if hlen > MAX_HEADER_BYTES:
        raise CheckpointError(f"{path}: header length {hlen} bytes: expected at most {MAX_HEADER_BYTES} "
                              "(corrupted file)")
    if 16 + hlen > len(blob):
        raise CheckpointError(f"{path}: truncated checkpoint: header of {hlen} bytes claimed, "
                              f"{len(blob) - 16} present")
    try:
        header = json.loads(blob[16:16 + hlen].decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise CheckpointError(f"{path}: corrupted checkpoint header ({' '.join(str(exc).split())[:200]})") from None
    if not isinstance(header, dict):
        raise CheckpointError(f"{path}: checkpoint header is a JSON {type(header).__name__}: expected an object "
                              f"with keys {sorted(HEADER_KEYS)}")
    for key, typ in HEADER_KEYS.items():
        if key not in header:
            raise CheckpointError(f"{path}: checkpoint header lacks {key!r} (has {sorted(header)[:10]})")
        if not isinstance(header[key], typ) or isinstance(header[key], bool):
            raise CheckpointError(f"{path}: checkpoint header {key!r} is a {type(header[key]).__name__}: "
                                  f"expected a {typ.__name__}")
    return header


def _read_payload(path: Path, payload: bytes) -> dict:
    """The payload's state dicts; a structure other than save_checkpoint's is a CheckpointError."""
    try:
        data = torch.load(io.BytesIO(payload), map_location="cpu", weights_only=True)
    except (RuntimeError, ValueError, EOFError, OSError, KeyError, TypeError, AttributeError, IndexError,
            pickle.UnpicklingError, UnicodeDecodeError, zipfile.BadZipFile) as exc:
        # the checksum matched, so the writer itself produced bytes torch cannot read back
        raise CheckpointError(f"{path}: payload is not a readable weights archive "
                              f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None
    if not isinstance(data, dict) or not isinstance(data.get("encoder"), dict):
        raise CheckpointError(f"{path}: payload lacks the encoder's state dict (key 'encoder')")
    if not isinstance(data.get("modules", {}), dict):
        raise CheckpointError(f"{path}: payload 'modules' is not a mapping of state dicts")
    for name, t in data["encoder"].items():
        if not isinstance(t, torch.Tensor):
            raise CheckpointError(f"{path}: encoder weight {name!r} is a {type(t).__name__}, not a tensor")
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            raise CheckpointError(f"{path}: encoder weight {name!r} holds NaN or inf: expected finite weights")
    for mod, sd in data.get("modules", {}).items():
        for name, t in (sd.items() if isinstance(sd, dict) else ()):
            if isinstance(t, torch.Tensor) and t.is_floating_point() and not bool(torch.isfinite(t).all()):
                raise CheckpointError(f"{path}: {mod} weight {name!r} holds NaN or inf: expected finite weights")
    return data


def read_checkpoint(path) -> tuple[EncoderConfig, dict, dict]:
    """Validate the file and return (config, extra, payload dict) without building a model.

    Every way a file can be wrong -- unreadable, too large, bad magic, truncated, corrupted, a header of the
    wrong structure, an invalid or oversized config, non-finite weights -- is a :class:`CheckpointError`.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_CHECKPOINT_BYTES:
            raise CheckpointError(f"{path}: {size} bytes, more than the limit of {MAX_CHECKPOINT_BYTES} bytes "
                                  "(MAX_CHECKPOINT_BYTES)")
        blob = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"cannot read checkpoint {path}: {exc.strerror or exc}") from None
    header = _read_header(path, blob)
    hlen = struct.unpack("<I", blob[12:16])[0]
    payload = blob[16 + hlen:]
    if len(payload) != header["payload_bytes"]:
        raise CheckpointError(f"{path}: truncated or padded checkpoint: payload has {len(payload)} bytes, "
                              f"header says {header['payload_bytes']}")
    if hashlib.sha256(payload).hexdigest() != header["payload_sha256"]:
        raise CheckpointError(f"{path}: corrupted checkpoint: payload SHA-256 does not match the header")
    try:
        config = EncoderConfig.from_dict(header["config"])
    except (ConfigError, TypeError) as exc:
        raise CheckpointError(f"{path}: checkpoint config is invalid: {exc}") from None
    return config, header["extra"], _read_payload(path, payload)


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
        # load_state_dict reports missing keys and shape mismatches as RuntimeError: from a file, bad input
        raise CheckpointError(f"{path}: weights do not match the checkpoint's config: "
                              f"{' '.join(str(exc).split())[:400]}") from None
    encoder.eval()
    extra = dict(extra)
    extra["state_dicts"] = data.get("modules", {})
    return encoder, extra
