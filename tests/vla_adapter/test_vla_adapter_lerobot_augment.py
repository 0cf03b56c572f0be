"""lerobot-augment: the tactile state of recordings added to a LeRobot v3.0 dataset, in a copy."""

from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
import pytest

from vla_adapter.cli import main
from vla_adapter.lerobot_export import QUANTILE_NAMES, pq, read_lerobot_v3

TASK_FPS = 10  # lerobot-export's button task: 100 Hz sensor / 10 ticks per policy step


def _tree_digest(root):
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _save_recording(path, ticks: int, seed: int, rate_hz: float = 100.0):
    t = np.arange(ticks) / rate_hz
    rng = np.random.default_rng(seed)
    force = 4.0 * np.clip(np.sin(2 * np.pi * t / (0.8 + 0.1 * seed)), 0, None) + 0.05 * rng.standard_normal(ticks)
    np.savez(path, t_s=t, force_N=force.astype(np.float32), sample_rate_hz=np.float64(rate_hz))
    return path


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds") / "button"
    assert main(["lerobot-export", "--task", "button", "--episodes", "3", "--out", str(root), "--quiet"]) == 0
    return root


@pytest.fixture(scope="module")
def checkpoint(tiny_encoder, tmp_path_factory):
    from tacmamba.checkpoint import save_checkpoint

    path = tmp_path_factory.mktemp("ck") / "tiny.ckpt"
    save_checkpoint(path, tiny_encoder)
    return path


