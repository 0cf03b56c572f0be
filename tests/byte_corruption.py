"""The corruptions the reader fuzz tests apply to a valid file: bit flips, truncation, inserted junk."""

from __future__ import annotations

from hypothesis import strategies as st


def corrupt(data: st.DataObject, blob: bytes) -> bytes:
    """`blob` with 1-4 bytes flipped, cut short, or with up to 64 random bytes spliced in (hypothesis draws which)."""
    out = bytearray(blob)
    kind = data.draw(st.sampled_from(["flip", "cut", "splice"]))
    if kind == "flip":
        for i in data.draw(st.lists(st.integers(0, len(out) - 1), min_size=1, max_size=4)):
            out[i] ^= data.draw(st.integers(1, 255))
    elif kind == "cut":
        out = out[:data.draw(st.integers(0, len(out) - 1))]
    else:
        i = data.draw(st.integers(0, len(out)))
        out[i:i] = data.draw(st.binary(min_size=1, max_size=64))
    return bytes(out)
