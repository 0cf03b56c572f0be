"""Activation ranges of the float encoder on tactile streams: what the int16 scales are made from.

`trace_float` re-runs the encoder's parallel forward (the same math as TacMambaEncoder.forward,
mamba_block.MambaMixer.forward and revin.RevIN.normalize) and keeps every intermediate tensor the
integer step quantizes, including the SSM state at every tick (via the same linear scan). Tests check
that its feature equals `encoder(x)`, so the ranges belong to the model that is exported.

Calibration streams come from the data stage's task generators (`tactile_data`) or from recordings.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from tacmamba.encoder import TacMambaEncoder
from tacmamba.selective_scan import linear_scan

from .errors import ExportError

# Names of the per-layer tensors whose max |value| becomes a scale; "ssm" and "dx" are per inner channel.
PER_LAYER = ("u", "x", "z", "xc", "xs", "dr", "B", "C", "dtp", "delta", "dx", "ssm", "y", "g", "yg", "o")
# "dx" gets one scale per inner channel (E,), the SSM state one per element (E, N)


@torch.no_grad()
def trace_float(encoder: TacMambaEncoder, x: torch.Tensor) -> dict:
    """x: (batch, L, C) force [N] -> dict of intermediates (float64 numpy), keys:

    "zr" (b*C, L) RevIN output before its affine; "resid" list of (b*C, L, D) residual streams (embed
    out, after each layer); "feat" (b, L, C*D); per layer l: f"L{l}.<name>" for name in PER_LAYER with
    shapes (b*C, L, width) and "ssm" (b*C, L, E, N).
    """
    cfg = encoder.config
    b, length, ch = x.shape
    revin = encoder.revin
    out: dict = {}
    if revin.mode == "streaming":
        # zr before the affine, in float64 like the deployed step
        x64 = x.to(torch.float64)
        mu64, sig64 = _revin_stats64(revin, x64)
        zr = (x64 - mu64) / sig64
        xn = zr.to(x.dtype) * revin.affine_weight + revin.affine_bias
    elif revin.mode == "none":
        zr = x.to(torch.float64)
        xn = x * revin.affine_weight + revin.affine_bias
    else:
        raise ExportError("RevIN mode 'window' has no streaming step; the firmware needs revin='streaming' or 'none'")
    out["zr"] = zr.permute(0, 2, 1).reshape(b * ch, length).numpy()
    h = encoder.embed(xn.permute(0, 2, 1).reshape(b * ch, length, 1))
    resid = [h.double().numpy()]
    for li, layer in enumerate(encoder.layers):
        m = layer.mixer
        u = layer.norm(h)
        xz = m.in_proj(u)
        xi, z = xz.chunk(2, dim=-1)
        xt = xi.transpose(1, 2)
        xpad = torch.cat([xt.new_zeros(b * ch, m.d_inner, m.d_conv - 1), xt], dim=2)
        xc = F.conv1d(xpad, m.conv1d.weight, m.conv1d.bias, groups=m.d_inner).transpose(1, 2)
        xs = F.silu(xc)
        dbc = m.x_proj(xs)
        dr, B, C = torch.split(dbc, [m.dt_rank, m.d_state, m.d_state], dim=-1)
        dtp = m.dt_proj(dr)
        delta = F.softplus(dtp)
        A = -torch.exp(m.A_log)
        dA = torch.exp(delta.unsqueeze(-1) * A)
        dx = delta * xs
        hs = linear_scan(dA, dx.unsqueeze(-1) * B.unsqueeze(2), None, cfg.scan_chunk)   # (b, L, E, N)
        y = torch.einsum("bldn,bln->bld", hs, C) + m.D * xs
        g = F.silu(z)
        yg = y * g
        o = m.out_proj(yg)
        h = h + o
        resid.append(h.double().numpy())
        for name, t in (("u", u), ("x", xi), ("z", z), ("xc", xc), ("xs", xs), ("dr", dr), ("B", B), ("C", C),
                        ("dtp", dtp), ("delta", delta), ("dx", dx), ("ssm", hs), ("y", y), ("g", g),
                        ("yg", yg), ("o", o)):
            out[f"L{li}.{name}"] = t.double().numpy()
    out["resid"] = resid
    feat = encoder.norm_f(h)
    out["feat"] = feat.reshape(b, ch, length, -1).permute(0, 2, 1, 3).reshape(b, length, -1).double().numpy()
    return out


def _revin_stats64(revin, x64: torch.Tensor):
    """(mu, sigma) per tick in float64, as RevIN.step computes them (moments of x - K, bias corrected)."""
    shift = x64[:, :1]
    d = x64 - shift
    one_minus = 1.0 - revin.beta
    inputs = torch.stack([one_minus * d, one_minus * d * d, torch.full_like(d, one_minus)], dim=-1)
    zeros = torch.zeros_like(inputs[:, 0])
    moments = linear_scan(torch.full_like(inputs, revin.beta), inputs, zeros, chunk=256)
    m, q, w = moments.unbind(-1)
    mean_d = m / w
    sigma = revin._sigma(q / w - mean_d * mean_d)
    return mean_d + shift, sigma


def calibration_ranges(encoder: TacMambaEncoder, streams: np.ndarray, batch: int = 4) -> dict:
    """Max |value| of every quantized tensor over `streams` (n, L, C) [N].

    Returns {"zr": float, "resid": float, "feat": float, f"L{l}.{name}": float, except "dx" (E,) and
    "ssm" (E, N) arrays}, plus f"L{l}.delta_median" (E,): the typical Delta per inner channel (for the
    state-width choice, state_width.py).
    """
    streams = np.asarray(streams, dtype=np.float32)
    if streams.ndim != 3 or streams.shape[2] != encoder.config.n_channels:
        raise ExportError(f"calibration streams must be (n, L, n_channels={encoder.config.n_channels}), "
                          f"got {streams.shape}")
    if not np.isfinite(streams).all():
        raise ExportError("calibration streams contain NaN/inf samples")
    ranges: dict = {}
    medians: dict = {}

    def upd(key, val):
        ranges[key] = np.maximum(ranges[key], val) if key in ranges else val

    for i in range(0, streams.shape[0], batch):
        tr = trace_float(encoder, torch.from_numpy(streams[i:i + batch]))
        upd("zr", float(np.abs(tr["zr"]).max()))
        upd("resid", float(max(np.abs(r).max() for r in tr["resid"])))
        upd("feat", float(np.abs(tr["feat"]).max()))
        for li in range(encoder.config.n_layers):
            for name in PER_LAYER:
                t = np.abs(tr[f"L{li}.{name}"])
                if name == "delta":
                    medians.setdefault(f"L{li}.delta_median", []).append(np.median(t, axis=(0, 1)))
                if name == "ssm":
                    upd(f"L{li}.ssm", t.max(axis=(0, 1)))
                elif name == "dx":
                    upd(f"L{li}.dx", t.max(axis=(0, 1)))
                else:
                    upd(f"L{li}.{name}", float(t.max()))
    for key, parts in medians.items():        # median of the per-batch medians: enough for a typical Delta
        ranges[key] = np.median(np.stack(parts), axis=0)
    return ranges


def trained_presses(extra: dict | None) -> str:
    """The button press process a checkpoint was trained on (its train_config.button_presses); "narrow" for a
    fresh encoder or a checkpoint from before the choice existed."""
    tc = extra.get("train_config") if isinstance(extra, dict) else None
    return tc.get("button_presses", "narrow") if isinstance(tc, dict) else "narrow"


def tactile_streams(n: int, length: int, n_channels: int, seed: int, tasks=("button", "fries", "cloth"),
                    button_presses: str = "narrow") -> np.ndarray:
    """n generated 100 Hz force streams (n, length, n_channels) cycling through `tasks` (channels = independent
    episodes of the same task); the button's presses from the `button_presses` process."""
    from tactile_data import GeneratorConfig, generate_batch

    out = np.zeros((n, length, n_channels), np.float32)
    for i in range(n):
        task = tasks[i % len(tasks)]
        gcfg = GeneratorConfig(task=task, length_ticks=max(length, 500), button_presses=button_presses)
        x, _ = generate_batch(gcfg, n_channels, seed + i)
        out[i] = x[:, :length, 0].T
    return out
