"""``train`` / ``eval`` / ``data`` / ``demo`` / ``stage2-bench`` driven in-process through tacmamba.cli.main."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tacbase.atomic_output import read_manifest
from tacmamba.cli import main

TRAIN = ["--stage1-steps", "2", "--readout-steps", "2", "--window", "600", "--episodes", "4", "--eval-episodes", "1",
         "--quiet"]


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("train") / "run"
    assert main(["train", "--task", "button", "--out", str(out), *TRAIN]) == 0
    return out


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    rec = tmp_path_factory.mktemp("data") / "rec.npz"
    assert main(["data", "generate", "--ticks", "800", "--out", str(rec)]) == 0
    return rec


def test_train_writes_a_complete_run(trained_run):
    assert (trained_run / "encoder.ckpt").is_file() and (trained_run / "loss_curves.png").is_file()
    log = json.loads((trained_run / "train_log.json").read_text())
    assert len(log["stage1_loss"]) == 2 and len(log["stage2_loss"]) == 2 and "samples_per_s" in log
    m = read_manifest(trained_run)
    assert m["command"] == "tacmamba train" and m["complete"] and "encoder.ckpt" in m["files"]


def test_train_refuses_a_finished_run_without_resume_or_overwrite(trained_run, capsys):
    before = (trained_run / "encoder.ckpt").read_bytes()
    assert main(["train", "--out", str(trained_run), *TRAIN]) == 3
    err = capsys.readouterr().err
    assert err.startswith("error:") and "--resume" in err and "--overwrite" in err
    assert (trained_run / "encoder.ckpt").read_bytes() == before


def test_train_refuses_a_users_directory(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    assert main(["train", "--out", str(mine), *TRAIN]) == 3
    assert "no toolkit command wrote" in capsys.readouterr().err
    assert (mine / "notes.txt").read_text() == "keep me"


def test_interrupted_train_leaves_an_incomplete_run(tmp_path, monkeypatch, capsys):
    import tacmamba.training as training

    def interrupted(*a, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(training, "train", interrupted)
    out = tmp_path / "run"
    assert main(["train", "--out", str(out), *TRAIN]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("interrupted:") and "incomplete run" in err[0]
    m = read_manifest(out)
    assert m["command"] == "tacmamba train" and m["complete"] is False
    # a new run over it needs --resume or --overwrite, and says the old one was interrupted
    monkeypatch.undo()
    assert main(["train", "--out", str(out), *TRAIN]) == 3
    assert "interrupted training run" in capsys.readouterr().err


def test_old_readout_flag_spelling_still_works(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["train", "--out", str(out), "--stage1-steps", "0", "--stage2-steps", "1", "--short-steps", "1",
            "--window", "600", "--episodes", "4", "--eval-episodes", "1", "--no-progress"]
    assert main(argv) == 0
    assert len(json.loads((out / "train_log.json").read_text())["stage2_loss"]) == 1
    assert main([*argv, "--overwrite"]) == 0
    assert read_manifest(out)["complete"]


@pytest.mark.parametrize("argv", [["train", "--out", "x", "--window", "1000000000"],
                                  ["demo", "--seconds", "0"], ["demo", "--seconds", "nan"]])
def test_unbounded_sizes_are_usage_errors(argv, capsys):
    assert main(argv) == 2
    assert "outside" in capsys.readouterr().err


def test_eval_prints_accuracy_and_writes_predictions(trained_run, recording, tmp_path, capsys):
    pred = tmp_path / "pred.npz"
    assert main(["eval", "--checkpoint", str(trained_run / "encoder.ckpt"), "--data", str(recording),
                 "--predictions", str(pred)]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("accuracy=") and 0.0 <= float(last.split("=")[1]) <= 1.0
    p = np.load(pred)
    assert p["pred_count"].shape == (800,) and np.issubdtype(p["pred_count"].dtype, np.integer)
    # without labels: predictions only
    z = dict(np.load(recording))
    nolab = tmp_path / "nolab.npz"
    np.savez(nolab, t_s=z["t_s"], force_N=z["force_N"])
    assert main(["eval", "--checkpoint", str(trained_run / "encoder.ckpt"), "--data", str(nolab),
                 "--predictions", str(pred)]) == 0
    assert "accuracy=" not in capsys.readouterr().out


def test_eval_refuses_to_write_predictions_onto_its_input(trained_run, recording, capsys):
    before = recording.read_bytes()
    assert main(["eval", "--checkpoint", str(trained_run / "encoder.ckpt"), "--data", str(recording),
                 "--predictions", str(recording)]) == 3
    assert "also an input" in capsys.readouterr().err
    assert recording.read_bytes() == before


def test_eval_names_a_channel_mismatch_and_a_missing_checkpoint(trained_run, tmp_path, capsys):
    two = tmp_path / "two.npz"
    np.savez(two, t_s=np.arange(600) / 100.0, force_N=np.ones((600, 2)))
    assert main(["eval", "--checkpoint", str(trained_run / "encoder.ckpt"), "--data", str(two)]) == 3
    assert "2 channel(s): the model expects 1" in capsys.readouterr().err
    assert main(["eval", "--checkpoint", str(tmp_path / "missing.ckpt"), "--data", str(two)]) == 3
    assert capsys.readouterr().err.startswith("error: cannot read checkpoint")


def test_data_check_and_generate(tmp_path, capsys):
    p = tmp_path / "ep.npz"
    assert main(["data", "generate", "--task", "cloth", "--ticks", "1000", "--out", str(p)]) == 0
    assert main(["data", "check", str(p)]) == 0
    out = capsys.readouterr().out
    assert "measured 100 Hz" in out and "masked samples: 0" in out
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,force_N\n0,1\n-1,2\n")
    assert main(["data", "check", str(bad)]) == 3
    err = capsys.readouterr().err
    assert err.startswith("error:") and "line 3" in err and "backwards" in err


def test_gaps_are_masked_by_flag(tmp_path, capsys):
    p = tmp_path / "gap.npz"
    t = np.concatenate([np.arange(100), np.arange(100) + 150]) / 100.0
    np.savez(p, t_s=t, force_N=np.ones(200))
    assert main(["data", "check", str(p)]) == 3
    assert "gap of 0.51 s" in capsys.readouterr().err
    assert main(["data", "check", str(p), "--timing-policy", "mask"]) == 0
    assert "gaps: 1" in capsys.readouterr().out


def test_stage2_bench_names_the_new_command(capsys):
    assert main(["stage2-bench", "--task", "button"]) == 2
    assert "python -m stage2 bench" in capsys.readouterr().err


def test_info_and_bad_config(tmp_path, capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "MACs per tick" in out and "slowest decay mode" in out
    bad = tmp_path / "bad.json"
    bad.write_text('{"n_layers": 10000000}')
    assert main(["info", "--config", str(bad)]) == 3
    assert "n_layers = 10000000" in capsys.readouterr().err


def test_subprocess_smoke(tmp_path):
    """One real process: the 3-line __main__, exit code 3 and a one-line error without a traceback."""
    r = subprocess.run([sys.executable, "-m", "tacmamba", "data", "check", str(tmp_path / "none.npz")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 3 and r.stderr.startswith("error:") and "no such file" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_data_commands_do_not_import_torch(tmp_path):
    """`tacmamba data ...` and recipe validation stay torch-free (the torch modules load on first use)."""
    code = ("import sys\nfrom tacmamba.cli import main\nfrom tacmamba.train_config import TrainConfig\n"
            f"assert main(['data', 'generate', '--ticks', '600', '--out', {str(tmp_path / 'r.npz')!r}]) == 0\n"
            f"assert main(['data', 'check', {str(tmp_path)!r}]) == 0\nTrainConfig(window_ticks=600)\n"
            "assert 'torch' not in sys.modules, 'torch was imported'\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_baseline_names_match_the_baselines():
    from tacmamba.baselines import BASELINES
    from tacmamba.train_config import BASELINE_NAMES

    assert tuple(BASELINES) == BASELINE_NAMES


def test_a_run_written_before_manifests_needs_overwrite_and_is_replaced(trained_run, tmp_path, capsys):
    old = tmp_path / "old"
    old.mkdir()
    for name in ("encoder.ckpt", "train_log.json", "loss_curves.png"):
        (old / name).write_bytes((trained_run / name).read_bytes())
    assert main(["train", "--out", str(old), *TRAIN]) == 3
    assert "holds an earlier training run" in capsys.readouterr().err
    assert main(["train", "--out", str(old), *TRAIN, "--overwrite"]) == 0
    assert read_manifest(old)["complete"]
