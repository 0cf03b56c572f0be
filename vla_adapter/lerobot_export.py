"""Export episodes with the tactile state as a feature in the LeRobot dataset v3.0 layout, and read
them back with pyarrow, without the ``lerobot`` package (it needs Python >= 3.12 and heavy pins).

Layout written (``codebase_version`` "v3.0")::

    <root>/meta/info.json                              schema: fps, features, path templates, totals
    <root>/meta/stats.json                             per feature (default columns too): min/max/mean/std/
                                                       count and quantiles q01/q10/q50/q90/q99, all frames
    <root>/meta/tasks.parquet                          task string (pandas index) -> task_index
    <root>/meta/episodes/chunk-000/file-000.parquet    one row per episode: length, tasks, row range,
                                                       data file it lives in, per-episode stats/<f>/<s>
    <root>/data/chunk-{c:03d}/file-{f:03d}.parquet     frames of many episodes per file

Frame columns: each user feature (e.g. ``observation.state``, ``action``, ``observation.tactile_state``)
plus LeRobot's default ``timestamp`` (float32, s), ``frame_index``, ``episode_index``, ``index``,
``task_index`` (int64). A feature of shape [1] is a scalar column (LeRobot stores it as a plain
``Value``); shape [n] is a fixed-size list column of n elements. A new data file is started when the
current one would exceed ``data_files_size_in_mb``, and a new chunk every ``chunks_size`` files.

The dataset is staged in a sibling directory and moved into place whole (``tacbase.atomic_output``), with a
manifest naming this exporter: a crash leaves no half dataset, and ``overwrite`` replaces only a dataset this
exporter wrote, never a directory of anything else.
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tacbase.atomic_output import atomic_write_json, staged_output_dir
from tacbase.errors import require_module
from vla_adapter.errors import LeRobotExportError

pa = require_module("pyarrow", "pip install 'pyarrow>=14,<21'")
pq = require_module("pyarrow.parquet", "pip install 'pyarrow>=14,<21'")

EXPORT_COMMAND = "vla_adapter lerobot-export"  # the writer named in the dataset's manifest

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
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_NAMES = ("q01", "q10", "q50", "q90", "q99")
STAT_NAMES = ("min", "max", "mean", "std", "count", *QUANTILE_NAMES)  # in meta/stats.json for every feature
IMAGE_NAMES = ["height", "width", "channels"]
# Integer columns keep their width (a uint8 feature stays uint8, as LeRobot's own writer keeps it).
_INTS = ("int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64")
_NUMPY = {"float32": np.float32, "float64": np.float64, "bool": np.bool_, **{n: np.dtype(n).type for n in _INTS}}
_ARROW = {name: pa.from_numpy_dtype(np.dtype(t)) for name, t in _NUMPY.items()}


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
            raise LeRobotExportError(f"fps must be an integer in 1..10000 Hz, got {self.fps!r}")
        if self.chunks_size < 1:
            raise LeRobotExportError(f"chunks_size must be >= 1, got {self.chunks_size}")
        if not self.data_files_size_in_mb > 0:
            raise LeRobotExportError(f"data_files_size_in_mb must be > 0, got {self.data_files_size_in_mb}")


@dataclass
class Episode:
    """One episode: ``frames`` maps feature name -> array (T, *shape); ``names`` optionally gives
    per-dimension names for a feature (stored in info.json)."""

    task: str
    frames: dict[str, np.ndarray]
    names: dict[str, list[str]] = field(default_factory=dict)


def _dtype_name(arr: np.ndarray, key: str) -> str:
    """The stored dtype: bool, the integer's own width, float64, or float32 for any other float."""
    if arr.dtype == np.bool_:
        return "bool"
    if np.issubdtype(arr.dtype, np.integer):
        return arr.dtype.name
    if arr.dtype == np.float64:
        return "float64"
    if np.issubdtype(arr.dtype, np.floating):
        return "float32"
    raise LeRobotExportError(f"feature {key!r}: unsupported dtype {arr.dtype} (expected bool, an integer or a float)")


