"""The three runnable forms of the integer step behind one interface (firmware_loop.TickKernel).

* ReferenceTickKernel: the numpy specification (integer_step.ReferenceStep), or with native=None/True the same
  integers from the generated C on the host (native_step.NativeStep, bit-exact, about 100x faster); cycles from
  `cycle_estimate` (fitted on emulator measurements of this kernel: an estimate, labelled so).
* HostCTickKernel: the generated C compiled with the host gcc, called through ctypes (fast, always there).
* EmulatedTickKernel: the generated C cross-compiled for the profile's core and run on the emulated
  MCU (unicorn); per-tick instruction mix from the emulator. Optionally checks every tick against the
  numpy reference and records whether the whole run was bit-exact, and (a build with step markers) splits
  every tick's instructions by numbered tick step (step_breakdown).
"""

from __future__ import annotations

import ctypes
import tempfile
from pathlib import Path

import numpy as np

from integer_step import ReferenceStep, Stream, act_scale, image_meta
from integer_step.image_format import FirmwareImage
from integer_step.image_layout import flash_weight_bytes, ram_state_bytes

from .arm_emulator import CortexMEmulator
from .c_codegen import GeneratedSources, generate
from .cross_build import build_host_library, build_target
from .cycle_estimate import SOURCE as SOURCE_ESTIMATE
from .cycle_estimate import estimate_kernel_cycles, estimate_placement
from .errors import FirmwareSimError
from .firmware_loop import KernelTick
from .mcu_profiles import MCUProfile
from .weight_placement import choose_placement


def wire_requant(image: FirmwareImage) -> tuple[int, int, int]:
    """(frac_bits f, M, s) to put the int16 feature on tacwire's power-of-two grid (value = raw 2^-f).

    The feature's scale (feat.scale) is not a power of two, so the firmware requantises each element
    once before framing: raw_wire = sat16(rshift_round(feat_q * M, s)) with M / 2^s = feat_scale * 2^f
    and f = floor(-log2(feat_scale)) (capped to tacwire's 0..15), so |raw_wire| <= |feat_q| always fits.
    Integer multiplier + shift as everywhere in the kernel; M has 31 bits."""
    import math

    scale = act_scale(image, "feat")
    f = int(min(max(math.floor(-math.log2(scale)), 0), 15))
    ratio = scale * 2.0 ** f
    mant, e = math.frexp(ratio)
    m = round(mant * (1 << 31))
    if m == 1 << 31:
        m //= 2
        e += 1
    return f, int(m), int(31 - e)


def to_wire(out_q: np.ndarray, requant: tuple[int, int, int]) -> np.ndarray:
    """int16 feature (any shape) -> int16 on tacwire's grid with the (f, M, s) of wire_requant."""
    _, m, s = requant
    v = np.asarray(out_q, np.int64) * m
    return np.clip((v + (1 << (s - 1))) >> s, -32768, 32767).astype(np.int16)


