"""One episode as a tactile_data NPZ recording, written atomically, with the recorder's metadata beside it.

The file is what :func:`tactile_data.recordings.load_recording` reads -- ``t_s`` (T,) s from the episode's
start, ``force_N`` (T,) or (T, C), ``sample_rate_hz`` 100 -- plus keys that loader does not read:
``rate_in_hz`` (the sensor's rate), ``incomplete`` (bool: interrupted or cut by a vanished port) and
``metadata_json`` (uint8, UTF-8 JSON: port, format, start time, device id, units, tool version, counts; no
pickle). Invalid ticks (gaps) are left out of ``t_s``, so the loader sees them as timing gaps: refused by
default, masked with ``timing_policy="mask"`` -- never interpolated silently. Files are named
``episode_<6 digits>.npz``, numbered after the highest one already in the folder: an earlier episode or run
is never overwritten.
"""

from __future__ import annotations

import json
import re
from importlib import metadata as importlib_metadata
from pathlib import Path

import numpy as np

from tacbase.atomic_output import atomic_write_with

from .errors import RecorderError
from .resampling import RATE_OUT_HZ

EPISODE_NAME = re.compile(r"episode_(\d{6,})\.npz$")
METADATA_VERSION = 1


def tool_version() -> str:
    try:
        return importlib_metadata.version("tacmamba-toolkit")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def next_episode_index(out_dir: Path) -> int:
    """One past the highest ``episode_NNNNNN.npz`` index in `out_dir` (0 for a new folder)."""
    if out_dir.exists() and not out_dir.is_dir():
        raise RecorderError(f"--out {out_dir}: is a file, expected a folder for the recordings")
    if not out_dir.exists():
        return 0
    idx = [int(m.group(1)) for p in out_dir.iterdir() if (m := EPISODE_NAME.match(p.name))]
    return max(idx) + 1 if idx else 0


def write_episode(path: Path, force: np.ndarray, valid: np.ndarray, rate_in_hz: float, meta: dict) -> int:
    """Write force (T, C) [N or counts] / valid (T,) at 100 Hz to `path`; returns the ticks written (valid only)."""
    t = np.arange(force.shape[0]) / RATE_OUT_HZ
    keep = np.asarray(valid, bool)
    f = force[keep]
    arrays = {
        "t_s": t[keep],
        "force_N": f[:, 0] if f.shape[1] == 1 else f,
        "sample_rate_hz": np.float64(RATE_OUT_HZ),
        "rate_in_hz": np.float64(rate_in_hz),
        "incomplete": np.bool_(meta.get("incomplete", False)),
        "metadata_json": np.frombuffer(json.dumps({"metadata_version": METADATA_VERSION, **meta},
                                                  allow_nan=False).encode(), np.uint8),
    }
    atomic_write_with(path, lambda fh: np.savez(fh, **arrays))
    return int(keep.sum())


def read_metadata(path: str | Path) -> dict:
    """The metadata dict of a recorded episode (its ``metadata_json`` key), read without pickle."""
    with np.load(path, allow_pickle=False) as z:
        if "metadata_json" not in z:
            raise RecorderError(f"{path}: no metadata_json: not written by `tacmamba record`")
        return json.loads(z["metadata_json"].tobytes().decode())
