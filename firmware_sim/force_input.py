"""The force stream a firmware run consumes: a user's recording or a generated button episode.

The firmware's timer samples one force value per channel every 100 Hz tick. A recording is read and validated by
tactile_data (structure, dtypes, finiteness, timing); this module checks only what the firmware adds:

* the channel count must equal the image's: a 2-channel file on a 1-channel image is refused, never truncated;
* the stream is resampled to the 100 Hz tick if it was recorded at another rate, and its length in ticks must
  stay within :data:`MAX_TICKS`, checked from the timestamps BEFORE anything of that length is allocated.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import FirmwareSimError

TICK_RATE_HZ = 100.0
# 10^4 s of 100 Hz ticks (2.8 h). The loop keeps ~150 bytes per tick (timing arrays, outputs, wire bytes), so this
# is ~0.2 GB, and one emulated tick costs ~5 ms of host time (~1.4 h at the limit). Longer runs: split the input.
MAX_TICKS = 1_000_000
DEFAULT_GENERATED_TICKS = 5000


@dataclass(frozen=True)
class ForceStream:
    """force_N: (T, C) float64 newtons, one row per 100 Hz tick; description: where it came from (for reports)."""

    force_N: np.ndarray
    description: str

    @property
    def ticks(self) -> int:
        return int(self.force_N.shape[0])


def check_ticks(ticks: int | None, what: str = "--ticks") -> None:
    """Refuse a tick count outside [1, MAX_TICKS] (the documented run-length limit) with a named error."""
    if ticks is not None and not 1 <= int(ticks) <= MAX_TICKS:
        raise FirmwareSimError(f"{what}={ticks} is outside [1, {MAX_TICKS}] (100 Hz ticks; the limit bounds the "
                               "memory and emulation time of one run; split longer inputs)")


def generated_force(n_channels: int, ticks: int | None = None, seed: int = 0) -> ForceStream:
    """A generated button-pressing episode per channel: true contact force (before the ADC), (ticks, C) N."""
    from tactile_data import GeneratorConfig
    from tactile_data.task_generators import generate_episode

    n = int(ticks or DEFAULT_GENERATED_TICKS)
    check_ticks(n)
    rng = np.random.default_rng(seed)
    eps = [generate_episode(GeneratorConfig(task="button", length_ticks=max(n, 500)), rng) for _ in range(n_channels)]
    force = np.stack([e.true_force_N[:n] for e in eps], axis=1).astype(np.float64)
    return ForceStream(force, f"generated button episode (seed {seed}, true contact force before the ADC)")


def recording_force(path: str | Path, n_channels: int, ticks: int | None = None,
                    resample_to_tick: bool = True) -> ForceStream:
    """The recording at `path` as (T, n_channels) newtons at 100 Hz (first `ticks` ticks when given).

    Raises FirmwareSimError when the file's channel count differs from `n_channels` or its length in 100 Hz ticks
    exceeds MAX_TICKS (pass `ticks` to use the beginning of a longer recording), and, with `resample_to_tick`
    False, when it was not recorded at 100 Hz; tactile_data's own errors name malformed files.
    """
    from tactile_data.recordings import load_recording, resample

    check_ticks(ticks)
    rec = load_recording(path)
    if rec.n_channels != n_channels:
        raise FirmwareSimError(f"{path}: {rec.n_channels} force channel(s), the firmware image takes {n_channels}; "
                               "record or select exactly that many channels")
    if rec.n_samples == 0:
        raise FirmwareSimError(f"{path}: the recording holds no samples")
    t0 = float(rec.t_s[0])
    if ticks:
        # Only the span the run uses is resampled, so a long recording with --ticks costs what --ticks costs.
        keep = int(np.searchsorted(rec.t_s, t0 + ticks / TICK_RATE_HZ, side="right")) + 1
        rec = _head(rec, keep)
    span_ticks = int(np.floor((float(rec.t_s[-1]) - t0) * TICK_RATE_HZ + 1e-9)) + 1
    if span_ticks > MAX_TICKS:
        raise FirmwareSimError(f"{path}: spans {span_ticks} ticks at 100 Hz ({rec.t_s[-1] - t0:.6g} s), more than the "
                               f"limit of {MAX_TICKS}; pass --ticks N to run its beginning")
    if abs(rec.sample_rate_hz - TICK_RATE_HZ) > 1e-6 and not resample_to_tick:
        raise FirmwareSimError(f"{path}: recorded at {rec.sample_rate_hz:g} Hz; the board takes one sample per "
                               "100 Hz tick as recorded (resample it to 100 Hz first, e.g. with firmware_sim run's "
                               "input path or tactile_data.recordings.resample)")
    if abs(rec.sample_rate_hz - TICK_RATE_HZ) > 1e-6:
        rate = rec.sample_rate_hz
        rec = resample(rec, TICK_RATE_HZ)
        what = f"recording {path} ({rec.n_samples} ticks resampled from {rate:g} Hz)"
    else:
        what = f"recording {path} ({rec.n_samples} samples at 100 Hz)"
    force = np.asarray(rec.force_N[:, :n_channels], dtype=np.float64)
    if ticks:
        force = force[:ticks]
    return ForceStream(force, what)


def _head(rec, n: int):
    """The first `n` samples of a tactile_data Recording (all of it when shorter)."""
    if n >= rec.n_samples:
        return rec
    return dataclasses.replace(rec, t_s=rec.t_s[:n], force_N=rec.force_N[:n], valid=rec.valid[:n],
                               labels={k: v[:n] for k, v in rec.labels.items()})


def load_force(path: str | Path | None, n_channels: int, ticks: int | None = None, seed: int = 0) -> ForceStream:
    """The run's input: the recording at `path`, or a generated episode when `path` is None."""
    if path is None:
        return generated_force(n_channels, ticks, seed)
    return recording_force(path, n_channels, ticks)
