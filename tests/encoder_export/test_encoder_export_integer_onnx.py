"""step_int8.onnx (the integer graph of onnx_integer.py) against the numpy integer kernel: bit for bit.

Small encoders, a few hundred ticks each (fast). Both sides run free from zero state and feed back their
own states, so a single differing bit in any tensor would propagate into the compared feature and state.
"""

import functools

import numpy as np
import onnx
import pytest
import torch

from encoder_export.calibration import calibration_ranges, tactile_streams
from encoder_export.onnx_integer import build_integer_model
from encoder_export.parity import integer_step_fn, onnx_vs_kernel_lsb, ort_session
from encoder_export.quantize import quantize_encoder
from integer_step import IntegerStep
from integer_step.image_format import FirmwareImage
from tacmamba import EncoderConfig, TacMambaEncoder

TICKS = 300


@functools.lru_cache(maxsize=4)
def _image(revin="streaming", n_channels=1, state_bits=16):
    torch.manual_seed(3)
    cfg = EncoderConfig(d_model=8, n_layers=2, d_state=4, expand=2, revin=revin, n_channels=n_channels)
    enc = TacMambaEncoder(cfg).eval()
    image = quantize_encoder(enc, calibration_ranges(enc, tactile_streams(2, 1200, n_channels, seed=11)),
                             ssm_state_bits=state_bits)
    # a press stream with idle stretches, plus a few samples beyond the +-256 N input saturation
    x = tactile_streams(1, TICKS, n_channels, seed=99)[0].copy()
    x[TICKS // 2] = 300.0
    x[TICKS // 2 + 1] = -300.0
    return image, x


def assert_bit_exact(model: onnx.ModelProto, image: FirmwareImage, x: np.ndarray) -> dict:
    """Raise AssertionError (naming the first differing tick) unless the ONNX model's rollout equals the
    integer kernel's in every feature and state integer."""
    k = IntegerStep(image)
    res = onnx_vs_kernel_lsb(ort_session(model.SerializeToString()), integer_step_fn(k), x, k.feat_scale)
    assert res["feature_lsb"]["max"] == 0 and res["state_lsb"]["max"] == 0, (
        f"integer ONNX differs from the integer kernel from tick {res['first_mismatch_tick']}: feature max "
        f"{res['feature_lsb']['max']} LSB, state max {res['state_lsb']['max']} LSB")
    return res


@pytest.mark.parametrize("revin,n_channels,state_bits", [("streaming", 1, 16), ("none", 1, 16),
                                                         ("streaming", 2, 16), ("streaming", 1, 32)])
def test_integer_onnx_is_bit_exact_with_kernel(revin, n_channels, state_bits):
    image, x = _image(revin, n_channels, state_bits)
    model = build_integer_model(image)
    onnx.checker.check_model(model, full_check=True)
    res = assert_bit_exact(model, image, x)
    assert res["ticks"] == TICKS and res["first_mismatch_tick"] is None


def test_integer_onnx_contract_and_quantized_boundaries():
    image, _ = _image()
    model = build_integer_model(image)
    ins = [(i.name, i.type.tensor_type.elem_type) for i in model.graph.input]
    outs = [o.name for o in model.graph.output]
    T = onnx.TensorProto
    assert ins == [("x", T.FLOAT), ("revin_state", T.INT64), ("conv_state_0", T.INT16), ("ssm_state_0", T.INT16),
                   ("conv_state_1", T.INT16), ("ssm_state_1", T.INT16)]
    assert outs == ["feature"] + [n + "_out" for n, _ in ins[1:]]
    ops = {n.op_type for n in model.graph.node}
    assert {"DequantizeLinear", "Gather", "MatMul", "Mod", "Clip"} <= ops
    assert not ops & {"Sigmoid", "Exp", "Softplus", "Softmax"}        # no float transcendental in the graph
    from integer_step import TickStep

    assert {n.name.split("_")[0] for n in model.graph.node} >= {f"n{int(s)}" for s in TickStep}   # numbered steps
    int8 = [i for i in model.graph.initializer if i.data_type == T.INT8]
    assert len(int8) >= 1 + 2 * 5                                     # embed + 5 weight tensors per layer


def test_a_wrong_constant_is_caught():
    """The check is a real one: an ONNX graph built from an image with one int8 weight changed fails it."""
    image, x = _image()
    bad = dict(image.sections)
    w = np.asarray(bad["L0.in_proj.w"]).copy()
    w[0, 0] = -w[0, 0] if w[0, 0] != 0 else 64
    bad["L0.in_proj.w"] = w
    model = build_integer_model(FirmwareImage(config=image.config, sections=bad))
    with pytest.raises(AssertionError, match="differs from the integer kernel from tick"):
        assert_bit_exact(model, image, x)
    k = IntegerStep(image)
    res = onnx_vs_kernel_lsb(ort_session(model.SerializeToString()), integer_step_fn(k), x, k.feat_scale)
    assert res["feature_lsb"]["max"] > 1