def feature_spec(arr: np.ndarray, key: str, names) -> dict:
    """The info.json feature of frames `arr`: (T,) or (T, n) numbers, or (T, H, W, 3) uint8 camera images."""
    if arr.ndim == 4:
        if arr.dtype != np.uint8 or arr.shape[-1] != 3:
            raise LeRobotExportError(f"feature {key!r}: image frames must be (T, H, W, 3) uint8, got {arr.shape} "
                                     f"{arr.dtype}")
        return {"dtype": "image", "shape": [int(d) for d in arr.shape[1:]], "names": IMAGE_NAMES}
    if arr.ndim not in (1, 2):
        raise LeRobotExportError(f"feature {key!r}: frames must be (T,), (T, n) or (T, H, W, 3) images, "
                                 f"got {arr.shape}")
    shape = [1] if arr.ndim == 1 else [int(arr.shape[1])]
    if names is not None and len(names) != shape[0]:
        raise LeRobotExportError(f"feature {key!r}: {len(names)} names for shape {shape}")
    return {"dtype": _dtype_name(arr, key), "shape": shape, "names": names}


def episode_features(episodes: list[Episode]) -> dict[str, dict]:
    """The features of `episodes` (the first episode's, which every other must match), checked: names, lengths,
    shapes, dtypes, finiteness."""
    if not episodes:
        raise LeRobotExportError("no episodes to export")
    first = episodes[0]
    feats: dict[str, dict] = {}
    for key, arr in first.frames.items():
        if key in DEFAULT_FEATURES:
            raise LeRobotExportError(f"feature {key!r} is reserved (written by the exporter)")
        feats[key] = feature_spec(np.asarray(arr), key, first.names.get(key))
    for i, ep in enumerate(episodes):
        if set(ep.frames) != set(feats):
            raise LeRobotExportError(f"episode {i}: features {sorted(ep.frames)} differ from {sorted(feats)}")
        lengths = {k: len(v) for k, v in ep.frames.items()}
        if len(set(lengths.values())) != 1 or 0 in lengths.values():
            raise LeRobotExportError(f"episode {i}: feature lengths differ or are empty: {lengths}")
        for k, v in ep.frames.items():
            v = np.asarray(v)
            spec = feature_spec(v, k, feats[k]["names"] if feats[k]["dtype"] != "image" else None)
            if spec["shape"] != feats[k]["shape"] or spec["dtype"] != feats[k]["dtype"]:
                raise LeRobotExportError(f"episode {i}, feature {k!r}: shape {v.shape} / dtype {v.dtype} "
                                         f"does not match {feats[k]}")
            if v.dtype.kind == "f" and not np.isfinite(v).all():
                raise LeRobotExportError(f"episode {i}, feature {k!r}: NaN or inf in frames")
    return feats


def _png(frame: np.ndarray) -> bytes:
    image = require_module("PIL.Image", "pip install pillow")
    buf = io.BytesIO()
    image.fromarray(frame).save(buf, format="PNG")
    return buf.getvalue()


def feature_column(arr: np.ndarray, spec: dict) -> pa.Array:
    """Frames `arr` (N, *shape) as the pyarrow column LeRobot stores for the info.json feature `spec`."""
    if spec["dtype"] == "image":  # LeRobot's (HF datasets') Image: a struct of PNG bytes and a path
        frames = np.asarray(arr)
        return pa.StructArray.from_arrays(
            [pa.array([_png(f) for f in frames], pa.binary()), pa.array([None] * len(frames), pa.string())],
            names=["bytes", "path"])
    typ = _ARROW[spec["dtype"]]
    flat = pa.array(np.asarray(arr).reshape(-1).astype(_NUMPY[spec["dtype"]]), type=typ)
    if spec["shape"] == [1]:
        return flat
    n = spec["shape"][0]
    return pa.FixedSizeListArray.from_arrays(flat, n)


def column_stats(arr: np.ndarray, spec: dict) -> dict[str, list]:
    """:func:`feature_stats` of a column; camera images per channel on [0, 1], nested (3, 1, 1) as LeRobot
    keeps image statistics."""
    if spec["dtype"] != "image":
        return feature_stats(arr)
    per_channel = feature_stats(np.asarray(arr).reshape(-1, 3) / 255.0)
    return {k: v if k == "count" else [[[x]] for x in v] for k, v in
            {**per_channel, "count": [int(len(arr))]}.items()}


