"""Corruption models shared by the property tests and benchmarks/wire_fuzz.py.

Each case builds a clean stream of valid frames (state frames, or all four frame kinds), corrupts it
(random bytes, truncation, bit flips, byte insertion/deletion) and feeds it to a fresh FrameDecoder.
The invariant checked: the decoder never raises, and every frame it yields is byte-identical to one
of the frames that was sent (a corrupted frame passing CRC-32 would have to be a 2**-32 accident;
random bytes would have to form a CRC-valid COBS frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tacwire.frame import (
    COUNTER_NAMES,
    Command,
    CommandFrame,
    CountersFrame,
    FrameDecoder,
    RawSampleFrame,
    StateFrame,
    Stream,
    encode_frame,
)

ALL_KINDS = (StateFrame, RawSampleFrame, CommandFrame, CountersFrame)

CORRUPTIONS = ("random_bytes", "truncate", "bit_flips", "insert_delete", "splice_noise")


@dataclass
class FuzzOutcome:
    """One case: the corruption, frames sent, frames the decoder yielded, and those not identical to a sent one."""

    kind: str
    frames_sent: int
    frames_yielded: int
    bad_frames_yielded: int  # frames not identical to any sent frame: must stay 0


def _other_kind(rng: np.random.Generator, i: int):
    """A random valid raw-sample, command or counters frame."""
    pick = int(rng.integers(0, 3))
    if pick == 0:
        c, n = int(rng.integers(1, 17)), int(rng.integers(1, 9))
        if rng.random() < 0.5:
            return RawSampleFrame(i, int(rng.integers(0, 2**63)), rng.integers(-(2**31), 2**31, (n, c), dtype=np.int32))
        return RawSampleFrame(i, i, rng.normal(size=(n, c)).astype(np.float32), sample_period_us=1000)
    if pick == 1:
        cmd = Command(int(rng.integers(1, 4)))
        return CommandFrame(i, cmd, int(rng.integers(1, 4)) if cmd is Command.SET_STREAM else 0)
    n = int(rng.integers(1, len(COUNTER_NAMES) + 1))
    return CountersFrame(i, i, int(rng.integers(0, 2**16)), Stream(int(rng.integers(1, 4))),
                         dict(zip(COUNTER_NAMES[:n], rng.integers(0, 2**32, n).tolist())))


def clean_stream(rng: np.random.Generator, n_frames: int, mixed: bool = False) -> tuple[list, bytes]:
    """`n_frames` valid state frames (random length 1-64, int16 or float16 payloads) and their wire bytes; with
    `mixed`, each frame is instead, with probability 1/2, a raw-sample, command or counters frame."""
    n = int(rng.integers(1, 65))
    gen = int(rng.integers(0, 2**16))
    base = int(rng.integers(0, 2**32))
    frames = []
    for i in range(n_frames):
        if mixed and rng.random() < 0.5:
            frames.append(_other_kind(rng, i))
            continue
        if rng.random() < 0.5:
            payload = rng.normal(scale=4.0, size=n).astype(np.float16)
            frames.append(StateFrame((base + i) % 2**32, int(rng.integers(0, 2**63)), gen, payload))
        else:
            payload = rng.integers(-(2**15), 2**15, size=n).astype(np.int16)
            frames.append(StateFrame((base + i) % 2**32, i, gen, payload, frac_bits=int(rng.integers(0, 16))))
    return frames, b"".join(encode_frame(f) for f in frames)


def corrupt(rng: np.random.Generator, kind: str, stream: bytes) -> bytes:
    """`stream` damaged by one corruption of kind `kind` (one of CORRUPTIONS)."""
    data = bytearray(stream)
    if kind == "random_bytes":
        return rng.integers(0, 256, size=int(rng.integers(0, 2048)), dtype=np.uint8).tobytes()
    if kind == "truncate":
        a = int(rng.integers(0, len(data) + 1))
        b = int(rng.integers(a, len(data) + 1))
        return bytes(data[a:b])
    if kind == "bit_flips":
        for _ in range(int(rng.integers(1, 9))):
            pos = int(rng.integers(0, len(data)))
            data[pos] ^= 1 << int(rng.integers(0, 8))
        return bytes(data)
    if kind == "insert_delete":
        for _ in range(int(rng.integers(1, 5))):
            pos = int(rng.integers(0, len(data) + 1))
            if rng.random() < 0.5 and len(data) > 1:
                del data[min(pos, len(data) - 1)]
            else:
                data.insert(pos, int(rng.integers(0, 256)))
        return bytes(data)
    if kind == "splice_noise":
        noise = rng.integers(0, 256, size=int(rng.integers(1, 300)), dtype=np.uint8).tobytes()
        pos = int(rng.integers(0, len(data) + 1))
        return bytes(data[:pos]) + noise + bytes(data[pos:])
    raise ValueError(f"unknown corruption kind {kind!r}; expected one of {CORRUPTIONS}")


def run_case(rng: np.random.Generator, kind: str, n_frames: int = 4) -> FuzzOutcome:
    """Build, corrupt and decode one stream in random fragments; the outcome the invariant is checked on. Half the
    cases mix all four frame kinds and decode them all."""
    mixed = bool(rng.random() < 0.5)
    frames, stream = clean_stream(rng, n_frames, mixed=mixed)
    data = corrupt(rng, kind, stream)
    dec = FrameDecoder(synced_at_start=bool(rng.random() < 0.5), accept=ALL_KINDS if mixed else (StateFrame,))
    got: list[StateFrame] = []
    # random fragmentation, as a serial read() returns arbitrary slices
    i = 0
    while i < len(data):
        step = int(rng.integers(1, 200))
        got += dec.feed(data[i : i + step])
        i += step
    sent = {encode_frame(f) for f in frames}
    bad = sum(encode_frame(f) not in sent for f in got)
    return FuzzOutcome(kind, len(frames), len(got), bad)
