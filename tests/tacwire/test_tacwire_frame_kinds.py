"""Wire revision 2: raw-sample, command and counters frames (Python and the firmware's C codec agree byte for byte)."""

import ctypes
import shutil
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tacwire import (
    COUNTER_NAMES,
    Command,
    CommandFrame,
    CountersFrame,
    FrameDecoder,
    RawSampleFrame,
    StateFrame,
    Stream,
    WireError,
    encode_frame,
)
from tacwire.frame import counter_names

ALL = (StateFrame, RawSampleFrame, CommandFrame, CountersFrame)
C_DIR = Path(__file__).resolve().parents[2] / "tacwire" / "c"


def _mixed_frames():
    counters = dict(zip(COUNTER_NAMES, range(100, 100 + len(COUNTER_NAMES))))
    return [
        StateFrame(0, 0, 1, np.array([1, 2, 3], np.int16), frac_bits=4),
        RawSampleFrame(0, 10_000, np.array([[2048]], np.int32)),
        RawSampleFrame(1, 11_000, np.arange(20, dtype=np.float32).reshape(10, 2) * 0.5, sample_period_us=1000),
        CommandFrame(7, Command.SET_STREAM, int(Stream.BOTH)),
        CommandFrame(8, Command.RESET_ENCODER),
        CountersFrame(8, 123_456, 2, Stream.STATES, counters),
        StateFrame(1, 10_000, 1, np.array([4, 5, 6], np.int16), frac_bits=4),
    ]


def test_every_kind_round_trips_and_a_states_reader_ignores_the_others():
    frames = _mixed_frames()
    wire = b"".join(encode_frame(f) for f in frames)
    dec = FrameDecoder(synced_at_start=True, accept=ALL)
    assert dec.feed(wire) == frames
    assert dec.counters.frames_ok == len(frames) and dec.counters.seq_gaps == 0
    states = FrameDecoder(synced_at_start=True)
    assert states.feed(wire) == [frames[0], frames[-1]]
    assert states.counters.ignored_frames == len(frames) - 2 and states.counters.format_errors == 0


def test_raw_sample_layout_matches_docstring():
    f = RawSampleFrame(0x01020304, 0x1122334455667788, np.array([[7, -1]], np.int32), sample_period_us=0)
    body = f.to_body()
    assert body[:4] == bytes([2, 1, 2, 0])
    assert body[4:8] == bytes([4, 3, 2, 1])
    assert body[8:16] == (0x1122334455667788).to_bytes(8, "little")
    assert body[16:20] == bytes(4) and body[20:22] == bytes([1, 0]) and body[22:24] == bytes(2)
    assert body[24:32] == np.array([7, -1], "<i4").tobytes()
    assert body[32:] == zlib.crc32(body[:32]).to_bytes(4, "little")
    cmd = CommandFrame(5, Command.SET_STREAM, 2).to_body()
    assert cmd[:8] == bytes([3, 2, 2, 0, 5, 0, 0, 0]) and len(cmd) == 12


def test_counters_frame_names_values_and_appended_unknowns():
    values = {name: i for i, name in enumerate(counter_names(len(COUNTER_NAMES) + 2))}
    f = CountersFrame(1, 2, 3, Stream.RAW, values)
    (got,) = FrameDecoder(synced_at_start=True, accept=ALL).feed(encode_frame(f))
    assert list(got.counters)[: len(COUNTER_NAMES)] == list(COUNTER_NAMES)
    assert got.counters[f"counter_{len(COUNTER_NAMES)}"] == len(COUNTER_NAMES)
    assert got.stream is Stream.RAW and got.encoder_generation == 3


def test_raw_sample_seq_gaps_are_counted_apart_from_state_gaps():
    frames = [RawSampleFrame(s, s, np.array([s], np.int32)) for s in (0, 1, 4, 5)]
    dec = FrameDecoder(synced_at_start=True, accept=ALL)
    dec.feed(b"".join(encode_frame(f) for f in frames))
    assert dec.counters.raw_seq_gaps == 1 and dec.counters.raw_frames_missing == 2 and dec.counters.seq_gaps == 0


