"""Calibration, quantizer, numpy integer kernel and the QDQ ONNX model on a tiny encoder (fast)."""

import functools

import numpy as np
import onnx
import pytest
import torch

from encoder_export.calibration import calibration_ranges, tactile_streams, trace_float
from encoder_export.errors import ProfileError
from encoder_export.firmware_profile import FirmwareProfile, check_config
from encoder_export.onnx_qdq import build_qdq_model
from encoder_export.parity import ort_rollout, ort_session, quantized_metrics, torch_rollout
from encoder_export.quantize import quantize_encoder
from integer_step import IntegerStep, QuantizationError, quantize_input
from integer_step.image_format import decode_image, encode_image
from tacmamba import EncoderConfig, TacMambaEncoder

TINY = EncoderConfig(d_model=8, n_layers=2, d_state=4, expand=2)


@functools.lru_cache(maxsize=2)
def _setup(n_channels=1):
    torch.manual_seed(3)
    enc = TacMambaEncoder(EncoderConfig(**{**TINY.to_dict(), "n_channels": n_channels})).eval()
    cal = tactile_streams(2, 1200, n_channels, seed=11)
    image = quantize_encoder(enc, calibration_ranges(enc, cal))
    test = tactile_streams(1, 600, n_channels, seed=99)[0]
    return enc, image, test


def test_trace_matches_encoder_forward():
    enc, _, test = _setup()
    tr = trace_float(enc, torch.from_numpy(test[None]))
    with torch.no_grad():
        ref = enc(torch.from_numpy(test[None])).numpy()
    np.testing.assert_allclose(tr["feat"], ref, atol=2e-5)


def test_image_survives_serialisation_and_kernel_is_deterministic():
    enc, image, test = _setup()
    back = decode_image(encode_image(image))
    k1, k2 = IntegerStep(image), IntegerStep(back)
    xq = quantize_input(test[:50])
    s1, s2 = k1.init_state(), k2.init_state()
    for t in range(50):
        before = s1.copy()
        f1, s1n = k1.step(xq[t:t + 1], s1)
        np.testing.assert_array_equal(s1.revin, before.revin)       # step does not modify its input state
        f2, s2 = k2.step(xq[t:t + 1], s2)
        np.testing.assert_array_equal(f1, f2)
        assert f1.dtype == np.int16
        s1 = s1n


def test_integer_kernel_tracks_float():
    enc, image, test = _setup()
    k = IntegerStep(image)
    f_f, s_f = torch_rollout(enc, test)
    f_q, st = k.rollout(test[None])
    ds = k.dequantize_state(st)
    s_last = [None, ds["conv_state_0"], ds["ssm_state_0"], ds["conv_state_1"], ds["ssm_state_1"]]
    m = quantized_metrics(f_q[0], s_last, f_f, s_f[-1], 2)
    assert m["state_rel_err"] < 0.02 and m["state_cosine"] > 0.999
    assert m["feature_rel_err_max"] < 0.02


def test_batch_and_channels_are_independent():
    enc, image, _ = _setup(n_channels=2)
    k = IntegerStep(image)
    x = tactile_streams(2, 120, 2, seed=5)
    fb, _ = k.rollout(x)
    f0, _ = k.rollout(x[:1])
    np.testing.assert_array_equal(fb[:1], f0)                # batch rows do not interact
    # channel independence: with equal RevIN affines (as initialised) the two channels run the same
    # integer network, so swapping the input channels swaps the feature halves exactly
    fs, _ = k.rollout(x[:1, :, ::-1].copy())
    D = TINY.d_model
    np.testing.assert_array_equal(fs[0, :, :D], f0[0, :, D:])
    np.testing.assert_array_equal(fs[0, :, D:], f0[0, :, :D])


def test_float_qdq_variant_checks_runs_and_is_close_to_integer_kernel():
    """step_qdq_float.onnx (float ops between Q/DQ): close to, not bit-exact with, the kernel (that is
    step_int8.onnx, tested in test_encoder_export_integer_onnx.py)."""
    enc, image, test = _setup()
    model = build_qdq_model(image)
    onnx.checker.check_model(model, full_check=True)
    ops = {n.op_type for n in model.graph.node}
    assert {"QuantizeLinear", "DequantizeLinear", "MatMul"} <= ops
    w_int8 = [i for i in model.graph.initializer if i.data_type == onnx.TensorProto.INT8]
    assert len(w_int8) >= 2 * 5
    assert [i.name for i in model.graph.input][:2] == ["x", "revin_state"]
    sess = ort_session(model.SerializeToString())
    f_o, s_o = ort_rollout(sess, enc, test)
    f_f, s_f = torch_rollout(enc, test)
    m = quantized_metrics(f_o, s_o[-1], f_f, s_f[-1], 2)
    assert m["state_rel_err"] < 0.02
    k = IntegerStep(image)
    f_q, _ = k.rollout(test[None])
    lsb = np.abs(np.round(f_q[0] / k.feat_scale) - np.round(f_o / k.feat_scale))
    assert np.median(lsb) <= 8 and np.mean(lsb) < 12      # LUT vs exact functions, 1-LSB tie rounding, feedback


