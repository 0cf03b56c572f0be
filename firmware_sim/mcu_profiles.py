"""MCU profiles: clock, the core's cycle table per instruction class, memory wait states, and sources.

Cycle model (what `cycles_for` computes for one tick of emulated instructions)::

    cycles = sum_c count_c * cost_c  +  taken_branches * refill  +  (ldm_regs + stm_regs) * 1
             + flash_weight_bytes * flash_ws_per_weight_byte
    then  * core_scale  (1 for in-order cores with a published table; < 1 for the dual-issue M7)

where flash_weight_bytes counts only the weight bytes that live in flash in that build: a build whose weight
tables were copied to zero-wait-state SRAM at reset (firmware_sim.weight_placement) passes 0; the copy itself is
a one-off at reset, reported as boot cycles and not charged per tick.

with the class counts measured by the emulator (thumb_decode classes). The documented CPI of a run
is cycles / instructions. Every constant carries a low/high value; `cycles_for(..., bound="low"|"high")`
gives the uncertainty band, which budget tables print beside the nominal figure.

Sources (cited per constant below):
  [M4TRM]  Arm Cortex-M4 Technical Reference Manual r0p1, section 3.3.1 "Cortex-M4 instruction set
           summary" (cycle counts: data processing 1, LDR 2 / pipelined N+1, STR 1-2, LDM/STM 1+N,
           MUL/MLA/SMULL/SMLAL 1, SDIV/UDIV 2-12, branch 1+P with P = 1..3 pipeline refill), and
           chapter "Exceptions": 12-cycle interrupt entry latency, ~10 cycles exit (also in the Cortex-M4 Devices
           Generic User Guide).
  [M0pTRM] Arm Cortex-M0+ Technical Reference Manual r0p1, section 3.3 (ARMv6-M timings: data
           processing 1, load/store 2, LDM/STM 1+N, B taken 2, BL 3, BX 2, MULS 1 with the
           single-cycle multiplier option, which the STM32G0 implements); interrupt entry 15 cycles.
  [RM0090] ST RM0090 (STM32F405/407), section 3.5.1: 5 flash wait states at 168 MHz / 2.7-3.6 V;
           ART accelerator with 64 x 128-bit instruction cache lines and 8 x 128-bit data lines.
           Section 2.3 (memory map) and 2.3.1: 1 MB flash at 0x08000000; SRAM1 112 KB + SRAM2 16 KB contiguous at
           0x20000000, read and written at CPU speed with 0 wait states; 64 KB CCM data RAM at 0x10000000 (CPU
           data bus only).
  [RM0444] ST RM0444 (STM32G0x1), section 3.3.4: 2 flash wait states at 64 MHz; prefetch and a
           small instruction cache, no data cache. STM32G0B1xE (the [MLPT] part): 512 KB flash at
           0x08000000, 144 KB SRAM at 0x20000000 (128 KB of it with parity), 0 wait states (datasheet DS13560).
  [RM0433] ST RM0433 (STM32H742/743/753/750), section 2.3 memory map: 128 KB DTCM RAM at 0x20000000 (0 wait
           states at the core clock), 512 KB AXI SRAM at 0x24000000, 2 MB flash at 0x08000000 (STM32H743xI).
  [S3DS]   Espressif ESP32-S3 datasheet, section "Memory": 512 KB internal SRAM (part of it taken by the cache
           and ESP-IDF at run time), external SPI flash through a 16-64 KB cache.
  [QEMU]   qemu-system-arm 7.2 `-M netduinoplus2` (the board image's emulator), `info mtree`: STM32F405.flash at
           0x08000000 (1 MB) and STM32F405.sram at 0x20000000 (192 KB), no CCM region (upstream QEMU added an
           STM32F405.ccm region at 0x10000000 later). The board image therefore keeps everything in the first 128 KB
           at 0x20000000, which both QEMU and the real part have.
  [MLPT]   MLPerf Tiny v1.0 inference results, anomaly detection (FC autoencoder, ~264k MACs):
           STM32L4R5 (M4 @120 MHz) 5.26 ms = 2.39 cycles/MAC, STM32H7A3 (M7 @280 MHz) 1.23 ms =
           1.30 cycles/MAC, STM32G0B1 (M0+ @64 MHz) 40.9 ms = 9.9 cycles/MAC (CMSIS-NN kernels).
  [ESPNN]  Espressif ESP-NN README, kernel table on ESP32-S3 @240 MHz: s8 1x1 convolution 8x8x16 ->
           16 (16384 MACs) 300032 cycles in the ANSI C reference (18.3 cycles/MAC, data in PSRAM)
           and 43578 optimised (2.66 cycles/MAC).
  [EMU]    our emulator counts (arm_emulator + thumb_decode) of the generated kernel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .errors import FirmwareSimError

BOUNDS = ("nominal", "low", "high")


@dataclass(frozen=True)
class Cost:
    """One cycle constant with its uncertainty band and the source it comes from."""

    nominal: float
    low: float
    high: float
    source: str

    def __post_init__(self) -> None:
        if not (0 <= self.low <= self.nominal <= self.high):
            raise FirmwareSimError(f"Cost needs 0 <= low <= nominal <= high, got {self.low}, {self.nominal}, "
                                   f"{self.high} ({self.source})")

    def at(self, bound: str) -> float:
        """The constant at `bound` ("nominal", "low" or "high")."""
        if bound not in BOUNDS:
            raise FirmwareSimError(f"bound={bound!r} must be one of {BOUNDS}")
        return getattr(self, bound)


@dataclass(frozen=True)
class MemoryMap:
    """The part a profile models, as the build links it and the emulator maps it (addresses and sizes in bytes).

    sram_*: the zero-wait-state RAM holding .data, .bss, the stack and, when they fit (weight_placement), the
    weight tables; other_ram: further RAM of the part, as (name, base, bytes), that the emulator maps but the
    build leaves unused."""

    part: str
    flash_base: int
    flash_bytes: int
    sram_base: int
    sram_bytes: int
    source: str
    other_ram: tuple[tuple[str, int, int], ...] = ()

    def __post_init__(self) -> None:
        for name in ("flash_bytes", "sram_bytes"):
            v = getattr(self, name)
            if not isinstance(v, int) or v <= 0 or v % 1024:
                raise FirmwareSimError(f"MemoryMap({self.part}).{name}={v!r} must be a positive multiple of 1024")


@dataclass(frozen=True)
class MCUProfile:
    """A target MCU. `build_cpu` is the cross_build/emulator CPU whose instruction stream it times.

    emulated: True if `build_cpu`'s own ISA is emulated (instruction_source "emulator"); False for a
    core we cannot emulate here (ESP32-S3's Xtensa LX7), whose instruction count is modelled from
    the ARMv7E-M count times `isa_factor`. flash_ws_per_weight_byte: extra cycles per weight byte read from
    flash in one tick, charged only for the weight bytes a build leaves in flash. memory: the part's flash
    and SRAM (what the weight placement fits against and the emulator maps).
    """

    name: str
    core: str
    clock_hz: int
    build_cpu: str
    emulated: bool
    costs: dict[str, Cost]
    taken_branch_refill: Cost
    flash_ws_per_weight_byte: Cost
    core_scale: Cost
    isa_factor: Cost
    irq_entry_exit_cycles: Cost
    adc_read_cycles: Cost
    frame_cycles_per_byte: Cost
    cycles_per_mac_reference: float
    reference: str
    memory: MemoryMap
    notes: str = ""
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.clock_hz, int) or self.clock_hz <= 0:
            raise FirmwareSimError(f"MCUProfile.clock_hz={self.clock_hz!r} must be a positive integer (Hz)")

    @property
    def source(self) -> str:
        """One-line citation of the cycle model, for timing.json."""
        return self.reference

    def cycles_for(self, classes: dict[str, int], taken_branches: int, flash_weight_bytes: int,
                   bound: str = "nominal") -> float:
        """Cycles of one emulated call from its class mix; flash_weight_bytes: weight bytes the call reads from
        flash (0 when the build placed the weights in SRAM; see the module docstring)."""
        c = 0.0
        for name, cost in self.costs.items():
            c += classes.get(name, 0) * cost.at(bound)
        c += (classes.get("ldm_regs", 0) + classes.get("stm_regs", 0)) * 1.0
        c += taken_branches * self.taken_branch_refill.at(bound)
        c += flash_weight_bytes * self.flash_ws_per_weight_byte.at(bound)
        return c * self.core_scale.at(bound) * self.isa_factor.at(bound)

    def cpi(self, classes: dict[str, int], taken_branches: int, flash_weight_bytes: int, instructions: int,
            bound: str = "nominal") -> float:
        """Cycles per instruction of one tick's instruction mix (see cycles_for)."""
        if instructions <= 0:
            raise FirmwareSimError("CPI needs a positive instruction count")
        return self.cycles_for(classes, taken_branches, flash_weight_bytes, bound) / instructions


def _arm_v7m_costs(tag: str) -> dict[str, Cost]:
    # Per-instruction issue cost; LDM/STM add 1 per register separately; taken branches add the refill.
    return {
        "alu": Cost(1, 1, 1, f"{tag}: data processing 1 cycle"),
        "load": Cost(2, 1, 2, f"{tag}: LDR 2 cycles, 1 when pipelined behind another load/store"),
        "store": Cost(1, 1, 2, f"{tag}: STR 1 cycle (write buffer), 2 when followed by a dependent access"),
        "multiple": Cost(1, 1, 1, f"{tag}: LDM/STM/PUSH/POP 1 + N (N added per register)"),
        "mul": Cost(1, 1, 2, f"{tag}: MUL/SMULL/SMLAL 1 cycle; MLA listed as 1-2"),
        "div": Cost(7, 2, 12, f"{tag}: SDIV/UDIV 2-12 cycles (early termination)"),
        "branch": Cost(1, 1, 1, f"{tag}: branch issue 1 cycle (+P refill when taken)"),
        "fp": Cost(1, 1, 14, f"{tag}: FPU 1 cycle, VDIV/VSQRT 14; the kernel is expected to have none"),
    }


def _arm_v6m_costs(tag: str) -> dict[str, Cost]:
    return {
        "alu": Cost(1, 1, 1, f"{tag}: data processing 1 cycle"),
        "load": Cost(2, 2, 2, f"{tag}: load 2 cycles"),
        "store": Cost(2, 2, 2, f"{tag}: store 2 cycles"),
        "multiple": Cost(1, 1, 1, f"{tag}: LDM/STM/PUSH/POP 1 + N"),
        "mul": Cost(1, 1, 1, f"{tag}: MULS 1 cycle (the single-cycle multiplier option, which STM32G0 has)"),
        "div": Cost(40, 30, 60, f"{tag}: no divide instruction (libgcc __aeabi_idiv is counted as code)"),
        "branch": Cost(1, 1, 1, f"{tag}: branch issue 1 cycle (+1 taken, BL/BX +1..2)"),
        "fp": Cost(1, 1, 1, f"{tag}: no FPU (soft float would be counted as code)"),
    }


PROFILES: dict[str, MCUProfile] = {}


def _add(p: MCUProfile) -> None:
    PROFILES[p.name] = p


_add(MCUProfile(
    name="cortex-m4f-168", core="Arm Cortex-M4F (STM32F407-class)", clock_hz=168_000_000,
    build_cpu="cortex-m4", emulated=True, costs=_arm_v7m_costs("[M4TRM]"),
    taken_branch_refill=Cost(2, 1, 3, "[M4TRM] P = 1..3; hot loops sit in the ART instruction cache [RM0090]"),
    flash_ws_per_weight_byte=Cost(5 / 16, 0, 5 / 4, "[RM0090] weights in flash: 5 WS per 128-bit ART data-line "
                                  "miss, weights read once per tick (16 int8 per line); high: 4-byte words miss"),
    core_scale=Cost(1, 1, 1, "in-order 3-stage pipeline: the table is the timing"),
    isa_factor=Cost(1, 1, 1, "emulated ISA (ARMv7E-M)"),
    irq_entry_exit_cycles=Cost(22, 18, 40, "[M4TRM] 12 entry + 10 exit; high: lazy FP stacking off, flash WS"),
    adc_read_cycles=Cost(60, 30, 150, "STM32 ADC data-register read + scaling in the ISR (model)"),
    frame_cycles_per_byte=Cost(12, 6, 25, "table CRC-32 (~7 cycles/byte) + COBS (~5 cycles/byte), model"),
    cycles_per_mac_reference=2.39, reference="[M4TRM] cycle table x [EMU] instruction mix; [RM0090] flash WS; "
    "cross-check [MLPT] STM32L4R5 2.39 cycles/MAC",
    memory=MemoryMap(part="STM32F405xG", flash_base=0x08000000, flash_bytes=1024 * 1024, sram_base=0x20000000,
                     sram_bytes=128 * 1024, source="[RM0090] 2.3: SRAM1 + SRAM2 at 0x20000000; the 64 KB CCM is left "
                     "unused because QEMU 7.2's netduinoplus2 does not map it [QEMU]",
                     other_ram=(("CCM data RAM", 0x10000000, 64 * 1024),)),
))
_add(MCUProfile(
    name="cortex-m7-480", core="Arm Cortex-M7 (STM32H7-class)", clock_hz=480_000_000,
    build_cpu="cortex-m7", emulated=True, costs=_arm_v7m_costs("[M4TRM] (M7 issues the same ISA)"),
    taken_branch_refill=Cost(2, 1, 5, "M7 has a branch predictor (hit ~0) but a 6-stage pipeline (miss ~5)"),
    flash_ws_per_weight_byte=Cost(0.25, 0.1, 1.0, "model, not measured: weights in flash read through the 16 KB "
                                  "L1 D-cache, one 32-byte line refill per 32 weight bytes and tick (a tick's "
                                  "weights do not stay cached); the flash wait states of [RM0433] spread over a line"),
    core_scale=Cost(0.54, 0.40, 0.80, "dual issue: M7/M4 cycles per MAC ratio 1.30/2.39 from [MLPT] "
                    "(same CMSIS-NN kernels), range for code that dual-issues less or more"),
    isa_factor=Cost(1, 1, 1, "emulated ISA (ARMv7E-M, -mcpu=cortex-m7 scheduling)"),
    irq_entry_exit_cycles=Cost(24, 20, 60, "M7 interrupt entry ~12 + exit ~12 (Arm M7 TRM), more with cache misses"),
    adc_read_cycles=Cost(60, 30, 200, "ADC data register over AHB/APB bridge from a 480 MHz core (model)"),
    frame_cycles_per_byte=Cost(7, 4, 20, "table CRC-32 + COBS, dual issue (model)"),
    cycles_per_mac_reference=1.30, reference="[M4TRM] table x [EMU] M7-built instruction mix x [MLPT] M7/M4 ratio",
    memory=MemoryMap(part="STM32H743xI", flash_base=0x08000000, flash_bytes=2048 * 1024, sram_base=0x20000000,
                     sram_bytes=128 * 1024, source="[RM0433] 2.3: DTCM RAM at 0x20000000 (0 WS)",
                     other_ram=(("AXI SRAM", 0x24000000, 512 * 1024),)),
))
_add(MCUProfile(
    name="esp32-s3-240", core="Xtensa LX7 (ESP32-S3), one core", clock_hz=240_000_000,
    build_cpu="cortex-m4", emulated=False, costs=_arm_v7m_costs("[M4TRM] applied to the ARMv7E-M count"),
    taken_branch_refill=Cost(2, 1, 3, "LX7 5-stage pipeline, taken branch ~2-3 (Xtensa ISA summary)"),
    flash_ws_per_weight_byte=Cost(0.5, 0.1, 2.0, "model, not measured: weights in external flash read through "
                                  "the flash cache [S3DS]; the tick's weights miss it once per tick"),
    core_scale=Cost(1.0, 0.9, 1.5, "single-issue in-order like the M4; high: cache misses and load-use stalls"),
    isa_factor=Cost(1.2, 0.9, 2.0, "Xtensa instructions per Thumb-2 instruction for this integer C "
                    "(no conditional execution, no SMLAL: 64-bit products need MULL+MULSH); not measured here"),
    irq_entry_exit_cycles=Cost(100, 60, 300, "ESP-IDF level-1 interrupt dispatch ~0.4 us (model)"),
    adc_read_cycles=Cost(200, 100, 600, "ESP32-S3 SAR ADC oneshot read driver (model)"),
    frame_cycles_per_byte=Cost(12, 6, 30, "table CRC-32 + COBS (model)"),
    cycles_per_mac_reference=18.3, reference="model: [EMU] ARMv7E-M count x ISA factor x [M4TRM]-like costs; "
    "bracket [ESPNN] 2.66 (SIMD) .. 18.3 (ANSI C, PSRAM) cycles/MAC",
    memory=MemoryMap(part="ESP32-S3", flash_base=0x42000000, flash_bytes=8 * 1024 * 1024, sram_base=0x3FC88000,
                     sram_bytes=512 * 1024, source="[S3DS] 512 KB internal SRAM (not all free under ESP-IDF); "
                     "8 MB flash of an ESP32-S3-WROOM-1-N8 module; not emulated, used only for the placement rule"),
    notes="not emulated: Xtensa LX7 has no emulator in this toolchain; instruction_source = model",
))
_add(MCUProfile(
    name="cortex-m0plus-64", core="Arm Cortex-M0+ (STM32G0-class)", clock_hz=64_000_000,
    build_cpu="cortex-m0plus", emulated=True, costs=_arm_v6m_costs("[M0pTRM]"),
    taken_branch_refill=Cost(1, 1, 3, "[M0pTRM] taken branch 2 = 1 + 1; [RM0444] 2 WS when the I-cache misses"),
    flash_ws_per_weight_byte=Cost(2, 0.5, 2, "[RM0444] weights in flash: 2 WS per flash data read, no data "
                                  "cache; low: one read per 4 weight bytes (word loads)"),
    core_scale=Cost(1, 1, 1, "in-order 2-stage pipeline: the table is the timing"),
    isa_factor=Cost(1, 1, 1, "emulated ISA (ARMv6-M)"),
    irq_entry_exit_cycles=Cost(30, 26, 45, "[M0pTRM] 15 entry + ~13 exit"),
    adc_read_cycles=Cost(60, 30, 150, "STM32 ADC data-register read + scaling (model)"),
    frame_cycles_per_byte=Cost(20, 10, 40, "table CRC-32 + COBS on ARMv6-M (model)"),
    cycles_per_mac_reference=9.9, reference="[M0pTRM] cycle table x [EMU] ARMv6-M instruction mix; [RM0444]; "
    "cross-check [MLPT] STM32G0B1 9.9 cycles/MAC",
    memory=MemoryMap(part="STM32G0B1xE", flash_base=0x08000000, flash_bytes=512 * 1024, sram_base=0x20000000,
                     sram_bytes=144 * 1024, source="[RM0444] / DS13560: 144 KB SRAM at 0x20000000, 512 KB flash"),
))

DEFAULT_PROFILE = "cortex-m4f-168"


def memory_for_cpu(cpu: str) -> MemoryMap:
    """The memory map of the emulated profile whose build CPU is `cpu` (the part the harness image is linked for)."""
    for p in PROFILES.values():
        if p.emulated and p.build_cpu == cpu:
            return p.memory
    raise FirmwareSimError(f"no emulated MCU profile builds for cpu={cpu!r}; known: "
                           f"{sorted({p.build_cpu for p in PROFILES.values() if p.emulated})}")


def get_profile(name: str) -> MCUProfile:
    """The profile called `name` (a key of PROFILES), or FirmwareSimError listing the known ones."""
    try:
        return PROFILES[name]
    except KeyError:
        raise FirmwareSimError(f"unknown MCU profile {name!r}; known profiles: {', '.join(PROFILES)}") from None
