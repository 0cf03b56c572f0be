"""The generated C of the integer step against the numpy reference (integer_step.ReferenceStep): bit-exact on the
host over a 5000-tick force stream and on the emulated Cortex-M4, for the default, int32-state and revin='none'
images. The numpy kernels against each other: tests/integer_step."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.cross_build import have_host_gcc
from integer_step import ReferenceStep, Stream, quantize_input
from integer_step.image_layout import ram_state_bytes
from tactile_data import GeneratorConfig, generate_batch

TICKS = 5000
needs_gcc = pytest.mark.skipif(not have_host_gcc(), reason="host gcc missing")


@pytest.fixture(scope="module")
def stream():
    """Q12 force of a 5000-tick button episode (presses, idle, dropouts)."""
    x, _ = generate_batch(GeneratorConfig(task="button", length_ticks=TICKS), 1, 11)
    return quantize_input(x[0])[:, 0]


@pytest.fixture(scope="module")
def reference_outputs(default_image, stream):
    k = Stream(ReferenceStep(default_image))
    return np.stack([k.step(np.array([v])) for v in stream])


def _image(config_kw: dict, bits: int = 16, seed: int = 0):
    import torch

    from encoder_export.calibration import calibration_ranges, tactile_streams
    from encoder_export.quantize import quantize_encoder
    from tacmamba import EncoderConfig, TacMambaEncoder

    torch.manual_seed(seed)
    enc = TacMambaEncoder(EncoderConfig(**config_kw)).eval()
    return quantize_encoder(enc, calibration_ranges(enc, tactile_streams(2, 600, 1, seed=0)), ssm_state_bits=bits)


@needs_gcc
def test_host_c_bit_exact_5000_ticks(default_image, stream, reference_outputs, tmp_path):
    from firmware_sim.tick_kernels import HostCTickKernel

    host = HostCTickKernel(default_image, tmp_path)
    out = np.stack([host.step(v) for v in stream])
    assert out.shape == (TICKS, 16)
    mism = np.flatnonzero((out != reference_outputs).any(axis=1))
    assert mism.size == 0, f"host C differs from the numpy reference at ticks {mism[:10]}"
    assert np.unique(out[:, 0]).size > 50            # the output actually moves (not a constant stream)


def test_generated_c_carries_the_numbered_tick_steps(default_image, tmp_path):
    from firmware_sim.c_codegen import generate
    from integer_step import TickStep

    gen = generate(default_image, tmp_path)
    data = (tmp_path / "fw_model_data.h").read_text()
    step_c = gen.sources[0].read_text()
    for s in TickStep:
        assert f"#define TM_STEP_{s.name} {int(s)}" in data
        assert f"TM_STEP_MARK(TM_STEP_{s.name})" in step_c


@pytest.mark.needs_arm
@pytest.mark.parametrize("n_ticks", [1500, pytest.param(TICKS, marks=pytest.mark.slow)])
def test_emulated_cortex_m4_bit_exact(default_image, stream, reference_outputs, tmp_path, n_ticks):
    from firmware_sim.arm_emulator import CortexMEmulator
    from firmware_sim.c_codegen import generate
    from firmware_sim.cross_build import build_target

    gen = generate(default_image, tmp_path / "src")
    build = build_target(gen.sources, gen.out_dir, tmp_path / "build", "cortex-m4")
    emu = CortexMEmulator(build.binary, "cortex-m4")
    outs, instr, fp = [], [], 0
    for v in stream[:n_ticks]:
        _, out, c = emu.tick(int(v))
        outs.append(out)
        instr.append(c.instructions)
        fp += c.classes["fp"]
    outs = np.stack(outs)
    mism = np.flatnonzero((outs != reference_outputs[:n_ticks]).any(axis=1))
    assert mism.size == 0, f"emulated Cortex-M4 differs from the numpy reference at ticks {mism[:10]}"
    assert fp == 0, "floating-point instructions executed in the tick path"
    assert np.unique(outs[:, 0]).size > 20
    instr = np.array(instr)
    assert 10_000 < instr.max() < 1_000_000
    # O(1) per tick: the last third costs what the first third did (no growth with history).
    third = n_ticks // 3
    assert instr[-third:].mean() < 1.02 * instr[:third].mean()


@needs_gcc
def test_state_bits_32_variant_matches_host_c(stream, tmp_path):
    from firmware_sim.tick_kernels import HostCTickKernel

    img = _image({}, bits=32)
    assert img.config["state_bits"] == 32
    ref, host = Stream(ReferenceStep(img)), HostCTickKernel(img, tmp_path)
    for v in stream[:800]:
        np.testing.assert_array_equal(ref.step(np.array([v])), host.step(v))
    assert ref.state.ssm[0].dtype == np.int32
    assert ram_state_bytes(img) == 32 + 2 * 32 * (2 * 3 + 4 * 16)


@needs_gcc
def test_host_c_builds_and_matches_for_a_revin_none_d_state_8_encoder(stream, tmp_path):
    """The trained checkpoints use revin='none' and d_state=8: the generated C must build (-Werror) for them too."""
    from firmware_sim.tick_kernels import HostCTickKernel

    img = _image({"revin": "none", "d_state": 8}, seed=1)
    ref, host = Stream(ReferenceStep(img)), HostCTickKernel(img, tmp_path)
    for v in stream[:600]:
        np.testing.assert_array_equal(ref.step(np.array([v])), host.step(v))


@needs_gcc
@pytest.mark.parametrize("flags", [["-DTM_KERNEL_REFERENCE=1"], ["-DTM_SCAN_FORCE_GENERAL=1"]],
                         ids=["reference_kernel", "general_scan_rows"])
def test_host_c_variants_match_the_numpy_reference(default_image, stream, reference_outputs, tmp_path, flags):
    """The plain C reference kernel, and the optimized kernel with every scan row through its general (large Delta)
    loop, give the numpy reference's integers on the host."""
    import ctypes

    from firmware_sim.c_codegen import generate
    from firmware_sim.cross_build import C_FLAGS, _run

    gen = generate(default_image, tmp_path / "src")
    assert "#define TM_SCAN_OPT_OK 1" in (gen.out_dir / "fw_model_data.h").read_text()
    lib_path = tmp_path / "lib.so"
    _run(["gcc", *C_FLAGS, *flags, "-fPIC", "-shared", f"-I{gen.out_dir}", *map(str, gen.sources), "-o",
          str(lib_path)], "host gcc build")
    lib = ctypes.CDLL(str(lib_path))
    lib.fw_init()
    fw_in = (ctypes.c_int32 * 1).in_dll(lib, "fw_in")
    fw_out = (ctypes.c_int16 * 16).in_dll(lib, "fw_out")
    n = 1500
    outs = []
    for v in stream[:n]:
        fw_in[0] = int(v)
        lib.fw_tick()
        outs.append(np.frombuffer(fw_out, np.int16).copy())
    mism = np.flatnonzero((np.stack(outs) != reference_outputs[:n]).any(axis=1))
    assert mism.size == 0, f"{flags} differs from the numpy reference at ticks {mism[:10]}"


