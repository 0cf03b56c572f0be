"""Round trips, field validation and an independent from-the-docstring reader for tacwire frames."""

import struct
import zlib

import numpy as np
import pytest

from tacwire import FrameDecoder, PayloadDType, StateFrame, WireError, encode_body, encode_frame
from tacwire.frame import MAX_PAYLOAD_ELEMENTS


def spec_reader(stream: bytes) -> list[dict]:
    """A reader written only from tacwire.frame's docstring (own COBS decoder, zlib CRC)."""
    out = []
    for chunk in stream.split(b"\x00"):
        body, i, ok = bytearray(), 0, bool(chunk)
        while i < len(chunk):
            code = chunk[i]
            if code == 0 or i + code > len(chunk):
                ok = False
                break
            body += chunk[i + 1 : i + code]
            i += code
            if code < 255 and i < len(chunk):
                body.append(0)
        if not ok or len(body) < 26:
            continue
        version, dtype, frac, res, seq, t_us, gen, n = struct.unpack_from("<BBBBIQHH", body)
        if len(body) != 24 + 2 * n:
            continue
        (crc,) = struct.unpack_from("<I", body, 20 + 2 * n)
        if crc != zlib.crc32(bytes(body[: 20 + 2 * n])) or version != 1:
            continue
        raw = np.frombuffer(bytes(body[20 : 20 + 2 * n]), dtype="<i2" if dtype == 1 else "<f2")
        vals = raw.astype(np.float64) * (2.0**-frac if dtype == 1 else 1.0)
        out.append({"seq": seq, "t_us": t_us, "gen": gen, "values": vals})
    return out


def test_crc_check_value_of_spec():
    assert zlib.crc32(b"123456789") == 0xCBF43926


@pytest.mark.parametrize("dtype", ["float16", "int16"])
def test_round_trip_and_spec_reader_agree(dtype):
    rng = np.random.default_rng(0)
    frames = [
        StateFrame.from_float(s, 10_000 * s + 7, 3, rng.normal(size=48) * 2, dtype=dtype,
            frac_bits=10 if dtype == "int16" else 0)
        for s in range(20)
    ]
    stream = b"".join(encode_frame(f) for f in frames)
    dec = FrameDecoder(synced_at_start=True)
    got = dec.feed(stream)
    assert got == frames
    assert dec.counters.frames_ok == 20 and dec.counters.crc_errors == 0 and dec.counters.seq_gaps == 0
    spec = spec_reader(stream)
    assert [d["seq"] for d in spec] == list(range(20))
    for d, f in zip(spec, frames):
        assert d["t_us"] == f.device_time_us and d["gen"] == 3
        np.testing.assert_allclose(d["values"], f.values(), rtol=0, atol=0)


def test_payload_with_zeros_and_long_runs_survives_cobs():
    # 255+ non-zero bytes in a row exercise COBS's 0xFF code; zeros exercise the implied-zero rule.
    payload = np.concatenate([np.full(300, 0x0101, np.int16), np.zeros(10, np.int16)])
    f = StateFrame(1, 2, 3, payload)
    wire = encode_frame(f)
    assert wire.count(0) == 1 and wire.endswith(b"\x00")
    assert FrameDecoder(synced_at_start=True).feed(wire) == [f]
    assert len(spec_reader(wire)) == 1


def test_byte_layout_matches_docstring():
    f = StateFrame(0x01020304, 0x1122334455667788, 0xABCD, np.array([1, -2], np.int16), frac_bits=3)
    body = encode_body(f)
    assert body[:4] == bytes([1, 1, 3, 0])
    assert body[4:8] == bytes([4, 3, 2, 1])
    assert body[8:16] == (0x1122334455667788).to_bytes(8, "little")
    assert body[16:18] == bytes([0xCD, 0xAB]) and body[18:20] == bytes([2, 0])
    assert body[20:24] == np.array([1, -2], "<i2").tobytes()
    assert body[24:] == zlib.crc32(body[:24]).to_bytes(4, "little")