def feature_stats(arr: np.ndarray) -> dict[str, list]:
    """Per-dimension statistics of frames (T, *shape): min, max, mean, std, count and the quantiles LeRobot's
    QUANTILES normalisation (pi0 / pi0.5) reads, q01 q10 q50 q90 q99 (numpy's linear interpolation)."""
    a = np.asarray(arr, np.float64).reshape(len(arr), -1)
    out = {"min": a.min(0).tolist(), "max": a.max(0).tolist(), "mean": a.mean(0).tolist(),
           "std": a.std(0).tolist(), "count": [int(len(a))]}
    for name, q in zip(QUANTILE_NAMES, np.quantile(a, QUANTILES, axis=0)):
        out[name] = q.tolist()
    return out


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
                      overwrite: bool = False, inputs: Iterable = ()) -> Path:
    """Write `episodes` as a LeRobot v3.0 dataset at `root`; returns `root`.

    `root` must be new, empty, or a dataset this exporter wrote (then `overwrite` is needed); it must not be or
    contain one of `inputs` (files the caller read, e.g. the encoder checkpoint).
    """
    cfg = config or ExportConfig()
    root = Path(root)
    feats = episode_features(episodes)
    with staged_output_dir(root, EXPORT_COMMAND, overwrite=overwrite, inputs=inputs,
                           manifest_extra={"format": f"LeRobot {CODEBASE_VERSION}"}) as stage:
        ep_rows, defaults = _write_data_files(stage, episodes, feats, cfg)
        _write_meta(stage, episodes, feats, ep_rows, defaults, cfg)
    return root


def task_index_of(episodes: list[Episode]) -> dict[str, int]:
    return {t: i for i, t in enumerate(dict.fromkeys(ep.task for ep in episodes))}


def default_columns(n: int, ep_i: int, first_index: int, task_i: int, fps: int) -> dict[str, np.ndarray]:
    """LeRobot's default columns of an n-frame episode: timestamp (n,) float32 [s] at `fps`, indices (n,) int64."""
    return {"timestamp": np.arange(n, dtype=np.float32) / np.float32(fps),
            "frame_index": np.arange(n, dtype=np.int64),
            "episode_index": np.full(n, ep_i, np.int64),
            "index": np.arange(first_index, first_index + n, dtype=np.int64),
            "task_index": np.full(n, task_i, np.int64)}


def frame_table(ep: Episode, defaults: dict[str, np.ndarray], feats: dict) -> pa.Table:
    """The episode's frames plus its default columns."""
    cols = {k: feature_column(ep.frames[k], feats[k]) for k in feats}
    cols.update({k: feature_column(v, DEFAULT_FEATURES[k]) for k, v in defaults.items()})
    return pa.table(cols)


