"""Corruption models shared by the property tests and benchmarks/wire_fuzz.py.

Each case builds a clean stream of valid frames, corrupts it (random bytes, truncation, bit flips,
byte insertion/deletion) and feeds it to a fresh FrameDecoder. The invariant checked: the decoder
never raises, and every frame it yields is byte-identical to one of the frames that was sent
(a corrupted frame passing CRC-32 would have to be a 2**-32 accident; random bytes would have to
form a CRC-valid COBS frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tacwire.frame import FrameDecoder, StateFrame, encode_frame

CORRUPTIONS = ("random_bytes", "truncate", "bit_flips", "insert_delete", "splice_noise")


@dataclass
class FuzzOutcome:
    """One case: the corruption, frames sent, frames the decoder yielded, and those not identical to a sent one."""

    kind: str
    frames_sent: int
    frames_yielded: int
    bad_frames_yielded: int  # frames not identical to any sent frame: must stay 0


def clean_stream(rng: np.random.Generator, n_frames: int) -> tuple[list[StateFrame], bytes]:
    """`n_frames` valid state frames (random length 1-64, int16 or float16 payloads) and their wire bytes."""
    n = int(rng.integers(1, 65))
    gen = int(rng.integers(0, 2**16))
    base = int(rng.integers(0, 2**32))
    frames = []
    for i in range(n_frames):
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
    """Build, corrupt and decode one stream in random fragments; the outcome the invariant is checked on."""
    frames, stream = clean_stream(rng, n_frames)
    data = corrupt(rng, kind, stream)
    dec = FrameDecoder(synced_at_start=bool(rng.random() < 0.5))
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
