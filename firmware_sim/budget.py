"""Does the encoder fit the 10 ms tick? Per MCU profile, over a sweep of model sizes, from emulated counts.

For every (d_model, n_layers) of the sweep a freshly initialised encoder (seed 0) is calibrated on a
generated tactile stream and quantized by encoder_export into a firmware image; the generated C is
cross-compiled for each emulated core (Cortex-M4, M7, M0+) and a few ticks of a force stream are run
on the emulator. The tick's CPU time is what the firmware loop charges:

    ISR + ADC read + kernel (max over the measured ticks, from the instruction mix) + frame (CRC/COBS)

converted with the profile's cycle table (nominal, and the low/high bounds of its constants). ESP32-S3
is not emulated: it reuses the ARMv7E-M counts with its ISA factor (instruction_source "model").
Without the Arm toolchain the sweep falls back to `cycle_estimate` (fitted on emulator measurements of this
kernel; such rows keep source "model", carry extra["estimate"] = True, are labelled "estimate" in the table and
count as fitting only when their high bound fits).

Memory: every build is linked for its profile's part (mcu_profiles.MemoryMap) and places its weight tables per
weight_placement (SRAM when tables + runtime RAM + stack reserve fit the part's SRAM with the margin, else
flash); only weights left in flash pay the flash wait states per tick. A row fits only when its build fits the
part too (`fits_memory`: RAM, and flash where the link measured it; a build the linker refused counts as not
fitting and keeps the estimate's cycles, labelled so).
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .cross_build import have_arm_gcc
from .cycle_estimate import estimate_kernel_cycles, estimate_placement
from .errors import FirmwareSimError
from .mcu_profiles import PROFILES, MCUProfile
from .weight_placement import STACK_RESERVE_BYTES, choose_placement

DEFAULT_D_MODELS = (8, 16, 32, 64, 128)
DEFAULT_N_LAYERS = (1, 2, 4)
FRAME_OVERHEAD_BYTES = 24 + 3        # tacwire header + CRC + COBS code bytes and delimiter (approx.)


@dataclass
class KernelMeasure:
    """Emulated kernel of one image on one core: instructions and cycle bounds per tick (max over ticks)."""

    cpu: str
    instructions_max: int
    classes: dict
    taken_branches: int
    bit_exact: bool | None
    text_bytes: int = 0
    stack_bytes: int = 0
    weight_table_bytes: int = 0
    runtime_ram_bytes: int = 0       # .data + .bss without the weight tables
    flash_image_bytes: int = 0


@dataclass
class BudgetRow:
    profile: str
    d_model: int
    n_layers: int
    macs: int
    instructions: int | None
    cycles: dict            # {"nominal", "low", "high"} CPU cycles per tick (ISR + ADC + kernel + frame)
    kernel_cycles: float
    source: str             # "emulator" | "model" (not emulated: ESP32-S3, or the estimate without a toolchain)
    period_cycles: int
    clock_hz: int
    ram_state_bytes: int
    flash_weight_bytes: int         # the image's integer weight bytes (charged wait states only if weights_in flash)
    extra: dict = field(default_factory=dict)
    weights_in: str = "flash"
    ram_used_bytes: int = 0         # SRAM before the stack: runtime RAM + the tables when in SRAM (bytes)
    sram_bytes: int = 0             # the part's SRAM (bytes)
    fits_memory: bool = True        # RAM (with the stack reserve) and, where linked, flash of the part

    @property
    def ms(self) -> float:
        return self.cycles["nominal"] / self.clock_hz * 1e3

    @property
    def utilization(self) -> float:
        return self.cycles["nominal"] / self.period_cycles

    @property
    def estimate(self) -> bool:
        """True when the kernel cycles come from cycle_estimate (no emulator measurement at all)."""
        return bool(self.extra.get("estimate"))

    @property
    def fits(self) -> bool:
        """Nominal cycles within the period and the build within the part's memory; for an estimate the high bound
        must fit too."""
        if not self.fits_memory:
            return False
        if self.estimate:
            return self.fits_high
        return self.cycles["nominal"] <= self.period_cycles

    @property
    def fits_high(self) -> bool:
        return self.cycles["high"] <= self.period_cycles

    @property
    def margin_ms(self) -> float:
        return (self.period_cycles - self.cycles["nominal"]) / self.clock_hz * 1e3

    @property
    def cycles_per_mac(self) -> float:
        return self.kernel_cycles / max(self.macs, 1)


def build_image(d_model: int, n_layers: int, seed: int = 0, calib_ticks: int = 600):
    """A quantized firmware image of a freshly initialised encoder of this size (encoder_export)."""
    import torch

    from encoder_export.calibration import calibration_ranges, tactile_streams
    from encoder_export.quantize import quantize_encoder
    from tacmamba import EncoderConfig, TacMambaEncoder

    torch.manual_seed(seed)
    enc = TacMambaEncoder(EncoderConfig(d_model=d_model, n_layers=n_layers)).eval()
    streams = tactile_streams(2, calib_ticks, 1, seed=seed)
    return quantize_encoder(enc, calibration_ranges(enc, streams))


def probe_stream(n_ticks: int, seed: int = 0) -> np.ndarray:
    """Q12 force samples of a button episode around its first press (so saturating paths are exercised)."""
    from integer_step import quantize_input
    from tactile_data import GeneratorConfig, generate_batch

    x, labels = generate_batch(GeneratorConfig(task="button", length_ticks=1000), 1, seed)
    f = x[0, :, 0]
    contact = np.flatnonzero(labels["label_phase"][0] != 0)
    start = max(0, int(contact[0]) - n_ticks // 2) if contact.size else 0
    return quantize_input(f[start:start + n_ticks, None])[:, 0]


def measure_kernel(image, cpu: str, xq: np.ndarray, warmup: np.ndarray | None = None,
                   work_dir: Path | None = None, check_reference: bool = True) -> KernelMeasure:
    """Emulate the image's C kernel on `cpu` over the Q12 samples `xq`; counts are the max per tick."""
    from integer_step import ReferenceStep, Stream

    from .arm_emulator import CortexMEmulator
    from .c_codegen import generate
    from .cross_build import build_target

    with tempfile.TemporaryDirectory(prefix="fwsim_budget_") as tmp:
        wd = Path(work_dir or tmp)
        gen = generate(image, wd / "src")
        build = build_target(gen.sources, gen.out_dir, wd / "build", cpu)
        emu = CortexMEmulator(build.binary, cpu)
        ref = Stream(ReferenceStep(image)) if check_reference else None
        best = None
        exact = True
        for i, x in enumerate(np.concatenate([warmup if warmup is not None else np.zeros(0, np.int32), xq])):
            _, out, cnt = emu.tick(int(x))
            if ref is not None:
                exact &= bool(np.array_equal(out, ref.step(np.array([int(x)]))))
            if warmup is not None and i < len(warmup):
                continue
            if best is None or cnt.instructions > best.instructions:
                best = cnt
        return KernelMeasure(cpu=cpu, instructions_max=best.instructions, classes=best.classes,
                             taken_branches=best.taken_branches, bit_exact=exact if ref is not None else None,
                             text_bytes=build.text_bytes, stack_bytes=emu.stack_bytes_used(),
                             weight_table_bytes=build.weight_table_bytes,
                             runtime_ram_bytes=build.placement.runtime_ram_bytes,
                             flash_image_bytes=build.flash_image_bytes)


