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
