"""``train --data DIR``: Stage 1 on every recording, the readout on the labelled ones, a held-out split by episode,
and the recording folders ``data generate --episodes`` writes; driven in-process through tacmamba.cli.main."""

import json

import numpy as np
import pytest

from tacbase.atomic_output import read_manifest
from tacmamba.cli import main
from tacmamba.recording_training import (
    TrainingRecording,
    contact_pieces,
    crop_pool,
    load_training_folder,
    splice_pool,
    split_by_episode,
)
from tacmamba.training_cli import FINETUNE_LR

STEPS = ["--stage1-steps", "2", "--readout-steps", "3", "--short-steps", "2", "--episodes", "6", "--quiet"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """6 generated 900-tick episodes, 3 labelled, 3 unlabelled."""
    d = tmp_path_factory.mktemp("recs") / "folder"
    assert main(["data", "generate", "--episodes", "6", "--labelled", "3", "--ticks", "900", "--seed", "3",
                 "--out", str(d), "--quiet"]) == 0
    return d


@pytest.fixture(scope="module")
def data_run(folder, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "run"
    assert main(["train", "--data", str(folder), "--out", str(out), "--val-fraction", "0.34", *STEPS]) == 0
    return out


def test_generate_writes_a_folder_of_labelled_and_unlabelled_episodes(folder, capsys):
    files = sorted(folder.glob("episode_*.npz"))
    assert [f.name for f in files] == [f"episode_{k:06d}.npz" for k in range(6)]
    labelled = [("label_count" in np.load(f).files) for f in files]
    assert labelled == [True] * 3 + [False] * 3
    manifest = read_manifest(folder)
    assert manifest["command"] == "tacmamba data generate" and manifest["presses"] == "diverse"
    # an earlier folder is replaced only with --overwrite
    assert main(["data", "generate", "--episodes", "2", "--ticks", "600", "--out", str(folder)]) == 3
    assert "--overwrite" in capsys.readouterr().err
    assert main(["data", "generate", "--episodes", "2", "--labelled", "3", "--ticks", "600",
                 "--out", str(folder / "x")]) == 3
    assert "--labelled 3" in capsys.readouterr().err


def test_train_data_splits_by_episode_and_prints_heldout_accuracy(folder, data_run, capsys):
    log = json.loads((data_run / "train_log.json").read_text())
    split = log["data"]
    assert len(split["heldout"]) == 1 and len(split["train_labelled"]) == 2 and len(split["train_unlabelled"]) == 3
    assert not set(split["heldout"]) & set(split["train_labelled"])
    assert [r["name"] for r in log["heldout"]["recordings"]] == split["heldout"]
    assert 0.0 <= log["heldout"]["accuracy"] <= 1.0
    assert len(log["stage1_loss"]) == 2 and len(log["stage2_loss"]) == 3
    assert read_manifest(data_run)["complete"] and (data_run / "loss_curves.png").is_file()
    # the checkpoint has a readout: eval scores it on the held-out recording, as train did
    capsys.readouterr()
    held = folder / split["heldout"][0]
    assert main(["eval", "--checkpoint", str(data_run / "encoder.ckpt"), "--data", str(held)]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert abs(float(last.split("=")[1]) - log["heldout"]["accuracy"]) < 1e-6


def test_train_data_last_line_and_resume(folder, data_run, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--data", str(folder), "--out", str(out), *STEPS]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("heldout_accuracy=") and 0.0 <= float(last.split("=")[1]) <= 1.0
    # a finished run resumes (nothing left to train) with the same folder, never with another one
    assert main(["train", "--data", str(folder), "--out", str(out), "--resume", "--quiet"]) == 0
    other = tmp_path / "other"
    other.mkdir()
    for f in sorted(folder.glob("*.npz"))[:4]:
        (other / f.name).write_bytes(f.read_bytes())
    assert main(["train", "--data", str(other), "--out", str(out), "--resume", "--quiet"]) == 3
    assert "differ" in capsys.readouterr().err
    assert main(["train", "--out", str(out), "--resume", "--quiet"]) == 3
    assert "--data" in capsys.readouterr().err


def test_without_labels_it_stops_after_stage1(folder, tmp_path, capsys):
    unl = tmp_path / "unl"
    unl.mkdir()
    for f in sorted(folder.glob("*.npz"))[3:]:
        (unl / f.name).write_bytes(f.read_bytes())
    out = tmp_path / "run"
    assert main(["train", "--data", str(unl), "--out", str(out), *STEPS]) == 0
    text = capsys.readouterr().out
    assert "stopped after Stage 1" in text and "heldout_accuracy" not in text
    emb = tmp_path / "emb"
    assert main(["embed", "--checkpoint", str(out / "encoder.ckpt"), "--data", str(unl), "--out", str(emb),
                 "--quiet"]) == 0
    z = np.load(emb / "episode_000003.npz")
    assert z["h"].shape == (900, 16) and "pred_count" not in z.files   # no untrained readout's counts
    assert main(["eval", "--checkpoint", str(out / "encoder.ckpt"), "--data", str(unl)]) == 3
    assert "no readout" in capsys.readouterr().err
    assert main(["train", "--data", str(unl), "--out", str(out), "--resume"]) == 3
    assert "nothing is left to train" in capsys.readouterr().err


def test_a_bad_file_is_named_before_training(folder, tmp_path, capsys):
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in sorted(folder.glob("*.npz"))[:3]:
        (bad / f.name).write_bytes(f.read_bytes())
    (bad / "broken.csv").write_text("t_s,force_N\n0.0,0.1\n0.01,nan\n")
    out = tmp_path / "run"
    assert main(["train", "--data", str(bad), "--out", str(out), *STEPS]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "broken.csv" in err[0] and "line 3" in err[0] and "non-finite" in err[0]
    assert not out.exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["train", "--data", str(empty), "--out", str(out), *STEPS]) == 3
    assert "no recordings" in capsys.readouterr().err
    assert main(["train", "--val-fraction", "0.5", "--out", str(out), *STEPS]) == 3
    assert "--data" in capsys.readouterr().err
    assert main(["train", "--data", str(folder), "--keep-last", "--out", str(out), *STEPS]) == 3
    assert "--keep-last" in capsys.readouterr().err and not out.exists()


def test_init_default_fine_tunes_and_another_shape_is_refused(folder, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--data", str(folder), "--out", str(out), "--init", "default", *STEPS]) == 0
    assert "starting from" in capsys.readouterr().out
    log = json.loads((out / "train_log.json").read_text())
    assert log["init"].endswith("default.ckpt") and log["train_config"]["d_model"] == 16
    assert log["train_config"]["lr"] == FINETUNE_LR            # a fine-tune's rate unless --lr says otherwise
    assert main(["train", "--data", str(folder), "--out", str(tmp_path / "r3"), "--init", "default",
                 "--lr", "0.02", *STEPS]) == 0
    assert json.loads((tmp_path / "r3" / "train_log.json").read_text())["train_config"]["lr"] == 0.02
    assert main(["train", "--data", str(folder), "--out", str(tmp_path / "r2"), "--init", "default",
                 "--d-model", "8", *STEPS]) == 3
    err = capsys.readouterr().err
    assert "d_model=16" in err and "d_model=8" in err
    assert main(["train", "--data", str(folder), "--out", str(out), "--init", "default", "--resume"]) == 3
    assert "give one of them" in capsys.readouterr().err


def test_init_of_an_encoder_the_recipe_cannot_build_is_named(folder, tmp_path, capsys):
    from tacmamba import EncoderConfig, TacMambaEncoder
    from tacmamba.checkpoint import save_checkpoint

    ck = tmp_path / "other.ckpt"
    save_checkpoint(ck, TacMambaEncoder(EncoderConfig(d_model=8, n_layers=1, expand=4)))   # expand: not a recipe field
    assert main(["train", "--data", str(folder), "--out", str(tmp_path / "run"), "--init", str(ck), *STEPS]) == 3
    err = capsys.readouterr().err
    assert err.startswith("error:") and "differs" in err and "expand" in err and str(ck) in err


def _recording(force, valid, count=None):
    from tactile_data.phase_segmentation import segment_index, segment_phases
    auto = segment_phases(force)
    return TrainingRecording("r", force[:, None].astype(np.float32), valid, segment_index(auto), auto == 0,
                             auto, count)


def test_windows_never_hold_an_invalid_tick(folder):
    recs = load_training_folder(folder)
    lab = [r for r in recs if r.labelled]
    r = lab[0]
    valid = r.valid.copy()
    valid[300:340] = False                       # a gap: its ticks carry a sentinel no window may contain
    f = r.force_N[:, 0].copy()
    f[300:340] = 1e3
    rec = _recording(f, valid, r.count)
    for pool in (crop_pool([rec], 40, 250, 0, need_boundary=False, what="t"),
                 splice_pool([rec], 10, 500, 0, "t")):
        assert pool.force.max() < 1e3
        assert np.all(np.diff(pool.count, axis=1) >= 0) and np.all(np.diff(pool.segments, axis=1) >= 0)
    for a, s, e, b in contact_pieces(rec):
        assert rec.valid[a:b].all() and not rec.rest[s:e].any()


def test_split_by_episode_is_seeded_and_keeps_a_labelled_recording(folder):
    recs = load_training_folder(folder)
    a = split_by_episode(recs, 0.9, seed=1).describe()
    assert a == split_by_episode(recs, 0.9, seed=1).describe()
    assert len(a["heldout"]) == 2 and len(a["train_labelled"]) == 1
    assert split_by_episode(recs, 0.0, seed=1).heldout == []


def test_generate_presses_picks_the_press_process(tmp_path):
    forces = {}
    for presses in ("diverse", "narrow"):
        out = tmp_path / presses
        assert main(["data", "generate", "--episodes", "1", "--ticks", "3000", "--seed", "4", "--presses", presses,
                     "--out", str(out), "--quiet"]) == 0
        assert read_manifest(out)["presses"] == presses
        forces[presses] = np.load(out / "episode_000000.npz")["force_N"]
    assert not np.array_equal(forces["diverse"], forces["narrow"])


def test_recording_benchmark_variants_parse_and_seed_summary():
    import importlib.util
    from pathlib import Path

    from tacmamba.cli import build_parser

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "recording_training.py"
    spec = importlib.util.spec_from_file_location("recording_training_bench", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    for flags in bench.ALL_VARIANTS.values():
        if flags is not None:
            build_parser().parse_args(["train", "--data", "D", "--out", "O", *flags])
    text = bench._seed_summary({"a@seed0": {"variant": "a", "seed": 0, "test_accuracy": 0.9},
                                "a@seed1": {"variant": "a", "seed": 1, "test_accuracy": 0.8},
                                "b": {"variant": "b", "seed": None, "test_accuracy": 0.5}})
    assert "| a | 0.8500 | 0.8000 | seed 0: 0.9000, seed 1: 0.8000 |" in text and "| b |" not in text


def test_an_init_fine_tune_keeps_the_better_of_init_and_fine_tuned_weights(folder, tmp_path, capsys):
    import torch

    from tacmamba.pretrained import DEFAULT_CHECKPOINT
    from tacmamba.training_checkpoint import load_training

    def same_weights(a, b):
        return all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))

    shipped, _, _ = load_training(DEFAULT_CHECKPOINT)
    # Adam at lr 5 wrecks the pretrained weights within the few steps: the held-out recording must prefer the init
    flags = ["--data", str(folder), "--init", "default", "--val-fraction", "0.34", "--lr", "5", *STEPS]
    out = tmp_path / "wrecked"
    assert main(["train", "--out", str(out), *flags]) == 0
    text = capsys.readouterr().out
    choice = json.loads((out / "train_log.json").read_text())["init_or_finetuned"]
    assert choice["kept"] == "init" and choice["heldout_accuracy_init"] > choice["heldout_accuracy_finetuned"]
    assert "kept the --init weights" in text and f"heldout_accuracy={choice['heldout_accuracy_init']:.6f}" in text
    kept, _, _ = load_training(out / "encoder.ckpt")
    assert same_weights(kept, shipped)
    # the rewritten checkpoint is still a finished training run: --resume reads it and has nothing left to do
    assert main(["train", "--data", str(folder), "--out", str(out), "--resume", "--quiet"]) == 0
    assert same_weights(load_training(out / "encoder.ckpt")[0], shipped)
    # --keep-last keeps the fine-tuned weights whatever they score
    out_last = tmp_path / "last"
    assert main(["train", "--out", str(out_last), "--keep-last", *flags]) == 0
    assert "init_or_finetuned" not in json.loads((out_last / "train_log.json").read_text())
    assert not same_weights(load_training(out_last / "encoder.ckpt")[0], shipped)
