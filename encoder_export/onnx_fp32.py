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
from pathlib import Path

import onnx
import torch
from onnx import TensorProto, helper

from tacbase.atomic_output import atomic_write_bytes
from tacmamba.encoder import EncoderState, TacMambaEncoder

from .errors import ExportError


def state_names(n_layers: int) -> list[str]:
    return EncoderState.names(n_layers)


def input_names(n_layers: int) -> list[str]:
    return ["x"] + state_names(n_layers)


def output_names(n_layers: int) -> list[str]:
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
    _atomic_save(model, Path(path))
    return model


def _atomic_save(model: onnx.ModelProto, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    data = model.SerializeToString()
    if len(data) > 2**31 - 1:
        raise ExportError(f"{path}: model is {len(data)} bytes, above protobuf's 2 GB limit for embedded weights")
    atomic_write_bytes(path, data)


def op_types(model: onnx.ModelProto) -> list[str]:
    return sorted({n.op_type for n in model.graph.node})


def step_graph_model(nodes, initializers, dims: dict, state_types: dict, graph_name: str, doc: str,
                     opset: int, what: str) -> onnx.ModelProto:
    """Wrap a hand-built step graph into a checked model with the contract's signature (module docstring):
    x [1, C] float32, revin_state [1, C, 4], conv_state_i [C, E, K-1], ssm_state_i [C, E, N] for each layer,
    outputs feature [1, C*D] float32 then the same states with `_out`. dims: C, D, E, N, K, n_layers;
    state_types: TensorProto element types for "revin", "conv", "ssm". Raises ExportError if onnx.checker
    rejects the model (`what` names it)."""
    C, D, E, N, K, nl = (dims[k] for k in ("C", "D", "E", "N", "K", "n_layers"))
    vi = helper.make_tensor_value_info
    inputs = [vi("x", TensorProto.FLOAT, [1, C]), vi("revin_state", state_types["revin"], [1, C, 4])]
    outputs = [vi("feature", TensorProto.FLOAT, [1, C * D]), vi("revin_state_out", state_types["revin"], [1, C, 4])]
    for li in range(nl):
        for side, suffix in ((inputs, ""), (outputs, "_out")):
            side.append(vi(f"conv_state_{li}{suffix}", state_types["conv"], [C, E, K - 1]))
            side.append(vi(f"ssm_state_{li}{suffix}", state_types["ssm"], [C, E, N]))
    graph = helper.make_graph(nodes, graph_name, inputs, outputs, initializer=initializers)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)], producer_name="encoder_export",
                              doc_string=doc)
    model.ir_version = 10
    try:
        onnx.checker.check_model(model, full_check=True)
    except onnx.checker.ValidationError as exc:
        raise ExportError(f"{what} failed onnx.checker: {exc}") from exc
    return model
