"""Classify Thumb/Thumb-2 instructions into the timing classes of the Cortex-M cycle tables.

The emulator reports executed basic blocks (address, size); this module splits a block into
instructions (a halfword whose top five bits are 0b11101, 0b11110 or 0b11111 starts a 32-bit
encoding, ARMv7-M ARM A5.1) and sorts each into one class of the Cortex-M4 TRM instruction timing
table (ALU, load, store, load/store multiple with its register count, multiply, divide, branch,
floating point). Hand-written because no maintained Python disassembler is installed here
(capstone is not a dependency) and only this coarse split is needed; encodings follow the ARMv7-M
Architecture Reference Manual, sections A5.2 (16-bit) and A5.3 (32-bit).
"""

from __future__ import annotations

from collections import Counter

CLASSES = ("alu", "load", "store", "ldm_regs", "stm_regs", "multiple", "mul", "div", "branch", "fp")


def is_32bit(hw: int) -> bool:
    """True when the Thumb halfword `hw` starts a 32-bit (Thumb-2) instruction (top five bits 0b11101..0b11111)."""
    return (hw >> 11) in (0b11101, 0b11110, 0b11111)


def _classify16(hw: int) -> dict[str, int]:
    if (hw >> 11) == 0b01001:                          # LDR (literal)
        return {"load": 1}
    if (hw >> 12) == 0b0101:                           # load/store register offset
        return {"store": 1} if ((hw >> 9) & 7) <= 2 else {"load": 1}
    if (hw >> 13) == 0b011 or (hw >> 12) in (0b1000, 0b1001):   # LDR/STR(B/H) imm, SP-relative
        return {"load": 1} if (hw >> 11) & 1 else {"store": 1}
    if (hw >> 12) == 0b1100:                           # STM/LDM
        n = bin(hw & 0xFF).count("1")
        return {"multiple": 1, "ldm_regs": n} if (hw >> 11) & 1 else {"multiple": 1, "stm_regs": n}
    if (hw & 0xFE00) == 0xB400:                        # PUSH {.., LR}
        return {"multiple": 1, "stm_regs": bin(hw & 0x1FF).count("1")}
    if (hw & 0xFE00) == 0xBC00:                        # POP {.., PC}: also a branch when PC is popped
        out = {"multiple": 1, "ldm_regs": bin(hw & 0x1FF).count("1")}
        if hw & 0x100:
            out["branch"] = 1
        return out
    if (hw >> 12) == 0b1101 and ((hw >> 8) & 0xF) < 0xE:    # B<cond>
        return {"branch": 1}
    if (hw >> 11) == 0b11100:                          # B
        return {"branch": 1}
    if (hw & 0xFF00) == 0x4700:                        # BX / BLX register
        return {"branch": 1}
    if (hw & 0xF500) == 0xB100:                        # CBZ / CBNZ
        return {"branch": 1}
    if (hw & 0xFFC0) == 0x4340:                        # MULS
        return {"mul": 1}
    if (hw & 0xFF87) == 0x4687:                        # MOV PC, Rm
        return {"branch": 1}
    return {"alu": 1}


def _classify32(hw1: int, hw2: int) -> dict[str, int]:
    op1 = (hw1 >> 11) & 3
    op2 = (hw1 >> 4) & 0x7F
    if op1 == 0b01:
        if (op2 & 0b1100100) == 0b0000000:             # LDM / STM (and POP.W / PUSH.W)
            n = bin(hw2 & 0xFFFF).count("1")
            load = (hw1 >> 4) & 1
            out = {"multiple": 1, ("ldm_regs" if load else "stm_regs"): n}
            if load and hw2 & 0x8000:
                out["branch"] = 1
            return out
        if (op2 & 0b1100100) == 0b0000100:             # LDRD/STRD, LDREX/STREX, TBB/TBH
            if (hw1 & 0xFFF0) == 0xE8D0 and (hw2 & 0xFFE0) in (0xF000,):   # TBB/TBH
                return {"load": 1, "branch": 1}
            load = (hw1 >> 4) & 1
            if (op2 & 0b0010010) or (op2 & 0b1000000) == 0 and (hw1 >> 8) & 1:
                return {"multiple": 1, ("ldm_regs" if load else "stm_regs"): 2}
            return {"load": 1} if load else {"store": 1}
        if (op2 & 0b1100000) == 0b0100000:             # data processing, shifted register
            return {"alu": 1}
        return {"fp": 1}                               # coprocessor / FPU
    if op1 == 0b10:
        if hw2 & 0x8000:                               # branches and miscellaneous control
            kind = (hw2 >> 12) & 0b101
            if kind in (0b001, 0b101, 0b100):          # B.W, BL, BLX
                return {"branch": 1}
            cond = (hw1 >> 6) & 0xF
            if kind == 0b000 and cond < 0xE:           # B<cond>.W
                return {"branch": 1}
            return {"alu": 1}                          # MSR/MRS/hints/barriers
        return {"alu": 1}                              # data processing, immediate
    # op1 == 0b11
    if (op2 & 0b1110001) == 0b0000000:                 # store single
        return {"store": 1}
    if (op2 & 0b1100111) in (0b0000001, 0b0000011, 0b0000101):   # LDRB/LDRH/LDR (+ hints)
        rt = (hw2 >> 12) & 0xF
        if (op2 & 0b1100111) == 0b0000101 and rt == 15:           # LDR PC
            return {"load": 1, "branch": 1}
        return {"load": 1}
    if (op2 & 0b1110000) == 0b0100000:                 # data processing, register
        return {"alu": 1}
    if (op2 & 0b1111000) == 0b0110000:                 # multiply, multiply-accumulate
        return {"mul": 1}
    if (op2 & 0b1111000) == 0b0111000:                 # long multiply, long MAC, divide
        sub1 = (hw1 >> 4) & 7
        sub2 = (hw2 >> 4) & 0xF
        if sub1 in (0b001, 0b011) and sub2 == 0b1111:
            return {"div": 1}
        return {"mul": 1}
    return {"fp": 1}


def classify_block(code: bytes) -> tuple[int, Counter]:
    """Split `code` (little-endian Thumb) into instructions: (count, Counter of class -> occurrences)."""
    counts: Counter = Counter()
    n = 0
    i = 0
    size = len(code)
    while i + 1 < size:
        hw = code[i] | (code[i + 1] << 8)
        if is_32bit(hw):
            if i + 3 >= size:
                break
            hw2 = code[i + 2] | (code[i + 3] << 8)
            counts.update(_classify32(hw, hw2))
            i += 4
        else:
            counts.update(_classify16(hw))
            i += 2
        n += 1
    return n, counts
