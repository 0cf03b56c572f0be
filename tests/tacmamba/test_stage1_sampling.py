import numpy as np
import pytest
import torch

from tacmamba.readout import phase_uniform_weights, readout_tick_weights
from tacmamba.temporal_discrimination import (
    EARLIER,
    LATER,
    SAME,
    TemporalDiscriminator,
    discrimination_loss,
    relation_labels,
    sample_balanced_pairs,
)
from tactile_data import GeneratorConfig, TactileDataError, generate_episode
from tactile_data.phase_segmentation import segment_index, segment_phases


def _segments(n=6, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([segment_index(segment_phases(generate_episode(GeneratorConfig(), rng).force_N))
                     for _ in range(n)])


def test_relation_balanced_batches_are_uniform_and_correct():
    seg = _segments()
    rng = np.random.default_rng(0)
    b, i, j, y = sample_balanced_pairs(seg, 20, rng)
    counts = np.bincount(y, minlength=3)
    assert counts[EARLIER] == counts[SAME] == counts[LATER] == 20 * seg.shape[0]
    # labels agree with the phase order of the sampled ticks
    np.testing.assert_array_equal(y, relation_labels(seg[b, i], seg[b, j]))
    # per window too
    for k in range(seg.shape[0]):
        assert np.all(np.bincount(y[b == k], minlength=3) == 20)
    # uniform tick sampling would be heavily unbalanced (most pairs cross a boundary)
    ii, jj = rng.integers(0, seg.shape[1], (2, 2000))
    naive = np.bincount(relation_labels(seg[0, ii], seg[0, jj]), minlength=3) / 2000
    assert naive[SAME] < 0.25


def test_single_phase_window_is_skipped_or_rejected():
    seg = np.zeros((2, 100), np.int64)
    with pytest.raises(TactileDataError, match="more than one phase"):
        sample_balanced_pairs(seg, 4, np.random.default_rng(0))
    seg[1, 50:] = 1
    b, *_ = sample_balanced_pairs(seg, 4, np.random.default_rng(0))
    assert set(b.tolist()) == {1}


def test_discriminator_learns_order_from_time_features():
    # sanity: with features that encode the phase index, Eq. (3) is minimised
    torch.manual_seed(0)
    seg = _segments(4)
    d = TemporalDiscriminator(feature_dim=2)
    opt = torch.optim.Adam(d.parameters(), lr=1e-2)
    rng = np.random.default_rng(1)
    for _ in range(150):
        b, i, j, y = sample_balanced_pairs(seg, 16, rng)
        f = torch.tensor(seg, dtype=torch.float32)[..., None] / 10
        feats = torch.cat([f, torch.ones_like(f)], -1)
        loss, acc = discrimination_loss(d, feats[b, i], feats[b, j], torch.as_tensor(y))
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert acc > 0.9


def test_phase_uniform_weights_eq4():
    seg = np.array([[0] * 90 + [1] * 10])
    w = phase_uniform_weights(seg)
    assert w.sum() == pytest.approx(1.0)
    assert w[0, :90].sum() == pytest.approx(0.5) and w[0, 90:].sum() == pytest.approx(0.5)


def test_readout_tick_weights_mix_phase_uniform_and_uniform():
    seg = np.array([[0] * 90 + [1] * 10])
    np.testing.assert_allclose(readout_tick_weights(seg, 0.0), phase_uniform_weights(seg))
    np.testing.assert_allclose(readout_tick_weights(seg, 1.0), np.full((1, 100), 0.01))
    w = readout_tick_weights(seg, 0.5)
    assert w.sum() == pytest.approx(1.0)
    # the idle phase gets half of Eq. 4's 0.5 plus half of its 0.9 share of uniform ticks
    assert w[0, :90].sum() == pytest.approx(0.5 * 0.5 + 0.5 * 0.9)
    with pytest.raises(ValueError, match="uniform_frac"):
        readout_tick_weights(seg, 1.5)
