"""Run the bare-metal kernel image on an emulated Cortex-M (unicorn) and count what each tick executes.

unicorn (the QEMU CPU core as a library, PyPI `unicorn`) runs the flat binary from cross_build in
M-profile Thumb mode with the CPU model of the target (Cortex-M4, M7 or M0). The harness calls the
entry-table functions directly: it sets r0 (the ADC sample), LR = a stop address and runs until the
call returns, so every tick is one emulated function call and nothing else runs.

Counting: a basic-block hook records every executed block as (size << 32 | address) -- a small C
callback (c_runtime/block_trace.c, built with the host gcc) writing into a numpy buffer, or a Python
callback when no host compiler exists -- and after each call numpy counts how often each block ran;
each distinct block is decoded once by thumb_decode into instruction classes. Tests check the block
count against an independent per-instruction hook. A block that does not start where the previous
one ended was entered by a taken branch, which the cycle model charges a pipeline refill. Per tick we
therefore know exactly how many instructions ran and their class mix (loads, multiplies, branches).

Memory: the emulator maps the part of the profile the image was linked for (mcu_profiles.MemoryMap: its flash,
its SRAM and any further RAM such as the STM32F405's CCM), nothing more, so an access outside the part faults.
The stack starts at the top of the SRAM. The reset call (fw_reset: weight tables to SRAM when the build placed
them there, .data, .bss) is counted too (`reset_counts`).
"""

from __future__ import annotations

import ctypes
import hashlib
import struct
import subprocess
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import FirmwareSimError
from .mcu_profiles import MemoryMap, memory_for_cpu
from .thumb_decode import CLASSES, classify_block

PAGE = 4096                     # unicorn maps whole 4 KB pages
STOP_ADDR = 0x0000F000          # LR target: a mapped, never-executed page marks "call returned"
ENTRY_MAGIC = 0x544D4657
ENTRY_VERSION = 2
ENTRY_SEARCH_BYTES = 4096      # a board image's vector table (98 words on the STM32F405) comes before the table
STACK_PAINT = 0xA5
# Guard against a runaway kernel. A wall-clock timeout rather than unicorn's instruction `count`:
# `count` makes unicorn hook every instruction, which slowed a tick ~10x.
CALL_TIMEOUT_US = 60_000_000

UNICORN_CPU = {"cortex-m4": "UC_CPU_ARM_CORTEX_M4", "cortex-m7": "UC_CPU_ARM_CORTEX_M7",
               "cortex-m0plus": "UC_CPU_ARM_CORTEX_M0"}


@dataclass
class CallCount:
    """What one emulated call executed: instructions, taken branches and the class mix."""

    instructions: int
    taken_branches: int
    classes: dict[str, int] = field(default_factory=dict)
    steps: np.ndarray | None = None     # (step_breakdown.N_SLOTS,) instructions per TickStep value (marked builds)


@dataclass(frozen=True)
class EntryTable:
    """The firmware entry table at flash offset 0 (c_runtime/fw_runtime.c): Thumb addresses of fw_reset, fw_init
    and fw_tick, the addresses of the fw_out (n_out int16) and fw_in (n_in int32) buffers, the kernel state size
    in bytes and the end of .bss."""

    reset: int
    init: int
    tick: int
    out_addr: int
    n_out: int
    state_bytes: int
    ram_end: int
    in_addr: int
    n_in: int


TRACE_CAPACITY = 1 << 22       # blocks per call; a tick of the largest swept model needs < 10^6


class _TraceBuffer(ctypes.Structure):
    _fields_ = [("buf", ctypes.c_void_p), ("cap", ctypes.c_uint64), ("n", ctypes.c_uint64)]


_NATIVE_HOOK: ctypes.CDLL | None | bool = None


def _native_hook_lib():
    """The compiled block_trace.c (host gcc), cached per source hash; None if it cannot be built."""
    global _NATIVE_HOOK
    if _NATIVE_HOOK is None:
        src = Path(__file__).resolve().parent / "c_runtime" / "block_trace.c"
        digest = hashlib.sha256(src.read_bytes()).hexdigest()[:16]
        out = Path(tempfile.gettempdir()) / f"fwsim_block_trace_{digest}.so"
        try:
            if not out.exists():
                tmp = out.with_suffix(f".{__import__('os').getpid()}.tmp")
                subprocess.run(["gcc", "-O2", "-shared", "-fPIC", str(src), "-o", str(tmp)], check=True,
                               capture_output=True)
                tmp.replace(out)
            _NATIVE_HOOK = ctypes.CDLL(str(out))
        except (OSError, subprocess.CalledProcessError):
            _NATIVE_HOOK = False
    return _NATIVE_HOOK or None


def have_unicorn() -> bool:
    """True when the unicorn package (the emulated Cortex-M core) imports."""
    try:
        import unicorn  # noqa: F401
    except ImportError:
        return False
    return True


