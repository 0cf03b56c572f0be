"""The two numpy integer kernels against each other (bit-exact), the one API they share, and one pinned number."""

from __future__ import annotations

import numpy as np
import pytest

from integer_step import IntegerStep, KernelInputError, ReferenceStep, Stream, encode_image, quantize_input
from integer_step.image_layout import flash_weight_bytes, ram_state_bytes


def _forces(n_ticks: int, n_streams: int, n_channels: int, seed: int) -> np.ndarray:
    """(n_streams, n_ticks, n_channels) force [N] from the task generators, with the saturation ends."""
    from tactile_data import GeneratorConfig, generate_batch

    x, _ = generate_batch(GeneratorConfig(task="button", length_ticks=max(n_ticks, 500)), n_streams * n_channels,
                          seed)
    f = x[:, :n_ticks, 0].reshape(n_streams, n_channels, n_ticks).transpose(0, 2, 1).copy()
    f[0, n_ticks // 2] = 300.0                      # beyond +-256 N: the Q12 input saturates
    f[-1, n_ticks // 2 + 1] = -300.0
    return f


@pytest.mark.parametrize("which", ["default_image", "tiny_image"])
def test_reference_and_batched_agree_bit_for_bit(which, request):
    image = request.getfixturevalue(which)
    ref, bat = ReferenceStep(image), IntegerStep(image)
    xq = quantize_input(_forces(400, 3, image.config["n_channels"], seed=5))
    s_r, s_b = ref.init_state(3), bat.init_state(3)
    for t in range(xq.shape[1]):
        f_r, s_r = ref.step(xq[:, t], s_r)
        f_b, s_b = bat.step(xq[:, t], s_b)
        np.testing.assert_array_equal(f_r, f_b, err_msg=f"tick {t}")
    np.testing.assert_array_equal(s_r.revin, s_b.revin)
    for a, b in zip(s_r.ssm + s_r.conv, s_b.ssm + s_b.conv):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)


def test_int32_state_and_two_channels_agree(tiny_encoder):
    import torch

    from encoder_export.calibration import calibration_ranges, tactile_streams
    from encoder_export.quantize import quantize_encoder
    from tacmamba import EncoderConfig, TacMambaEncoder

    torch.manual_seed(2)
    enc = TacMambaEncoder(EncoderConfig(d_model=8, n_layers=1, d_state=4, n_channels=2, revin="none")).eval()
    img = quantize_encoder(enc, calibration_ranges(enc, tactile_streams(2, 600, 2, seed=0)), ssm_state_bits=32)
    ref, bat = ReferenceStep(img), IntegerStep(img)
    xq = quantize_input(_forces(200, 2, 2, seed=9))
    f_r, _ = ref.rollout(xq * 2.0 ** -12)
    f_b, st = bat.rollout(xq * 2.0 ** -12)
    np.testing.assert_array_equal(f_r, f_b)
    assert st.ssm[0].dtype == np.int32 and st.ssm[0].shape == (4, img.config["d_inner"], 4)


def test_step_leaves_its_state_and_stream_keeps_one(tiny_image):
    k = IntegerStep(tiny_image)
    st = k.init_state(1)
    before = st.copy()
    f, st2 = k.step(np.array([[4096]], np.int32), st)
    np.testing.assert_array_equal(st.revin, before.revin)          # the input state is not modified
    assert f.shape == (1, k.n_out) and f.dtype == np.int16
    s = Stream(ReferenceStep(tiny_image))
    np.testing.assert_array_equal(s.step([4096]), f[0])
    s.reset()
    np.testing.assert_array_equal(s.step(np.array([4096])), f[0])


def test_reference_has_no_float_in_the_tick_path(tiny_image, monkeypatch):
    k = ReferenceStep(tiny_image)
    st = k.init_state(1)

    def poisoned(*a, **kw):
        raise AssertionError("np.sqrt called in the integer tick path")

    monkeypatch.setattr(np, "sqrt", poisoned)
    f, st = k.step(np.array([[4096]], np.int32), st)
    f, st = k.step(np.array([[-9000]], np.int32), st)
    assert f.dtype == np.int16 and st.revin.dtype == np.int64 and all(s.dtype == np.int16 for s in st.ssm)


@pytest.mark.parametrize("x, needle", [
    (np.array([[1 << 20]], np.int32), "21-bit"),
    (np.array([[1.5]]), "integer Q12"),
    (np.array([[1, 2]], np.int32), "n_channels=1"),
])
def test_bad_tick_input_is_a_named_error(tiny_image, x, needle):
    for kernel in (ReferenceStep(tiny_image), IntegerStep(tiny_image)):
        with pytest.raises(KernelInputError, match=needle):
            kernel.step(x, kernel.init_state(1))
    with pytest.raises(KernelInputError, match="finite"):
        quantize_input([float("nan")])


def test_sizes(default_image):
    assert ram_state_bytes(default_image) == 32 + 2 * 2 * 32 * (3 + 16)
    assert 10_000 < flash_weight_bytes(default_image) < 40_000


def test_pinned_default_image_and_feature(default_image):
    """Regression pin of the export stage. Changes when the quantizer, the calibration data, the encoder's
    initialisation, the image format or the integer arithmetic change; update the numbers only on purpose
    (and say why in the commit).

    Not pinned: the image's CRC. Its float sections (the dequantisation scales) come from a float calibration
    whose last bits differ between CPU / library stacks (the same code gave two CRCs on two machines), while the
    integer step below gave the same numbers on both; the scales are pinned to a relative 1e-5 instead."""
    from encoder_export.calibration import tactile_streams

    blob = encode_image(default_image)
    assert (len(blob), len(default_image.sections)) == (33072, 109)
    np.testing.assert_allclose(default_image.sections["act.scales"][:4],
                               [1.3182213e-05, 8.9464020e-06, 6.8840159e-06, 3.5384094e-04], rtol=1e-5)
    np.testing.assert_allclose(default_image.sections["L1.ssm.nu"][:3], [1.0, 0.18994449, 0.17626619], rtol=1e-5)
    k = IntegerStep(default_image)
    xq = quantize_input(tactile_streams(1, 300, 1, seed=7)[0])
    st = k.init_state(1)
    for t in range(300):
        f, st = k.step(xq[t:t + 1], st)
    assert f[0, :4].tolist() == [6888, 9364, -4952, -7099]
    assert int(st.ssm[1].astype(np.int64).sum()) == 59596
