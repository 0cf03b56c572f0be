"""Export episodes with the tactile state as a feature in the LeRobot dataset v3.0 layout, and read
them back with pyarrow, without the ``lerobot`` package (it needs Python >= 3.12 and heavy pins).

Layout written (``codebase_version`` "v3.0")::

    <root>/meta/info.json                              schema: fps, features, path templates, totals
    <root>/meta/stats.json                             per-feature min/max/mean/std/count over all frames
    <root>/meta/tasks.parquet                          task string (pandas index) -> task_index
    <root>/meta/episodes/chunk-000/file-000.parquet    one row per episode: length, tasks, row range,
                                                       data file it lives in, per-episode stats/<f>/<s>
    <root>/data/chunk-{c:03d}/file-{f:03d}.parquet     frames of many episodes per file

Frame columns: each user feature (e.g. ``observation.state``, ``action``, ``observation.tactile_state``)
plus LeRobot's default ``timestamp`` (float32, s), ``frame_index``, ``episode_index``, ``index``,
``task_index`` (int64). A feature of shape [1] is a scalar column (LeRobot stores it as a plain
``Value``); shape [n] is a fixed-size list column of n elements. A new data file is started when the
current one would exceed ``data_files_size_in_mb``, and a new chunk every ``chunks_size`` files.
Writing goes to a temporary sibling directory renamed into place, so a crash leaves no half dataset.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from tacbase.errors import ToolkitError

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DEFAULT_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
_ARROW = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64(), "bool": pa.bool_()}
_NUMPY = {"float32": np.float32, "float64": np.float64, "int64": np.int64, "bool": np.bool_}


class LeRobotExportError(ToolkitError, ValueError):
    """Inconsistent episodes or a dataset on disk that does not match its info.json."""


@dataclass(frozen=True)
class ExportConfig:
    """fps: frame rate of the rows [Hz]. robot_type: free text stored in info.json.
    chunks_size: files per chunk directory. data_files_size_in_mb: roll-over size of a data file."""

    fps: int = 100
    robot_type: str = "agilex_piper"
    chunks_size: int = 1000
    data_files_size_in_mb: float = 100.0

    def __post_init__(self) -> None:
        if not (isinstance(self.fps, int) and 1 <= self.fps <= 10_000):
            raise ValueError(f"fps must be an integer in 1..10000 Hz, got {self.fps!r}")
        if self.chunks_size < 1:
            raise ValueError(f"chunks_size must be >= 1, got {self.chunks_size}")
        if not self.data_files_size_in_mb > 0:
            raise ValueError(f"data_files_size_in_mb must be > 0, got {self.data_files_size_in_mb}")


@dataclass
class Episode:
    """One episode: ``frames`` maps feature name -> array (T, *shape); ``names`` optionally gives
    per-dimension names for a feature (stored in info.json)."""

    task: str
    frames: dict[str, np.ndarray]
    names: dict[str, list[str]] = field(default_factory=dict)


def _dtype_name(arr: np.ndarray, key: str) -> str:
    if arr.dtype == np.bool_:
        return "bool"
    if np.issubdtype(arr.dtype, np.integer):
        return "int64"
    if arr.dtype == np.float64:
        return "float64"
    if np.issubdtype(arr.dtype, np.floating):
        return "float32"
    raise LeRobotExportError(f"feature {key!r}: unsupported dtype {arr.dtype}")


def _features_of(episodes: list[Episode]) -> dict[str, dict]:
    if not episodes:
        raise LeRobotExportError("no episodes to export")
    first = episodes[0]
    feats: dict[str, dict] = {}
    for key, arr in first.frames.items():
        if key in DEFAULT_FEATURES:
            raise LeRobotExportError(f"feature {key!r} is reserved (written by the exporter)")
        arr = np.asarray(arr)
        if arr.ndim not in (1, 2):
            raise LeRobotExportError(f"feature {key!r}: frames must be (T,) or (T, n), got {arr.shape}")
        shape = [1] if arr.ndim == 1 else [int(arr.shape[1])]
        names = first.names.get(key)
        if names is not None and len(names) != shape[0]:
            raise LeRobotExportError(f"feature {key!r}: {len(names)} names for shape {shape}")
        feats[key] = {"dtype": _dtype_name(arr, key), "shape": shape, "names": names}
    for i, ep in enumerate(episodes):
        if set(ep.frames) != set(feats):
            raise LeRobotExportError(f"episode {i}: features {sorted(ep.frames)} differ from {sorted(feats)}")
        lengths = {k: len(v) for k, v in ep.frames.items()}
        if len(set(lengths.values())) != 1 or 0 in lengths.values():
            raise LeRobotExportError(f"episode {i}: feature lengths differ or are empty: {lengths}")
        for k, v in ep.frames.items():
            v = np.asarray(v)
            shape = [1] if v.ndim == 1 else list(v.shape[1:])
            if shape != feats[k]["shape"] or _dtype_name(v, k) != feats[k]["dtype"]:
                raise LeRobotExportError(f"episode {i}, feature {k!r}: shape {v.shape} / dtype {v.dtype} "
                                         f"does not match {feats[k]}")
            if v.dtype.kind == "f" and not np.isfinite(v).all():
                raise LeRobotExportError(f"episode {i}, feature {k!r}: NaN or inf in frames")
    return feats


def _column(arr: np.ndarray, spec: dict) -> pa.Array:
    typ = _ARROW[spec["dtype"]]
    flat = pa.array(np.asarray(arr).reshape(-1).astype(_NUMPY[spec["dtype"]]), type=typ)
    if spec["shape"] == [1]:
        return flat
    n = spec["shape"][0]
    return pa.FixedSizeListArray.from_arrays(flat, n)


def _stats(arr: np.ndarray) -> dict[str, list]:
    a = np.asarray(arr, np.float64).reshape(len(arr), -1)
    return {"min": a.min(0).tolist(), "max": a.max(0).tolist(), "mean": a.mean(0).tolist(),
            "std": a.std(0).tolist(), "count": [int(len(a))]}


def _tasks_table(tasks: list[str]) -> pa.Table:
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), "task": pa.array(tasks)})
    # LeRobot reads tasks.parquet with pandas and uses the task string as the DataFrame index; this
    # is the metadata pandas itself writes for such a frame (we do not depend on pandas).
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
             "metadata": None},
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object",
             "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def export_lerobot_v3(root: str | os.PathLike, episodes: list[Episode], config: ExportConfig | None = None,
                      overwrite: bool = False) -> Path:
    """Write ``episodes`` as a LeRobot v3.0 dataset at ``root``; returns ``root``."""
    cfg = config or ExportConfig()
    root = Path(root)
    if root.exists() and not overwrite:
        raise LeRobotExportError(f"{root} exists; replace it explicitly (overwrite=True, CLI --overwrite)")
    feats = _features_of(episodes)
    all_feats = {**feats, **DEFAULT_FEATURES}
    tasks = list(dict.fromkeys(ep.task for ep in episodes))
    task_index = {t: i for i, t in enumerate(tasks)}
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{root.name}.", dir=root.parent))
    try:
        limit = cfg.data_files_size_in_mb * 1e6
        chunk, file_i, pending, pending_bytes = 0, 0, [], 0
        ep_rows, global_index = [], 0

        def flush() -> None:
            nonlocal chunk, file_i, pending, pending_bytes
            if not pending:
                return
            path = tmp / DATA_PATH.format(chunk_index=chunk, file_index=file_i)
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(pa.concat_tables(pending), path)
            pending, pending_bytes = [], 0
            file_i += 1
            if file_i >= cfg.chunks_size:
                chunk, file_i = chunk + 1, 0

        for ep_i, ep in enumerate(episodes):
            n = len(next(iter(ep.frames.values())))
            cols = {k: _column(ep.frames[k], feats[k]) for k in feats}
            cols["timestamp"] = pa.array(np.arange(n, dtype=np.float32) / np.float32(cfg.fps), pa.float32())
            cols["frame_index"] = pa.array(np.arange(n), pa.int64())
            cols["episode_index"] = pa.array(np.full(n, ep_i), pa.int64())
            cols["index"] = pa.array(np.arange(global_index, global_index + n), pa.int64())
            cols["task_index"] = pa.array(np.full(n, task_index[ep.task]), pa.int64())
            table = pa.table(cols)
            if pending and pending_bytes + table.nbytes > limit:
                flush()
            row = {"episode_index": ep_i, "tasks": [ep.task], "length": n,
                   "data/chunk_index": chunk, "data/file_index": file_i,
                   "dataset_from_index": global_index, "dataset_to_index": global_index + n,
                   "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
            for k in feats:
                for s, v in _stats(ep.frames[k]).items():
                    row[f"stats/{k}/{s}"] = v
            ep_rows.append(row)
            pending.append(table)
            pending_bytes += table.nbytes
            global_index += n
        flush()

        ep_path = tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
        ep_path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(ep_rows), ep_path)
        (tmp / "meta").mkdir(exist_ok=True)
        pq.write_table(_tasks_table(tasks), tmp / "meta" / "tasks.parquet")
        stats = {k: _stats(np.concatenate([np.asarray(ep.frames[k]) for ep in episodes])) for k in feats}
        (tmp / "meta" / "stats.json").write_text(json.dumps(stats, indent=2) + "\n")
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": cfg.robot_type,
            "total_episodes": len(episodes),
            "total_frames": global_index,
            "total_tasks": len(tasks),
            "chunks_size": cfg.chunks_size,
            "data_files_size_in_mb": cfg.data_files_size_in_mb,
            "video_files_size_in_mb": 500,
            "fps": cfg.fps,
            "splits": {"train": f"0:{len(episodes)}"},
            "data_path": DATA_PATH,
            "video_path": None,
            "features": all_feats,
        }
        (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=2) + "\n")
        if root.exists():
            shutil.rmtree(root)
        os.replace(tmp, root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return root


@dataclass
class LoadedDataset:
    info: dict
    frames: dict[str, np.ndarray]  # feature -> (N, *shape) over all episodes, in `index` order
    episodes: list[dict]
    tasks: list[str]


def read_lerobot_v3(root: str | os.PathLike) -> LoadedDataset:
    """Read a v3.0 dataset back with pyarrow and check it against its own metadata."""
    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise LeRobotExportError(f"{info_path} not found")
    info = json.loads(info_path.read_text())
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise LeRobotExportError(f"{info_path}: codebase_version {info.get('codebase_version')!r}, "
                                 f"expected {CODEBASE_VERSION!r}")
    feats = info["features"]
    files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    if not files:
        raise LeRobotExportError(f"no data/chunk-*/file-*.parquet under {root}")
    table = pa.concat_tables([pq.read_table(f) for f in files])
    missing = set(feats) - set(table.column_names)
    if missing:
        raise LeRobotExportError(f"data files lack feature columns {sorted(missing)}")
    frames = {}
    for k, spec in feats.items():
        col = table.column(k).combine_chunks()
        if spec["shape"] == [1]:
            arr = col.to_numpy(zero_copy_only=False)
        else:
            if not pa.types.is_fixed_size_list(col.type) or col.type.list_size != spec["shape"][0]:
                raise LeRobotExportError(f"column {k!r} has type {col.type}, info.json says shape {spec['shape']}")
            arr = col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), spec["shape"][0])
        if str(arr.dtype) != spec["dtype"]:
            raise LeRobotExportError(f"column {k!r} has dtype {arr.dtype}, info.json says {spec['dtype']}")
        frames[k] = arr
    if len(table) != info["total_frames"] or not np.array_equal(frames["index"], np.arange(len(table))):
        raise LeRobotExportError(f"{len(table)} rows / index column inconsistent with total_frames "
                                 f"{info['total_frames']}")
    episodes = pq.read_table(root / EPISODES_PATH.format(chunk_index=0, file_index=0)).to_pylist()
    if len(episodes) != info["total_episodes"]:
        raise LeRobotExportError(f"{len(episodes)} episode rows, info.json says {info['total_episodes']}")
    for ep in episodes:
        sel = frames["episode_index"][ep["dataset_from_index"]:ep["dataset_to_index"]]
        if len(sel) != ep["length"] or not np.all(sel == ep["episode_index"]):
            raise LeRobotExportError(f"episode {ep['episode_index']}: row range does not match its frames")
    tasks = pq.read_table(root / "meta" / "tasks.parquet").column("task").to_pylist()
    return LoadedDataset(info, frames, episodes, tasks)