class CortexMEmulator:
    """One emulated MCU with the kernel image loaded; `tick(sample)` runs one step and counts it."""

    def __init__(self, binary: Path | bytes, cpu: str = "cortex-m4", count: bool = True,
                 step_marks: dict[int, int] | None = None, memory: MemoryMap | None = None):
        """`step_marks` {address: TickStep value} (step_breakdown.read_step_marks of a marked build): each counted
        call also splits its instructions by tick step (CallCount.steps). `memory`: the part the image was linked
        for (default: the emulated profile of `cpu`, mcu_profiles.memory_for_cpu)."""
        try:
            import unicorn
            from unicorn import arm_const
        except ImportError as exc:
            raise FirmwareSimError("the unicorn package is needed for the emulated MCU (pip install unicorn)") \
                from exc
        if cpu not in UNICORN_CPU:
            raise FirmwareSimError(f"cpu={cpu!r} not supported by the emulator; expected one of {sorted(UNICORN_CPU)}")
        self._uc_mod = unicorn
        self._arm = arm_const
        image = binary if isinstance(binary, bytes) else Path(binary).read_bytes()
        self.memory = memory = memory or memory_for_cpu(cpu)
        if len(image) > memory.flash_bytes:
            raise FirmwareSimError(f"image of {len(image)} bytes does not fit the {memory.part}'s "
                                   f"{memory.flash_bytes}-byte flash")
        self.ram_base, self.ram_size = memory.sram_base, memory.sram_bytes
        self.cpu = cpu
        self.name = f"unicorn {unicorn.__version__} ({UNICORN_CPU[cpu].removeprefix('UC_CPU_ARM_').lower()})"
        uc = unicorn.Uc(unicorn.UC_ARCH_ARM, unicorn.UC_MODE_THUMB | unicorn.UC_MODE_MCLASS)
        uc.ctl_set_cpu_model(getattr(arm_const, UNICORN_CPU[cpu]))
        uc.mem_map(0, 0x10000)                       # holds STOP_ADDR
        uc.mem_map(memory.flash_base, -(-memory.flash_bytes // PAGE) * PAGE)
        uc.mem_map(self.ram_base, -(-self.ram_size // PAGE) * PAGE)
        for _, base, size in memory.other_ram:
            uc.mem_map(base, -(-size // PAGE) * PAGE)
        uc.mem_write(memory.flash_base, image)
        uc.mem_write(self.ram_base, bytes([STACK_PAINT]) * self.ram_size)
        self.uc = uc
        self.entry = self._read_entry(image)
        self._block_info: dict[tuple[int, int], tuple[int, Counter]] = {}
        self._trace: list[int] = []
        self._append = self._trace.append
        self.count = count
        self._native = None
        self._steps = None
        if step_marks is not None and count:
            from .step_breakdown import StepAttributor

            self._steps = StepAttributor(step_marks, uc.mem_read)
        if count:
            lib = _native_hook_lib()
            if lib is not None:
                self._install_native_hook(lib)
            else:
                uc.hook_add(unicorn.UC_HOOK_BLOCK, self._on_block)
        _, self.reset_counts = self.call(self.entry.reset)
        self.call(self.entry.init)

    @staticmethod
    def _read_entry(image: bytes) -> EntryTable:
        """The entry table: at flash offset 0 (the harness image), or, in a board image, after its vector table
        (the first word-aligned ENTRY_MAGIC within ENTRY_SEARCH_BYTES)."""
        if len(image) < 44:
            raise FirmwareSimError("kernel binary is shorter than its entry table")
        magic_bytes = struct.pack("<I", ENTRY_MAGIC)
        for off in range(0, min(len(image) - 43, ENTRY_SEARCH_BYTES), 4):
            if image[off:off + 4] != magic_bytes:
                continue
            words = struct.unpack_from("<11I", image, off)
            if words[1] != ENTRY_VERSION:
                raise FirmwareSimError(f"kernel binary's entry table has version {words[1]}, expected {ENTRY_VERSION}")
            return EntryTable(*words[2:])
        magic, version = struct.unpack_from("<2I", image, 0)
        raise FirmwareSimError(f"kernel binary has no firmware entry table (magic {magic:#x}, version {version})")

    def _install_native_hook(self, lib) -> None:
        from unicorn.unicorn_py3.unicorn import uclib

        self._native_buf = np.zeros(TRACE_CAPACITY, dtype=np.uint64)
        self._native = _TraceBuffer(self._native_buf.ctypes.data, TRACE_CAPACITY, 0)
        from unicorn.unicorn_py3.unicorn import uc_hook_h

        handle = uc_hook_h()
        fn = ctypes.cast(lib.fwsim_block_hook, ctypes.c_void_p)
        err = uclib.uc_hook_add(self.uc._uch, ctypes.byref(handle), self._uc_mod.UC_HOOK_BLOCK, fn,
                                ctypes.cast(ctypes.byref(self._native), ctypes.c_void_p), 1, 0)
        if err != 0:
            raise FirmwareSimError(f"unicorn refused the native block hook (error {err})")
        self._native_lib = lib           # keep the library (and its function) alive

    def _on_block(self, uc, address, size, _user):
        # The cheapest hook we found: one list append of (size << 32 | address) per executed block;
        # all counting happens afterwards in numpy (_summarise).
        self._append(address | (size << 32))

    def call(self, func: int, *args: int) -> tuple[int, CallCount]:
        """Call a Thumb function (entry-table address, LSB set) with up to 4 int args; (r0, counts)."""
        a = self._arm
        uc = self.uc
        regs = [a.UC_ARM_REG_R0, a.UC_ARM_REG_R1, a.UC_ARM_REG_R2, a.UC_ARM_REG_R3]
        for reg, val in zip(regs, args):
            uc.reg_write(reg, int(val) & 0xFFFFFFFF)
        uc.reg_write(a.UC_ARM_REG_SP, self.ram_base + self.ram_size)
        uc.reg_write(a.UC_ARM_REG_LR, STOP_ADDR | 1)
        self._trace.clear()
        if self._native is not None:
            self._native.n = 0
        self._entry_pc = func & ~1
        try:
            uc.emu_start(func | 1, STOP_ADDR, timeout=CALL_TIMEOUT_US)
        except self._uc_mod.UcError as exc:
            pc = uc.reg_read(a.UC_ARM_REG_PC)
            raise FirmwareSimError(f"emulated {self.cpu} faulted at pc={pc:#010x}: {exc}") from exc
        pc = uc.reg_read(a.UC_ARM_REG_PC)
        if pc != STOP_ADDR:
            raise FirmwareSimError(f"emulated call at {func:#x} did not return within "
                                   f"{CALL_TIMEOUT_US / 1e6:.0f} s (pc={pc:#010x})")
        r0 = uc.reg_read(a.UC_ARM_REG_R0)
        return r0 - (1 << 32) if r0 & 0x80000000 else r0, self._summarise()

    def _summarise(self) -> CallCount:
        if not self.count:
            return CallCount(0, 0, {})
        if self._native is not None:
            n = int(self._native.n)
            if n > TRACE_CAPACITY:
                raise FirmwareSimError(f"one call executed {n} blocks, more than the trace buffer's {TRACE_CAPACITY}")
            trace = self._native_buf[:n].astype(np.int64)
        else:
            trace = np.fromiter(self._trace, dtype=np.int64, count=len(self._trace))
        if trace.size == 0:
            return CallCount(0, 0, {})
        keys, inverse, hits = np.unique(trace, return_inverse=True, return_counts=True)
        total = 0
        classes: Counter = Counter()
        per_key = np.zeros(keys.size, np.int64)
        for i, (key, h) in enumerate(zip(keys.tolist(), hits.tolist())):
            info = self._block_info.get(key)
            if info is None:
                info = classify_block(bytes(self.uc.mem_read(key & 0xFFFFFFFF, key >> 32)))
                self._block_info[key] = info
            n, cls = info
            per_key[i] = n
            total += n * h
            for k, v in cls.items():
                classes[k] += v * h
        steps = None if self._steps is None else self._steps.counts(keys, inverse.reshape(-1), per_key)
        # A block that does not start where the previous one ended was reached by a taken branch.
        starts = trace & 0xFFFFFFFF
        ends = starts + (trace >> 32)
        taken = int(np.count_nonzero(starts[1:] != ends[:-1]))
        taken += int(starts[0] != self._entry_pc)
        # + 1: the final return to STOP_ADDR, whose target block never runs.
        return CallCount(total, taken + 1, {k: int(classes.get(k, 0)) for k in CLASSES}, steps)

    def tick(self, samples) -> tuple[int, np.ndarray, CallCount]:
        """One firmware tick on `samples` (n_in int32 values written to fw_in): (status, int16 output, counts)."""
        vals = np.atleast_1d(np.asarray(samples, dtype=np.int64))
        if vals.size != self.entry.n_in:
            raise FirmwareSimError(f"kernel takes {self.entry.n_in} input samples per tick, got {vals.size}")
        self.uc.mem_write(self.entry.in_addr, vals.astype("<i4").tobytes())
        status, counts = self.call(self.entry.tick)
        out = np.frombuffer(bytes(self.uc.mem_read(self.entry.out_addr, 2 * self.entry.n_out)), dtype="<i2").copy()
        return status, out, counts

    def stack_bytes_used(self) -> int:
        """High-water mark of the stack since load, from the painted RAM (bytes below the top touched)."""
        ram = bytes(self.uc.mem_read(self.ram_base, self.ram_size))
        bss_end = self.entry.ram_end - self.ram_base
        for i in range(bss_end, self.ram_size):
            if ram[i] != STACK_PAINT:
                return self.ram_size - i
        return 0

    def read(self, address: int, n: int) -> bytes:
        """`n` bytes of emulated memory at `address` (flash or RAM)."""
        return bytes(self.uc.mem_read(address, n))
