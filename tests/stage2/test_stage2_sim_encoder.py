"""The encoder trained on the simulator's own force: pools built from the demonstrations' streams and labels, a
tiny training run through tacmamba's training functions, and the scores on held-out demonstrations."""

import numpy as np
import pytest

from sim_tasks import make_task, record_expert_demos
from stage2.sim_encoder import (
    SHORT_TICKS,
    decision_counts,
    score_encoder,
    sim_pools,
    sim_train_config,
    train_sim_encoder,
)


def test_pools_carry_the_simulators_labels():
    task = make_task("button", max_steps=25, policy_hz=1)
    d = record_expert_demos(task, 4, seed=0)
    short, long = sim_pools(d, seed=0)
    assert long.force.shape[0] == 4 and long.force.shape[1] <= d.force.shape[1]
    assert short.force.shape == (16, SHORT_TICKS, 1)
    # counts within a short window start from what the window itself shows (never negative, at most 3 clicks)
    assert short.count.min() == 0 and short.count.max() <= 3
    np.testing.assert_array_equal(long.count[:, -1], np.minimum(d.tick_count[:, -1], 7))
    counts = decision_counts(d)
    assert counts.shape == (int(d.steps.sum()),) and counts[0] == 0 and counts.max() == 3


def test_recipe_spans_whole_demonstrations_without_augmentation():
    task = make_task("fries", max_steps=20, policy_hz=1)
    d = record_expert_demos(task, 4, seed=0)
    short, long = sim_pools(d, seed=0)
    cfg = sim_train_config("fries", short, long, 0, 100, seed=0)
    # the long windows are the whole recorded streams: the count memory is trained across a demonstration
    assert cfg.window_ticks == max(500, long.force.shape[1]) and long.force.shape[1] >= int(d.steps.max()) * 100
    assert cfg.augment_config() is None and cfg.short_steps == 70
    assert (cfg.n_short_episodes, cfg.n_train_episodes) == (len(short), len(long))


@pytest.mark.slow
def test_tiny_training_and_scores():
    import torch

    from vla_adapter.demo_features import embed_demos

    torch.set_num_threads(1)
    task = make_task("button", max_steps=25, policy_hz=1)
    enc, head, info = train_sim_encoder(task, 8, 1, 2, seed=0)
    assert not any(p.requires_grad for p in enc.parameters())
    feats = embed_demos(record_expert_demos(task, 6, seed=0), enc)
    sc = score_encoder(enc, head, task, feats, 4, seed=0)
    for k in ("count_head_tick_accuracy", "count_head_decision_accuracy", "probe_decision_accuracy"):
        assert 0 <= sc[k] <= 1
    assert info["train_config"]["readout_steps"] == 2


def test_error_breakdown_separates_timing_from_missed_events():
    from stage2.sim_encoder import error_breakdown

    truth = np.zeros((2, 300), np.int64)
    truth[:, 100:] = 1
    pred = truth.copy()
    pred[0, 95:100] = 1          # read 5 ticks early: timing
    pred[1, 200:260] = 0         # forgotten 100 ticks after the event: a whole miss
    active = np.ones_like(truth, bool)
    active[1, 250:] = False      # not scored
    out = error_breakdown(pred, truth, active, near_ticks=30)
    assert out["errors_near_event_per_stream"] == [5, 0] and out["errors_far_per_stream"] == [0, 50]
    assert out["streams_with_far_errors"] == 1
    assert out["error_rate_near_event"] == pytest.approx(5 / 550)
    assert out["error_rate_far_from_events"] == pytest.approx(50 / 550)


@pytest.mark.slow
def test_sim_encoder_command(tmp_path, capsys):
    import json

    from stage2.cli import main

    out = tmp_path / "enc.json"
    args = ["sim-encoder", "--task", "button", "--demos", "10", "--encoder-demos", "8", "--encoder-stage1-steps",
            "1", "--encoder-readout-steps", "4", "--heldout", "2", "--short-step-frac", "0.25", "--out", str(out)]
    assert main(args) == 0
    assert "count head tick accuracy" in capsys.readouterr().out
    rep = json.loads(out.read_text())
    assert rep["command"].startswith("python -m stage2 sim-encoder --task button --policy-hz 1")
    assert 0 <= rep["scores"]["count_head_tick_accuracy"] <= 1
    assert len(rep["scores"]["count_head_errors"]["errors_far_per_stream"]) == 2
    from stage2.sim_encoder import SHORT_STEP_FRAC

    assert rep["train_config"]["short_window_steps"] == 1 and SHORT_STEP_FRAC["button"] == 0.7   # the default untouched
    assert rep["click_drop_frac"] == 0.5
    assert main(args) == 3                                   # an earlier result is not overwritten
    assert "exists" in capsys.readouterr().err
