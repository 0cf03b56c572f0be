"""Where a build keeps its weight tables: zero-wait-state SRAM (copied from flash at reset) or flash.

Rule (`choose_placement`): the tables go to SRAM when everything the part's SRAM must then hold fits with a margin,

    weight_table_bytes + runtime_ram_bytes + STACK_RESERVE_BYTES  <=  (1 - RAM_MARGIN_FRACTION) * sram_bytes

with runtime_ram_bytes the build's own RAM (.data + .bss: kernel state, input/output buffers, the board's UART
rings) and a stack reserve (the emulator measures 200-500 B of stack per tick; the reserve leaves room for
interrupts and the board's main loop). Otherwise the tables stay in flash and every tick pays the flash wait
states of the weight reads (mcu_profiles.MCUProfile.flash_ws_per_weight_byte).

The tables are the generated `.tm_weights.*` sections (c_codegen): the image's integer weights and the tables
derived from them. With the Arm toolchain their size is read from the linked ELF (cross_build); without it
`estimate_table_bytes` gives it from the image header, labelled an estimate.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from .errors import FirmwareSimError
from .mcu_profiles import MemoryMap

WEIGHTS_CHOICES = ("auto", "sram", "flash")
RAM_MARGIN_FRACTION = 0.10
STACK_RESERVE_BYTES = 4096


@dataclass(frozen=True)
class Placement:
    """A build's weight placement. Sizes in bytes.

    weights_in: "sram" or "flash"; requested: what was asked ("auto" applies the rule); weight_table_bytes: the
    `.tm_weights.*` tables; runtime_ram_bytes: .data + .bss without the tables; sram_needed_bytes: SRAM the
    build needs with the tables in SRAM (tables + runtime + stack reserve); sram_limit_bytes: what the rule
    allows (sram_bytes minus the margin); estimate: sizes estimated without a build."""

    weights_in: str
    requested: str
    part: str
    sram_bytes: int
    sram_limit_bytes: int
    weight_table_bytes: int
    runtime_ram_bytes: int
    stack_reserve_bytes: int
    sram_needed_bytes: int
    estimate: bool = False

    @property
    def fits_sram(self) -> bool:
        return self.sram_needed_bytes <= self.sram_limit_bytes

    @property
    def sram_weight_bytes(self) -> int:
        """Table bytes copied to SRAM at reset (0 when the tables stay in flash)."""
        return self.weight_table_bytes if self.weights_in == "sram" else 0

    @property
    def ram_used_bytes(self) -> int:
        """SRAM the build occupies before the stack: runtime RAM plus the tables when they are in SRAM."""
        return self.runtime_ram_bytes + self.sram_weight_bytes

    def reason(self) -> str:
        verb = "fit" if self.fits_sram else "do not fit"
        return (f"tables {self.weight_table_bytes} B + runtime RAM {self.runtime_ram_bytes} B + stack reserve "
                f"{self.stack_reserve_bytes} B = {self.sram_needed_bytes} B {verb} {self.sram_limit_bytes} B "
                f"({100 * (1 - RAM_MARGIN_FRACTION):.0f} % of the {self.part}'s {self.sram_bytes} B SRAM)"
                + ("" if self.requested == "auto" else f"; placement {self.requested!r} requested"))

    def as_dict(self) -> dict:
        d = asdict(self)
        d.update(fits_sram=self.fits_sram, sram_weight_bytes=self.sram_weight_bytes,
                 ram_used_bytes=self.ram_used_bytes, reason=self.reason())
        return d


def choose_placement(memory: MemoryMap, weight_table_bytes: int, runtime_ram_bytes: int, requested: str = "auto",
                     estimate: bool = False) -> Placement:
    """Apply the rule of the module docstring; `requested` "sram" or "flash" overrides it ("sram" still refuses
    a build whose tables and runtime RAM exceed the whole SRAM)."""
    if requested not in WEIGHTS_CHOICES:
        raise FirmwareSimError(f"weights={requested!r} must be one of {WEIGHTS_CHOICES}")
    if weight_table_bytes < 0 or runtime_ram_bytes < 0:
        raise FirmwareSimError(f"negative sizes: tables {weight_table_bytes} B, runtime RAM {runtime_ram_bytes} B")
    needed = weight_table_bytes + runtime_ram_bytes + STACK_RESERVE_BYTES
    limit = int(memory.sram_bytes * (1 - RAM_MARGIN_FRACTION))
    where = ("sram" if needed <= limit else "flash") if requested == "auto" else requested
    if where == "sram" and weight_table_bytes + runtime_ram_bytes > memory.sram_bytes:
        raise FirmwareSimError(f"weights='sram': tables {weight_table_bytes} B + runtime RAM {runtime_ram_bytes} B "
                               f"exceed the {memory.part}'s {memory.sram_bytes} B SRAM")
    return Placement(weights_in=where, requested=requested, part=memory.part, sram_bytes=memory.sram_bytes,
                     sram_limit_bytes=limit, weight_table_bytes=int(weight_table_bytes),
                     runtime_ram_bytes=int(runtime_ram_bytes), stack_reserve_bytes=STACK_RESERVE_BYTES,
                     sram_needed_bytes=needed, estimate=estimate)


# The optimized kernel's tables against the image's sections (c_codegen): per inner channel AQ_MAX (int32) and
# DT_BM (int64, which replaces dt_proj.b: the linker drops that); on DSP cores the 2 KB exp2 pair table, which
# replaces lut.exp2 (1028 B, dropped); the per-layer pointer table. No per-element table (spec_version 2).
_PER_CHANNEL_BYTES = 4            # AQ_MAX; DT_BM takes the place of dt_proj.b (8 B each)
_LAYER_TABLE_BYTES = 168
_EXP2_DIFF_BYTES = 2048 - 1028


def estimate_table_bytes(config: dict, image_weight_bytes: int) -> int:
    """Estimated `.tm_weights.*` bytes of the optimized kernel's build of an image (header `config`, integer_step
    flash_weight_bytes `image_weight_bytes`): within a few per cent of the linked size (the tests check it
    against builds). An estimate: used only when no Arm toolchain can link the image."""
    L, E = int(config["n_layers"]), int(config["d_inner"])
    return int(image_weight_bytes + L * (E * _PER_CHANNEL_BYTES + _LAYER_TABLE_BYTES) + _EXP2_DIFF_BYTES)


def estimate_runtime_ram_bytes(ram_state_bytes: int, n_in: int, n_out: int) -> int:
    """Estimated .data + .bss of the harness build: the kernel state, fw_in / fw_out and the per-tick scratch
    the step keeps static (an estimate, checked against builds by the tests)."""
    return int(ram_state_bytes + 4 * n_in + 2 * n_out + 640)
