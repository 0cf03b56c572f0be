"""The numbered steps of one tick, shared by every implementation of the integer step.

The numpy kernels (`reference.py`, `batched.py`), the ONNX builders (`encoder_export.onnx_integer`,
`encoder_export.onnx_qdq`: node names `n<number>_<Op>_<k>`) and the generated C (`TM_STEP_*` defines in
fw_model_data.h and `TM_STEP_MARK(...)` markers in tacmamba_step.c) use these numbers, so a per-step cost
or a per-step difference means the same code everywhere. Inside a Mamba layer the order is IN_PROJ (after
the pre-norm, which is a NORM step), CONV, X_PROJ_DELTA, SCAN, GATE, OUT_PROJ.
"""

from __future__ import annotations

from enum import IntEnum


class TickStep(IntEnum):
    """One numbered step of the tick; `spec` is its section of QUANTIZATION.md."""

    REVIN = 1           # streaming RevIN and the embedding (spec 5.1, 5.2)
    IN_PROJ = 2         # in_proj -> x, z (5.3 step 2)
    CONV = 3            # causal depthwise conv and SiLU (5.3 steps 3-4)
    X_PROJ_DELTA = 4    # x_proj -> (dr, B, C), dt_proj and softplus -> Delta (5.3 steps 5-6)
    SCAN = 5            # selective scan: decay, state update, y = C h + D x (5.3 steps 7-8; Eq. 2)
    GATE = 6            # y * SiLU(z) (5.3 step 9)
    OUT_PROJ = 7        # out_proj and the residual add (5.3 step 10)
    NORM = 8            # RMSNorm: each layer's pre-norm (5.3 step 1) and the final norm (5.4)

    @property
    def spec(self) -> str:
        return _SPEC[self]

    @property
    def label(self) -> str:
        """The name the reports use: "revin", "in_proj", "conv", "x_proj/delta", "scan", "gate", ..."""
        return self.name.lower().replace("x_proj_delta", "x_proj/delta")


_SPEC = {TickStep.REVIN: "5.1-5.2", TickStep.IN_PROJ: "5.3.2", TickStep.CONV: "5.3.3-4",
         TickStep.X_PROJ_DELTA: "5.3.5-6", TickStep.SCAN: "5.3.7-8", TickStep.GATE: "5.3.9",
         TickStep.OUT_PROJ: "5.3.10", TickStep.NORM: "4 (5.3.1, 5.4)"}
