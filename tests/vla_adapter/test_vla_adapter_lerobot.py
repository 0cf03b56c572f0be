"""LeRobot v3.0 export read back with pyarrow."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from tacbase.atomic_output import OutputError
from vla_adapter.lerobot_export import (
    DEFAULT_FEATURES,
    STAT_NAMES,
    Episode,
    ExportConfig,
    LeRobotExportError,
    export_lerobot_v3,
    read_lerobot_v3,
)


def _episodes(n_eps=3, d=32):
    rng = np.random.default_rng(0)
    eps = []
    for i in range(n_eps):
        t = 50 + 10 * i
        eps.append(Episode(
            task="press blue, pink, purple" if i % 2 == 0 else "pack three fries",
            frames={
                "observation.state": rng.normal(size=(t, 7)).astype(np.float32),
                "observation.tactile_state": rng.normal(size=(t, d)).astype(np.float32),
                "observation.tactile_force": rng.random(t).astype(np.float32),
                "observation.tactile_valid": np.ones(t, bool),
                "action": rng.normal(size=(t, 7)).astype(np.float32),
            },
            names={"observation.state": [f"joint_{j}" for j in range(6)] + ["gripper"]},
        ))
    return eps


def test_round_trip_layout_and_values(tmp_path):
    eps = _episodes()
    root = export_lerobot_v3(tmp_path / "ds", eps, ExportConfig(fps=100))
    info = json.loads((root / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["total_episodes"] == 3 and info["total_frames"] == 180
    assert info["features"]["observation.tactile_state"] == {"dtype": "float32", "shape": [32], "names": None}
    assert info["features"]["observation.tactile_force"]["shape"] == [1]
    assert (root / "data/chunk-000/file-000.parquet").is_file()
    loaded = read_lerobot_v3(root)
    cat = np.concatenate([e.frames["observation.tactile_state"] for e in eps])
    np.testing.assert_array_equal(loaded.frames["observation.tactile_state"], cat)
    np.testing.assert_array_equal(loaded.frames["observation.tactile_valid"], np.ones(180, bool))
    assert loaded.tasks == ["press blue, pink, purple", "pack three fries"]
    assert [e["length"] for e in loaded.episodes] == [50, 60, 70]
    assert loaded.frames["task_index"].tolist() == [0] * 50 + [1] * 60 + [0] * 70
    np.testing.assert_allclose(loaded.frames["timestamp"][:3], [0, 0.01, 0.02], rtol=1e-6)
    # pandas-compatible tasks table: the task string is the index column
    assert pq.read_schema(root / "meta/tasks.parquet").pandas_metadata["index_columns"] == ["task"]
    stats = json.loads((root / "meta/stats.json").read_text())
    np.testing.assert_allclose(stats["observation.tactile_state"]["mean"], cat.mean(0), rtol=1e-5, atol=1e-6)


def test_file_roll_over(tmp_path):
    root = export_lerobot_v3(tmp_path / "ds", _episodes(4), ExportConfig(data_files_size_in_mb=0.01))
    files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    assert len(files) == 4
    loaded = read_lerobot_v3(root)
    assert [(e["data/chunk_index"], e["data/file_index"]) for e in loaded.episodes] == [(0, i) for i in range(4)]


def test_bad_input_is_refused_and_nothing_half_written(tmp_path):
    eps = _episodes(2)
    eps[1].frames["observation.tactile_state"][3, 0] = np.nan
    with pytest.raises(LeRobotExportError, match="episode 1.*NaN"):
        export_lerobot_v3(tmp_path / "ds", eps)
    assert list(tmp_path.iterdir()) == []
    eps = _episodes(2)
    eps[1].frames["action"] = eps[1].frames["action"][:5]
    with pytest.raises(LeRobotExportError, match="lengths differ"):
        export_lerobot_v3(tmp_path / "ds", eps)
    export_lerobot_v3(tmp_path / "ds", _episodes(1))
    with pytest.raises(OutputError, match="pass --overwrite"):
        export_lerobot_v3(tmp_path / "ds", _episodes(1))
    root = export_lerobot_v3(tmp_path / "ds", _episodes(2), overwrite=True)
    assert read_lerobot_v3(root).info["total_episodes"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]  # no staging or old copy left beside it


def test_overwrite_never_replaces_a_directory_it_did_not_write(tmp_path):
    other = tmp_path / "my_dataset"
    other.mkdir()
    (other / "precious.parquet").write_bytes(b"not ours")
    with pytest.raises(OutputError, match="no toolkit command wrote"):
        export_lerobot_v3(other, _episodes(1), overwrite=True)
    assert [p.name for p in other.iterdir()] == ["precious.parquet"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["my_dataset"]


def test_reader_detects_tampering(tmp_path):
    root = export_lerobot_v3(tmp_path / "ds", _episodes(2))
    info = json.loads((root / "meta/info.json").read_text())
    info["features"]["observation.tactile_state"]["shape"] = [16]
    (root / "meta/info.json").write_text(json.dumps(info))
    with pytest.raises(LeRobotExportError, match="observation.tactile_state"):
        read_lerobot_v3(root)


@pytest.mark.parametrize("damage, named", [
    (lambda root: (root / "meta/info.json").write_text("{"), "not JSON"),
    (lambda root: (root / "meta/info.json").unlink(), "not a LeRobot dataset"),
    (lambda root: (root / "meta/tasks.parquet").write_bytes(b"PAR1 junk"), "tasks.parquet: not a readable parquet"),
    (lambda root: (root / "data/chunk-000/file-000.parquet").write_bytes(b"junk"), "not a readable parquet"),
])
def test_reader_names_the_broken_file(tmp_path, damage, named):
    root = export_lerobot_v3(tmp_path / "ds", _episodes(2))
    damage(root)
    with pytest.raises(LeRobotExportError, match=named):
        read_lerobot_v3(root)


def test_reader_names_a_missing_column(tmp_path):
    root = export_lerobot_v3(tmp_path / "ds", _episodes(2))
    path = root / "data/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    pq.write_table(table.drop(["observation.tactile_valid"]), path)
    with pytest.raises(LeRobotExportError, match=r"lack feature columns \['observation.tactile_valid'\]"):
        read_lerobot_v3(root)


def test_stats_hold_quantiles_for_every_numeric_feature(tmp_path):
    eps = _episodes(3)
    root = export_lerobot_v3(tmp_path / "ds", eps, ExportConfig(fps=100))
    stats = json.loads((root / "meta/stats.json").read_text())
    assert set(stats) == set(eps[0].frames) | set(DEFAULT_FEATURES)
    for name, s in stats.items():
        assert set(s) == set(STAT_NAMES), name
        q = np.array([s[k] for k in ("min", "q01", "q10", "q50", "q90", "q99", "max")])
        assert np.all(np.diff(q, axis=0) >= 0), name  # quantiles ordered between min and max
    cat = np.concatenate([e.frames["observation.tactile_state"] for e in eps])
    np.testing.assert_allclose(stats["observation.tactile_state"]["q50"], np.median(cat, 0), rtol=1e-6)
    assert stats["index"]["q50"] == [89.5] and stats["frame_index"]["max"] == [69]
    assert stats["timestamp"]["count"] == [180]
    per_episode = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert per_episode[1]["stats/frame_index/q99"] == pytest.approx([np.quantile(np.arange(60), 0.99)])


def test_integer_dtypes_are_kept(tmp_path):
    eps = _episodes(2)
    for e in eps:
        e.frames["observation.gripper_code"] = np.arange(len(e.frames["action"]), dtype=np.uint8)
    root = export_lerobot_v3(tmp_path / "ds", eps)
    back = read_lerobot_v3(root)
    assert back.info["features"]["observation.gripper_code"]["dtype"] == "uint8"
    assert back.frames["observation.gripper_code"].dtype == np.uint8


@pytest.mark.parametrize("layout", ["v3.0", "v2.1"])
def test_camera_images_round_trip_with_channel_stats(tmp_path, layout):
    from vla_adapter.lerobot_v21 import export_lerobot_v21, read_lerobot_v21

    write, read = {"v3.0": (export_lerobot_v3, read_lerobot_v3), "v2.1": (export_lerobot_v21, read_lerobot_v21)}[layout]
    rng = np.random.default_rng(1)
    eps = _episodes(2)
    for e in eps:
        e.frames["observation.images.cam"] = rng.integers(0, 256, (len(e.frames["action"]), 8, 12, 3), np.uint8)
    back = read(write(tmp_path / "ds", eps))
    assert back.info["features"]["observation.images.cam"] == {"dtype": "image", "shape": [8, 12, 3],
                                                               "names": ["height", "width", "channels"]}
    cat = np.concatenate([e.frames["observation.images.cam"] for e in eps])
    np.testing.assert_array_equal(back.frames["observation.images.cam"], cat)  # PNG: lossless
    if layout == "v2.1":  # per-episode stats with the quantiles (what LeRobot's v2.1 -> v3.0 converter averages)
        rows = [json.loads(line) for line in (tmp_path / "ds/meta/episodes_stats.jsonl").read_text().splitlines()]
        assert [r["episode_index"] for r in rows] == [0, 1]
        assert all(set(s) == set(STAT_NAMES) for r in rows for s in r["stats"].values())
        assert np.array(rows[0]["stats"]["observation.images.cam"]["q01"]).shape == (3, 1, 1)
        np.testing.assert_allclose(rows[1]["stats"]["action"]["q99"],
                                   np.quantile(eps[1].frames["action"], 0.99, axis=0), rtol=1e-9)
    # the dataset-level stats (the contract's meta/stats.json) in both layouts
    stats = json.loads((tmp_path / "ds/meta/stats.json").read_text())
    assert all(set(s) == set(STAT_NAMES) for s in stats.values()) and "index" in stats and "action" in stats
    np.testing.assert_allclose(stats["action"]["q99"],
                               np.quantile(np.concatenate([e.frames["action"] for e in eps]), 0.99, axis=0),
                               rtol=1e-9)
    stats = stats["observation.images.cam"]
    assert np.array(stats["mean"]).shape == (3, 1, 1) and np.array(stats["q99"]).shape == (3, 1, 1)
    np.testing.assert_allclose(np.array(stats["mean"])[:, 0, 0], cat.reshape(-1, 3).mean(0) / 255, rtol=1e-9)
    assert stats["count"] == [len(cat)]


def test_image_frames_must_be_uint8_rgb(tmp_path):
    eps = _episodes(1)
    eps[0].frames["observation.images.cam"] = np.zeros((50, 8, 8, 3), np.float32)
    with pytest.raises(LeRobotExportError, match=r"image frames must be \(T, H, W, 3\) uint8"):
        export_lerobot_v3(tmp_path / "ds", eps)