def _tick_cycles(profile: MCUProfile, kernel_cycles: dict, n_out: int) -> dict:
    frame = 2 * n_out + FRAME_OVERHEAD_BYTES
    return {b: (profile.irq_entry_exit_cycles.at(b) + profile.adc_read_cycles.at(b) + kernel_cycles[b]
                + frame * profile.frame_cycles_per_byte.at(b)) for b in ("nominal", "low", "high")}


def rows_for_image(image, measures: dict[str, KernelMeasure] | None, tick_rate_hz: float = 100.0,
                   link_errors: dict[str, str] | None = None) -> list[BudgetRow]:
    """One BudgetRow per profile for this image; `measures` maps build cpu -> KernelMeasure (None: model);
    `link_errors` build cpu -> the linker's refusal (the image does not fit that part): such rows take the
    estimate's cycles and do not fit."""
    from encoder_export.quantize import image_encoder_config
    from integer_step.image_layout import flash_weight_bytes, ram_state_bytes
    from tacmamba.model_cost import step_cost

    cfg = image_encoder_config(image)
    macs = step_cost(cfg).macs
    fwb = flash_weight_bytes(image)
    rsb = ram_state_bytes(image)
    rows = []
    for p in PROFILES.values():
        period = int(round(p.clock_hz / tick_rate_hz))
        m = (measures or {}).get(p.build_cpu)
        link_error = (link_errors or {}).get(p.build_cpu)
        fits_flash = True
        if m is not None:
            # the measured build's tables and RAM, placed by the rule on this profile's part
            placement = choose_placement(p.memory, m.weight_table_bytes, m.runtime_ram_bytes)
            in_flash = fwb if placement.weights_in == "flash" else 0
            kc = {b: p.cycles_for(m.classes, m.taken_branches, in_flash, b) for b in ("nominal", "low", "high")}
            src = "emulator" if p.emulated else "model"
            instr = m.instructions_max
            extra = {"bit_exact": m.bit_exact, "text_bytes": m.text_bytes, "stack_bytes": m.stack_bytes,
                     "cpi": kc["nominal"] / max(instr, 1), "weight_table_bytes": m.weight_table_bytes,
                     "flash_image_bytes": m.flash_image_bytes}
            fits_flash = m.flash_image_bytes <= p.memory.flash_bytes
            stack = max(m.stack_bytes, 0)
        else:
            # No emulator: the estimate fitted on emulator measurements of this kernel (cycle_estimate).
            kc = estimate_kernel_cycles(p.name, image.config, fwb, rsb)
            placement = estimate_placement(p.name, image.config, fwb, rsb)
            src, instr = "model", None
            extra = {"estimate": True, "cycle_model": "estimate calibrated on emulator measurements of this kernel "
                                                      "(firmware_sim/cycle_estimate.py)"}
            stack = 0
            if link_error is not None:
                extra["link_error"] = link_error
                fits_flash = False
        extra["weight_placement"] = placement.as_dict()
        fits_ram = placement.ram_used_bytes + max(stack, STACK_RESERVE_BYTES) <= p.memory.sram_bytes
        rows.append(BudgetRow(profile=p.name, d_model=cfg.d_model, n_layers=cfg.n_layers, macs=macs,
                              instructions=instr, cycles=_tick_cycles(p, kc, cfg.feature_dim),
                              kernel_cycles=kc["nominal"], source=src, period_cycles=period, clock_hz=p.clock_hz,
                              ram_state_bytes=rsb, flash_weight_bytes=fwb, extra=extra,
                              weights_in=placement.weights_in, ram_used_bytes=placement.ram_used_bytes,
                              sram_bytes=p.memory.sram_bytes, fits_memory=bool(fits_ram and fits_flash)))
    return rows


