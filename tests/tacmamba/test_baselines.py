"""Baselines behind the encoder interface: shapes, and per-tick steps equal to the batch forms."""

import pytest
import torch

from tacmamba.baselines import BASELINES, build_baseline


@pytest.mark.parametrize("name", sorted(BASELINES))
def test_baseline_shapes_and_step_matches_history_feature(name):
    torch.manual_seed(0)
    model = build_baseline(name, n_channels=2).eval()
    x = torch.randn(3, 40, 2)
    with torch.no_grad():
        y = model(x)
        assert y.shape == (3, 40, model.feature_dim)
        state = model.init_state(3)
        outs = []
        for t in range(40):
            f, state = model.step(x[:, t], state)
            outs.append(f)
        assert outs[-1].shape == (3, model.feature_dim)
        assert torch.allclose(outs[-1], model.history_feature(x), atol=1e-5)
        if name != "bilstm":      # the offline Bi-LSTM form sees the future by design
            assert torch.allclose(torch.stack(outs, 1), y, atol=1e-5)


def test_unknown_baseline_is_named():
    with pytest.raises(ValueError, match="unknown baseline 'gru'"):
        build_baseline("gru")


def test_cnn_has_a_fixed_receptive_field():
    model = build_baseline("cnn1d").eval()
    rf = model.receptive_field
    x = torch.randn(1, rf + 50, 1)
    x2 = x.clone()
    x2[:, :10] += 3.0      # a change far outside the last tick's window
    model.front.revin.mode = "none"     # RevIN statistics remember everything; the convs must not
    with torch.no_grad():
        assert torch.allclose(model(x)[:, -1], model(x2)[:, -1])
