"""The one API of the integer step: the state type, the input conversion, and the base both kernels share.

Two kernels implement QUANTIZATION.md section 5 behind this API (as TFLite Micro keeps reference and
optimized kernels): `reference.ReferenceStep`, one row at a time with loops shaped like the generated C and
no float at all, and `batched.IntegerStep`, vectorised over rows for long rollouts over many episodes. The
tests require them to agree bit for bit. Both take the image once (validated by `image_layout.validate_image`)
and then

    st = kernel.init_state(batch)                    # zeros: w = 0 marks a fresh RevIN
    feat_q, st = kernel.step(x_q, st)                # x_q (batch, C) int32 Q12 N -> feat_q (batch, C*D) int16
    real = feat_q * kernel.feat_scale                # feature in the float encoder's units

`step` never modifies the state it is given. `Stream` wraps a kernel for one stream with the state inside
(what a firmware loop calls once per tick).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import KernelInputError
from .fixed_point import I64, round_half_away, sat
from .image_format import FirmwareImage
from .image_layout import act_scale, validate_image

INPUT_FRAC_BITS = 12
INPUT_BITS = 21          # Q12 force saturates to 21 bits: +-256 N


def quantize_input(force_N, frac_bits: int = INPUT_FRAC_BITS) -> np.ndarray:
    """Force [N], any shape -> int32 Q12 of the same shape (round half away from zero, saturated to 21 bits =
    +-256 N): the host / ADC conversion, the only float in the data path. NaN/inf is a KernelInputError."""
    f = np.asarray(force_N, dtype=np.float64)
    if not np.isfinite(f).all():
        raise KernelInputError("quantize_input: force samples must be finite (got NaN/inf)")
    return sat(round_half_away(f * (1 << frac_bits)), INPUT_BITS).astype(np.int32)


@dataclass
class IntegerState:
    """The firmware's RAM for `rows` = batch * n_channels independent rows (channel-minor: row b*C + c).

    revin: (rows, 4) int64 = (m Q32 N, q Q30 N^2, w Q30, K Q12 N), the streaming RevIN moments of x - K;
    conv:  n_layers x (rows, E, K-1) int16, the last K-1 in_proj x values per inner channel;
    ssm:   n_layers x (rows, E, N) int16 (int32 for state_bits 32, 2^16 finer), the SSM state h.
    """

    revin: np.ndarray
    conv: list
    ssm: list

    def copy(self) -> IntegerState:
        """A deep copy (the kernels' step() works on one, so the caller's state is never modified)."""
        return IntegerState(self.revin.copy(), [c.copy() for c in self.conv], [s.copy() for s in self.ssm])


class StepKernel:
    """Shared part of the two integer kernels: image check, sizes, state, dequantization, rollout.

    Size names (glossary in integer_step/__init__.py): D d_model, E d_inner, N d_state, K d_conv, R dt_rank,
    C n_channels.
    """

    name = "integer step"

    def __init__(self, image: FirmwareImage):
        validate_image(image, "firmware image")
        self.image = image
        c = image.config
        self.D, self.E, self.N, self.K = (int(c[k]) for k in ("d_model", "d_inner", "d_state", "d_conv"))
        self.R, self.C, self.n_layers = int(c["dt_rank"]), int(c["n_channels"]), int(c["n_layers"])
        self.revin_mode = int(c["revin_mode"])
        self.state_bits = int(c["state_bits"])
        self.state_dtype = np.int16 if self.state_bits == 16 else np.int32
        self.n_out = self.C * self.D
        # int64 copies of every integer section: the spec computes in int64
        self.s = {k: np.asarray(v).astype(I64) for k, v in image.sections.items()
                  if np.asarray(v).dtype.kind in "iu" and k != "meta.json"}
        self.feat_scale = act_scale(image, "feat")

    def init_state(self, batch: int = 1) -> IntegerState:
        """All-zero state for `batch` streams (rows = batch * C)."""
        rows = int(batch) * self.C
        return IntegerState(revin=np.zeros((rows, 4), I64),
                            conv=[np.zeros((rows, self.E, self.K - 1), np.int16) for _ in range(self.n_layers)],
                            ssm=[np.zeros((rows, self.E, self.N), self.state_dtype) for _ in range(self.n_layers)])

    def _check_input(self, x_q, state: IntegerState) -> np.ndarray:
        x_q = np.asarray(x_q)
        if x_q.ndim != 2 or x_q.shape[1] != self.C or x_q.dtype.kind not in "iu":
            raise KernelInputError(f"{type(self).__name__}.step: x_q must be integer Q12 force of shape (batch, "
                                   f"n_channels={self.C}), got {x_q.dtype} array of shape {x_q.shape}")
        x = x_q.astype(I64)
        if ((x < -(1 << (INPUT_BITS - 1))) | (x >= (1 << (INPUT_BITS - 1)))).any():
            raise KernelInputError(f"{type(self).__name__}.step: Q12 input outside the 21-bit range "
                                   f"[-2^20, 2^20 - 1]: {x_q.ravel()[:8].tolist()}")
        if state.revin.shape[0] != x_q.shape[0] * self.C:
            raise KernelInputError(f"{type(self).__name__}.step: state has {state.revin.shape[0]} rows, x_q of "
                                   f"shape {x_q.shape} needs {x_q.shape[0] * self.C}")
        return x

    def step(self, x_q, state: IntegerState) -> tuple[np.ndarray, IntegerState]:
        """x_q (batch, C) int32 Q12 force -> (feature int16 (batch, C*D), new state). `state` is not modified."""
        raise NotImplementedError

    def dequantize_state(self, state: IntegerState) -> dict:
        """Real-valued conv and SSM states: {"conv_state_{l}": (rows, E, K-1), "ssm_state_{l}": (rows, E, N)}
        float64, in the float encoder's units (for comparisons with the float step)."""
        out = {}
        fine = 2.0 ** -16 if self.state_bits == 32 else 1.0
        for li in range(self.n_layers):
            out[f"conv_state_{li}"] = state.conv[li] * act_scale(self.image, f"L{li}.x")
            out[f"ssm_state_{li}"] = state.ssm[li] * (np.asarray(self.image[f"L{li}.ssm.scale"], np.float64)[None]
                                                      * fine)
        return out

    def rollout(self, force_N: np.ndarray, state: IntegerState | None = None, record_states: bool = False):
        """force_N (batch, L, C) [N] -> (features float64 (batch, L, C*D) in real units, final state
        [, per-tick list of dequantize_state dicts])."""
        force_N = np.asarray(force_N)
        xq = quantize_input(force_N)
        st = self.init_state(force_N.shape[0]) if state is None else state
        feats = np.zeros((force_N.shape[0], force_N.shape[1], self.n_out), np.float64)
        rec = []
        for t in range(force_N.shape[1]):
            f, st = self.step(xq[:, t], st)
            feats[:, t] = f * self.feat_scale
            if record_states:
                rec.append(self.dequantize_state(st))
        return (feats, st, rec) if record_states else (feats, st)


class Stream:
    """One stream through a kernel with the state kept inside: what the firmware loop calls once per tick."""

    def __init__(self, kernel: StepKernel):
        self.kernel = kernel
        self.n_out = kernel.n_out
        self.reset()

    def reset(self) -> None:
        """Zero the state (a fresh RevIN on the next tick)."""
        self.state = self.kernel.init_state(1)

    def step(self, x_q12) -> np.ndarray:
        """x_q12: C integer Q12 samples (one per channel) -> feature int16 (C*D,). Advances the state."""
        x = np.atleast_1d(np.asarray(x_q12))
        feat, self.state = self.kernel.step(x.reshape(1, -1), self.state)
        return feat[0]
