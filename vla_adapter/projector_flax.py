"""The projector's weights in flax nnx's layout, for putting `TactileProjector` inside openpi's JAX pi0.5.

openpi's JAX models are flax nnx modules; a `TactileProjector` trained here (torch) moves there as six arrays.
The mapping, one line per parameter (docs/openpi_integration.md shows the nnx module it fills):

    torch                      flax nnx                    note
    norm.weight   (D,)         norm/scale   (D,)           nnx.LayerNorm(D, epsilon=1e-5): flax's default is 1e-6
    norm.bias     (D,)         norm/bias    (D,)
    fc1.weight    (H, D)       fc1/kernel   (D, H)         torch stores (out, in), flax (in, out)
    fc1.bias      (H,)         fc1/bias     (H,)
    fc2.weight    (T*W, H)     fc2/kernel   (H, T*W)
    fc2.bias      (T*W,)       fc2/bias     (T*W,)

and between fc1 and fc2 the exact GELU, ``nnx.gelu(x, approximate=False)`` (flax's default is the tanh form).

`flax_forward` computes the projection the way that nnx module does, in numpy: JAX is not a dependency of this
project (it is openpi's), so the layout is checked against torch here without it. A round trip through the NPZ
file gives back the same torch weights bit for bit.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import torch
from scipy.special import erf

from tacbase.atomic_output import atomic_write_bytes
from vla_adapter.errors import VlaAdapterError
from vla_adapter.projector import ProjectorConfig, TactileProjector

LAYER_NORM_EPSILON = 1e-5  # torch.nn.LayerNorm's default, which the nnx module must be built with
# flax key -> (torch key, transpose)
FLAX_TO_TORCH = {
    "norm/scale": ("norm.weight", False),
    "norm/bias": ("norm.bias", False),
    "fc1/kernel": ("fc1.weight", True),
    "fc1/bias": ("fc1.bias", False),
    "fc2/kernel": ("fc2.weight", True),
    "fc2/bias": ("fc2.bias", False),
}


def to_flax_params(projector: TactileProjector) -> dict[str, np.ndarray]:
    """The projector's weights as float32 arrays under their flax nnx names (table in the module docstring)."""
    sd = projector.state_dict()
    out = {}
    for fk, (tk, transpose) in FLAX_TO_TORCH.items():
        a = sd[tk].detach().cpu().numpy().astype(np.float32)
        out[fk] = np.ascontiguousarray(a.T if transpose else a)
    return out


def from_flax_params(params: dict[str, np.ndarray], embed_width: int, source: str = "flax params") \
        -> TactileProjector:
    """A TactileProjector (eval mode) holding `params` (flax nnx names, shapes as in the module docstring).
    `embed_width` W splits fc2's T*W outputs into tokens. Missing keys or shapes that do not chain raise
    VlaAdapterError naming `source`."""
    missing = [k for k in FLAX_TO_TORCH if k not in params]
    if missing:
        raise VlaAdapterError(f"{source}: missing {missing}; expected the keys {list(FLAX_TO_TORCH)}")
    p = {k: np.asarray(params[k]) for k in FLAX_TO_TORCH}
    d, hidden = p["fc1/kernel"].shape if p["fc1/kernel"].ndim == 2 else (None, None)
    if d is None or p["fc2/kernel"].ndim != 2 or p["fc2/kernel"].shape[0] != hidden:
        raise VlaAdapterError(f"{source}: fc1/kernel {p['fc1/kernel'].shape} and fc2/kernel {p['fc2/kernel'].shape} "
                              "do not chain as (D, H) and (H, T*W)")
    out = p["fc2/kernel"].shape[1]
    if embed_width < 1 or out % embed_width:
        raise VlaAdapterError(f"{source}: fc2 has {out} outputs, not a multiple of embed_width {embed_width}")
    cfg = ProjectorConfig(state_dim=int(d), embed_width=int(embed_width), n_tokens=out // embed_width,
                          hidden_dim=int(hidden))
    proj = TactileProjector(cfg)
    sd = {}
    for fk, (tk, transpose) in FLAX_TO_TORCH.items():
        a = p[fk].T if transpose else p[fk]
        sd[tk] = torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))
    try:
        proj.load_state_dict(sd)
    except RuntimeError as exc:
        raise VlaAdapterError(f"{source}: {str(exc).splitlines()[0]}") from None
    return proj.eval()


def flax_forward(params: dict[str, np.ndarray], h: np.ndarray, n_tokens: int = 1) -> np.ndarray:
    """What the nnx module computes: h (B, D) float -> tokens (B, n_tokens, W) float32 (valid rows only; the
    mask is the caller's, as in TactileProjector)."""
    x = np.asarray(h, dtype=np.float32)
    mu = x.mean(-1, keepdims=True)
    var = ((x - mu) ** 2).mean(-1, keepdims=True)
    x = (x - mu) / np.sqrt(var + LAYER_NORM_EPSILON) * params["norm/scale"] + params["norm/bias"]
    z = x @ params["fc1/kernel"] + params["fc1/bias"]
    z = 0.5 * z * (1.0 + erf(z / np.sqrt(2.0)))
    z = z @ params["fc2/kernel"] + params["fc2/bias"]
    return z.reshape(x.shape[0], n_tokens, -1).astype(np.float32)


def save_flax_npz(projector: TactileProjector, path: str | os.PathLike) -> Path:
    """Write the flax-layout weights to an NPZ file (atomic; `np.load(path)` gives the six arrays by name, plus
    `embed_width`)."""
    buf = io.BytesIO()
    np.savez(buf, embed_width=np.int64(projector.config.embed_width), **to_flax_params(projector))
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path


def load_flax_npz(path: str | os.PathLike) -> TactileProjector:
    """The TactileProjector of an NPZ written by `save_flax_npz` (or by the JAX side with the same names)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            params = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise VlaAdapterError(f"{path}: no such file") from None
    except (OSError, ValueError) as exc:
        raise VlaAdapterError(f"{path}: not a readable NPZ file ({exc})") from None
    if "embed_width" not in params:
        raise VlaAdapterError(f"{path}: no 'embed_width' entry; expected a file written by save_flax_npz")
    return from_flax_params(params, int(params["embed_width"]), source=str(path))
