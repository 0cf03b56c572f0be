"""Where a tick's instructions go: per numbered tick step (integer_step.tick_steps.TickStep), from the emulator.

A build generated with step markers (c_codegen.generate(step_marks=True)) records the address of every
`TM_STEP_MARK(step)` of tacmamba_step.c in the ELF section c_codegen.STEP_MARK_SECTION as (address, step) word
pairs; the marker itself is a zero-size label. The emulator's block trace is the ordered list of executed basic
blocks; an instruction belongs to the step of the last marker address executed before it (a marker inside a
block splits that block at the marker's instruction). Every instruction of fw_tick is attributed, so the step
counts sum to the tick's count exactly; the few instructions before the first marker (fw_tick's prologue and
channel loop) go to the first step, REVIN, and those after the final NORM marker (epilogue) to NORM.

Cycles per step are modelled: the step's instructions times the tick's CPI from the profile's cycle model (the
same CPI timing.json reports), so they sum to the tick's kernel cycles. MACs per step follow
tacmamba.model_cost.step_cost, split by step (their sum is its total; tests check it), counted from the image
config so the run path needs no torch. The MAC floor is MACs x 2.39 cycles, the int8 cycles/MAC CMSIS-NN
kernels reach on a Cortex-M4 (MLPerf Tiny v1.0, STM32L4R5), the reference of mcu_profiles.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from integer_step.tick_steps import TickStep
from tacbase.markdown_table import markdown_table

from .c_codegen import STEP_MARK_SECTION
from .errors import FirmwareSimError
from .thumb_decode import is_32bit

MAC_FLOOR_CYCLES_PER_MAC = 2.39
N_SLOTS = max(int(s) for s in TickStep) + 1      # step value -> slot; slot 0 unused


def read_step_marks(elf: Path) -> dict[int, int]:
    """{Thumb address (bit 0 clear): TickStep value} from the ELF32 section STEP_MARK_SECTION of a marked build."""
    data = Path(elf).read_bytes()
    if data[:4] != b"\x7fELF" or data[4] != 1 or data[5] != 1:
        raise FirmwareSimError(f"{elf}: not a little-endian ELF32 file")
    shoff, = struct.unpack_from("<I", data, 0x20)
    shentsize, shnum, shstrndx = struct.unpack_from("<3H", data, 0x2E)

    def header(i):
        return struct.unpack_from("<10I", data, shoff + i * shentsize)

    str_off = header(shstrndx)[4]
    for i in range(shnum):
        h = header(i)
        name = data[str_off + h[0]:data.index(b"\0", str_off + h[0])].decode()
        if name == STEP_MARK_SECTION:
            words = np.frombuffer(data, "<u4", count=h[5] // 4, offset=h[4]).reshape(-1, 2)
            valid = {int(s) for s in TickStep}
            bad = [int(s) for s in words[:, 1] if int(s) not in valid]
            if bad:
                raise FirmwareSimError(f"{elf}: {STEP_MARK_SECTION} names unknown tick steps {bad[:4]}")
            return {int(a) & ~1: int(s) for a, s in words}
    raise FirmwareSimError(f"{elf}: no {STEP_MARK_SECTION} section (build generated without step markers)")


class StepAttributor:
    """Splits block traces into per-step instruction counts for one marked binary.

    `read_code(address, size)` returns the bytes of a block (the emulator's memory)."""

    def __init__(self, marks: dict[int, int], read_code):
        if not marks:
            raise FirmwareSimError("the binary has no step markers")
        self.marks = marks
        self._addrs = np.array(sorted(marks), np.int64)
        self._read = read_code
        self._segments: dict[int, list[tuple[int, int]]] = {}

    def _block_segments(self, key: int) -> list[tuple[int, int]]:
        """[(slot, instructions)] of one block: slot 0 is "the step the block was entered in"."""
        seg = self._segments.get(key)
        if seg is not None:
            return seg
        start, size = key & 0xFFFFFFFF, key >> 32
        code = bytes(self._read(start, size))
        seg, slot, n, i = [], 0, 0, 0
        while i + 1 < size:
            step = self.marks.get(start + i)
            if step is not None:
                if n:
                    seg.append((slot, n))
                slot, n = step, 0
            hw = code[i] | (code[i + 1] << 8)
            i += 4 if is_32bit(hw) else 2
            n += 1
        if n or not seg:
            seg.append((slot, n))
        self._segments[key] = seg
        return seg

    def counts(self, keys: np.ndarray, inverse: np.ndarray, instr_per_key: np.ndarray) -> np.ndarray:
        """Per-slot instruction counts (N_SLOTS,) int64 of one call's trace, given np.unique(trace) as `keys`,
        `inverse` and each key's instruction count."""
        starts = keys & 0xFFFFFFFF
        ends = starts + (keys >> 32)
        lo = np.searchsorted(self._addrs, starts, side="left")
        hi = np.searchsorted(self._addrs, ends, side="left")
        marked_key = hi > lo
        out = np.zeros(N_SLOTS, np.int64)
        marked_pos = np.flatnonzero(marked_key[inverse])
        # the step each marked block leaves behind; the step a block is entered in is that of the last marked
        # block before it (REVIN before the first marker)
        exit_slot = np.zeros(keys.size, np.int64)
        for k in np.flatnonzero(marked_key):
            exit_slot[k] = self._block_segments(int(keys[k]))[-1][0]
        entry = np.full(inverse.size, int(TickStep.REVIN), np.int64)
        if marked_pos.size:
            prev = np.searchsorted(marked_pos, np.arange(inverse.size), side="left") - 1
            has = prev >= 0
            entry[has] = exit_slot[inverse[marked_pos[prev[has]]]]
        plain = ~marked_key[inverse]
        out += np.bincount(entry[plain], weights=instr_per_key[inverse[plain]], minlength=N_SLOTS).astype(np.int64)
        for pos in marked_pos.tolist():
            for slot, n in self._block_segments(int(keys[inverse[pos]])):
                out[slot or entry[pos]] += n
        return out


def step_macs(config: dict) -> dict[TickStep, int]:
    """MACs per tick step of one tick, from the image config (the terms of tacmamba.model_cost.step_cost)."""
    D, E, N, K, R = (int(config[k]) for k in ("d_model", "d_inner", "d_state", "d_conv", "dt_rank"))
    L, C = int(config["n_layers"]), int(config["n_channels"])
    per = {TickStep.REVIN: D,                             # the embedding (RevIN itself: divisions, a sqrt)
           TickStep.IN_PROJ: L * D * 2 * E,
           TickStep.CONV: L * E * K,
           TickStep.X_PROJ_DELTA: L * (E * (R + 2 * N) + R * E),
           TickStep.SCAN: L * (3 * E * N + E),            # decay x state, Delta x B, C . h; the D skip
           TickStep.GATE: L * E,
           TickStep.OUT_PROJ: L * E * D,
           TickStep.NORM: (L + 1) * D}                    # each layer's pre-norm and the final norm
    return {s: C * v for s, v in per.items()}


def steps_list(instructions: np.ndarray, cpi: float, macs: dict[TickStep, int],
               instructions_mean: np.ndarray | None = None) -> list[dict]:
    """timing.json's `steps`: [{"name", "step", "instructions", "cycles", "macs", "mac_floor_cycles"
    [, "instructions_mean"]}] in TickStep order; cycles = instructions x cpi (modelled)."""
    out = []
    for s in TickStep:
        row = {"name": s.label, "step": int(s), "instructions": int(instructions[int(s)]),
               "cycles": float(instructions[int(s)] * cpi), "macs": int(macs[s]),
               "mac_floor_cycles": float(macs[s] * MAC_FLOOR_CYCLES_PER_MAC)}
        if instructions_mean is not None:
            row["instructions_mean"] = float(instructions_mean[int(s)])
        out.append(row)
    return out


def steps_markdown(steps: list[dict], profile_name: str) -> str:
    """The breakdown as a markdown table: instructions, modelled cycles, MACs, the MAC floor and cycles/MAC."""
    tot_i = sum(r["instructions"] for r in steps)
    tot_c = sum(r["cycles"] for r in steps)
    tot_m = sum(r["macs"] for r in steps)
    rows = []
    for r in steps + [{"name": "total", "instructions": tot_i, "cycles": tot_c, "macs": tot_m,
                       "mac_floor_cycles": tot_m * MAC_FLOOR_CYCLES_PER_MAC}]:
        share = 100.0 * r["instructions"] / tot_i if tot_i else 0.0
        cpm = f"{r['cycles'] / r['macs']:.1f}" if r["macs"] else "-"
        rows.append([r["name"], f"{r['instructions']}", f"{share:.1f}", f"{r['cycles']:.0f}", f"{r['macs']}",
                     f"{r['mac_floor_cycles']:.0f}", cpm])
    head = (f"Per-step breakdown of the worst tick on {profile_name} (emulated instructions; cycles modelled as "
            f"instructions x the tick's CPI; MAC floor = MACs x {MAC_FLOOR_CYCLES_PER_MAC} cycles).\n\n")
    return head + markdown_table(["step", "instructions", "% of tick", "cycles (modelled)", "MACs",
                                  "MAC floor cycles", "cycles/MAC"], rows,
                                 ["l", "r", "r", "r", "r", "r", "r"]) + "\n"


def plot_steps(steps: list[dict], path: Path, title: str = "") -> None:
    """steps.png: one stacked bar of the tick's modelled cycles by step, beside a bar of the MAC floor by step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tacbase.atomic_output import atomic_write_with

    fig, ax = plt.subplots(figsize=(7, 5))
    colors = plt.get_cmap("tab10").colors
    for col, key in ((0, "cycles"), (1, "mac_floor_cycles")):
        bottom = 0.0
        for i, r in enumerate(steps):
            ax.bar(col, r[key], bottom=bottom, color=colors[i % len(colors)], label=r["name"] if col == 0 else None,
                   edgecolor="white", width=0.6)
            bottom += r[key]
    ax.set_xticks([0, 1], ["emulated tick\n(modelled cycles)", f"MAC floor\n({MAC_FLOOR_CYCLES_PER_MAC} cycles/MAC)"])
    ax.set_ylabel("cycles per tick")
    ax.set_title(title or "cycles per tick by step")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    atomic_write_with(Path(path), lambda fh: fig.savefig(fh, format="png", dpi=110))
    plt.close(fig)
