"""Stand-in VLA policy for Stage 2: a small transformer over [CLS, visual token, proprio token, z_tac].

It plays the role pi0.5 plays in the paper at a size that trains on two CPU cores: the visual
feature and proprioception are embedded as tokens; the frozen encoder's state h_t goes through the
trainable soft-prompt projector (``vla_adapter.projector.TactileProjector``) into a z_tac token of
the transformer width; a masked z_tac (no state yet, or the vision-only variant) is removed from
attention with the key-padding mask, exactly as openpi's prefix input_mask would. The CLS output
gives logits over the task's discrete actions.
"""

from __future__ import annotations

import torch
from torch import nn

from vla_adapter.projector import ProjectorConfig, TactileProjector


class StandInVLA(nn.Module):
    """forward(vis (B, V), prop (B, P), h (B, D), h_valid (B,) bool) -> logits (B, n_actions)."""

    def __init__(self, visual_dim: int, proprio_dim: int, state_dim: int, n_actions: int, width: int = 64,
                 n_layers: int = 2, n_heads: int = 4, use_tactile: bool = True) -> None:
        super().__init__()
        self.use_tactile = use_tactile
        self.vis = nn.Sequential(nn.Linear(visual_dim, width), nn.GELU(), nn.Linear(width, width))
        self.prop = nn.Linear(proprio_dim, width)
        self.projector = TactileProjector(ProjectorConfig(state_dim=state_dim, embed_width=width,
                                                          hidden_dim=2 * width))
        self.cls = nn.Parameter(torch.zeros(1, 1, width))
        self.type_emb = nn.Parameter(0.02 * torch.randn(4, width))
        layer = nn.TransformerEncoderLayer(width, n_heads, 2 * width, dropout=0.0, batch_first=True,
                                           norm_first=True)
        self.transformer = nn.TransformerEncoder(layer, n_layers, enable_nested_tensor=False)
        self.head = nn.Linear(width, n_actions)

    def forward(self, vis: torch.Tensor, prop: torch.Tensor, h: torch.Tensor, h_valid: torch.Tensor) -> torch.Tensor:
        B = vis.shape[0]
        valid = h_valid.to(torch.bool) & self.use_tactile
        z, mask = self.projector(h, valid)                                   # (B, 1, W), (B, 1)
        tokens = torch.cat([self.cls.expand(B, -1, -1), self.vis(vis)[:, None], self.prop(prop)[:, None], z], 1)
        tokens = tokens + self.type_emb[None]
        pad = torch.cat([torch.zeros(B, 3, dtype=torch.bool, device=vis.device), ~mask], 1)
        out = self.transformer(tokens, src_key_padding_mask=pad)
        return self.head(out[:, 0])
