"""Add the tactile state of a user's recordings to an existing LeRobot v3.0 dataset, as new per-frame features.

``python -m vla_adapter lerobot-augment --dataset DS --recordings DIR --checkpoint CK --out DS2`` writes a copy of
DS with two features added to every frame:

* ``observation.tactile_state`` (D,) float32: the ``tacmamba embed`` output h of the episode's recording at tick
  ``floor((t + offset_s) * 100 + 1e-6)``, t the frame's timestamp [s]: the latest encoder state at or before the
  frame, causal, never from the future (the encoder runs over the whole recording, as ``embed`` does);
* ``observation.force`` (C,) float32 [N]: the recorded force at that same tick.

Matching: the recording of episode e is ``DIR/episode_<e as 6 digits>.npz`` (or ``.csv``; tactile_data's
recording format, validated by ``tactile_data.load_recording``), with clock offset 0: tick 0 of the recording is at
the episode's timestamp 0. An index file (``--index FILE``, JSON list of objects or CSV with the header
``episode_index,recording,offset_s``) names another file and/or an offset per episode; ``offset_s`` is the
recording's time [s] at the episode's timestamp 0 (positive: the recording started first). Estimating the offset
from a contact event seen in both streams is not implemented: the offset is 0 or what the index file says.

Refused by name (exit 3): an episode without a recording, a recording not at 100 Hz or with another channel count
than the encoder's, a recording shorter than its episode (a frame's tick past its last sample) or one whose offset
puts a frame before its first sample, and a feature of these names already in DS (unless ``--replace``).

Everything else is unchanged: the data files are rewritten with the new columns appended (every other column's
values as they were), meta/info.json gains the two features, meta/stats.json and the per-episode stats in
meta/episodes gain their statistics (min/max/mean/std/count and the quantiles q01/q10/q50/q90/q99), and every other
file (tasks, videos, ...) is copied byte for byte. The output is staged and moved into place whole
(``tacbase.atomic_output.staged_output_dir``); it may not be, or lie inside, the input dataset.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tacbase.atomic_output import (
    MANIFEST_NAME,
    atomic_write_json,
    check_output_dir,
    check_writable_dir,
    refuse_output_onto_inputs,
    staged_output_dir,
)
from vla_adapter.errors import LeRobotExportError
from vla_adapter.lerobot_export import (
    CODEBASE_VERSION,
    DEFAULT_FEATURES,
    feature_column,
    feature_spec,
    feature_stats,
    pa,
    pq,
    read_info,
    read_parquet,
)

AUGMENT_COMMAND = "vla_adapter lerobot-augment"
TACTILE_FEATURE = "observation.tactile_state"
FORCE_FEATURE = "observation.force"
TICK_HZ = 100.0
TICK_EPS = 1e-6            # the contract's tolerance: tick = floor(t * 100 + 1e-6)
MAX_FRAMES = 20_000_000    # frames a dataset may have here: the new features are held in memory (N x (D + C))
MAX_OFFSET_S = 86_400.0    # a clock offset beyond a day is a typo, not a clock
MAX_INDEX_BYTES = 16 << 20


class AugmentError(LeRobotExportError):
    """A dataset, recording or index file that does not fit the augmentation; the message names it."""


@dataclass(frozen=True)
class EpisodeRecording:
    """Which recording file holds episode `episode_index`, and its clock offset [s] (see the module doc)."""

    episode_index: int
    path: Path
    offset_s: float


def frame_ticks(timestamps_s: np.ndarray, offset_s: float = 0.0) -> np.ndarray:
    """(N,) int64 tick of each frame: floor((t + offset_s) * 100 + 1e-6).

    A float32 timestamp is read as the decimal it was written from (its shortest round-trip form): float32(0.7)
    is 0.69999999, which would otherwise land on tick 69 instead of 70."""
    t = np.asarray(timestamps_s)
    if t.dtype == np.float32:
        t = t.astype(str).astype(np.float64)   # numpy prints a float32 as its shortest round-trip decimal
    return np.floor((np.asarray(t, np.float64) + offset_s) * TICK_HZ + TICK_EPS).astype(np.int64)


# -- the index file --------------------------------------------------------------------------------
def _index_rows(path: Path) -> list[dict]:
    try:
        size = path.stat().st_size
        if size > MAX_INDEX_BYTES:
            raise AugmentError(f"--index {path}: {size} bytes, more than the limit of {MAX_INDEX_BYTES}")
        text = path.read_text()
    except FileNotFoundError:
        raise AugmentError(f"--index {path}: not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise AugmentError(f"--index {path}: cannot read it as text ({exc})") from None
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise AugmentError(f"--index {path}: not JSON ({exc})") from None
        if isinstance(data, dict):
            data = data.get("episodes")
        if not isinstance(data, list) or not all(isinstance(r, dict) for r in data):
            raise AugmentError(f"--index {path}: expected a JSON list of objects (episode_index, recording, "
                               "offset_s) or {\"episodes\": [...]}")
        return [{**r, "_where": f"entry {i}"} for i, r in enumerate(data)]
    reader = csv.DictReader(text.splitlines())
    if not reader.fieldnames or "episode_index" not in reader.fieldnames:
        raise AugmentError(f"--index {path}: expected a CSV header with episode_index[,recording][,offset_s], got "
                           f"{reader.fieldnames}")
    return [{**r, "_where": f"line {i + 2}"} for i, r in enumerate(reader)]


def read_index(path: Path, recordings_dir: Path, episodes: set[int]) -> dict[int, EpisodeRecording]:
    """The index file's entries by episode_index (recording paths relative to `recordings_dir`), checked."""
    out: dict[int, EpisodeRecording] = {}
    for row in _index_rows(path):
        where = f"--index {path}, {row['_where']}"
        try:
            e = int(str(row.get("episode_index")).strip())
        except ValueError:
            raise AugmentError(f"{where}: episode_index {row.get('episode_index')!r} is not an integer") from None
        if e not in episodes:
            raise AugmentError(f"{where}: episode_index {e} is not an episode of the dataset")
        if e in out:
            raise AugmentError(f"{where}: episode_index {e} is listed twice")
        rec = str(row.get("recording") or "").strip()
        raw_offset = row.get("offset_s")
        try:
            offset = 0.0 if raw_offset in (None, "") else float(raw_offset)
        except (TypeError, ValueError):
            raise AugmentError(f"{where}: offset_s {raw_offset!r} is not a number") from None
        if not math.isfinite(offset) or abs(offset) > MAX_OFFSET_S:
            raise AugmentError(f"{where}: offset_s {offset!r} must be finite and within +-{MAX_OFFSET_S:g} s")
        p = recordings_dir / rec if rec else default_recording(recordings_dir, e)
        if p is None or not p.is_file():
            raise AugmentError(f"{where}: recording {p or episode_stem(e)} not found in {recordings_dir}")
        out[e] = EpisodeRecording(e, p, offset)
    return out


