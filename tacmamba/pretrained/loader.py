"""``--init CKPT|default``: the checkpoint a training run fine-tunes from, checked against the recipe's model.

The model shape (d_model, n_layers, d_state, RevIN mode, dt_min, dt_rank) and the readout's classes come from the
checkpoint; a training flag asking for another shape, or an encoder config the recipe cannot build (another channel
count, expansion, conv kernel, ...), is a :class:`~tacmamba.checkpoint.CheckpointError` naming the fields, raised
before any data is read.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from ..checkpoint import CheckpointError, load_checkpoint, read_checkpoint
from ..config import ConfigError
from ..train_config import TrainConfig

DEFAULT_NAME = "default"
DEFAULT_CHECKPOINT = Path(__file__).with_name("default.ckpt")
# the TrainConfig fields that fix the encoder's shape; they are taken from the --init checkpoint
MODEL_FIELDS = ("d_model", "n_layers", "d_state", "revin", "dt_min", "dt_rank")


@dataclass
class InitWeights:
    """Where a run starts: the checkpoint `path` and its state dicts (``model`` and, when present and fitting,
    ``discriminator`` and ``readout``) for :func:`tacmamba.training.train` (``init=weights.state_dicts``)."""

    path: Path
    state_dicts: dict

    @property
    def parts(self) -> list[str]:
        return sorted(self.state_dicts)


def default_checkpoint() -> Path:
    """The shipped pretrained checkpoint's path (a CheckpointError when the installed package lacks it)."""
    if not DEFAULT_CHECKPOINT.is_file():
        raise CheckpointError(f"--init default: the shipped checkpoint {DEFAULT_CHECKPOINT} is missing from the "
                              "installed package (reinstall it, or pass --init CKPT)")
    return DEFAULT_CHECKPOINT


def load_init(spec: str, cfg: TrainConfig, asked: dict | None = None) -> tuple[TrainConfig, InitWeights]:
    """`cfg` with the model shape of checkpoint `spec` (a path, or ``"default"``), and the weights to start from.

    `asked` maps MODEL_FIELDS names to the values the user's flags gave (None: not given); one that differs from
    the checkpoint is an error, as is a checkpoint whose encoder config `cfg` cannot reproduce.
    """
    path = default_checkpoint() if spec == DEFAULT_NAME else Path(spec)
    enc_cfg, extra, _ = read_checkpoint(path)
    shape = {k: getattr(enc_cfg, k) for k in MODEL_FIELDS}
    clash = {k: v for k, v in (asked or {}).items() if v is not None and v != shape.get(k, v)}
    if clash:
        raise CheckpointError(f"--init {path}: the checkpoint's encoder has "
                              + ", ".join(f"{k}={shape[k]!r}" for k in clash) + "; the flags ask for "
                              + ", ".join(f"{k}={v!r}" for k, v in clash.items())
                              + " (fine-tuning keeps the checkpoint's shape: drop those flags or --init)")
    n_count = extra.get("n_count", cfg.n_count)
    if not isinstance(n_count, int) or isinstance(n_count, bool) or not 2 <= n_count <= 64:
        raise CheckpointError(f"{path}: extra.n_count = {n_count!r}: expected an integer in [2, 64]")
    try:
        cfg = replace(cfg, **shape, n_count=n_count)
    except ConfigError as exc:
        raise CheckpointError(f"--init {path}: the checkpoint's encoder cannot be trained by this recipe: "
                              f"{exc}") from None
    # the other EncoderConfig fields (channels, expand, conv kernel, ...) must be the ones the recipe builds
    enc, extra = load_checkpoint(path, expected_config=cfg.encoder_config())
    states = {"model": enc.state_dict()}
    sd = extra.get("state_dicts", {})
    for name in ("discriminator", "readout"):
        if name in sd:
            states[name] = _fitting_state(path, name, sd[name], enc.feature_dim, n_count)
    return cfg, InitWeights(path, states)


def _fitting_state(path: Path, name: str, state, feature_dim: int, n_count: int) -> dict:
    """`state` checked by loading it into a fresh module of the shape the run builds (a named error otherwise)."""
    from ..readout import Readout
    from ..temporal_discrimination import TemporalDiscriminator

    module = TemporalDiscriminator(feature_dim) if name == "discriminator" else Readout(feature_dim, n_count)
    try:
        module.load_state_dict(state)
    except (RuntimeError, KeyError, TypeError, AttributeError, ValueError) as exc:
        raise CheckpointError(f"--init {path}: state_dicts.{name} does not fit the model: "
                              f"{' '.join(str(exc).split())[:300]}") from None
    return module.state_dict()
