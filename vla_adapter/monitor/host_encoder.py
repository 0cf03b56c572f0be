"""The encoder the host runs itself when the stream carries force samples instead of encoder states.

One force sample in, one encoder step (``TacMambaEncoder.step``, O(1) per tick), the state out; with a checkpoint
that holds a trained readout (``python -m tacmamba train``), also the predicted click count and phase, exactly as
``python -m tacmamba eval`` computes them (argmax of the readout's logits), but causally, tick by tick.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from tacmamba import EncoderConfig, TacMambaEncoder
from tacmamba.checkpoint import load_checkpoint
from tacmamba.readout import Readout
from tacmamba.training_checkpoint import load_training

FRESH_ENCODER_SEED = 0  # a fresh encoder is seeded so that two monitors without --checkpoint show the same states


class HostEncoder:
    """Steps ``encoder`` one tick at a time; ``readout`` (or None) turns each state into (count, phase).

    ``description`` says on the page which encoder runs (checkpoint path, or that it is a fresh default encoder
    whose states mean nothing yet and which has no count).
    """

    def __init__(self, encoder: TacMambaEncoder, readout: Readout | None, description: str) -> None:
        self.encoder = encoder.eval()
        self.readout = None if readout is None else readout.eval()
        self.description = description
        self.state = encoder.init_state(1)

    @classmethod
    def from_checkpoint(cls, path: str | Path | None) -> HostEncoder:
        """The checkpoint's encoder (and its readout, when it has one), or a fresh default encoder for None."""
        if path is None:
            with torch.random.fork_rng():
                torch.manual_seed(FRESH_ENCODER_SEED)
                enc = TacMambaEncoder(EncoderConfig())
            return cls(enc, None, "fresh default encoder (no --checkpoint): states are untrained, no count")
        enc, extra = load_checkpoint(path)
        if "readout" in extra["state_dicts"] and "n_count" in extra:
            enc, head, _ = load_training(path)
            return cls(enc, head, f"checkpoint {path} (encoder + readout)")
        return cls(enc, None, f"checkpoint {path} (encoder only: no readout, no count)")

    @property
    def n_channels(self) -> int:
        return self.encoder.config.n_channels

    @property
    def feature_dim(self) -> int:
        return self.encoder.feature_dim

    @property
    def has_readout(self) -> bool:
        return self.readout is not None

    def reset(self) -> None:
        """Fresh encoder state (a new connection: the samples before it are not this stream's past)."""
        self.state = self.encoder.init_state(1)

    def step(self, force_N: np.ndarray) -> tuple[np.ndarray, int | None, int | None]:
        """force_N (C,) [N] at one tick -> (state (F,) float32, predicted count or None, predicted phase or None)."""
        x = torch.tensor(np.asarray(force_N, np.float32).reshape(1, -1))
        with torch.no_grad():
            feat, self.state = self.encoder.step(x, self.state)
        return (feat[0].numpy(), *self._read(feat))

    def read_state(self, state: np.ndarray) -> tuple[int | None, int | None]:
        """The readout on a state received from the device (F,) -> (count, phase), or (None, None)."""
        if self.readout is None or state.size != self.feature_dim:
            return None, None
        return self._read(torch.as_tensor(np.asarray(state, np.float32)[None]))

    def _read(self, feat: torch.Tensor) -> tuple[int | None, int | None]:
        if self.readout is None:
            return None, None
        with torch.no_grad():
            lc, lp = self.readout(feat)
        return int(lc[0].argmax()), int(lp[0].argmax())
