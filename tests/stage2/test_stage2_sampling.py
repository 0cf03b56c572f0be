"""Phase-Uniform Sampling (Eq. 2): weights per phase, and the sampler's draws."""

import numpy as np
import pytest

from stage2.phase_sampling import StepSampler, step_weights


def test_phase_uniform_weights_follow_eq2():
    seg = [np.array([0] * 90 + [1] * 2 + [2] * 8), np.array([0] * 10 + [1] * 10)]
    w = step_weights(seg, "phase_uniform")
    # trajectory 0: K=3, p(t in P_k) = 1/(K |P_k|), times 1/2 for the trajectory draw
    assert w[0] == pytest.approx(0.5 / (3 * 90)) and w[90] == pytest.approx(0.5 / (3 * 2))
    per_phase = [w[:90].sum(), w[90:92].sum(), w[92:100].sum()]
    assert per_phase == pytest.approx([0.5 / 3] * 3)
    u = step_weights(seg, "uniform")
    assert u[0] == pytest.approx(0.5 / 100) and u[100] == pytest.approx(0.5 / 20)
    assert w.sum() == pytest.approx(1) and u.sum() == pytest.approx(1)
    draws = StepSampler(seg, "phase_uniform", seed=0).sample(30_000)
    frac_short = np.mean((draws >= 90) & (draws < 92))
    assert frac_short == pytest.approx(1 / 6, abs=0.01)
    with pytest.raises(ValueError, match="scheme"):
        step_weights(seg, "balanced")


def test_cluster_bootstrap_interval_and_efficiency_ratio():
    from stage2.statistics import cell_means, ci95, efficiency_ratio, steps_to_reach

    pos = np.repeat(np.arange(50), 2)
    rng = np.random.default_rng(0)
    runs = [rng.random(100) < 0.7 for _ in range(3)]
    cells = cell_means(runs, pos)
    assert cells.shape == (3, 50)
    lo, hi = ci95(cells)
    assert lo < cells.mean() < hi and 0.05 < hi - lo < 0.3
    assert steps_to_reach([100, 200, 400], [0.5, 0.8, 0.9]) == pytest.approx(200)
    assert steps_to_reach([100, 200, 400], [0.5, 0.6, 0.7]) == float("inf")
    assert steps_to_reach([100, 400], [0.6, 1.0]) == pytest.approx(200)   # halfway in log(steps)
    fast = [np.full((3, 50), y) for y in (0.6, 1.0, 1.0)]
    slow = [np.full((3, 50), y) for y in (0.6, 0.6, 1.0)]
    r = efficiency_ratio([100, 400, 1600], slow, fast)
    assert r["ratio"] == pytest.approx(800 / 200) and r["ci95"] == pytest.approx([4.0, 4.0])


def test_cosine_schedule_ends_at_the_final_fraction():
    from stage2.config import BenchConfig
    from stage2.training import cosine_lr

    cfg = BenchConfig(train_steps=(10, 100), lr=1e-3, lr_final_frac=0.1)
    assert cosine_lr(cfg, 0) == pytest.approx(1e-3)
    assert cosine_lr(cfg, 99) == pytest.approx(1e-4)
    assert cosine_lr(cfg, 49) < cosine_lr(cfg, 10)
