"""Soft-prompt projector: tactile state h_t -> z_tac tokens in the VLA's embedding space.

Paper, Stage 2 (Sec. "Tactile-Guided VLA Tuning"): the pre-trained Mamba encoder is frozen and its
compressed state h_t is projected as a soft prompt z_tac into the VLA. Here
``z_tac = W2 GELU(W1 LN(h_t))`` reshaped to ``n_tokens`` tokens of ``embed_width`` (2048 = the
Gemma-2B width of pi0 / pi0.5's PaliGemma prefix). An invalid or stale state (mailbox read not
valid) yields an all-zero token with ``mask = False``: openpi's prefix carries a per-token input
mask, so a masked token is excluded from attention instead of feeding the policy a wrong memory.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from vla_adapter.errors import VlaAdapterError


@dataclass(frozen=True)
class ProjectorConfig:
    """state_dim: length of h_t (the encoder's feature_dim). embed_width: VLA token width (2048 for
    Gemma-2B). n_tokens: soft-prompt tokens per state. hidden_dim: MLP width (0 = embed_width)."""

    state_dim: int
    embed_width: int = 2048
    n_tokens: int = 1
    hidden_dim: int = 0

    def __post_init__(self) -> None:
        for name, lo, hi in (("state_dim", 1, 1 << 16), ("embed_width", 1, 1 << 15), ("n_tokens", 1, 64)):
            v = getattr(self, name)
            if not (isinstance(v, int) and lo <= v <= hi):
                raise VlaAdapterError(f"{name} must be an integer in {lo}..{hi}, got {v!r}")
        if not (isinstance(self.hidden_dim, int) and 0 <= self.hidden_dim <= 1 << 15):
            raise VlaAdapterError(
                f"hidden_dim must be an integer in 0..32768 (0 = embed_width), got {self.hidden_dim!r}"
            )


class TactileProjector(nn.Module):
    """forward(h: (B, state_dim) float, valid: (B,) bool) -> (z_tac: (B, n_tokens, embed_width),
    mask: (B, n_tokens) bool)."""

    def __init__(self, config: ProjectorConfig) -> None:
        super().__init__()
        self.config = config
        hidden = config.hidden_dim or config.embed_width
        self.norm = nn.LayerNorm(config.state_dim)
        self.fc1 = nn.Linear(config.state_dim, hidden)
        self.fc2 = nn.Linear(hidden, config.n_tokens * config.embed_width)

    def forward(
        self, h: torch.Tensor, valid: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        cfg = self.config
        if h.ndim != 2 or h.shape[1] != cfg.state_dim:
            raise VlaAdapterError(f"h must have shape (B, {cfg.state_dim}), got {tuple(h.shape)}")
        if valid is None:
            valid = torch.ones(h.shape[0], dtype=torch.bool, device=h.device)
        valid = valid.to(torch.bool) & torch.isfinite(h).all(dim=1)
        # Zero invalid rows before the MLP so a garbage/NaN state cannot reach weights or gradients.
        h = torch.where(valid[:, None], h, torch.zeros_like(h))
        z = self.fc2(nn.functional.gelu(self.fc1(self.norm(h))))
        z = z.view(h.shape[0], cfg.n_tokens, cfg.embed_width) * valid[:, None, None]
        mask = valid[:, None].expand(-1, cfg.n_tokens)
        return z, mask


class FrozenEncoderProjector(nn.Module):
    """Stage-2 wrapper: a frozen tactile encoder (any module mapping (B, L, C) force to (B, L, D)
    features, e.g. tacmamba.TacMambaEncoder) followed by a trainable TactileProjector.

    forward(x: (B, L, C) force [N], valid: (B,) bool) -> z_tac, mask from the last tick's feature.
    Only the projector's parameters require gradients; the encoder stays in eval mode.
    """

    def __init__(self, encoder: nn.Module, projector: TactileProjector) -> None:
        super().__init__()
        self.encoder = encoder
        self.projector = projector
        for p in self.encoder.parameters():
            p.requires_grad_(False)
        self.encoder.eval()

    def train(self, mode: bool = True) -> FrozenEncoderProjector:
        super().train(mode)
        self.encoder.eval()  # frozen: no dropout/statistics updates even while the projector trains
        return self

    def forward(
        self, x: torch.Tensor, valid: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            h = self.encoder(x)[:, -1]
        return self.projector(h, valid)