def sweep(d_models=DEFAULT_D_MODELS, n_layers=DEFAULT_N_LAYERS, n_ticks: int = 6, use_emulator: bool | None = None,
          progress=None) -> list[BudgetRow]:
    """Budget rows for every (d_model, n_layers) and profile. `progress(desc)` is called per config."""
    use_emulator = have_arm_gcc() if use_emulator is None else use_emulator
    xq = probe_stream(n_ticks)
    warm = probe_stream(40, seed=1)[:4]
    cpus = sorted({p.build_cpu for p in PROFILES.values()})
    rows: list[BudgetRow] = []
    for d in d_models:
        for nl in n_layers:
            if progress is not None:
                progress(f"d_model={d} n_layers={nl}")
            image = build_image(d, nl)
            measures, link_errors = None, {}
            if use_emulator:
                measures = {}
                for cpu in cpus:
                    try:
                        measures[cpu] = measure_kernel(image, cpu, xq, warmup=warm, check_reference=(d <= 32))
                    except FirmwareSimError as exc:
                        if "overflowed" not in str(exc) and "will not fit in region" not in str(exc):
                            # only "the image does not fit the part" is a result; anything else is a bug
                            raise
                        link_errors[cpu] = str(exc).splitlines()[-1]
            rows += rows_for_image(image, measures, link_errors=link_errors)
    return rows


def _fmt_ms(c: float, clock: int) -> str:
    return f"{c / clock * 1e3:.3f}"


def table_markdown(rows: list[BudgetRow]) -> str:
    head = ("| profile | d_model | n_layers | MACs/tick | instr/tick | kernel cycles/MAC | tick ms (low-high) "
            "| util % | fits 10 ms | margin ms | weights | RAM KiB (of) | source |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in sorted(rows, key=lambda r: (r.profile, r.d_model, r.n_layers)):
        band = f"{r.ms:.3f} ({_fmt_ms(r.cycles['low'], r.clock_hz)}-{_fmt_ms(r.cycles['high'], r.clock_hz)})"
        if not r.fits_memory:
            fit = "**NO** (does not fit the part's memory)"
        elif r.estimate:
            fit = "yes (estimate)" if r.fits_high else "**NO** (estimate; high bound over)"
        else:
            fit = "yes" if r.fits and r.fits_high else ("yes (nominal; high bound over)" if r.fits else "**NO**")
        src = "estimate" if r.estimate else r.source
        lines.append(f"| {r.profile} | {r.d_model} | {r.n_layers} | {r.macs} | "
                     f"{r.instructions if r.instructions is not None else '-'} | {r.cycles_per_mac:.2f} | {band} | "
                     f"{100 * r.utilization:.1f} | {fit} | {r.margin_ms:+.3f} | {r.weights_in} | "
                     f"{r.ram_used_bytes / 1024:.1f} ({r.sram_bytes // 1024}) | {src} |")
    return "\n".join(lines)


def largest_fitting(rows: list[BudgetRow]) -> dict[str, tuple[int, int] | None]:
    out = {}
    for p in PROFILES:
        ok = [r for r in rows if r.profile == p and r.fits and r.fits_high]
        out[p] = max(((r.macs, r.d_model, r.n_layers) for r in ok), default=None)
        out[p] = out[p][1:] if out[p] else None
    return out


def check_finite(rows: list[BudgetRow]) -> None:
    for r in rows:
        for b, v in r.cycles.items():
            if not math.isfinite(v) or v <= 0:
                raise FirmwareSimError(f"budget row {r.profile} d_model={r.d_model}: {b} cycles = {v}")
