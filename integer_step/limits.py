"""Size limits of the integer step: the largest model the spec's int64 bounds and the C kernel's tables hold.

Every reader of a user-controlled size (the image header, a config to quantize, a budget sweep) checks it
against these BEFORE allocating anything. Raising a limit means re-deriving the bounds of QUANTIZATION.md
section 1 for the new size, not just editing the number.
"""

from __future__ import annotations

MAX_D_MODEL = 1023      # in_proj accumulates D int8 x int16 products: |acc| < 2^32, as M31 requantisation needs
MAX_D_INNER = 1023      # x_proj / out_proj accumulate E products: the same bound
MAX_D_STATE = 256       # per-element state tables [E, N]
MAX_DT_RANK = 256
MAX_D_CONV = 16         # MIN_D_CONV = 2: the kernel needs a conv state
MIN_D_CONV = 2
MAX_LAYERS = 16
MAX_CHANNELS = 16
MAX_IMAGE_BYTES = 64 * 1024 * 1024     # a firmware image larger than this is refused before it is read

# config word -> (lowest, highest) accepted value (d_inner and dt_rank follow from d_model in the encoder, but
# the image states them and the kernels trust the header, so each is checked on its own)
SIZE_LIMITS = {
    "d_model": (1, MAX_D_MODEL),
    "d_inner": (1, MAX_D_INNER),
    "d_state": (1, MAX_D_STATE),
    "dt_rank": (1, MAX_DT_RANK),
    "d_conv": (MIN_D_CONV, MAX_D_CONV),
    "n_layers": (1, MAX_LAYERS),
    "n_channels": (1, MAX_CHANNELS),
}