def _write_data_files(stage: Path, episodes: list[Episode], feats: dict, cfg: ExportConfig) -> tuple[list, dict]:
    """Frames of many episodes per data file, rolled over at the size limit; returns (episode rows, the default
    columns over all frames)."""
    task_index = task_index_of(episodes)
    limit = cfg.data_files_size_in_mb * 1e6
    chunk, file_i, pending, pending_bytes = 0, 0, [], 0
    ep_rows, global_index, all_defaults = [], 0, []

    def flush() -> None:
        nonlocal chunk, file_i, pending, pending_bytes
        if not pending:
            return
        path = stage / DATA_PATH.format(chunk_index=chunk, file_index=file_i)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.concat_tables(pending), path)
        pending, pending_bytes = [], 0
        file_i += 1
        if file_i >= cfg.chunks_size:
            chunk, file_i = chunk + 1, 0

    for ep_i, ep in enumerate(episodes):
        n = len(next(iter(ep.frames.values())))
        defaults = default_columns(n, ep_i, global_index, task_index[ep.task], cfg.fps)
        table = frame_table(ep, defaults, feats)
        if pending and pending_bytes + table.nbytes > limit:
            flush()
        row = {"episode_index": ep_i, "tasks": [ep.task], "length": n,
               "data/chunk_index": chunk, "data/file_index": file_i,
               "dataset_from_index": global_index, "dataset_to_index": global_index + n,
               "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
        for k, frames in {**{k: ep.frames[k] for k in feats}, **defaults}.items():
            for stat, v in column_stats(frames, {**feats, **DEFAULT_FEATURES}[k]).items():
                row[f"stats/{k}/{stat}"] = v
        ep_rows.append(row)
        all_defaults.append(defaults)
        pending.append(table)
        pending_bytes += table.nbytes
        global_index += n
    flush()
    return ep_rows, {k: np.concatenate([d[k] for d in all_defaults]) for k in DEFAULT_FEATURES}


def _write_meta(stage: Path, episodes: list[Episode], feats: dict, ep_rows: list, defaults: dict,
                cfg: ExportConfig) -> None:
    """meta/episodes, meta/tasks.parquet, meta/stats.json (every feature, default columns too) and
    meta/info.json."""
    total_frames = len(defaults["index"])
    ep_path = stage / EPISODES_PATH.format(chunk_index=0, file_index=0)
    ep_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(ep_rows), ep_path)
    tasks = list(task_index_of(episodes))
    pq.write_table(_tasks_table(tasks), stage / "meta" / "tasks.parquet")
    stats = {k: column_stats(np.concatenate([np.asarray(ep.frames[k]) for ep in episodes]), feats[k]) for k in feats}
    stats.update({k: feature_stats(v) for k, v in defaults.items()})
    atomic_write_json(stage / "meta" / "stats.json", stats)
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": cfg.robot_type,
        "total_episodes": len(episodes),
        "total_frames": total_frames,
        "total_tasks": len(tasks),
        "chunks_size": cfg.chunks_size,
        "data_files_size_in_mb": cfg.data_files_size_in_mb,
        "video_files_size_in_mb": 500,
        "fps": cfg.fps,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": DATA_PATH,
        "video_path": None,
        "features": {**feats, **DEFAULT_FEATURES},
    }
    atomic_write_json(stage / "meta" / "info.json", info)


@dataclass
class LoadedDataset:
    """info: meta/info.json; frames: feature -> (N, *shape) over all episodes, in `index` order; episodes: the
    rows of meta/episodes; tasks: task strings by task_index."""

    info: dict
    frames: dict[str, np.ndarray]
    episodes: list[dict]
    tasks: list[str]


def read_info(root: Path, version: str = CODEBASE_VERSION) -> dict:
    """meta/info.json of a dataset of `version`, checked: version, totals, and every feature's dtype and shape."""
    path = root / "meta" / "info.json"
    try:
        info = json.loads(path.read_text())
    except FileNotFoundError:
        raise LeRobotExportError(f"{path} not found: not a LeRobot dataset") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LeRobotExportError(f"{path}: not JSON ({exc})") from None
    if not isinstance(info, dict):
        raise LeRobotExportError(f"{path}: expected a JSON object, got {type(info).__name__}")
    if info.get("codebase_version") != version:
        raise LeRobotExportError(f"{path}: codebase_version {info.get('codebase_version')!r}, expected {version!r}")
    for key, typ in (("features", dict), ("total_frames", int), ("total_episodes", int)):
        if not isinstance(info.get(key), typ):
            raise LeRobotExportError(f"{path}: field {key!r} is {info.get(key)!r}, expected a {typ.__name__}")
    for k, spec in info["features"].items():
        shape = spec.get("shape") if isinstance(spec, dict) else None
        dims = 3 if isinstance(spec, dict) and spec.get("dtype") == "image" else 1
        ok = (isinstance(spec, dict) and (spec.get("dtype") in _NUMPY or dims == 3) and isinstance(shape, list)
              and len(shape) == dims and all(isinstance(d, int) and d >= 1 for d in shape))
        if not ok:
            raise LeRobotExportError(f"{path}: features.{k} is {spec!r}, expected {{dtype: one of "
                                     f"{sorted(_NUMPY)}, shape: [n >= 1]}} or {{dtype: image, shape: [H, W, 3]}}")
    return info


def read_parquet(path: Path) -> pa.Table:
    try:
        return pq.read_table(path)
    except FileNotFoundError:
        raise LeRobotExportError(f"{path} not found") from None
    except pa.ArrowException as exc:
        raise LeRobotExportError(f"{path}: not a readable parquet file ({exc})") from None


