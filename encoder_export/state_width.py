"""`--ssm-state-bits auto`: pick the SSM state width of an image from its calibrated decays.

Why: an int16 leaky integrator h <- dA h + in cannot follow an element whose change per tick is below half an
LSB. With r = 1 - dA the per-tick decay, an element can freeze up to 0.5 / r LSB away from where the float
state is heading (QUANTIZATION.md 5.5): for the slow modes of a trained encoder (r ~ 1e-4) that dead band is
thousands of LSB and the state error grows through every idle stretch. The int32 variant (state 2^16 finer)
removes it at twice the state RAM.

Rule (measured, not guessed): the image is quantized with the int16 state and the batched integer kernel runs
one calibration stream (>= the deployed history, 10000 ticks by default); its SSM state after the last tick is
compared with the float encoder's (relative error of the concatenated states, the parity report's metric).
Above AUTO_STATE_ERR_LIMIT, half the export's 2 % target (the held-out parity stream and idle stretches longer
than the calibration's can be worse), the image gets the int32 state. The report also gives the dead-band
estimate of the decays,

    r_en  = 1 - exp(-Delta_e |A_en|)            Delta_e: median Delta of inner channel e over the calibration
    db_en = min(0.5 S_en / r_en, max|h_en|)     dead band in real units, at most the element's calibrated range
                                                (S_en = rho_e nu_n, the image's factored state scale)
    ratio = ||db|| / ||max|h|||                 over all elements of all layers

a worst case (every slow element frozen at once) that explains a large measured error but overstates a small one.
"""

from __future__ import annotations

import numpy as np

from .errors import ExportError
from .quantize import state_scales

AUTO_STATE_ERR_LIMIT = 0.01
STATE_HEADROOM = 1.5     # quantize_encoder's default state_headroom


def dead_band_ratio(encoder, ranges: dict, headroom: float = 1.25, state_headroom: float = STATE_HEADROOM) -> dict:
    """{"ratio": float, "per_layer": [float], "slowest_decay_per_tick": float} of the int16 state (module doc)."""
    sd = encoder.state_dict()
    num, den, per_layer, slowest = 0.0, 0.0, [], 1.0
    for li in range(encoder.config.n_layers):
        key = f"L{li}.delta_median"
        if key not in ranges:
            raise ExportError(f"calibration ranges lack {key!r}: calibrate with encoder_export.calibration_ranges")
        a_abs = np.exp(sd[f"layers.{li}.mixer.A_log"].detach().double().numpy())          # (E, N)
        r = -np.expm1(-np.asarray(ranges[key], np.float64)[:, None] * a_abs)              # 1 - dA
        _, _, rho, nu = state_scales(ranges, li, headroom, state_headroom)
        s_ssm = np.outer(rho, nu)
        h = np.asarray(ranges[f"L{li}.ssm"], np.float64)
        db = np.minimum(0.5 * s_ssm / np.maximum(r, 1e-300), h)
        num_l, den_l = float(np.sum(db ** 2)), float(np.sum(h ** 2))
        per_layer.append(float(np.sqrt(num_l / den_l)) if den_l > 0 else 0.0)
        num, den = num + num_l, den + den_l
        slowest = min(slowest, float(r.min()))
    return {"ratio": float(np.sqrt(num / den)) if den > 0 else 0.0, "per_layer": per_layer,
            "slowest_decay_per_tick": slowest}


def int16_state_error(encoder, image16, stream: np.ndarray) -> float:
    """Relative SSM-state error after the last tick of `stream` (L, C) [N]: int16 image vs float encoder."""
    import torch

    from integer_step import IntegerStep

    from .calibration import trace_float

    k = IntegerStep(image16)
    _, st = k.rollout(stream[None])
    deq = k.dequantize_state(st)
    tr = trace_float(encoder, torch.from_numpy(np.asarray(stream, np.float32)[None]))
    hq = np.concatenate([deq[f"ssm_state_{li}"].ravel() for li in range(encoder.config.n_layers)])
    hf = np.concatenate([tr[f"L{li}.ssm"][:, -1].ravel() for li in range(encoder.config.n_layers)])
    nf = float(np.linalg.norm(hf))
    return float(np.linalg.norm(hq - hf) / nf) if nf > 0 else float(np.linalg.norm(hq))


def choose_state_bits(encoder, ranges: dict, requested, stream: np.ndarray, quantize) -> tuple[int, dict]:
    """(state bits, {"requested", "chosen", "reason", "int16_state_rel_err", "dead_band"}) for `requested` in
    (16, 32, "auto"). quantize(bits) -> FirmwareImage; stream (L, C) [N] is a calibration stream."""
    if requested in (16, 32):
        return int(requested), {"requested": int(requested), "chosen": int(requested),
                                "reason": "set by --ssm-state-bits"}
    if requested != "auto":
        raise ExportError(f"ssm_state_bits = {requested!r}: expected 16, 32 or 'auto'")
    err = int16_state_error(encoder, quantize(16), stream)
    bits = 32 if err > AUTO_STATE_ERR_LIMIT else 16
    rel = ">" if bits == 32 else "<="
    reason = (f"int16 state rel. error {err:.4f} after {len(stream)} calibration ticks {rel} limit "
              f"{AUTO_STATE_ERR_LIMIT}")
    return bits, {"requested": "auto", "chosen": bits, "reason": reason, "int16_state_rel_err": err,
                  "calibration_ticks": int(len(stream)), "dead_band": dead_band_ratio(encoder, ranges)}