@pytest.mark.parametrize("make, match", [
    (lambda: RawSampleFrame(0, 0, np.array([np.nan], np.float32)), "NaN"),
    (lambda: RawSampleFrame(0, 0, np.zeros((1, 17), np.int32)), "channels"),
    (lambda: RawSampleFrame(0, 0, np.zeros((1025, 1), np.int32)), "values per frame"),
    (lambda: RawSampleFrame(0, 0, np.zeros(2, np.float64)), "dtype"),
    (lambda: CommandFrame(0, 9), "command"),
    (lambda: CommandFrame(0, Command.SET_STREAM, 4), "SET_STREAM"),
    (lambda: CommandFrame(0, Command.RESET_ENCODER, 1), "no argument"),
    (lambda: CountersFrame(0, 0, 0, 5, {"ticks": 1}), "stream"),
    (lambda: CountersFrame(0, 0, 0, 1, {"ticks": -1}), "counter ticks"),
])
def test_bad_fields_are_refused_by_name(make, match):
    with pytest.raises(WireError, match=match):
        make()


MIXED = b"".join(encode_frame(f) for f in _mixed_frames())
MIXED_SENT = {encode_frame(f) for f in _mixed_frames()}


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, len(MIXED) - 1), st.integers(0, 7)), min_size=1, max_size=8),
       st.binary(max_size=64))
def test_mixed_kind_stream_under_bit_flips_never_yields_an_unsent_frame(flips, noise):
    data = bytearray(MIXED)
    for pos, bit in flips:
        data[pos] ^= 1 << bit
    dec = FrameDecoder(accept=ALL)
    for f in dec.feed(noise + bytes(data)):
        assert encode_frame(f) in MIXED_SENT


# ---- the C codec the firmware links ---------------------------------------------------------------------------

class _Frame(ctypes.Structure):
    _fields_ = [("type", ctypes.c_uint8), ("seq", ctypes.c_uint32), ("device_time_us", ctypes.c_uint64),
                ("command", ctypes.c_uint8), ("argument", ctypes.c_uint16), ("n_samples", ctypes.c_uint16),
                ("n_channels", ctypes.c_uint8), ("samples", ctypes.c_int32 * 16)]


@pytest.fixture(scope="module")
def clib(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("host gcc missing (apt-get install gcc)")
    so = tmp_path_factory.mktemp("tw") / "libtacwire.so"
    subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC",
                    str(C_DIR / "tacwire.c"), "-o", str(so)], check=True, capture_output=True)
    lib = ctypes.CDLL(str(so))
    for name in ("tw_encode_state", "tw_encode_samples_i32", "tw_encode_counters", "tw_crc32"):
        getattr(lib, name).restype = ctypes.c_size_t if name != "tw_crc32" else ctypes.c_uint32
    lib.tw_crc32.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
    lib.tw_encode_state.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint32, ctypes.c_uint64,
                                    ctypes.c_uint16, ctypes.POINTER(ctypes.c_int16), ctypes.c_uint16, ctypes.c_uint8]
    lib.tw_encode_samples_i32.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint32, ctypes.c_uint64,
                                          ctypes.c_uint32, ctypes.POINTER(ctypes.c_int32), ctypes.c_uint16,
                                          ctypes.c_uint8]
    lib.tw_encode_counters.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint32, ctypes.c_uint64,
                                       ctypes.c_uint16, ctypes.c_uint8, ctypes.POINTER(ctypes.c_uint32),
                                       ctypes.c_uint8]
    lib.tw_rx_byte.restype = ctypes.c_int
    return lib


def _c_call(fn, *args):
    buf = ctypes.create_string_buffer(4096)
    n = fn(buf, len(buf), *args)
    assert n > 0
    return buf.raw[:n]


