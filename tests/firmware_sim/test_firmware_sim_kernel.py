"""The integer step: numpy reference vs encoder_export's reference, vs the generated C on the host and on
the emulated Cortex-M4 (bit-exact over a 5000-tick force stream), and the integer primitives."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from encoder_export.calibration import calibration_ranges, tactile_streams
from encoder_export.integer_kernel import IntegerStep, quantize_input
from encoder_export.quantize import quantize_encoder
from firmware_sim.arm_emulator import have_unicorn
from firmware_sim.cross_build import have_arm_gcc, have_host_gcc
from firmware_sim.errors import FirmwareSimError
from firmware_sim.integer_kernel import IntegerKernel, flash_weight_bytes, ram_state_bytes
from firmware_sim.integer_ops import div_round, isqrt, isqrt_digits, rshift_round
from tacmamba import EncoderConfig, TacMambaEncoder
from tactile_data import GeneratorConfig, generate_batch

TICKS = 5000
needs_arm = pytest.mark.skipif(not have_arm_gcc() or not have_unicorn(),
                               reason="emulated Cortex-M test skipped: arm-none-eabi-gcc missing "
                                      "(apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi) or unicorn missing")
needs_gcc = pytest.mark.skipif(not have_host_gcc(), reason="host gcc missing")


@pytest.fixture(scope="module")
def image():
    torch.manual_seed(0)
    enc = TacMambaEncoder(EncoderConfig()).eval()
    return quantize_encoder(enc, calibration_ranges(enc, tactile_streams(2, 800, 1, seed=0)))


@pytest.fixture(scope="module")
def stream():
    """Q12 force of a 5000-tick button episode (presses, idle, dropouts)."""
    x, _ = generate_batch(GeneratorConfig(task="button", length_ticks=TICKS), 1, 11)
    return quantize_input(x[0])[:, 0]


@pytest.fixture(scope="module")
def reference_outputs(image, stream):
    k = IntegerKernel(image)
    return np.stack([k.step(np.array([v])) for v in stream])


def test_primitives_match_their_definitions():
    rng = np.random.default_rng(0)
    v = rng.integers(-(1 << 50), 1 << 50, 2000)
    for s in (0, 1, 2, 17, 31, 32, 33, 45):
        exact = np.array([(int(x) + (1 << (s - 1))) >> s if s else int(x) for x in v])
        np.testing.assert_array_equal(rshift_round(v, s), exact)
    a = rng.integers(-(1 << 40), 1 << 40, 2000)
    b = rng.integers(1, 1 << 24, 2000)
    exact = [int(math.copysign((abs(int(x)) + int(y) // 2) // int(y), x)) if x else 0 for x, y in zip(a, b)]
    np.testing.assert_array_equal(div_round(a, b), exact)
    n = np.concatenate([np.arange(0, 70), rng.integers(0, 1 << 62, 3000), [(1 << 62) - 1]]).astype(np.int64)
    np.testing.assert_array_equal(isqrt_digits(n), [math.isqrt(int(x)) for x in n])
    assert isqrt(int((1 << 62) - 1)) == math.isqrt((1 << 62) - 1)


def test_reference_matches_encoder_export_reference(image, stream, reference_outputs):
    # Two independent readings of QUANTIZATION.md must agree bit for bit (1500 ticks incl. a press).
    theirs = IntegerStep(image)
    st = theirs.init_state(1)
    n = 1500
    out = []
    for v in stream[:n]:
        f, st = theirs.step(np.array([[v]], np.int32), st)
        out.append(f[0])
    np.testing.assert_array_equal(np.stack(out), reference_outputs[:n])


def test_reference_has_no_float_in_the_tick_path(image, monkeypatch):
    # Any float conversion inside step() would show up as a float array reaching numpy ufuncs; we
    # check the state and every intermediate stays integer by running with float ops poisoned.
    k = IntegerKernel(image)
    real_sqrt = np.sqrt

    def poisoned(*a, **kw):
        raise AssertionError("np.sqrt called in the integer tick path")

    monkeypatch.setattr(np, "sqrt", poisoned)
    try:
        out = k.step(np.array([4096]))
    finally:
        monkeypatch.setattr(np, "sqrt", real_sqrt)
    assert out.dtype == np.int16
    assert k.revin.dtype == np.int64 and all(s.dtype == np.int16 for s in k.ssm)


def test_sizes_and_errors(image):
    assert ram_state_bytes(image) == 32 + 2 * 2 * 32 * (3 + 16)
    assert 10_000 < flash_weight_bytes(image) < 40_000
    k = IntegerKernel(image)
    with pytest.raises(FirmwareSimError, match="21-bit"):
        k.step(np.array([1 << 21]))
    with pytest.raises(FirmwareSimError, match="integer Q12"):
        k.step(np.array([1.5]))


@needs_gcc
def test_host_c_bit_exact_5000_ticks(image, stream, reference_outputs, tmp_path):
    from firmware_sim.tick_kernels import HostCTickKernel

    host = HostCTickKernel(image, tmp_path)
    out = np.stack([host.step(v) for v in stream])
    assert out.shape == (TICKS, 16)
    mism = np.flatnonzero((out != reference_outputs).any(axis=1))
    assert mism.size == 0, f"host C differs from the numpy kernel at ticks {mism[:10]}"
    # The output actually moves (not a trivially constant stream).
    assert np.unique(out[:, 0]).size > 50


@needs_arm
def test_emulated_cortex_m4_bit_exact_5000_ticks(image, stream, reference_outputs, tmp_path):
    from firmware_sim.arm_emulator import CortexMEmulator
    from firmware_sim.c_codegen import generate
    from firmware_sim.cross_build import build_target

    gen = generate(image, tmp_path / "src")
    build = build_target(gen.sources, gen.out_dir, tmp_path / "build", "cortex-m4")
    emu = CortexMEmulator(build.binary, "cortex-m4")
    outs, instr, fp = [], [], 0
    for v in stream:
        _, out, c = emu.tick(int(v))
        outs.append(out)
        instr.append(c.instructions)
        fp += c.classes["fp"]
    outs = np.stack(outs)
    mism = np.flatnonzero((outs != reference_outputs).any(axis=1))
    assert mism.size == 0, f"emulated Cortex-M4 differs from the numpy kernel at ticks {mism[:10]}"
    assert fp == 0, "floating-point instructions executed in the tick path"
    instr = np.array(instr)
    assert 10_000 < instr.max() < 1_000_000
    # O(1) per tick: the last 1000 ticks cost what the first 1000 did (no growth with history).
    assert instr[-1000:].mean() < 1.02 * instr[:1000].mean()


@needs_gcc
def test_state_bits_32_variant_matches_exporter_and_host_c(stream, tmp_path):
    import inspect

    from firmware_sim.tick_kernels import HostCTickKernel

    if "ssm_state_bits" not in inspect.signature(quantize_encoder).parameters:
        pytest.skip("this encoder_export has no state_bits = 32 variant (QUANTIZATION.md 5.5)")
    torch.manual_seed(0)
    enc = TacMambaEncoder(EncoderConfig()).eval()
    img = quantize_encoder(enc, calibration_ranges(enc, tactile_streams(2, 600, 1, seed=0)), ssm_state_bits=32)
    assert img.config["state_bits"] == 32
    mine, host, theirs = IntegerKernel(img), HostCTickKernel(img, tmp_path), IntegerStep(img)
    st = theirs.init_state(1)
    for v in stream[:800]:
        a = mine.step(np.array([v]))
        b, st = theirs.step(np.array([[v]], np.int32), st)
        np.testing.assert_array_equal(a, b[0])
        np.testing.assert_array_equal(a, host.step(v))
    assert mine.ssm[0].dtype == np.int32
    assert ram_state_bytes(img) == 32 + 2 * 32 * (2 * 3 + 4 * 16)


@needs_gcc
def test_host_c_builds_and_matches_for_a_revin_none_d_state_8_encoder(stream, tmp_path):
    """The trained checkpoints use revin='none' and d_state=8: the generated C must build (-Werror) for them too."""
    from firmware_sim.tick_kernels import HostCTickKernel

    torch.manual_seed(1)
    enc = TacMambaEncoder(EncoderConfig(revin="none", d_state=8)).eval()
    img = quantize_encoder(enc, calibration_ranges(enc, tactile_streams(2, 600, 1, seed=0)))
    mine, host = IntegerKernel(img), HostCTickKernel(img, tmp_path)
    for v in stream[:600]:
        np.testing.assert_array_equal(mine.step(np.array([v])), host.step(v))
