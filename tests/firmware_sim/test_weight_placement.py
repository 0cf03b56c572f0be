"""Weight placement: the rule (SRAM when tables + runtime RAM + stack reserve fit the part with the margin), the
profiles' memory maps as the emulator maps them, the reset copy that really puts the tables into SRAM, the cycle
model charging flash wait states only for weights left in flash, timing.json's placement keys and the budget's RAM
accounting."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from firmware_sim.errors import FirmwareSimError
from firmware_sim.mcu_profiles import PROFILES, get_profile
from firmware_sim.weight_placement import RAM_MARGIN_FRACTION, STACK_RESERVE_BYTES, choose_placement


def test_rule_puts_tables_in_sram_only_when_they_fit_with_the_margin():
    mem = get_profile("cortex-m4f-168").memory
    assert mem.sram_bytes == 128 * 1024 and mem.other_ram == (("CCM data RAM", 0x10000000, 64 * 1024),)
    limit = int(mem.sram_bytes * (1 - RAM_MARGIN_FRACTION))
    runtime = 3000
    edge = limit - runtime - STACK_RESERVE_BYTES
    assert choose_placement(mem, edge, runtime).weights_in == "sram"
    over = choose_placement(mem, edge + 1, runtime)
    assert over.weights_in == "flash" and not over.fits_sram and over.sram_weight_bytes == 0
    assert over.ram_used_bytes == runtime and "do not fit" in over.reason()
    assert choose_placement(mem, 1000, runtime, requested="flash").weights_in == "flash"
    forced = choose_placement(mem, edge + 1, runtime, requested="sram")       # past the margin, inside the SRAM
    assert forced.weights_in == "sram" and forced.ram_used_bytes == edge + 1 + runtime
    with pytest.raises(FirmwareSimError, match="exceed"):
        choose_placement(mem, mem.sram_bytes, runtime, requested="sram")
    with pytest.raises(FirmwareSimError, match="weights="):
        choose_placement(mem, 1000, runtime, requested="ccm")


def test_every_profile_names_its_part_and_sram():
    parts = {n: (p.memory.part, p.memory.sram_bytes, p.memory.flash_bytes) for n, p in PROFILES.items()}
    assert parts["cortex-m4f-168"] == ("STM32F405xG", 128 * 1024, 1024 * 1024)
    assert parts["cortex-m0plus-64"] == ("STM32G0B1xE", 144 * 1024, 512 * 1024)
    assert parts["cortex-m7-480"] == ("STM32H743xI", 128 * 1024, 2048 * 1024)
    for p in PROFILES.values():
        assert p.memory.source and p.flash_ws_per_weight_byte.nominal > 0


def _toy_image_source(tmp_path):
    """A kernel-shaped toy: one weight table in a .tm_weights section, summed by fw_tick."""
    src = tmp_path / "toy.c"
    (tmp_path / "fw_kernel.h").write_text(
        "#include <stdint.h>\n#define FW_N_IN 1\n#define FW_N_OUT 1\n#define FW_STATE_BYTES 0\n"
        "extern int16_t fw_out[FW_N_OUT];\nextern int32_t fw_in[FW_N_IN];\nvoid fw_init(void);\n"
        "int32_t fw_tick(void);\n")
    vals = ", ".join(str((i * 37) % 251 - 125) for i in range(4096))
    src.write_text('#include "fw_kernel.h"\nint16_t fw_out[FW_N_OUT];\nint32_t fw_in[FW_N_IN];\n'
                   'static const int8_t TM_W[4096] __attribute__((section(".tm_weights.TM_W"), aligned(4))) = {'
                   + vals + '};\nvoid fw_init(void) { fw_out[0] = 0; }\n'
                   'int32_t fw_tick(void) { int32_t s = fw_in[0]; for (int i = 0; i < 4096; i++) s += TM_W[i];\n'
                   '  fw_out[0] = (int16_t)s; return 0; }\n')
    return src, np.array([(i * 37) % 251 - 125 for i in range(4096)], np.int8)


@pytest.mark.needs_arm
@pytest.mark.parametrize("cpu", ["cortex-m4", "cortex-m0plus"])
def test_emulator_maps_exactly_the_part_and_the_reset_copies_the_tables(tmp_path, cpu):
    from unicorn import UcError

    from firmware_sim.arm_emulator import CortexMEmulator
    from firmware_sim.cross_build import build_target

    src, table = _toy_image_source(tmp_path)
    out = {}
    for w in ("sram", "flash"):
        b = build_target([src], tmp_path, tmp_path / w, cpu, weights=w)
        assert b.weights_in == w and b.weight_table_bytes == 4096
        emu = CortexMEmulator(b.binary, cpu)
        mem = emu.memory
        addr = _symbol(b.elf, "TM_W")
        if w == "sram":
            assert mem.sram_base <= addr < mem.sram_base + mem.sram_bytes
            # the reset copied the table from its flash load address: RAM holds the weights
            assert np.array_equal(np.frombuffer(emu.read(addr, 4096), np.int8), table)
            assert emu.reset_counts.instructions > 4096 // 4        # at least one store per word
        else:
            assert mem.flash_base <= addr < mem.flash_base + mem.flash_bytes
            assert emu.reset_counts.instructions < 100               # nothing to copy
        _, o, cnt = emu.tick(5)
        out[w] = (int(o[0]), cnt.instructions)
        with pytest.raises(UcError):                                  # nothing mapped past the part's SRAM
            emu.uc.mem_read(mem.sram_base + mem.sram_bytes, 4)
    assert out["sram"][0] == out["flash"][0] == np.int16(5 + int(table.astype(np.int64).sum()))
    assert out["sram"][1] == out["flash"][1]


def _symbol(elf, name: str) -> int:
    from firmware_sim.cross_build import ARM_GCC

    nm = ARM_GCC.replace("gcc", "nm")
    for line in subprocess.run([nm, str(elf)], capture_output=True, text=True, check=True).stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2] == name:
            return int(parts[0], 16)
    raise AssertionError(f"{name} not in {elf}")


@pytest.mark.needs_arm
def test_default_image_runs_bit_exact_from_sram_and_pays_no_flash_wait_states(default_image, tmp_path):
    from firmware_sim.tick_kernels import EmulatedTickKernel
    from firmware_sim.weight_placement import estimate_table_bytes
    from integer_step.image_layout import flash_weight_bytes

    p = get_profile("cortex-m4f-168")
    k = {w: EmulatedTickKernel(default_image, p, work_dir=tmp_path / w, weights=w) for w in ("sram", "flash")}
    wb = flash_weight_bytes(default_image)
    assert k["sram"].placement.weights_in == "sram" and k["sram"].flash_weight_bytes == 0
    assert k["flash"].flash_weight_bytes == wb
    auto = EmulatedTickKernel(default_image, p, work_dir=tmp_path / "auto", check_reference=False)
    assert auto.placement.weights_in == "sram" and auto.placement.requested == "auto"
    tables = k["sram"].build.weight_table_bytes
    assert tables > wb * 0.9
    assert abs(estimate_table_bytes(default_image.config, wb) / tables - 1) < 0.05
    # a weight table's run address is in SRAM and holds the image's weights after the reset copy
    addr = _symbol(k["sram"].build.elf, "TM_L0_IN_PROJ_W")
    assert p.memory.sram_base <= addr < p.memory.sram_base + p.memory.sram_bytes
    w = np.asarray(default_image.sections["L0.in_proj.w"]).reshape(-1)
    assert np.array_equal(np.frombuffer(k["sram"].emu.read(addr, w.size), np.int8), w)
    assert _symbol(k["flash"].build.elf, "TM_L0_IN_PROJ_W") < p.memory.flash_base + p.memory.flash_bytes
    # the flash build's reset only zeroes .bss; the SRAM build's also copies one word per store
    assert k["flash"].boot_cycles < 5000 and k["sram"].boot_cycles > k["flash"].boot_cycles + tables / 4
    rng = np.random.default_rng(1)
    for x in rng.integers(-2000, 30000, 12):
        a, b = k["sram"].tick(int(x)), k["flash"].tick(int(x))
        assert np.array_equal(a.out, b.out) and a.instructions == b.instructions
        ws = p.cycles_for(b.classes, b.taken_branches, wb) - p.cycles_for(a.classes, a.taken_branches, 0)
        assert ws == pytest.approx(wb * 5 / 16)
    assert k["sram"].bit_exact and k["flash"].bit_exact


@pytest.mark.needs_arm
def test_timing_json_says_where_the_weights_are(default_image, tmp_path):
    from firmware_sim.cli import main
    from integer_step.image_format import write_image
    from integer_step.image_layout import flash_weight_bytes

    img = tmp_path / "d.fwimg"
    write_image(img, default_image)
    assert main(["run", "--image", str(img), "--profile", "cortex-m0plus-64", "--ticks", "8", "--out",
                 str(tmp_path / "r"), "--quiet"]) == 0
    t = json.loads((tmp_path / "r" / "timing.json").read_text())
    assert t["weights_in"] == "sram" and t["flash_weight_bytes"] == 0 and t["sram_weight_bytes"] > 0
    assert t["weight_placement"]["part"] == "STM32G0B1xE" and t["weight_placement"]["fits_sram"]
    assert t["boot_copy"]["bytes"] == t["sram_weight_bytes"] and t["boot_copy"]["cycles"] > 0
    mem = t["emulator"]["memory"]
    assert mem["weights_in"] == "sram" and mem["sram_bytes"] == 144 * 1024
    assert t["sram_weight_bytes"] < mem["ram_used_bytes"] < mem["sram_bytes"]
    assert t["emulator"]["bit_exact_vs_reference"] is True
    # the model-only run applies the same rule on estimated sizes
    assert main(["run", "--image", str(img), "--profile", "cortex-m0plus-64", "--ticks", "8", "--no-emulator",
                 "--out", str(tmp_path / "m"), "--quiet"]) == 0
    m = json.loads((tmp_path / "m" / "timing.json").read_text())
    assert m["weights_in"] == "sram" and m["weight_placement"]["estimate"] and m["boot_copy"] is None
    assert flash_weight_bytes(default_image) > 0 and m["flash_weight_bytes"] == 0


def test_budget_counts_the_tables_in_ram_and_falls_back_to_flash(default_image):
    """Synthetic measurements (no toolchain needed): tables that fit go to SRAM without wait states; tables too big
    for the SRAM stay in flash and pay the profile's wait states per image weight byte."""
    from firmware_sim.budget import KernelMeasure, rows_for_image
    from integer_step.image_layout import flash_weight_bytes

    wb = flash_weight_bytes(default_image)
    classes = {"alu": 50_000, "load": 20_000, "store": 5_000, "mul": 5_000}

    def rows(tables):
        m = {cpu: KernelMeasure(cpu=cpu, instructions_max=80_000, classes=classes, taken_branches=4_000,
                                bit_exact=True, text_bytes=tables + 10_000, stack_bytes=300,
                                weight_table_bytes=tables, runtime_ram_bytes=3_000,
                                flash_image_bytes=tables + 10_000)
             for cpu in ("cortex-m4", "cortex-m7", "cortex-m0plus")}
        return {r.profile: r for r in rows_for_image(default_image, m)}

    small, big = rows(40_000), rows(140_000)
    m4s, m4b = small["cortex-m4f-168"], big["cortex-m4f-168"]
    assert m4s.weights_in == "sram" and m4s.ram_used_bytes == 43_000 and m4s.fits_memory
    assert m4b.weights_in == "flash" and m4b.ram_used_bytes == 3_000 and m4b.fits_memory
    assert m4b.kernel_cycles - m4s.kernel_cycles == pytest.approx(wb * 5 / 16)
    assert big["esp32-s3-240"].weights_in == "sram"        # 512 KB of SRAM holds what the F405 cannot
    assert small["cortex-m0plus-64"].weights_in == "sram" and big["cortex-m0plus-64"].weights_in == "flash"
    huge = rows(600_000)["cortex-m0plus-64"]                # more than the G0B1's 512 KB flash
    assert not huge.fits_memory and not huge.fits


def test_a_build_the_linker_refused_does_not_fit(default_image):
    from firmware_sim.budget import rows_for_image

    rows = {r.profile: r for r in rows_for_image(default_image, {}, link_errors={
        "cortex-m0plus": "region `FLASH' overflowed by 428000 bytes"})}
    m0 = rows["cortex-m0plus-64"]
    assert m0.estimate and not m0.fits_memory and not m0.fits and "overflowed" in m0.extra["link_error"]
    assert rows["cortex-m4f-168"].fits_memory
