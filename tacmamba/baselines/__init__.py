"""Baseline encoders behind TacMamba's interface (paper Table I): history (batch, L, C) -> features.

Every model has `forward(x) -> (batch, L, F)`, `history_feature(x) -> (batch, F)` (the feature a deployed
model outputs at the last tick of x), `init_state(batch)`, `step(x_t, state) -> (feature, state)` and
`feature_dim`.
"""

from .cnn1d import CNN1DBaseline
from .lstm import BiLSTMBaseline, LSTMBaseline
from .transformer import KVCacheTransformer, TransformerBaseline

BASELINES = {
    "cnn1d": CNN1DBaseline,
    "lstm": LSTMBaseline,
    "bilstm": BiLSTMBaseline,
    "transformer": TransformerBaseline,
    "transformer_kv": KVCacheTransformer,
}


def build_baseline(name: str, n_channels: int = 1, **kwargs):
    """The baseline `name` (one of BASELINES) for `n_channels` force channels: (B, L, C) [N] -> (B, L, feature_dim)."""
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; choose one of {sorted(BASELINES)}")
    return BASELINES[name](n_channels=n_channels, **kwargs)


__all__ = ["BASELINES", "BiLSTMBaseline", "CNN1DBaseline", "KVCacheTransformer", "LSTMBaseline",
           "TransformerBaseline", "build_baseline"]
