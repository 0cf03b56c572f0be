"""The LeRobot v2.1 layout, which openpi's training pins (its LeRobot reads ``meta/*.jsonl`` and one parquet file
per episode), written and read back with pyarrow like the v3.0 export (``lerobot_export``).

Layout written (``codebase_version`` "v2.1")::

    <root>/meta/info.json                                    schema: fps, features, path templates, totals
    <root>/meta/tasks.jsonl                                  {"task_index", "task"} per line
    <root>/meta/episodes.jsonl                               {"episode_index", "tasks", "length"} per line
    <root>/meta/episodes_stats.jsonl                         {"episode_index", "stats": {feature: {min, max,
                                                             mean, std, count, q01, q10, q50, q90, q99}}} per
                                                             line (LeRobot v2.1 aggregates the dataset stats
                                                             from these)
    <root>/meta/stats.json                                   the same stats over the whole dataset, as in the
                                                             v3.0 export (v2.1's reader recomputes them from
                                                             episodes_stats.jsonl; v2.0 readers and tools that
                                                             look for the file read this one)
    <root>/data/chunk-{c:03d}/episode_{e:06d}.parquet        one episode's frames; chunk c = e // chunks_size

Frame columns, dtypes and the staged, manifest-guarded write are the v3.0 export's.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from tacbase.atomic_output import atomic_write_json, atomic_write_text, staged_output_dir
from vla_adapter.errors import LeRobotExportError
from vla_adapter.lerobot_export import (
    DEFAULT_FEATURES,
    EXPORT_COMMAND,
    Episode,
    ExportConfig,
    LoadedDataset,
    column_stats,
    default_columns,
    episode_features,
    feature_array,
    frame_table,
    pa,
    pq,
    read_info,
    read_parquet,
    task_index_of,
)

CODEBASE_VERSION_V21 = "v2.1"
DATA_PATH_V21 = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
# Per-episode stats carry the quantiles too: LeRobot v2.1's reader aggregates min/max/mean/std/count and lets the
# quantiles pass its shape checks unused, while LeRobot >= 0.4's v2.1 -> v3.0 converter averages them weighted by
# count, so a converted dataset has the q01/q99 its QUANTILES normaliser (pi0.5) needs.


def _jsonl(rows: list[dict]) -> str:
    return "".join(json.dumps(r, allow_nan=False) + "\n" for r in rows)


def export_lerobot_v21(root: str | os.PathLike, episodes: list[Episode], config: ExportConfig | None = None,
                       overwrite: bool = False, inputs: Iterable = ()) -> Path:
    """Write `episodes` as a LeRobot v2.1 dataset at `root` (same refusals as ``export_lerobot_v3``)."""
    cfg = config or ExportConfig()
    root = Path(root)
    feats = episode_features(episodes)
    task_index = task_index_of(episodes)
    with staged_output_dir(root, EXPORT_COMMAND, overwrite=overwrite, inputs=inputs,
                           manifest_extra={"format": f"LeRobot {CODEBASE_VERSION_V21}"}) as stage:
        ep_rows, stat_rows, all_columns, first = [], [], [], 0
        specs = {**feats, **DEFAULT_FEATURES}
        for ep_i, ep in enumerate(episodes):
            n = len(next(iter(ep.frames.values())))
            defaults = default_columns(n, ep_i, first, task_index[ep.task], cfg.fps)
            path = stage / DATA_PATH_V21.format(episode_chunk=ep_i // cfg.chunks_size, episode_index=ep_i)
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(frame_table(ep, defaults, feats), path)
            ep_rows.append({"episode_index": ep_i, "tasks": [ep.task], "length": n})
            columns = {**{k: np.asarray(ep.frames[k]) for k in feats}, **defaults}
            all_columns.append(columns)
            stat_rows.append({"episode_index": ep_i, "stats": {
                k: column_stats(a, specs[k]) for k, a in columns.items()}})
            first += n
        meta = stage / "meta"
        meta.mkdir(parents=True, exist_ok=True)
        atomic_write_text(meta / "tasks.jsonl", _jsonl([{"task_index": i, "task": t} for t, i in task_index.items()]))
        atomic_write_text(meta / "episodes.jsonl", _jsonl(ep_rows))
        atomic_write_text(meta / "episodes_stats.jsonl", _jsonl(stat_rows))
        atomic_write_json(meta / "stats.json", {
            k: column_stats(np.concatenate([c[k] for c in all_columns]), specs[k]) for k in specs})
        atomic_write_json(meta / "info.json", {
            "codebase_version": CODEBASE_VERSION_V21,
            "robot_type": cfg.robot_type,
            "total_episodes": len(episodes),
            "total_frames": first,
            "total_tasks": len(task_index),
            "total_videos": 0,
            "total_chunks": (len(episodes) - 1) // cfg.chunks_size + 1,
            "chunks_size": cfg.chunks_size,
            "fps": cfg.fps,
            "splits": {"train": f"0:{len(episodes)}"},
            "data_path": DATA_PATH_V21,
            "video_path": None,
            "features": {**feats, **DEFAULT_FEATURES},
        })
    return root


def _read_jsonl(path: Path) -> list[dict]:
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise LeRobotExportError(f"{path} not found") from None
    rows = []
    for i, line in enumerate(lines, 1):
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            raise LeRobotExportError(f"{path}, line {i}: not JSON ({exc})") from None
        if not isinstance(row, dict):
            raise LeRobotExportError(f"{path}, line {i}: expected a JSON object")
        rows.append(row)
    return rows


def read_lerobot_v21(root: str | os.PathLike) -> LoadedDataset:
    """Read a v2.1 dataset back with pyarrow and check it against its own metadata (named errors throughout)."""
    root = Path(root)
    info = read_info(root, CODEBASE_VERSION_V21)
    feats = info["features"]
    episodes = _read_jsonl(root / "meta" / "episodes.jsonl")
    if len(episodes) != info["total_episodes"]:
        raise LeRobotExportError(f"{root}: {len(episodes)} lines in meta/episodes.jsonl, info.json says "
                                 f"{info['total_episodes']}")
    tables = []
    for ep in episodes:
        idx = ep.get("episode_index")
        if not isinstance(idx, int):
            raise LeRobotExportError(f"{root}/meta/episodes.jsonl: episode_index {idx!r}, expected an integer")
        path = root / DATA_PATH_V21.format(episode_chunk=idx // info.get("chunks_size", 1000), episode_index=idx)
        t = read_parquet(path)
        if len(t) != ep.get("length"):
            raise LeRobotExportError(f"{path}: {len(t)} rows, meta/episodes.jsonl says {ep.get('length')}")
        tables.append(t)
    try:
        table = pa.concat_tables(tables)
    except pa.ArrowInvalid as exc:
        raise LeRobotExportError(f"{root}/data: the episode files have different schemas ({exc})") from None
    missing = set(feats) - set(table.column_names)
    if missing:
        raise LeRobotExportError(f"{root}/data: the episode files lack feature columns {sorted(missing)}")
    frames = {k: feature_array(table, k, spec) for k, spec in feats.items()}
    if len(table) != info["total_frames"] or not np.array_equal(frames["index"], np.arange(len(table))):
        raise LeRobotExportError(f"{root}: {len(table)} rows / index column inconsistent with total_frames "
                                 f"{info['total_frames']}")
    tasks = sorted(_read_jsonl(root / "meta" / "tasks.jsonl"), key=lambda r: r.get("task_index", 0))
    return LoadedDataset(info, frames, episodes, [t.get("task") for t in tasks])