def episode_stem(e: int) -> str:
    return f"episode_{e:06d}"


def default_recording(recordings_dir: Path, e: int) -> Path | None:
    """DIR/episode_<6 digits>.npz or .csv; both present is ambiguous."""
    found = [p for p in (recordings_dir / f"{episode_stem(e)}.npz", recordings_dir / f"{episode_stem(e)}.csv")
             if p.is_file()]
    if len(found) > 1:
        raise AugmentError(f"{recordings_dir}: both {found[0].name} and {found[1].name} exist for episode {e}; "
                           "remove one or name it in --index")
    return found[0] if found else None


def match_recordings(recordings_dir: Path, episodes: list[int], index: Path | None) -> dict[int, EpisodeRecording]:
    """The recording of every episode: the index file's entry, else the file named after the episode."""
    if not recordings_dir.is_dir():
        raise AugmentError(f"--recordings {recordings_dir}: not a directory")
    chosen = read_index(index, recordings_dir, set(episodes)) if index is not None else {}
    for e in episodes:
        if e not in chosen:
            p = default_recording(recordings_dir, e)
            if p is None:
                raise AugmentError(f"episode {e}: no recording {episode_stem(e)}.npz or .csv in {recordings_dir} "
                                   "(or name one in --index)")
            chosen[e] = EpisodeRecording(e, p, 0.0)
    return chosen


