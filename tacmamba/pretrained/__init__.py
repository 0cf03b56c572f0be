"""The pretrained checkpoint shipped inside the package, and ``--init CKPT|default``: where fine-tuning starts.

``default.ckpt`` (beside this file, package data) is a small TacMamba training checkpoint (d_model 16, 2 layers,
encoder + Stage-1 discriminator + count/phase readout) trained on the generated tasks; the command that made it is
in this folder's README. :func:`load_init` turns ``--init`` into the recipe's model shape and the weights a fresh
run starts from.
"""

from __future__ import annotations

from .loader import DEFAULT_CHECKPOINT, DEFAULT_NAME, MODEL_FIELDS, InitWeights, default_checkpoint, load_init

__all__ = ["DEFAULT_CHECKPOINT", "DEFAULT_NAME", "MODEL_FIELDS", "InitWeights", "default_checkpoint", "load_init"]