class ReferenceTickKernel:
    """The integer step on one stream without the emulator; kernel cycles per tick from the calibrated estimate
    (`cycle_source` "estimate"; `cycle_estimate` holds its nominal/low/high band).

    native: False the numpy ReferenceStep; None the fastest available (NativeStep when a C compiler exists, else
    numpy with one note); True NativeStep or native_step.NativeStepUnavailable. All give the same integers."""

    def __init__(self, image: FirmwareImage, profile: MCUProfile | None = None, native: bool | None = False,
                 weights: str = "auto"):
        from tacmamba.config import EncoderConfig
        from tacmamba.model_cost import step_cost

        from .native_step import load_step

        step = load_step(image, native=native)
        self.kernel = Stream(step)
        self.name = "numpy integer reference" if isinstance(step, ReferenceStep) else step.name
        self.n_out = self.kernel.n_out
        self.requant = wire_requant(image)
        self.frac_bits = self.requant[0]
        self.ram_state_bytes = ram_state_bytes(image)
        self.macs = step_cost(EncoderConfig.from_dict(image_meta(image)["encoder_config"])).macs
        self.profile = profile
        self.cycle_source = SOURCE_ESTIMATE
        wb = flash_weight_bytes(image)
        self.cycle_estimate = None if profile is None else estimate_kernel_cycles(profile.name, image.config, wb,
                                                                                  self.ram_state_bytes, weights)
        # where a build would put the weights (estimated sizes, or `weights` forced): the bytes the tick reads
        # from flash
        self.placement = None if profile is None else estimate_placement(profile.name, image.config, wb,
                                                                         self.ram_state_bytes, weights)
        self.flash_weight_bytes = 0 if self.placement is not None and self.placement.weights_in == "sram" else wb
        self.boot_cycles = None

    def reset(self) -> None:
        self.kernel.reset()

    def to_wire(self, out_q):
        return to_wire(out_q, self.requant)

    def tick(self, code) -> KernelTick:
        out = self.kernel.step(np.atleast_1d(np.asarray(code, dtype=np.int64)))
        cyc = None if self.cycle_estimate is None else self.cycle_estimate["nominal"]
        return KernelTick(out=out, model_cycles=cyc)


class HostCTickKernel:
    """The generated C on the host: for fast bit-exact tests and long rollouts."""

    def __init__(self, image: FirmwareImage, work_dir: Path | None = None, reference_kernel: bool = False):
        """reference_kernel: the plain C reference kernel instead of the optimized one (the same integers)."""
        self._tmp = None
        if work_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="fwsim_host_")
            work_dir = Path(self._tmp.name)
        gen: GeneratedSources = generate(image, Path(work_dir) / "src")
        lib_path = build_host_library(gen.sources, gen.out_dir, Path(work_dir) / "libtacmamba_step.so",
                                      reference_kernel=reference_kernel)
        self.lib = ctypes.CDLL(str(lib_path))
        self.lib.fw_tick.restype = ctypes.c_int32
        self.lib.fw_tick.argtypes = []
        self.lib.fw_init.restype = None
        self._in = (ctypes.c_int32 * gen.n_in).in_dll(self.lib, "fw_in")
        self._out = (ctypes.c_int16 * gen.n_out).in_dll(self.lib, "fw_out")
        self.name = "generated C (host gcc)"
        self.n_in, self.n_out = gen.n_in, gen.n_out
        self.requant = wire_requant(image)
        self.frac_bits = self.requant[0]
        self.flash_weight_bytes = gen.flash_weight_bytes
        self.ram_state_bytes = gen.ram_state_bytes
        self.reset()

    def reset(self) -> None:
        self.lib.fw_init()

    def to_wire(self, out_q):
        return to_wire(out_q, self.requant)

    def step(self, x_q12) -> np.ndarray:
        vals = np.atleast_1d(np.asarray(x_q12, dtype=np.int64))
        if vals.size != self.n_in:
            raise FirmwareSimError(f"host kernel takes {self.n_in} samples per tick, got {vals.size}")
        for i, v in enumerate(vals):
            self._in[i] = int(v)
        self.lib.fw_tick()
        return np.frombuffer(self._out, dtype=np.int16).copy()

    def tick(self, code) -> KernelTick:
        return KernelTick(out=self.step(code))