def test_fragmented_feed_and_counters():
    frames = [StateFrame.from_float(s, s, 0, np.ones(8)) for s in (0, 1, 2, 5, 6)]
    stream = b"".join(encode_frame(f) for f in frames)
    dec = FrameDecoder(synced_at_start=True)
    got = []
    for i in range(0, len(stream), 7):
        got += dec.feed(stream[i : i + 7])
    assert got == frames
    assert dec.counters.seq_gaps == 1 and dec.counters.frames_missing == 2


def test_joining_mid_stream_resyncs_once():
    frames = [StateFrame.from_float(s, s, 0, np.ones(8)) for s in range(4)]
    stream = b"".join(encode_frame(f) for f in frames)
    dec = FrameDecoder()
    got = dec.feed(stream[9:])
    assert got == frames[1:]
    assert dec.counters.resyncs == 1 and dec.counters.bytes_discarded > 0


def test_generation_change_is_not_a_gap():
    a = StateFrame.from_float(100, 0, 1, np.ones(4))
    b = StateFrame.from_float(0, 0, 2, np.ones(4))
    dec = FrameDecoder(synced_at_start=True)
    dec.feed(encode_frame(a) + encode_frame(b))
    assert dec.counters.generation_changes == 1 and dec.counters.seq_gaps == 0


def test_crc_valid_but_unknown_version_is_format_error():
    from cobs import cobs

    body = bytearray(encode_body(StateFrame.from_float(1, 1, 1, np.ones(4))))
    body[0] = 9
    body[-4:] = zlib.crc32(bytes(body[:-4])).to_bytes(4, "little")
    dec = FrameDecoder(synced_at_start=True)
    assert dec.feed(cobs.encode(bytes(body)) + b"\x00") == []
    assert dec.counters.format_errors == 1


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(seq=-1), "seq"),
        (dict(seq=2**32), "seq"),
        (dict(device_time_us=2**64), "device_time_us"),
        (dict(encoder_generation=70000), "encoder_generation"),
        (dict(payload=np.zeros(0, np.float16)), "payload length"),
        (dict(payload=np.zeros(MAX_PAYLOAD_ELEMENTS + 1, np.float16)), "payload length"),
        (dict(payload=np.zeros(4, np.float32)), "dtype"),
        (dict(payload=np.array([np.nan], np.float16)), "NaN"),
        (dict(payload=np.zeros((2, 2), np.float16)), "1-D"),
        (dict(frac_bits=16, payload=np.zeros(2, np.int16)), "frac_bits"),
    ],
)
def test_bad_frames_are_refused_with_named_field(kwargs, match):
    args = dict(seq=0, device_time_us=0, encoder_generation=0, payload=np.zeros(4, np.float16))
    args.update(kwargs)
    with pytest.raises(WireError, match=match):
        StateFrame(**args)


def test_from_float_refuses_overflow_instead_of_clipping():
    with pytest.raises(WireError, match="float16"):
        StateFrame.from_float(0, 0, 0, np.array([1e6]))
    with pytest.raises(WireError, match="int16"):
        StateFrame.from_float(0, 0, 0, np.array([40.0]), dtype="int16", frac_bits=10)
    with pytest.raises(WireError, match="NaN"):
        StateFrame.from_float(0, 0, 0, np.array([np.inf]))
    f = StateFrame.from_float(0, 0, 0, np.array([1.5, -2.25]), dtype=PayloadDType.INT16, frac_bits=8)
    np.testing.assert_array_equal(f.values(), [1.5, -2.25])


def test_pinned_wire_bytes_of_one_frame():
    # Regression pin: the exact wire bytes of one int16 frame. Any change to the layout, the CRC or the COBS
    # stuffing changes this string and breaks every deployed reader: that needs a new WIRE_VERSION, not a re-pin.
    f = StateFrame(seq=7, device_time_us=70_000, encoder_generation=1,
                   payload=np.array([256, -512, 0, 1000], np.int16), frac_bits=8)
    assert encode_frame(f).hex() == "040101080207010104701101010101010201020401020102fe0107e80336fcdba300"
