"""The pretrained checkpoint shipped in the package and the ``--init`` loader."""

import sys
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib

from tacmamba.checkpoint import CheckpointError
from tacmamba.pretrained import DEFAULT_CHECKPOINT, default_checkpoint, load_init
from tacmamba.train_config import TrainConfig
from tacmamba.training_checkpoint import load_training

ROOT = Path(__file__).resolve().parents[2]


def test_the_shipped_checkpoint_is_small_and_has_the_recipe_shape():
    path = default_checkpoint()
    assert path == DEFAULT_CHECKPOINT and path.stat().st_size < 1 << 20
    enc, head, extra = load_training(path)
    assert (enc.config.d_model, enc.config.n_layers) == (16, 2)
    assert head.n_count == extra["n_count"]


def test_the_checkpoint_is_package_data():
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    assert DEFAULT_CHECKPOINT.name in data["tacmamba.pretrained"]
    assert (DEFAULT_CHECKPOINT.parent / "README.md").is_file()


def test_load_init_takes_the_checkpoints_shape_and_weights():
    cfg, init = load_init("default", TrainConfig(d_model=8, n_layers=1))
    enc, _, _ = load_training(DEFAULT_CHECKPOINT)
    assert cfg.encoder_config() == enc.config
    assert {"model", "readout", "discriminator"} <= set(init.state_dicts)
    with pytest.raises(CheckpointError, match="n_layers=2.*n_layers=3"):
        load_init("default", TrainConfig(), asked={"n_layers": 3})


def test_a_missing_or_broken_init_is_named(tmp_path):
    with pytest.raises(CheckpointError, match="nope.ckpt"):
        load_init(str(tmp_path / "nope.ckpt"), TrainConfig())
    junk = tmp_path / "junk.ckpt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="bad magic"):
        load_init(str(junk), TrainConfig())
