"""``embed`` and ``data check DIR`` driven in-process: per-recording state files, folder tables, bad files named."""

import numpy as np
import pytest
import torch

from tacbase.atomic_output import read_manifest
from tacmamba.checkpoint import save_checkpoint
from tacmamba.cli import main
from tacmamba.readout import Readout
from tacmamba.recording_inference import run_on_recording
from tacmamba.train_config import TrainConfig
from tacmamba.training import train


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("recs")
    for seed in (1, 2):
        assert main(["data", "generate", "--ticks", "600", "--seed", str(seed), "--out", str(d / f"ep{seed}.npz")]) == 0
    t = np.arange(450) / 100.0
    np.savez(d / "unlabelled.npz", t_s=t, force_N=np.sin(t))
    return d


@pytest.fixture(scope="module")
def trained_ckpt(tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "encoder.ckpt"
    train(TrainConfig(window_ticks=600, short_window_ticks=600, n_train_episodes=2, n_short_episodes=2,
                      stage1_steps=1, short_steps=1, stage2_steps=1, batch_size=2, long_batch_size=2,
                      pairs_per_class=2, d_model=8, n_layers=1, d_state=4), progress=False, checkpoint_path=path)
    return path


def test_chunked_run_equals_one_forward(tiny_encoder):
    f = np.random.default_rng(0).normal(size=(700, 1)).astype(np.float32)
    out = run_on_recording(tiny_encoder, f, Readout(8, 8).eval(), every=3, chunk_ticks=128)
    with torch.no_grad():
        full = tiny_encoder(torch.as_tensor(f[None]))[0].numpy()
    np.testing.assert_allclose(out.h, full[::3], atol=1e-5)
    assert out.ticks.tolist()[:3] == [0, 3, 6] and out.pred_count.shape == (len(out.ticks),)


def test_embed_folder_with_a_readout(folder, trained_ckpt, tmp_path, capsys):
    out = tmp_path / "emb"
    assert main(["embed", "--checkpoint", str(trained_ckpt), "--data", str(folder), "--out", str(out),
                 "--every", "10", "--quiet"]) == 0
    assert sorted(p.name for p in out.glob("*.npz")) == ["ep1.npz", "ep2.npz", "unlabelled.npz"]
    z = np.load(out / "ep1.npz")
    assert z["h"].shape == (60, 8) and z["h"].dtype == np.float32
    np.testing.assert_allclose(z["t_s"], np.arange(0, 600, 10) / 100.0)
    assert z["pred_count"].shape == (60,) and np.issubdtype(z["pred_count"].dtype, np.integer)
    assert read_manifest(out)["command"] == "tacmamba embed"
    # a second run needs --overwrite; the first run's files stay as they were
    before = (out / "ep1.npz").read_bytes()
    assert main(["embed", "--checkpoint", str(trained_ckpt), "--data", str(folder), "--out", str(out)]) == 3
    assert "--overwrite" in capsys.readouterr().err and (out / "ep1.npz").read_bytes() == before


def test_embed_file_without_a_readout(folder, tiny_encoder, tmp_path):
    ckpt = tmp_path / "enc.ckpt"
    save_checkpoint(ckpt, tiny_encoder)
    out = tmp_path / "emb"
    assert main(["embed", "--checkpoint", str(ckpt), "--data", str(folder / "unlabelled.npz"), "--out", str(out)]) == 0
    z = np.load(out / "unlabelled.npz")
    assert z["h"].shape == (450, 8) and "pred_count" not in z.files


def test_embed_refuses_its_input_folder_as_output(folder, trained_ckpt, capsys):
    assert main(["embed", "--checkpoint", str(trained_ckpt), "--data", str(folder), "--out", str(folder)]) == 3
    assert "error:" in capsys.readouterr().err
    assert sorted(p.name for p in folder.iterdir()) == ["ep1.npz", "ep2.npz", "unlabelled.npz"]


def test_data_check_folder_table_and_bad_files(folder, tmp_path, capsys):
    assert main(["data", "check", str(folder)]) == 0
    out = capsys.readouterr().out
    assert "| ep1.npz | ok | 600 |" in out and "| unlabelled.npz | ok | 450 |" in out
    assert "ok: 3 recordings, 2 labelled" in out
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("ep1.npz", "unlabelled.npz"):
        (bad / name).write_bytes((folder / name).read_bytes())
    (bad / "nan.csv").write_text("t_s,force_N\n0,1\n0.01,nan\n")
    (bad / "junk.npz").write_bytes(b"not a zip")
    assert main(["data", "check", str(bad)]) == 3
    captured = capsys.readouterr()
    assert "| junk.npz | BAD |" in captured.out and "nan.csv: line 3: non-finite force" in captured.out
    assert captured.err.startswith("error:") and "2 of 4 recordings refused: junk.npz, nan.csv" in captured.err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["data", "check", str(empty)]) == 3
    assert "no recordings" in capsys.readouterr().err


def test_eval_folder_prints_per_file_and_overall_accuracy(folder, trained_ckpt, tmp_path, capsys):
    assert main(["eval", "--checkpoint", str(trained_ckpt), "--data", str(folder)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    per_file = [ln for ln in lines if ln.startswith("[eval] ep")]
    assert len(per_file) == 2 and all(", accuracy " in ln for ln in per_file)
    assert any(ln.startswith("[eval] unlabelled.npz: 450 ticks") for ln in lines)
    # overall = valid labelled ticks pooled over the two labelled recordings of equal length
    accs = [float(ln.rsplit(" ", 1)[1]) for ln in per_file]
    assert lines[-1].startswith("accuracy=") and float(lines[-1].split("=")[1]) == pytest.approx(np.mean(accs),
                                                                                              abs=1e-4)
    assert main(["eval", "--checkpoint", str(trained_ckpt), "--data", str(folder),
                 "--predictions", str(tmp_path / "p.npz")]) == 3
    assert "use `python -m tacmamba embed" in capsys.readouterr().err


def test_data_summary_plots_the_folder(folder, tmp_path, capsys):
    png = tmp_path / "summary.png"
    assert main(["data", "summary", str(folder), "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "3 of 3 recordings drawn" in capsys.readouterr().out
    assert main(["data", "summary", str(folder), "--plot", str(folder / "ep1.npz")]) == 3
    assert "also an input" in capsys.readouterr().err