def _decode_images(col, k: str, spec: dict) -> np.ndarray:
    image = require_module("PIL.Image", "pip install pillow")
    if not pa.types.is_struct(col.type) or col.type.get_field_index("bytes") < 0:
        raise LeRobotExportError(f"column {k!r} has type {col.type}, info.json says image")
    frames = []
    for i, b in enumerate(col.field("bytes").to_pylist()):
        try:
            frames.append(np.asarray(image.open(io.BytesIO(b)).convert("RGB")))
        except (OSError, TypeError, ValueError) as exc:
            raise LeRobotExportError(f"column {k!r}, row {i}: not a readable image ({exc})") from None
    arr = np.stack(frames) if frames else np.zeros((0, *spec["shape"]), np.uint8)
    if list(arr.shape[1:]) != spec["shape"]:
        raise LeRobotExportError(f"column {k!r}: images of shape {list(arr.shape[1:])}, info.json says "
                                 f"{spec['shape']}")
    return arr


def feature_array(table: pa.Table, k: str, spec: dict) -> np.ndarray:
    """Column `k` as (N, *shape) numbers, or (N, H, W, 3) uint8 decoded images, checked against `spec`."""
    col = table.column(k).combine_chunks()
    if spec["dtype"] == "image":
        return _decode_images(col, k, spec)
    if spec["shape"] == [1]:
        arr = col.to_numpy(zero_copy_only=False)
    else:
        if not pa.types.is_fixed_size_list(col.type) or col.type.list_size != spec["shape"][0]:
            raise LeRobotExportError(f"column {k!r} has type {col.type}, info.json says shape {spec['shape']}")
        arr = col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), spec["shape"][0])
    if str(arr.dtype) != spec["dtype"]:
        raise LeRobotExportError(f"column {k!r} has dtype {arr.dtype}, info.json says {spec['dtype']}")
    return arr


def read_lerobot_v3(root: str | os.PathLike) -> LoadedDataset:
    """Read a v3.0 dataset back with pyarrow and check it against its own metadata (named errors throughout)."""
    root = Path(root)
    info = read_info(root)
    feats = info["features"]
    files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    if not files:
        raise LeRobotExportError(f"no data/chunk-*/file-*.parquet under {root}")
    try:
        table = pa.concat_tables([read_parquet(f) for f in files])
    except pa.ArrowInvalid as exc:
        raise LeRobotExportError(f"{root}/data: the data files have different schemas ({exc})") from None
    missing = set(feats) - set(table.column_names)
    if missing:
        raise LeRobotExportError(f"{root}/data: the data files lack feature columns {sorted(missing)} "
                                 "that meta/info.json declares")
    frames = {k: feature_array(table, k, spec) for k, spec in feats.items()}
    if "index" not in frames or "episode_index" not in frames:
        raise LeRobotExportError(f"{root}/meta/info.json: features lack LeRobot's default 'index' / "
                                 "'episode_index' columns")
    if len(table) != info["total_frames"] or not np.array_equal(frames["index"], np.arange(len(table))):
        raise LeRobotExportError(f"{root}: {len(table)} rows / index column inconsistent with total_frames "
                                 f"{info['total_frames']}")
    episodes = read_parquet(root / EPISODES_PATH.format(chunk_index=0, file_index=0)).to_pylist()
    if len(episodes) != info["total_episodes"]:
        raise LeRobotExportError(f"{root}: {len(episodes)} episode rows, info.json says {info['total_episodes']}")
    for ep in episodes:
        try:
            lo, hi, length, idx = (ep["dataset_from_index"], ep["dataset_to_index"], ep["length"],
                                   ep["episode_index"])
        except KeyError as exc:
            raise LeRobotExportError(f"{root}/meta/episodes: a row lacks the field {exc}") from None
        sel = frames["episode_index"][lo:hi]
        if len(sel) != length or not np.all(sel == idx):
            raise LeRobotExportError(f"{root}: episode {idx}: row range {lo}:{hi} does not match its frames")
    tasks_table = read_parquet(root / "meta" / "tasks.parquet")
    if "task" not in tasks_table.column_names:
        raise LeRobotExportError(f"{root}/meta/tasks.parquet: no 'task' column")
    return LoadedDataset(info, frames, episodes, tasks_table.column("task").to_pylist())