def test_profile_rejects_what_firmware_cannot_hold():
    with pytest.raises(ProfileError, match="revin = 'window'"):
        check_config(EncoderConfig(revin="window"))
    with pytest.raises(ProfileError, match="d_model = 16 exceeds"):
        check_config(EncoderConfig(), FirmwareProfile(max_d_model=8))
    with pytest.raises(ProfileError, match="RAM"):
        check_config(EncoderConfig(d_model=256, n_layers=4), FirmwareProfile(max_d_inner=1023))
    with pytest.raises(ProfileError, match="d_inner"):
        check_config(EncoderConfig(d_model=600, expand=2))


def test_accuracy_drop_with_fitted_readout():
    enc, image, _ = _setup()
    from encoder_export.onnx_qdq import build_qdq_model
    from encoder_export.readout_eval import accuracy_drop

    res = accuracy_drop(enc, ort_session(build_qdq_model(image).SerializeToString()), IntegerStep(image), {},
                        n_train=2, n_test=1, length=600)
    assert res["readout"].startswith("ridge") and res["queries"] == len(range(100, 600, 25))
    assert abs(res["accuracy_drop_points"] - 100 * (res["accuracy_float"] - res["accuracy_int8_onnx"])) < 1e-9


def test_int32_state_variant_tracks_float_and_qdq():
    enc, _, test = _setup()
    cal = tactile_streams(2, 1200, 1, seed=11)
    image = quantize_encoder(enc, calibration_ranges(enc, cal), ssm_state_bits=32)
    assert image.config["state_bits"] == 32
    k = IntegerStep(image)
    assert k.init_state().ssm[0].dtype == np.int32
    f_f, s_f = torch_rollout(enc, test)
    f_q, st = k.rollout(test[None])
    ds = k.dequantize_state(st)
    s_last = [None, ds["conv_state_0"], ds["ssm_state_0"], ds["conv_state_1"], ds["ssm_state_1"]]
    m = quantized_metrics(f_q[0], s_last, f_f, s_f[-1], 2)
    assert m["state_rel_err"] < 0.02
    f_o, s_o = ort_rollout(ort_session(build_qdq_model(image).SerializeToString()), enc, test)
    mo = quantized_metrics(f_o, s_o[-1], f_f, s_f[-1], 2)
    assert mo["state_rel_err"] < 0.02
    with pytest.raises(QuantizationError, match="ssm_state_bits = 8"):
        quantize_encoder(enc, calibration_ranges(enc, cal), ssm_state_bits=8)


def test_auto_state_width_follows_the_measured_int16_drift(tiny_encoder, monkeypatch):
    import encoder_export.state_width as sw

    cal = tactile_streams(1, 800, 1, seed=4)
    ranges = calibration_ranges(tiny_encoder, cal)
    assert ranges["L0.delta_median"].shape == (tiny_encoder.config.d_inner,)

    def quantize(bits):
        return quantize_encoder(tiny_encoder, ranges, ssm_state_bits=bits)

    err = sw.int16_state_error(tiny_encoder, quantize(16), cal[0])
    assert 0.0 < err < 0.5
    for limit, want in ((err * 0.5, 32), (err * 2.0, 16)):
        monkeypatch.setattr(sw, "AUTO_STATE_ERR_LIMIT", limit)
        bits, info = sw.choose_state_bits(tiny_encoder, ranges, "auto", cal[0], quantize)
        assert bits == want and info["chosen"] == want and info["requested"] == "auto"
        assert info["int16_state_rel_err"] == pytest.approx(err) and "calibration ticks" in info["reason"]
        assert info["dead_band"]["ratio"] >= 0.0
    assert sw.choose_state_bits(tiny_encoder, ranges, 16, cal[0], quantize)[0] == 16


def test_a_delta_at_the_q26_limit_saturates_and_beyond_it_is_refused():
    import json

    from encoder_export.quantize import DTP_MAX_CLIP, DTP_SATURATION

    enc, _, test = _setup()
    ranges = dict(calibration_ranges(enc, tactile_streams(2, 1200, 1, seed=11)))
    # a layer whose pre-softplus Delta reached 31.9 in calibration (as a trained checkpoint's did): the int16 dtp
    # saturates at DTP_SATURATION instead of range x headroom, so Delta stays inside Q26's 32
    ranges["L1.dtp"] = 31.9
    image = quantize_encoder(enc, ranges)
    meta = json.loads(bytes(image.sections["meta.json"]).decode())
    assert meta["act_scales"]["L1.dtp"] == pytest.approx(DTP_SATURATION / 32767)
    assert meta["scan_split"]["L1"]["dtp_saturated_at"] == DTP_SATURATION
    assert "dtp_saturated_at" not in meta["scan_split"]["L0"]
    feats, _ = IntegerStep(image).rollout(test[None])
    assert np.all(np.isfinite(feats))
    ranges["L1.dtp"] = DTP_MAX_CLIP * DTP_SATURATION + 1.0
    with pytest.raises(QuantizationError, match="L1.dtp"):
        quantize_encoder(enc, ranges)
