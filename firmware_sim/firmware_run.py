"""One simulated firmware run: pick the kernel form, run the 100 Hz loop over the Q12 force samples, summarise.

With the Arm toolchain the step runs as generated C on the emulated core of the profile and, unless told not
to, is compared tick by tick with the numpy integer kernel; without it the integer step runs on the host (the
native C step when a C compiler exists, else numpy: the same integers) and the calibrated cycle estimate prices
each tick (``instruction_source`` "model"). timing.json's ``kernel`` names the form that ran.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tacbase.progress import progress

from .firmware_loop import LoopConfig, LoopResult, TickKernel, simulate
from .mcu_profiles import MCUProfile


@dataclass
class FirmwareRun:
    """result: the loop's per-tick record; kernel: the kernel form that ran; emulator: its summary (None when the
    numpy kernel ran); wall_s: host seconds the loop took; steps: the per-step breakdown of the worst emulated tick
    (step_breakdown.steps_list), None without the emulator."""

    result: LoopResult
    kernel: TickKernel
    emulator: dict | None
    wall_s: float
    steps: list[dict] | None = None

    @property
    def bit_exact(self) -> bool | None:
        """True/False when the emulated C was compared with the numpy kernel on every tick, else None."""
        if self.emulator is None or not self.emulator["ticks_compared"]:
            return None
        return bool(self.emulator["bit_exact_vs_reference"])


def choose_emulator(requested: bool) -> bool:
    """Whether the run can use the emulated core: requested and arm-none-eabi-gcc present (else a note)."""
    from .cross_build import APT_HINT, have_arm_gcc

    if requested and not have_arm_gcc():
        print(f"note: arm-none-eabi-gcc not found ({APT_HINT}); timing is an estimate from the cycle model "
              "fitted on emulator runs", file=sys.stderr)
        return False
    return requested


def run_firmware(image, profile: MCUProfile, xq: np.ndarray, loop: LoopConfig, *, emulate: bool,
                 check_reference: bool = True, build_dir: Path | None = None, quiet: bool = False,
                 adc_codes: np.ndarray | None = None, weights: str = "auto") -> FirmwareRun:
    """Run the loop over `xq` (T, C) int32 Q12 newtons (one row per tick) on `profile`; `adc_codes` (T, C) are
    the counts behind them, streamed as raw-sample frames when the loop's link asks for them.

    `emulate`: the generated C on the emulated core (needs the Arm toolchain and unicorn); `build_dir` keeps its
    sources and binaries (else a temporary directory). `check_reference` compares every emulated tick with the
    numpy kernel. `weights`: the weight placement ("auto", "sram", "flash"; weight_placement), of the build or,
    without the emulator, of the estimate.
    """
    from .tick_kernels import EmulatedTickKernel, ReferenceTickKernel

    if emulate:
        kernel = EmulatedTickKernel(image, profile, work_dir=build_dir, check_reference=check_reference,
                                    step_marks=True, bound=loop.bound, weights=weights)
    else:
        # the fastest host form of the same integers
        kernel = ReferenceTickKernel(image, profile, native=None, weights=weights)
    codes = xq if xq.shape[1] > 1 else xq[:, 0]
    bar = progress(total=len(codes), desc=f"firmware loop on {profile.name}", unit="tick", quiet=quiet)
    inner = kernel.tick

    def counted(code):
        bar.update(1)
        return inner(code)

    kernel.tick = counted
    t0 = time.perf_counter()
    try:
        res = simulate(kernel, codes, profile, loop, raw_samples=adc_codes)
    finally:
        bar.close()
        kernel.tick = inner
    wall = time.perf_counter() - t0
    return FirmwareRun(res, kernel, emulator_summary(kernel, res, profile) if emulate else None, wall,
                       tick_steps(kernel, image) if emulate else None)


def tick_steps(kernel, image) -> list[dict] | None:
    """timing.json's ``steps`` (step_breakdown.steps_list) of the tick with the most instructions; None when the
    build had no step markers or no tick ran."""
    from .step_breakdown import step_macs, steps_list

    if kernel.worst_tick_steps is None:
        return None
    worst = kernel.worst_tick_steps
    cpi = kernel.worst_tick_cycles / max(int(worst.sum()), 1)
    return steps_list(worst, cpi, step_macs(image.config), kernel.step_instructions_sum / max(kernel.ticks_run, 1))


def emulator_summary(kernel, res: LoopResult, profile: MCUProfile) -> dict:
    """timing.json's ``emulator`` block: instruction counts per tick, bit-exactness, FP use, stack and text bytes,
    and ``memory``: the part the build was linked for and what it occupies (bytes; ram_used_bytes = .data + .bss
    + the weight tables when they are in SRAM + the measured stack)."""
    ran = res.instructions[res.instructions >= 0]
    stack = kernel.emu.stack_bytes_used()
    b = kernel.build
    mem = b.memory
    memory = None if mem is None else {
        "part": mem.part, "sram_bytes": mem.sram_bytes, "flash_bytes": mem.flash_bytes, "weights_in": b.weights_in,
        "weight_table_bytes": b.weight_table_bytes, "ram_used_bytes": b.placement.ram_used_bytes + stack,
        "flash_image_bytes": b.flash_image_bytes, "source": mem.source}
    return {"name": kernel.name, "instructions_per_tick_max": int(kernel.max_instructions),
            "bit_exact_vs_reference": kernel.bit_exact if kernel.bit_exact is not None else False,
            "ticks_compared": kernel.ticks_run if kernel.reference is not None else 0,
            "mismatched_ticks": kernel.mismatched_ticks, "cpu": profile.build_cpu,
            "fp_instructions": int(kernel.fp_instructions), "stack_bytes": stack,
            "text_bytes": kernel.build.text_bytes, "memory": memory,
            "instructions_per_tick_mean": float(ran.mean()) if ran.size else 0.0}