def test_c_encoders_write_the_python_bytes(clib):
    assert clib.tw_crc32(b"123456789", 9) == 0xCBF43926
    payload = np.array([256, -512, 0, 1000] + [0x0101] * 200, np.int16)      # > 254 non-zero bytes: COBS 0xFF
    ref = encode_frame(StateFrame(7, 70_000, 1, payload, frac_bits=8))
    got = _c_call(clib.tw_encode_state, 7, 70_000, 1, payload.ctypes.data_as(ctypes.POINTER(ctypes.c_int16)),
                  payload.size, 8)
    assert got == ref
    samples = np.array([[1, -2], [3, 40000]], np.int32)
    ref = encode_frame(RawSampleFrame(9, 2**40, samples, sample_period_us=1000))
    got = _c_call(clib.tw_encode_samples_i32, 9, 2**40, 1000, samples.ctypes.data_as(ctypes.POINTER(ctypes.c_int32)),
                  2, 2)
    assert got == ref
    vals = np.arange(1, len(COUNTER_NAMES) + 1, dtype=np.uint32)
    ref = encode_frame(CountersFrame(3, 5, 6, Stream.BOTH, dict(zip(COUNTER_NAMES, vals.tolist()))))
    got = _c_call(clib.tw_encode_counters, 3, 5, 6, 3, vals.ctypes.data_as(ctypes.POINTER(ctypes.c_uint32)), vals.size)
    assert got == ref


_RX_BODY = 24 + 4 * 16 + 4          # TW_RX_MAX_BODY with the default TW_RX_MAX_VALUES of 16


class _Rx(ctypes.Structure):
    """tw_rx_t as declared in tacwire.h (ctypes lays it out as the C compiler does)."""

    _fields_ = [("buf", ctypes.c_uint8 * (_RX_BODY + _RX_BODY // 254 + 2)), ("len", ctypes.c_size_t),
                ("overflow", ctypes.c_uint8), ("frames_ok", ctypes.c_uint32), ("crc_errors", ctypes.c_uint32),
                ("bad_frames", ctypes.c_uint32)]


def test_c_receiver_accepts_python_frames_and_counts_bad_ones(clib):
    rx = _Rx()
    clib.tw_rx_init(ctypes.byref(rx))
    out = _Frame()
    from cobs import cobs

    body = bytearray(CommandFrame(12, Command.RESET_ENCODER).to_body())
    body[4] ^= 0x40                                                  # seq changed after the CRC was computed
    bad = cobs.encode(bytes(body)) + b"\x00"
    wire = (b"\x00\x00" + encode_frame(CommandFrame(11, Command.SET_STREAM, 3))
            + encode_frame(RawSampleFrame(4, 40_000, np.array([[1234]], np.int32)))
            + bytes(bad)                                                                # CRC error
            + encode_frame(RawSampleFrame(5, 0, np.array([[1.0]], np.float32))))        # newtons: not for the ADC path
    got = []
    for b in wire:
        if clib.tw_rx_byte(ctypes.byref(rx), ctypes.c_uint8(b), ctypes.byref(out)):
            if out.type == 3:
                got.append(("command", out.seq, out.command, out.argument))
            else:
                got.append(("samples", out.seq, out.device_time_us, out.n_samples, out.n_channels, out.samples[0]))
    assert got == [("command", 11, 2, 3), ("samples", 4, 40_000, 1, 1, 1234)]
    assert (rx.frames_ok, rx.crc_errors, rx.bad_frames) == (2, 1, 1)


def test_counters_frame_refuses_names_out_of_wire_order():
    # the wire carries counters by position: {"ticks", "overruns"} would decode as ticks and state_frames_sent
    with pytest.raises(WireError, match="COUNTER_NAMES in order"):
        CountersFrame(0, 0, 0, Stream.RAW, {"ticks": 31, "overruns": 2})
