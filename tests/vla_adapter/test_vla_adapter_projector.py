"""Projector: width, masking of invalid state, frozen encoder / trainable projector."""

import pytest
import torch
from torch import nn

from vla_adapter.projector import FrozenEncoderProjector, ProjectorConfig, TactileProjector


def test_default_width_is_gemma_2b_and_mask_zeroes_invalid():
    proj = TactileProjector(ProjectorConfig(state_dim=32, hidden_dim=64))
    h = torch.randn(3, 32)
    h[2] = float("nan")  # a garbage state must not leak through
    z, mask = proj(h, torch.tensor([True, False, True]))
    assert z.shape == (3, 1, 2048) and mask.shape == (3, 1)
    assert mask[:, 0].tolist() == [True, False, False]
    assert torch.isfinite(z).all()
    assert z[1].abs().sum() == 0 and z[2].abs().sum() == 0 and z[0].abs().sum() > 0


def test_multiple_tokens_and_config_errors():
    z, mask = TactileProjector(ProjectorConfig(state_dim=8, embed_width=16, n_tokens=4))(torch.randn(2, 8))
    assert z.shape == (2, 4, 16) and mask.all()
    with pytest.raises(ValueError, match="embed_width"):
        ProjectorConfig(state_dim=8, embed_width=0)
    with pytest.raises(ValueError, match=r"shape \(B, 8\)"):
        TactileProjector(ProjectorConfig(state_dim=8, embed_width=16))(torch.randn(2, 9))


class _ToyEncoder(nn.Module):
    """(B, L, C) -> (B, L, D) causal cumulative features with dropout, to check eval() is kept."""

    def __init__(self):
        super().__init__()
        self.lin = nn.Linear(1, 8)
        self.drop = nn.Dropout(0.5)

    def forward(self, x):
        return self.drop(self.lin(x).cumsum(1))


def test_encoder_frozen_projector_trains():
    enc = _ToyEncoder()
    model = FrozenEncoderProjector(enc, TactileProjector(ProjectorConfig(state_dim=8, embed_width=16)))
    model.train()
    assert not enc.training and model.projector.training
    before = {k: v.clone() for k, v in enc.state_dict().items()}
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-2)
    x = torch.randn(4, 20, 1)
    target = torch.randn(4, 1, 16)
    losses = []
    for _ in range(100):
        z, _ = model(x)
        loss = ((z - target) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]
    for k, v in enc.state_dict().items():
        assert torch.equal(v, before[k])
    assert all(p.grad is None for p in enc.parameters())