@pytest.fixture(scope="module")
def recordings(dataset, tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    for ep in read_lerobot_v3(dataset).episodes:
        # a few ticks past the last frame's tick, as a recorder stopped a moment after the robot
        _save_recording(d / f"episode_{ep['episode_index']:06d}.npz", ep["length"] * 10 + 7, ep["episode_index"])
    return d


@pytest.fixture(scope="module")
def embeddings(recordings, checkpoint, tmp_path_factory):
    """`tacmamba embed` of every recording: the contract's reference h."""
    from tacmamba.cli import main as tacmamba_main

    out = tmp_path_factory.mktemp("emb") / "emb"
    assert tacmamba_main(["embed", "--checkpoint", str(checkpoint), "--data", str(recordings), "--out", str(out),
                          "--quiet"]) == 0
    return out


def _augment(dataset, recordings, checkpoint, out, *extra):
    return main(["lerobot-augment", "--dataset", str(dataset), "--recordings", str(recordings), "--checkpoint",
                 str(checkpoint), "--out", str(out), "--quiet", *extra])


def test_augment_adds_the_embed_state_at_the_contract_tick(dataset, recordings, checkpoint, embeddings, tmp_path):
    before = _tree_digest(dataset)
    out = tmp_path / "aug"
    assert _augment(dataset, recordings, checkpoint, out, "--replace") == 0
    assert _tree_digest(dataset) == before                      # the input dataset is untouched

    src, aug = read_lerobot_v3(dataset), read_lerobot_v3(out)    # the reader checks it against its own metadata
    for ep in aug.episodes:
        e, lo, hi = ep["episode_index"], ep["dataset_from_index"], ep["dataset_to_index"]
        ref = np.load(embeddings / f"episode_{e:06d}.npz")
        rec = np.load(recordings / f"episode_{e:06d}.npz")
        ticks = aug.frames["frame_index"][lo:hi] * (100 // TASK_FPS)   # t = frame_index / 10 s -> tick 10 t
        assert np.array_equal(ref["tick"][ticks], ticks)
        assert np.array_equal(aug.frames["observation.tactile_state"][lo:hi], ref["h"][ticks])
        assert np.array_equal(aug.frames["observation.force"][lo:hi], rec["force_N"][ticks])
    feats = aug.info["features"]
    assert feats["observation.tactile_state"]["shape"] == [ref["h"].shape[1]]
    assert feats["observation.force"] == {"dtype": "float32", "shape": [1], "names": ["force_N"]}

    # every other column holds the input's values; every other file is the input's, byte for byte
    for k, v in src.frames.items():
        if k != "observation.tactile_state":
            assert np.array_equal(aug.frames[k], v), k
    assert {k: v for k, v in aug.info.items() if k != "features"} == {k: v for k, v in src.info.items()
                                                                       if k != "features"}
    assert (out / "meta/tasks.parquet").read_bytes() == (dataset / "meta/tasks.parquet").read_bytes()

    stats = json.loads((out / "meta/stats.json").read_text())
    old_stats = json.loads((dataset / "meta/stats.json").read_text())
    force = aug.frames["observation.force"]
    for q, name in zip((0.01, 0.10, 0.50, 0.90, 0.99), QUANTILE_NAMES):
        assert stats["observation.force"][name] == pytest.approx([np.quantile(force, q)])
        assert len(stats["observation.tactile_state"][name]) == ref["h"].shape[1]
    assert stats["observation.force"]["count"] == [len(force)]
    assert {k: v for k, v in stats.items() if k not in ("observation.force", "observation.tactile_state")} == \
        {k: v for k, v in old_stats.items() if k != "observation.tactile_state"}
    ep_table = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    for ep in ep_table:
        lo, hi = ep["dataset_from_index"], ep["dataset_to_index"]
        assert ep["stats/observation.force/q50"] == pytest.approx([np.quantile(force[lo:hi], 0.5)])
        assert ep["stats/observation.force/count"] == [hi - lo]


def test_index_file_names_the_recording_and_its_clock_offset(dataset, recordings, checkpoint, embeddings,
                                                             tmp_path):
    rec = tmp_path / "rec"
    shutil.copytree(recordings, rec)
    (rec / "episode_000001.npz").rename(rec / "second_take.npz")
    index = tmp_path / "index.csv"
    index.write_text("episode_index,recording,offset_s\n1,second_take.npz,0.05\n")
    out = tmp_path / "aug"
    assert _augment(dataset, rec, checkpoint, out, "--replace", "--index", str(index)) == 0
    aug = read_lerobot_v3(out)
    ep = aug.episodes[1]
    lo, hi = ep["dataset_from_index"], ep["dataset_to_index"]
    ticks = aug.frames["frame_index"][lo:hi] * 10 + 5         # the recording's 0.05 s is the episode's 0
    ref = np.load(embeddings / "episode_000001.npz")
    assert np.array_equal(aug.frames["observation.tactile_state"][lo:hi], ref["h"][ticks])


def test_mismatched_recordings_and_outputs_are_refused(dataset, recordings, checkpoint, tmp_path, capsys):
    def refused(rec, *extra, out=None):
        out = out or tmp_path / "aug"
        code = _augment(dataset, rec, checkpoint, out, *extra)
        err = capsys.readouterr().err
        assert code == 3 and err.startswith("error:") and len(err.strip().splitlines()) == 1, err
        assert not out.exists() or out == dataset / "aug"
        return err

    short = tmp_path / "short"
    shutil.copytree(recordings, short)
    _save_recording(short / "episode_000002.npz", 100, 2)        # 1 s of an episode that lasts longer
    assert "episode_000002.npz" in (err := refused(short, "--replace")) and "shorter" in err
    slow = tmp_path / "slow"
    shutil.copytree(recordings, slow)
    _save_recording(slow / "episode_000000.npz", 400, 0, rate_hz=50.0)
    assert "50 Hz" in refused(slow, "--replace")
    missing = tmp_path / "missing"
    shutil.copytree(recordings, missing)
    (missing / "episode_000001.npz").unlink()
    assert "episode_000001" in refused(missing, "--replace")
    assert "--replace" in refused(recordings)                   # the export already has observation.tactile_state
    assert "inside" in refused(recordings, "--replace", out=dataset / "aug")
    assert not (dataset / "aug").exists()
