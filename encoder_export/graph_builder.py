"""The small graph-builder base both hand-built ONNX step graphs share: names, constants, nodes, model writing.

`onnx_integer` (the integer graph `step_int8.onnx`) and `onnx_qdq` (the float-QDQ variant) subclass
`GraphBuilder` with their own primitives. Inside `with g.tick_step(TickStep.X):` every node is named
`n<number>_<Op>_<k>` with the step number of integer_step.tick_steps that the numpy kernels and the generated
C use (outside a step `n_<Op>_<k>`), so a node of the graph can be traced to its step of the spec.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from integer_step.tick_steps import TickStep
from tacbase.atomic_output import atomic_write_bytes

from .errors import ExportError


class GraphBuilder:
    """Node and initializer bookkeeping of one graph. `share_consts`: reuse one initializer for equal small
    constants (shifts, bounds), which keeps the integer graph's file smaller."""

    share_consts = False
    default_dtype = None          # dtype of `const` when none is given (None: the array's own)

    def __init__(self):
        self.nodes: list = []
        self.inits: list = []
        self._n = 0
        self._consts: dict = {}
        self.step: TickStep | None = None

    @contextmanager
    def tick_step(self, step: TickStep):
        """Name the nodes made inside the block `n<step number>_<Op>_<k>`."""
        outer, self.step = self.step, step
        try:
            yield self
        finally:
            self.step = outer

    def name(self, base: str) -> str:
        """A fresh tensor or initializer name `<base>_<k>`."""
        self._n += 1
        return f"{base}_{self._n}"

    def const(self, arr, base: str = "c", dtype=None) -> str:
        """An initializer holding `arr` (as `dtype`, default `default_dtype` or the array's own); returns its name."""
        dtype = dtype if dtype is not None else self.default_dtype
        a = np.array(arr, dtype=dtype, order="C")         # (ascontiguousarray would make scalars 1-d)
        key = (a.dtype.str, a.shape, a.tobytes()) if self.share_consts and a.size <= 64 else None
        if key is not None and key in self._consts:
            return self._consts[key]
        n = self.name(base)
        self.inits.append(numpy_helper.from_array(a, n))
        if key is not None:
            self._consts[key] = n
        return n

    def op(self, op_type: str, inputs, base: str | None = None, n_out: int = 1, **attrs):
        """Append one node; returns its output name (a list of names when n_out > 1)."""
        outs = [self.name(base or op_type.lower()) for _ in range(n_out)]
        prefix = "n_" if self.step is None else f"n{int(self.step)}_"
        self.nodes.append(helper.make_node(op_type, list(inputs), outs, name=self.name(prefix + op_type), **attrs))
        return outs[0] if n_out == 1 else outs

    def output(self, op_type: str, inputs, out: str, **attrs) -> None:
        """A node writing the graph output `out` (a fixed name of the contract)."""
        self.nodes.append(helper.make_node(op_type, list(inputs), [out], name=out + "_" + op_type.lower(), **attrs))

    def state_outputs(self, new_states: dict, in_names: list[str], out_names: list[str]) -> None:
        """Identity nodes from the new state tensors to the `*_out` outputs, in the contract's order."""
        for name, out in zip(in_names, out_names):
            self.nodes.append(helper.make_node("Identity", [new_states[name]], [out], name=out + "_identity"))


def step_graph_model(nodes, initializers, dims: dict, state_types: dict, graph_name: str, doc: str,
                     opset: int, what: str) -> onnx.ModelProto:
    """Wrap a hand-built step graph into a checked model with the contract's signature (onnx_fp32 docstring):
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


def save_model(model: onnx.ModelProto, path) -> None:
    """Write `model` atomically with its weights embedded (no external .onnx.data file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = model.SerializeToString()
    if len(data) > 2**31 - 1:
        raise ExportError(f"{path}: model is {len(data)} bytes, above protobuf's 2 GB limit for embedded weights")
    atomic_write_bytes(path, data)