# -- the per-frame features ------------------------------------------------------------------------
def episode_features(encoder, match: EpisodeRecording, timestamps_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(h (n, D) float32, force (n, C) float32) of an episode's n frames from its recording (see the module doc)."""
    from tacmamba.recording_inference import run_on_recording
    from tactile_data import load_recording

    rec = load_recording(match.path)
    cfg = encoder.config
    if abs(rec.sample_rate_hz - TICK_HZ) > 1e-6 * TICK_HZ:
        raise AugmentError(f"{match.path}: recorded at {rec.sample_rate_hz:.6g} Hz, expected {TICK_HZ:g} Hz (the "
                           "encoder's tick; resample it first, e.g. record with --rate-in)")
    if rec.n_channels != cfg.n_channels:
        raise AugmentError(f"{match.path}: {rec.n_channels} force channel(s), the encoder of --checkpoint takes "
                           f"{cfg.n_channels}")
    ticks = frame_ticks(timestamps_s, match.offset_s)
    if ticks.size and ticks.min() < 0:
        k = int(np.argmin(ticks))
        raise AugmentError(f"{match.path}: episode {match.episode_index} frame {k} at t={float(timestamps_s[k]):.6g} "
                           f"s with offset_s {match.offset_s:g} falls before the recording's first sample")
    if ticks.size and ticks.max() >= rec.n_samples:
        k = int(np.argmax(ticks))
        raise AugmentError(f"{match.path}: {rec.n_samples} samples ({rec.n_samples / TICK_HZ:g} s) is shorter than "
                           f"episode {match.episode_index}: its frame {k} at t={float(timestamps_s[k]):.6g} s "
                           f"(offset_s {match.offset_s:g}) needs tick {int(ticks[k])}")
    out = run_on_recording(encoder, rec.force_N, None, every=1)
    return out.h[ticks], rec.force_N[ticks].astype(np.float32)


# -- the dataset -----------------------------------------------------------------------------------
def _frame_columns(root: Path, files: list[Path]) -> dict[str, np.ndarray]:
    cols = {"index": [], "episode_index": [], "timestamp": []}
    for f in files:
        try:
            t = pq.read_table(f, columns=list(cols))
        except FileNotFoundError:
            raise AugmentError(f"{f} not found") from None
        except (pa.ArrowException, KeyError) as exc:
            raise AugmentError(f"{f}: cannot read the index/episode_index/timestamp columns ({exc})") from None
        for k in cols:
            cols[k].append(t.column(k).to_numpy())
    return {k: np.concatenate(v) for k, v in cols.items()}


def _with_column(table: pa.Table, name: str, column) -> pa.Table:
    i = table.schema.get_field_index(name)
    return table.set_column(i, name, column) if i >= 0 else table.append_column(name, column)


def augment_dataset(dataset: str | Path, recordings: str | Path, checkpoint: str | Path, out: str | Path,
                    index: str | Path | None = None, replace: bool = False, overwrite: bool = False,
                    say=lambda *a: None) -> dict:
    """Write DS + the tactile features at `out` (see the module doc); returns a summary dict."""
    from vla_adapter.frozen_encoder import load_frozen_encoder

    root, rec_dir, out = Path(dataset), Path(recordings), Path(out)
    index = Path(index) if index is not None else None
    for src in (root, rec_dir):
        if out.resolve() == src.resolve() or out.resolve().is_relative_to(src.resolve()):
            raise AugmentError(f"--out {out} is, or lies inside, the input {src}; choose a path outside it")
    inputs = [root, rec_dir, checkpoint, *([index] if index is not None else [])]
    # every refusal the final move would make, made before any embedding
    refuse_output_onto_inputs([out], inputs)
    check_output_dir(out, AUGMENT_COMMAND, overwrite=overwrite)
    check_writable_dir(out)
    info = read_info(root, CODEBASE_VERSION)
    feats = info["features"]
    if info["total_frames"] > MAX_FRAMES:
        raise AugmentError(f"{root}: {info['total_frames']} frames, more than the limit of {MAX_FRAMES}")
    clash = [k for k in (TACTILE_FEATURE, FORCE_FEATURE) if k in feats]
    if clash and not replace:
        raise AugmentError(f"{root}/meta/info.json already has the feature(s) {clash}; pass --replace to replace "
                           "them with the recordings' values")
    data_files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    ep_files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not data_files or not ep_files:
        raise AugmentError(f"{root}: no data/chunk-*/file-*.parquet or meta/episodes/chunk-*/file-*.parquet")
    frames = _frame_columns(root, data_files)
    n = frames["index"].size
    if n != info["total_frames"] or not np.array_equal(frames["index"], np.arange(n)):
        raise AugmentError(f"{root}: {n} rows / index column inconsistent with total_frames {info['total_frames']}")
    ep_tables = [read_parquet(f) for f in ep_files]
    ep_rows = [r for t in ep_tables for r in t.select(["episode_index", "dataset_from_index",
                                                        "dataset_to_index"]).to_pylist()]
    episodes = [int(r["episode_index"]) for r in ep_rows]
    matches = match_recordings(rec_dir, episodes, index)

    encoder, enc_desc = load_frozen_encoder(str(checkpoint))
    h_all = np.zeros((n, encoder.feature_dim), np.float32)
    f_all = np.zeros((n, encoder.config.n_channels), np.float32)
    for r in ep_rows:
        e, lo, hi = int(r["episode_index"]), int(r["dataset_from_index"]), int(r["dataset_to_index"])
        if not (0 <= lo <= hi <= n) or not np.all(frames["episode_index"][lo:hi] == e):
            raise AugmentError(f"{root}: episode {e}: row range {lo}:{hi} does not match its frames")
        h_all[lo:hi], f_all[lo:hi] = episode_features(encoder, matches[e], frames["timestamp"][lo:hi])
        say(f"episode {e}: {hi - lo} frames from {matches[e].path.name} (offset {matches[e].offset_s:g} s)")
    force_names = ["force_N"] if f_all.shape[1] == 1 else [f"force_N_{c + 1}" for c in range(f_all.shape[1])]
    new = {TACTILE_FEATURE: h_all, FORCE_FEATURE: f_all[:, 0] if f_all.shape[1] == 1 else f_all}
    specs = {TACTILE_FEATURE: feature_spec(h_all, TACTILE_FEATURE, None),
             FORCE_FEATURE: feature_spec(new[FORCE_FEATURE], FORCE_FEATURE, force_names)}

    rewritten = {*data_files, *ep_files, root / "meta" / "info.json", root / "meta" / "stats.json"}
    with staged_output_dir(out, AUGMENT_COMMAND, overwrite=overwrite, inputs=inputs,
                           manifest_extra={"format": f"LeRobot {CODEBASE_VERSION}", "dataset": str(root),
                                           "recordings": str(rec_dir), "checkpoint": str(checkpoint)}) as stage:
        copied = 0
        for src in sorted(root.rglob("*")):
            if src.is_file() and src not in rewritten and src.relative_to(root) != Path(MANIFEST_NAME):
                dst = stage / src.relative_to(root)
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(src, dst)
                copied += 1
        for f in data_files:
            table = read_parquet(f)
            rows = table.column("index").to_numpy()
            for k, arr in new.items():
                table = _with_column(table, k, feature_column(arr[rows], specs[k]))
            dst = stage / f.relative_to(root)
            dst.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(table, dst)
        for f, table in zip(ep_files, ep_tables):
            ranges = list(zip(table.column("dataset_from_index").to_pylist(),
                              table.column("dataset_to_index").to_pylist()))
            for k, arr in new.items():
                per_ep = [feature_stats(arr[lo:hi]) for lo, hi in ranges]
                for stat in per_ep[0] if per_ep else ():
                    table = _with_column(table, f"stats/{k}/{stat}", pa.array([s[stat] for s in per_ep]))
            dst = stage / f.relative_to(root)
            dst.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(table, dst)
        user = {k: v for k, v in feats.items() if k not in DEFAULT_FEATURES and k not in new}
        defaults = {k: v for k, v in feats.items() if k in DEFAULT_FEATURES}
        atomic_write_json(stage / "meta" / "info.json", {**info, "features": {**user, **specs, **defaults}})
        stats_path = root / "meta" / "stats.json"
        try:
            stats = json.loads(stats_path.read_text()) if stats_path.is_file() else {}
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise AugmentError(f"{stats_path}: not JSON ({exc})") from None
        stats.update({k: feature_stats(arr) for k, arr in new.items()})
        atomic_write_json(stage / "meta" / "stats.json", stats)
    return {"root": str(out), "episodes": len(episodes), "frames": n, "copied_files": copied,
            "rewritten_files": len(rewritten), "state_dim": int(h_all.shape[1]), "encoder": enc_desc,
            "features": {k: specs[k] for k in new}}