@pytest.mark.needs_arm
@pytest.mark.parametrize("profile", ["cortex-m4f-168", "cortex-m0plus-64"])
def test_optimized_and_reference_kernels_agree_on_the_emulator(default_image, stream, reference_outputs, tmp_path,
                                                               profile):
    """TFLite-Micro style: the optimized kernel (DSP instructions on the M4, 32-bit multiplies on the M0+) and the plain
    C reference kernel, built for the same core, give identical outputs tick by tick, equal to the numpy reference,
    and the optimized one runs fewer instructions."""
    from firmware_sim.mcu_profiles import get_profile
    from firmware_sim.tick_kernels import EmulatedTickKernel

    prof = get_profile(profile)
    opt = EmulatedTickKernel(default_image, prof, tmp_path / "opt", check_reference=False)
    ref = EmulatedTickKernel(default_image, prof, tmp_path / "ref", check_reference=False, reference_kernel=True)
    assert "reference kernel" in ref.name and "reference kernel" not in opt.name
    opt.reset()
    ref.reset()
    n = 300
    a, b, ia, ib = [], [], [], []
    for v in stream[:n]:
        ta, tb = opt.tick(int(v)), ref.tick(int(v))
        a.append(ta.out)
        b.append(tb.out)
        ia.append(ta.instructions)
        ib.append(tb.instructions)
    a, b = np.stack(a), np.stack(b)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, reference_outputs[:n])
    assert max(ia) < 0.9 * max(ib), (max(ia), max(ib))


@pytest.mark.needs_arm
def test_state_bits_32_variant_optimized_scan_on_the_emulator(stream):
    """The int32-state image (spec 5.5) takes the optimized scan too; bit-exact on the emulated M4 and M0+."""
    from firmware_sim.mcu_profiles import get_profile
    from firmware_sim.tick_kernels import EmulatedTickKernel

    img = _image({}, bits=32)
    for profile in ("cortex-m4f-168", "cortex-m0plus-64"):
        k = EmulatedTickKernel(img, get_profile(profile))
        k.reset()
        for v in stream[:150]:
            k.tick(int(v))
        assert k.bit_exact is True, profile
