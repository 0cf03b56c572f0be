import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import torch

from tacmamba.training import TrainConfig, evaluate, load_training, make_pool, resume_state, train
from tactile_data import TactileDataError

TINY = TrainConfig(window_ticks=600, short_window_ticks=600, n_train_episodes=6, n_short_episodes=6, short_steps=1,
                   stage1_steps=3, stage2_steps=3, batch_size=2,
                   pairs_per_class=4, ckpt_every=2, train_attempts_per_5000=(10, 20))


def test_train_checkpoint_resume_is_deterministic(tmp_path):
    torch.set_num_threads(1)
    full = train(TINY, progress=False, checkpoint_path=tmp_path / "a.ckpt")
    # interrupted run: stop after stage 1, then resume to the same budget
    part = replace(TINY, stage2_steps=0)
    train(part, progress=False, checkpoint_path=tmp_path / "b.ckpt")
    cfg, state = resume_state(tmp_path / "b.ckpt")
    assert state["stage1_step"] == 3 and state["stage2_step"] == 0
    resumed = train(replace(cfg, stage2_steps=3), progress=False, checkpoint_path=tmp_path / "b.ckpt", resume=state)
    np.testing.assert_allclose(full.log["stage2_loss"], resumed.log["stage2_loss"], rtol=1e-4)
    for a, b in zip(full.model.state_dict().values(), resumed.model.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    enc, head, extra = load_training(tmp_path / "a.ckpt")
    assert extra["stage2_step"] == 3 and head.n_count == TINY.n_count


@pytest.mark.parametrize("model", ["bilstm", "cnn1d"])
def test_same_protocol_for_baselines(model):
    res = train(replace(TINY, model=model, noncausal_queries=2), progress=False)
    pool = make_pool("button", 2, 600, 5)
    ev = evaluate(res.model, res.readout, model, pool, TINY.n_count, queries=10)
    assert 0.0 <= ev["accuracy"] <= 1.0 and ev["query_ticks"] == 20


def test_config_validation():
    with pytest.raises(TactileDataError, match="model"):
        TrainConfig(model="gru")
    with pytest.raises(TactileDataError, match="window_ticks"):
        TrainConfig(window_ticks=10)
    with pytest.raises(TactileDataError, match="uniform_tick_weight"):
        TrainConfig(uniform_tick_weight=2.0)
    with pytest.raises(TactileDataError, match="dt_min"):
        TrainConfig(dt_min=0.0)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "tacmamba", *args], capture_output=True, text=True)


def test_train_and_eval_cli(tmp_path):
    out = tmp_path / "run"
    r = _cli("train", "--task", "button", "--out", str(out), "--stage1-steps", "2", "--stage2-steps", "2",
             "--window", "600", "--episodes", "4", "--eval-episodes", "1", "--quiet")
    assert r.returncode == 0, r.stderr
    assert (out / "encoder.ckpt").is_file() and (out / "loss_curves.png").is_file()
    log = json.loads((out / "train_log.json").read_text())
    assert len(log["stage1_loss"]) == 2 and "samples_per_s" in log
    rec = tmp_path / "rec.npz"
    r = subprocess.run([sys.executable, "-m", "tacmamba", "data", "generate", "--ticks", "800",
                        "--out", str(rec)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    pred = tmp_path / "pred.npz"
    r = _cli("eval", "--checkpoint", str(out / "encoder.ckpt"), "--data", str(rec), "--predictions", str(pred))
    assert r.returncode == 0, r.stderr
    last = r.stdout.strip().splitlines()[-1]
    assert last.startswith("accuracy=") and 0.0 <= float(last.split("=")[1]) <= 1.0
    p = np.load(pred)
    assert p["pred_count"].shape == (800,) and np.issubdtype(p["pred_count"].dtype, np.integer)
    # without labels: predictions only, still pred_count
    z = dict(np.load(rec))
    nolab = tmp_path / "nolab.npz"
    np.savez(nolab, t_s=z["t_s"], force_N=z["force_N"])
    r = _cli("eval", "--checkpoint", str(out / "encoder.ckpt"), "--data", str(nolab), "--predictions", str(pred))
    assert r.returncode == 0 and "accuracy=" not in r.stdout
    assert np.load(pred)["pred_count"].shape == (800,)
    r = _cli("eval", "--checkpoint", str(tmp_path / "missing.ckpt"), "--data", str(rec))
    assert r.returncode == 2 and r.stderr.startswith("error:") and "Traceback" not in r.stderr
