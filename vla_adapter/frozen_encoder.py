"""The frozen TacMamba encoder every host-side consumer uses: a trained checkpoint, or a seeded random one."""

from __future__ import annotations

import torch


def load_frozen_encoder(checkpoint: str | None, seed: int = 0):
    """(encoder in eval mode with every parameter frozen, one-line description of where it came from).

    `checkpoint`: a ``tacmamba train`` checkpoint file, or None for a fresh ``EncoderConfig()`` encoder whose
    weights are drawn with ``torch.manual_seed(seed)`` (said so in the description).
    """
    if checkpoint:
        from tacmamba.checkpoint import load_checkpoint

        encoder, _extra = load_checkpoint(checkpoint)
        desc = f"checkpoint {checkpoint}"
    else:
        from tacmamba import EncoderConfig, TacMambaEncoder

        torch.manual_seed(seed)
        encoder = TacMambaEncoder(EncoderConfig())
        desc = "random initialisation (seeded, no --checkpoint): frozen untrained TacMamba"
    encoder.eval()
    for p in encoder.parameters():
        p.requires_grad_(False)
    return encoder, desc
