"""The emulated Cortex-M harness: cross build, entry table, instruction counting, class decoding."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from firmware_sim.arm_emulator import CortexMEmulator, have_unicorn
from firmware_sim.cross_build import build_host_library, build_target, have_host_gcc
from firmware_sim.errors import FirmwareSimError
from firmware_sim.thumb_decode import classify_block, is_32bit

TOY_H = """#include <stdint.h>
#define FW_N_OUT 8
#define FW_N_IN 1
#define FW_STATE_BYTES 32
extern int16_t fw_out[FW_N_OUT];
extern int32_t fw_in[FW_N_IN];
void fw_init(void);
int32_t fw_tick(void);
"""
TOY_C = """#include "fw_kernel.h"
int16_t fw_out[FW_N_OUT];
int32_t fw_in[FW_N_IN];
static int32_t acc[FW_N_OUT];
static const int8_t w[FW_N_OUT] = {1, -2, 3, -4, 5, -6, 7, -8};
void fw_init(void) { for (int i = 0; i < FW_N_OUT; i++) acc[i] = 0; }
int32_t fw_tick(void) {
    int32_t s = fw_in[0];
    int32_t n = s & 7;                  /* data-dependent trip count: the counter must follow it */
    for (int i = 0; i < FW_N_OUT; i++) {
        int64_t p = (int64_t)acc[i] * 3 + (int64_t)w[i] * s;
        for (int j = 0; j < n; j++) p += j;
        acc[i] = (int32_t)(p >> 2);
        fw_out[i] = (int16_t)(acc[i] >> 4);
    }
    return n;
}
"""


def _toy_reference(samples):
    acc = np.zeros(8, np.int64)
    w = np.array([1, -2, 3, -4, 5, -6, 7, -8], np.int64)
    outs = []
    for s in samples:
        n = s & 7
        p = acc * 3 + w * s + n * (n - 1) // 2
        acc = p >> 2
        outs.append((acc >> 4).astype(np.int16))
    return np.array(outs)


@pytest.fixture(scope="module")
def toy_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("toy")
    (d / "fw_kernel.h").write_text(TOY_H)
    (d / "toy.c").write_text(TOY_C)
    return d


def test_thumb_lengths_and_classes():
    assert not is_32bit(0x4770)            # BX LR
    assert is_32bit(0xF000) and is_32bit(0xE92D) and is_32bit(0xFB00)
    n, cls = classify_block(bytes.fromhex("7047"))          # bx lr
    assert n == 1 and cls["branch"] == 1
    n, cls = classify_block(bytes.fromhex("0068"))          # ldr r0, [r0]
    assert cls["load"] == 1
    n, cls = classify_block(bytes.fromhex("2DE9F041"))      # push.w {r4-r8, lr}
    assert n == 1 and cls["multiple"] == 1 and cls["stm_regs"] == 6
    n, cls = classify_block(bytes.fromhex("83FB0223"))      # smull r2, r3, r3, r2
    assert cls["mul"] == 1
    n, cls = classify_block(bytes.fromhex("90FBF1F0"))      # sdiv r0, r0, r1
    assert cls["div"] == 1


@pytest.mark.needs_arm
@pytest.mark.parametrize("cpu", ["cortex-m4", "cortex-m0plus"])
def test_emulated_toy_matches_python_and_per_instruction_count(toy_dir, tmp_path, cpu):
    import unicorn

    build = build_target([toy_dir / "toy.c"], toy_dir, tmp_path / cpu, cpu)
    emu = CortexMEmulator(build.binary, cpu)
    # An independent per-instruction hook counts the same run: the block-based counter must agree.
    per_insn = {"n": 0}

    def on_code(uc, address, size, _):
        if address != 0xF000:
            per_insn["n"] += 1

    emu.uc.hook_add(unicorn.UC_HOOK_CODE, on_code)
    samples = [1000, -37, 5, 12345, 7, 0]
    outs, counts = [], []
    for s in samples:
        per_insn["n"] = 0
        status, out, c = emu.tick(s)
        assert status == (s & 7)
        assert c.instructions == per_insn["n"], "block counting disagrees with per-instruction counting"
        outs.append(out)
        counts.append(c.instructions)
    np.testing.assert_array_equal(np.array(outs), _toy_reference(samples))
    # The inner loop runs s & 7 times: more work, more instructions.
    assert counts[3] > counts[5]
    assert emu.stack_bytes_used() > 0


@pytest.mark.skipif(not have_host_gcc(), reason="host gcc missing")
def test_host_build_errors_are_reported(tmp_path):
    bad = tmp_path / "bad.c"
    bad.write_text("int f(void) { return undefined_symbol; }\n")
    with pytest.raises(FirmwareSimError, match="host gcc build failed"):
        build_host_library([bad], tmp_path, tmp_path / "bad.so")


def test_emulator_rejects_non_image(tmp_path):
    if not have_unicorn():
        pytest.skip("unicorn missing")
    with pytest.raises(FirmwareSimError, match="entry table"):
        CortexMEmulator(b"\x00" * 64, "cortex-m4")


@pytest.mark.needs_arm
def test_pinned_instructions_per_tick_of_the_default_image(default_image):
    # Regression pin of the firmware stage: emulated Cortex-M4 instructions of each of 8 ticks of the default image
    # (conftest: default config, seed 0, calibrated on 2 x 800 ticks) on a 0..7 N ramp, measured with
    # arm-none-eabi-gcc 12.2.1 -O3 and unicorn 2. It changes when the generated C (firmware_sim.c_codegen,
    # c_runtime/tacmamba_step.c), the compiler version or flags, the quantizer's image, or the instruction
    # counting change: re-measure and re-pin deliberately, saying why in the commit. (The plain C reference kernel,
    # -DTM_KERNEL_REFERENCE=1, ran 133033..134344 on the same ticks.)
    from firmware_sim.mcu_profiles import get_profile
    from firmware_sim.tick_kernels import EmulatedTickKernel

    kernel = EmulatedTickKernel(default_image, get_profile("cortex-m4f-168"))
    kernel.reset()
    counts = [kernel.tick(int(x)).instructions for x in np.arange(8) * 4096]
    assert kernel.bit_exact is True
    assert counts == [59144, 59295, 59300, 59315, 59340, 59343, 59337, 59346]
