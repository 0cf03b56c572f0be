"""TacMamba: a Mamba tactile encoder that folds a 100 Hz force history into a fixed-size state.

The torch modules load on first use, so the command line's data commands (``python -m tacmamba data ...``) and
``EncoderConfig`` work without importing torch.
"""

from .config import ConfigError, EncoderConfig

__all__ = ["ConfigError", "EncoderConfig", "EncoderState", "TacMambaEncoder"]


def __getattr__(name: str):
    if name in ("EncoderState", "TacMambaEncoder"):
        from . import encoder

        return getattr(encoder, name)
    raise AttributeError(f"module 'tacmamba' has no attribute {name!r}")
