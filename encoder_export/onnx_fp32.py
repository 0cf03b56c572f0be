"""Float export of the encoder step through torch.onnx.export, with the state as explicit named tensors.

Graph signature (batch 1, shapes for config (D, E, N, K, C, n_layers)):

    inputs : x [1, C] float32 force [N], revin_state [1, C, 4] float64 (m, q, w, K of x - K),
             conv_state_{i} [C, E, K-1] float32, ssm_state_{i} [C, E, N] float32 for i in 0..n_layers-1,
             in EncoderState.tensors() order (revin, conv_0, ssm_0, conv_1, ssm_1, ...)
    outputs: feature [1, C*D] float32, then revin_state_out, conv_state_{i}_out, ssm_state_{i}_out in the
             same order.

The RevIN moments stay float64, as in the torch encoder (see tacmamba/revin.py for why float32 drifts).
Weights are embedded (no external .onnx.data file).
"""

from __future__ import annotations

import io
import warnings

import onnx
import torch

from tacmamba.encoder import EncoderState, TacMambaEncoder

from .errors import ExportError
from .graph_builder import save_model


def state_names(n_layers: int) -> list[str]:
    """State tensor names in EncoderState order: revin_state, conv_state_0, ssm_state_0, conv_state_1, ..."""
    return EncoderState.names(n_layers)


def input_names(n_layers: int) -> list[str]:
    """Step-model inputs: "x" then the state names."""
    return ["x"] + state_names(n_layers)


def output_names(n_layers: int) -> list[str]:
    """Step-model outputs: "feature" then each state name with "_out"."""
    return ["feature"] + [n + "_out" for n in state_names(n_layers)]


class StepModule(torch.nn.Module):
    """(x_t, *state tensors) -> (feature, *new state tensors): the encoder step with a flat signature."""

    def __init__(self, encoder: TacMambaEncoder):
        super().__init__()
        self.encoder = encoder

    def forward(self, x, *states):
        feat, st = self.encoder.step(x, EncoderState.from_tensors(states))
        return (feat, *st.tensors())


def export_fp32(encoder: TacMambaEncoder, path) -> onnx.ModelProto:
    """Export the step to `path` (written atomically) and return the checked model."""
    encoder = encoder.eval()
    cfg = encoder.config
    if cfg.revin == "window":
        raise ExportError("revin = 'window' has no per-tick step; export needs revin = 'streaming' or 'none'")
    state = encoder.init_state(1)
    x = torch.zeros(1, cfg.n_channels)
    module = StepModule(encoder)
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(module, (x, *state.tensors()), buf, input_names=input_names(cfg.n_layers),
                          output_names=output_names(cfg.n_layers), opset_version=18, dynamo=False)
    model = onnx.load_model_from_string(buf.getvalue())
    onnx.checker.check_model(model, full_check=True)
    save_model(model, path)
    return model


def op_types(model: onnx.ModelProto) -> list[str]:
    """Sorted distinct op types of the model's graph."""
    return sorted({n.op_type for n in model.graph.node})

