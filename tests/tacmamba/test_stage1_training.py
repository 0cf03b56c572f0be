"""Training: determinism and resume, the same protocol for baselines, config bounds, one pinned accuracy."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from tacmamba import ConfigError
from tacmamba.evaluation import evaluate
from tacmamba.train_config import MAX_WINDOW_TICKS, TrainConfig
from tacmamba.training import train
from tacmamba.training_checkpoint import load_training, resume_state
from tacmamba.window_sampling import make_pool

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


@pytest.mark.parametrize("kw,needle", [
    ({"model": "gru"}, "model"),
    ({"window_ticks": 10}, "window_ticks"),
    ({"window_ticks": 10 ** 9}, f"{MAX_WINDOW_TICKS}"),
    ({"uniform_tick_weight": 2.0}, "uniform_tick_weight"),
    ({"dt_min": 0.0}, "dt_min"),
    ({"n_layers": 10 ** 7}, "n_layers"),
    ({"n_train_episodes": 10_000, "window_ticks": 100_000}, "MAX_POOL_TICKS"),
    # a batch larger than the pool it is drawn from, the old "Cannot take a larger sample than population"
    ({"n_short_episodes": 2, "batch_size": 4}, "n_short_episodes = 2"),
    ({"n_train_episodes": 1, "long_batch_size": 2}, "long-window batch"),
    ({"eval_queries_per_episode": 600, "eval_ticks": 500}, "eval_ticks = 500"),
])
def test_config_bounds_name_the_field(kw, needle):
    with pytest.raises(ConfigError, match=needle):
        TrainConfig(**kw)


def test_empty_pool_is_a_named_error():
    # the old "need at least one array to stack"
    with pytest.raises(ConfigError, match="n = 0 episodes of 'button'"):
        make_pool("button", 0, 600, 0)


def test_pinned_tiny_run_accuracy():
    """Regression pin: a tiny deterministic run (d_model 8, 1 layer, 150 readout steps on 600-tick windows, 1 torch
    thread) scores 0.5225 count accuracy at 400 query ticks of 4 held-out episodes (measured, torch 2.13 CPU, with the
    diverse button generator, the training augmentation and the click-event loss; 0.5375 before them).

    The number changes with the training recipe (sampling, augmentation, losses, lr schedule), the encoder's
    initialisation or numerics, or the generators; a torch/BLAS version can move it by a query tick or two.
    """
    torch.set_num_threads(1)
    cfg = TrainConfig(window_ticks=600, short_window_ticks=600, n_train_episodes=4, n_short_episodes=16,
                      short_attempts_per_5000=(10, 25), stage1_steps=3, short_steps=150, stage2_steps=150,
                      batch_size=4, pairs_per_class=4, d_model=8, n_layers=1, d_state=4)
    res = train(cfg, progress=False)
    ev = evaluate(res.model, res.readout, "tacmamba", make_pool("button", 4, 600, 7, (10, 25)), cfg.n_count, 100)
    assert ev["accuracy"] == pytest.approx(0.5225, abs=0.02)


def _pool_with_boundaries(n: int, with_boundary: int, ticks: int = 200):
    from tacmamba.window_sampling import Pool
    seg = np.zeros((n, ticks), np.int64)
    seg[:with_boundary, ticks // 2:] = 1
    zeros = np.zeros((n, ticks), np.int64)
    return Pool(np.zeros((n, ticks, 1), np.float32), zeros, zeros.copy(), seg)


def test_stage1_redraws_a_batch_without_a_phase_boundary_and_names_a_pool_without_contacts():
    from tacmamba.stage1_training import stage1_step
    from tacmamba.temporal_discrimination import TemporalDiscriminator
    from tacmamba.train_config import build_model
    from tactile_data.errors import TactileDataError
    cfg = replace(TINY, batch_size=1, use_augmentation=False)
    torch.manual_seed(0)
    model = build_model(cfg)
    disc = TemporalDiscriminator(model.feature_dim)
    opt = torch.optim.Adam([*model.parameters(), *disc.parameters()], lr=1e-3)
    # one window in four holds a boundary: every step still trains (on that window)
    for step in range(6):
        loss, acc, n = stage1_step(cfg, model, disc, opt, _pool_with_boundaries(4, 1), step)
        assert np.isfinite(loss) and n == 1
    with pytest.raises(TactileDataError, match="no phase boundary"):
        stage1_step(cfg, model, disc, opt, _pool_with_boundaries(4, 0), 0)
