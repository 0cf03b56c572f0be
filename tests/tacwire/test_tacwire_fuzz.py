"""Property tests: hostile input never crashes the decoder or yields a frame that was not sent."""

import zlib

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tacwire import FrameDecoder, StateFrame, encode_body, encode_frame
from tacwire.fuzz import CORRUPTIONS, run_case

FRAMES = [StateFrame.from_float(s, 1000 * s, 7, np.linspace(-1, 1, 16) * s) for s in range(5)]
STREAM = b"".join(encode_frame(f) for f in FRAMES)
SENT = {encode_frame(f) for f in FRAMES}


def _all_sent(frames):
    for f in frames:
        body = encode_body(f)
        assert zlib.crc32(body[:-4]) == int.from_bytes(body[-4:], "little")
        assert encode_frame(f) in SENT


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=4096))
def test_random_bytes_never_crash_or_yield_frames(data):
    dec = FrameDecoder()
    out = dec.feed(data)
    # a CRC-valid COBS frame from random bytes is a ~2**-32 event: none should appear
    assert out == []


@settings(max_examples=300, deadline=None)
@given(st.integers(0, len(STREAM)), st.integers(0, len(STREAM)))
def test_truncation_yields_only_whole_sent_frames(a, b):
    a, b = min(a, b), max(a, b)
    dec = FrameDecoder()
    out = dec.feed(STREAM[a:b])
    _all_sent(out)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, len(STREAM) - 1), st.integers(0, 7)), min_size=1, max_size=8))
def test_bit_flips_never_yield_a_corrupted_frame(flips):
    data = bytearray(STREAM)
    for pos, bit in flips:
        data[pos] ^= 1 << bit
    dec = FrameDecoder(synced_at_start=True)
    out = dec.feed(bytes(data))
    _all_sent(out)
    touched = {pos for pos, _ in flips}
    # frames whose wire bytes were not touched must still come through
    # (a flip to/from 0x00 can only damage the neighbouring frame's delimiter)
    offset = 0
    expected_intact = 0
    for f in FRAMES:
        w = encode_frame(f)
        span = range(max(0, offset - 1), offset + len(w) + 1)
        if not touched.intersection(span):
            expected_intact += 1
        offset += len(w)
    assert len(out) >= expected_intact
    c = dec.counters
    assert c.frames_ok == len(out)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300), st.binary(max_size=300))
def test_garbage_around_a_frame_then_resync(pre, post):
    dec = FrameDecoder()
    out = dec.feed(pre + b"\x00" + STREAM + post)
    assert out == FRAMES
    assert dec.counters.frames_ok == len(FRAMES)


def test_oversize_run_is_bounded_and_recovers():
    dec = FrameDecoder(synced_at_start=True)
    assert dec.feed(b"\x01" * 50_000) == []
    assert dec.counters.oversize_drops == 1
    assert dec.feed(b"\x00" + STREAM) == FRAMES
    assert dec.counters.resyncs == 1


def test_seeded_corruption_models_hold_invariant():
    rng = np.random.default_rng(1234)
    for i in range(500):
        kind = CORRUPTIONS[i % len(CORRUPTIONS)]
        outcome = run_case(rng, kind)
        assert outcome.bad_frames_yielded == 0, outcome