class EmulatedTickKernel:
    """The generated C on the emulated MCU of `profile` (its build_cpu)."""

    def __init__(self, image: FirmwareImage, profile: MCUProfile, work_dir: Path | None = None,
                 check_reference: bool = True, step_marks: bool = False, bound: str = "nominal",
                 reference_kernel: bool = False, weights: str = "auto"):
        """step_marks: build with the tick-step markers and record per-step instructions: the sum over the ticks
        (`step_instructions_sum`) and the split of the tick with the most instructions (`worst_tick_steps`, with
        its modelled cycles at `bound`, `worst_tick_cycles`). reference_kernel: run the plain C reference kernel
        (cross_build.REFERENCE_KERNEL_FLAGS) instead of the optimized one. weights: the weight placement
        ("auto": weight_placement's rule on the profile's SRAM, "sram", "flash"); only the weight bytes left in
        flash are charged flash wait states per tick, and the reset's copy is reported as `boot_cycles`."""
        self._tmp = None
        if work_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="fwsim_arm_")
            work_dir = Path(self._tmp.name)
        gen = generate(image, Path(work_dir) / "src", step_marks=step_marks)
        # a core we do not emulate runs the build of its ISA's emulated part; the placement is its own
        self.build = build_target(gen.sources, gen.out_dir, Path(work_dir) / "build", profile.build_cpu,
                                  reference_kernel=reference_kernel,
                                  memory=profile.memory if profile.emulated else None, weights=weights)
        self.placement = self.build.placement if profile.emulated else choose_placement(
            profile.memory, self.build.weight_table_bytes, self.build.placement.runtime_ram_bytes, weights)
        marks = None
        if step_marks:
            from .step_breakdown import read_step_marks

            marks = read_step_marks(self.build.elf)
        self.emu = CortexMEmulator(self.build.binary, profile.build_cpu, step_marks=marks, memory=self.build.memory)
        self.profile, self.bound = profile, bound
        self.step_marks = step_marks
        self.step_instructions_sum = None
        self.worst_tick_steps = None
        self.worst_tick_cycles = 0.0
        self.name = f"generated C{' (reference kernel)' if reference_kernel else ''} on {self.emu.name}"
        self.n_out = gen.n_out
        self.requant = wire_requant(image)
        self.frac_bits = self.requant[0]
        self.flash_weight_bytes = gen.flash_weight_bytes if self.placement.weights_in == "flash" else 0
        self.ram_state_bytes = gen.ram_state_bytes
        # the reset's copy reads every table byte from flash once
        rc = self.emu.reset_counts
        self.boot_cycles = profile.cycles_for(rc.classes, rc.taken_branches, self.placement.sram_weight_bytes, bound)
        self.boot_instructions = rc.instructions
        self.reference = Stream(ReferenceStep(image)) if check_reference else None
        self.mismatched_ticks = 0
        self.ticks_run = 0
        self.max_instructions = 0
        self.fp_instructions = 0

    def reset(self) -> None:
        self.emu.call(self.emu.entry.init)
        if self.reference is not None:
            self.reference.reset()
        self.mismatched_ticks = 0
        self.ticks_run = 0
        self.max_instructions = 0
        self.step_instructions_sum = None
        self.worst_tick_steps = None

    def to_wire(self, out_q):
        return to_wire(out_q, self.requant)

    @property
    def bit_exact(self) -> bool | None:
        return None if self.reference is None else self.mismatched_ticks == 0

    def tick(self, code) -> KernelTick:
        _, out, cnt = self.emu.tick(code)
        self.ticks_run += 1
        if cnt.steps is not None:
            self.step_instructions_sum = cnt.steps.copy() if self.step_instructions_sum is None \
                else self.step_instructions_sum + cnt.steps
            if self.worst_tick_steps is None or cnt.instructions > self.max_instructions:
                self.worst_tick_steps = cnt.steps.copy()
                self.worst_tick_cycles = self.profile.cycles_for(cnt.classes, cnt.taken_branches,
                                                                 self.flash_weight_bytes, self.bound)
        self.max_instructions = max(self.max_instructions, cnt.instructions)
        self.fp_instructions += cnt.classes.get("fp", 0)
        if self.reference is not None:
            ref = self.reference.step(np.atleast_1d(np.asarray(code, dtype=np.int64)))
            if not np.array_equal(ref, out):
                self.mismatched_ticks += 1
        return KernelTick(out=out, instructions=cnt.instructions, taken_branches=cnt.taken_branches,
                          classes=cnt.classes)
