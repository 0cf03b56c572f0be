"""TacWire: the wire frames between the fingertip firmware and the host.

The device sends one state frame per encoder tick (100 Hz): the encoder's state vector ``h_t`` together
with the tick's sequence number, the device timestamp of the force sample that produced it, and the
encoder generation (bumped by the device whenever it resets its encoder state). It may also stream the raw
force samples, and it answers the host's command frames with a counters frame. This module is imported by
both ends (``firmware_sim`` writes frames, ``vla_adapter`` and the recorder read them), so it must stay small
and import nothing above the wire. A C implementation for the firmware is in ``tacwire/c/``.

Frame types (wire revision 2)
=============================

Every frame is ``COBS(body) || 0x00`` with a CRC-32 at the end of ``body``; byte 0 of the body is the frame
type, which fixes the layout of the rest:

    type  direction      frame            layout
    ----  -------------  ---------------  --------------------------------------------------------------
    1     device->host   state frame      below ("version 1": revision 1 called byte 0 the version)
    2     either         raw-sample frame force samples, ADC counts or newtons (`RawSampleFrame`)
    3     host->device   command frame    reset the encoder / choose the stream / report (`CommandFrame`)
    4     device->host   counters frame   the device's counters, the answer to every command (`CountersFrame`)

A revision-1 reader drops frames of types 2-4 as format errors (CRC-valid, unknown version) and keeps
reading: the state frame's bytes are unchanged, so old hosts keep working with a revision-2 device.

State frame (type 1, layout version 1)
======================================

A frame on the wire is ``COBS(body) || 0x00``. Every multi-byte integer in ``body`` is
little-endian; there is no padding.

Body (before COBS), ``20 + 2*n + 4`` bytes::

    offset size type     field
    ------ ---- -------- -----------------------------------------------------------------
    0      1    uint8    version             frame type 1 (the state frame's layout version 1)
    1      1    uint8    payload_dtype       1 = int16 fixed point, 2 = IEEE 754 binary16 (float16)
    2      1    uint8    frac_bits           int16 only: value = raw * 2**-frac_bits (0..15);
                                             must be 0 for float16
    3      1    uint8    reserved            must be 0
    4      4    uint32   seq                 tick counter, +1 per frame, wraps modulo 2**32
    8      8    uint64   device_time_us      device clock of the force sample behind this state [us]
    16     2    uint16   encoder_generation  bumped by the device on every encoder-state reset,
                                             wraps modulo 2**16
    18     2    uint16   n                   number of payload elements, 1..MAX_PAYLOAD_ELEMENTS (4096)
    20     2*n  int16[n] or float16[n]       payload: the state vector h_t, element i at 20 + 2*i
    20+2n  4    uint32   crc32               CRC-32 of body[0 : 20+2n]

CRC-32 is the IEEE 802.3 / zlib / PNG CRC: polynomial 0x04C11DB7 (processed reflected, i.e. the
LSB-first constant 0xEDB88320), initial value 0xFFFFFFFF, input and output reflected, final XOR
0xFFFFFFFF. Check value: CRC-32 of the ASCII bytes ``123456789`` is 0xCBF43926. It equals
``zlib.crc32(body[:-4])`` in Python and ``crc32()`` in zlib's C API.

COBS (Consistent Overhead Byte Stuffing, Cheshire & Baker, IEEE/ACM ToN 1999) removes every 0x00
from the body so that 0x00 can delimit frames: the encoded block is a sequence of groups, each a
code byte ``c`` (1..255) followed by ``c - 1`` non-zero data bytes; a group with ``c < 255`` is
followed by an implied 0x00 in the decoded data, except the last group of the block. A reader
therefore (1) splits the byte stream at 0x00, (2) COBS-decodes each chunk, (3) checks the length
is ``24 + 2*n`` for the header's ``n``, (4) checks the CRC, (5) checks version/dtype/reserved.
Any failure drops that chunk only; the next 0x00 re-synchronises the reader. The ``cobs`` package
(``cobs.cobs.encode/decode``) implements exactly this block encoding; we add the delimiter.

A float16 payload that holds NaN or +-inf is refused by both the encoder and the decoder: the
state must be finite for the policy, and a non-finite value means the device-side conversion
overflowed.

Raw-sample frame (type 2), ``24 + 4*S*C + 4`` bytes
====================================================

Force samples as the sensor produced them: S samples of C channels, the first taken at
``device_time_us``, the next ones ``sample_period_us`` apart. A device streams them for recording; the host
sends them to a board running the replay input source (one sample per 100 Hz tick)::

    offset size type        field
    ------ ---- ----------- ---------------------------------------------------------------
    0      1    uint8       frame type 2
    1      1    uint8       unit                1 = ADC counts (int32), 2 = newtons (IEEE 754 binary32)
    2      1    uint8       n_channels C        1..MAX_SAMPLE_CHANNELS (16)
    3      1    uint8       reserved            must be 0
    4      4    uint32      seq                 +1 per raw-sample frame, wraps modulo 2**32
    8      8    uint64      device_time_us      device clock of the first sample [us]
    16     4    uint32      sample_period_us    spacing of the samples [us]; 0 when S = 1
    20     2    uint16      n_samples S         1..; S * C <= MAX_SAMPLE_VALUES (1024)
    22     2    uint16      reserved            must be 0
    24     4*S*C int32 or float32  samples, sample-major: value (s, c) at 24 + 4*(s*C + c)
    24+4SC 4    uint32      crc32               CRC-32 of everything before it

A newtons payload holding NaN or +-inf is refused by both ends.

Command frame (type 3, host -> device), 12 bytes
================================================

::

    offset size type     field
    ------ ---- -------- ---------------------------------------------------------------
    0      1    uint8    frame type 3
    1      1    uint8    command   1 = RESET_ENCODER: zero the encoder state, bump encoder_generation
                                   2 = SET_STREAM: argument 1 = state frames, 2 = raw samples, 3 = both
                                   3 = REPORT_COUNTERS: only the answer
    2      2    uint16   argument  SET_STREAM's choice; 0 for the others
    4      4    uint32   seq       the host's command number, echoed by the answer
    8      4    uint32   crc32

The device answers every command it accepts, after carrying it out, with a counters frame echoing ``seq``.

Counters frame (type 4, device -> host), ``20 + 4*n + 4`` bytes
===============================================================

::

    offset size type      field
    ------ ---- --------- ---------------------------------------------------------------
    0      1    uint8     frame type 4
    1      1    uint8     n         number of counters, 1..MAX_COUNTERS (32)
    2      1    uint8     stream    the stream selection now in force (1 states, 2 raw, 3 both)
    3      1    uint8     reserved  must be 0
    4      4    uint32    seq       the command answered
    8      8    uint64    device_time_us
    16     2    uint16    encoder_generation
    18     2    uint16    reserved  must be 0
    20     4*n  uint32[n] counters, in COUNTER_NAMES order (a newer device may append; readers take the first
                          names they know and keep the rest as ``counter_<i>``)
    20+4n  4    uint32    crc32
"""

from __future__ import annotations

import enum
import struct
import zlib
from dataclasses import dataclass, field

import numpy as np
from cobs import cobs

from tacbase.errors import ToolkitError

WIRE_VERSION = 1          # layout version of the state frame (its byte 0); unchanged since revision 1
WIRE_REVISION = 2         # this document: frame types 1-4
MAX_PAYLOAD_ELEMENTS = 4096
MAX_SAMPLE_CHANNELS = 16
MAX_SAMPLE_VALUES = 1024  # S * C of one raw-sample frame: its body stays below the state frame's maximum
MAX_COUNTERS = 32
HEADER = struct.Struct("<BBBBIQHH")
HEADER_BYTES = HEADER.size  # 20
CRC_BYTES = 4
MIN_BODY_BYTES = HEADER_BYTES + 2 + CRC_BYTES
MAX_BODY_BYTES = HEADER_BYTES + 2 * MAX_PAYLOAD_ELEMENTS + CRC_BYTES
# COBS adds one code byte per started run of 254 data bytes, plus one.
MAX_ENCODED_BYTES = MAX_BODY_BYTES + MAX_BODY_BYTES // 254 + 1
DELIMITER = b"\x00"


class WireError(ToolkitError, ValueError):
    """A frame that cannot be put on the wire (bad field value, payload type or range)."""


class FrameType(enum.IntEnum):
    """Byte 0 of every body."""

    STATE = 1
    RAW_SAMPLES = 2
    COMMAND = 3
    COUNTERS = 4


class PayloadDType(enum.IntEnum):
    """A state frame's payload element type (body byte 1)."""

    INT16 = 1
    FLOAT16 = 2


class SampleUnit(enum.IntEnum):
    """Unit of a raw-sample frame's values: ADC counts (int32) or newtons (float32)."""

    ADC_COUNTS = 1
    NEWTONS = 2


class Command(enum.IntEnum):
    """A command frame's command (body byte 1)."""

    RESET_ENCODER = 1
    SET_STREAM = 2
    REPORT_COUNTERS = 3


class Stream(enum.IntEnum):
    """What the device streams (SET_STREAM's argument): a bit set of state frames and raw samples."""

    STATES = 1
    RAW = 2
    BOTH = 3


# The device's counters, in the order a counters frame carries them (append only; never reorder).
COUNTER_NAMES = (
    "ticks",                 # timer ticks since boot
    "state_frames_sent",
    "raw_frames_sent",
    "rx_frames_ok",          # frames the device decoded (commands and raw samples)
    "rx_crc_errors",
    "rx_bad_frames",         # COBS, length or field errors
    "rx_overflow_bytes",     # bytes lost because the RX ring was full
    "samples_missing",       # forward gaps in the raw-sample seq the device received
    "ticks_without_sample",  # replay input: a tick found no sample waiting (the sample runs at a later tick)
    "overruns",              # a tick edge found the previous step still running
    "held_frames",           # hold policy: the previous state sent again in a late step's slot
    "skipped_ticks",         # skip policy: samples discarded by an overrun
    "commands",              # commands carried out
    "tx_frames_dropped",     # frames not sent because the TX ring was full
    "samples_dropped",       # replay input: samples refused because the sample queue was full
    "stack_used_bytes",      # stack high-water mark since boot (painted RAM below the stack that was touched)
)


_NUMPY_DTYPE = {PayloadDType.INT16: np.dtype("<i2"), PayloadDType.FLOAT16: np.dtype("<f2")}


@dataclass(frozen=True, eq=False)
class StateFrame:
    """One encoder tick as carried on the wire.

    ``payload`` is a 1-D int16 or float16 array of ``n`` elements (the state vector h_t); it is
    stored as a read-only copy. ``frac_bits`` scales an int16 payload (value = raw * 2**-frac_bits).
    ``device_time_us`` is the device clock of the force sample behind this state, in microseconds.
    """

    seq: int
    device_time_us: int
    encoder_generation: int
    payload: np.ndarray
    frac_bits: int = 0
    dtype: PayloadDType = field(init=False)

    def __post_init__(self) -> None:
        _check_uint("seq", self.seq, 32)
        _check_uint("device_time_us", self.device_time_us, 64)
        _check_uint("encoder_generation", self.encoder_generation, 16)
        arr = np.asarray(self.payload)
        if arr.ndim != 1:
            raise WireError(f"payload must be 1-D, got shape {arr.shape}")
        if not 1 <= arr.size <= MAX_PAYLOAD_ELEMENTS:
            raise WireError(f"payload length {arr.size} outside 1..{MAX_PAYLOAD_ELEMENTS}")
        if arr.dtype == np.int16:
            dtype = PayloadDType.INT16
            if not (isinstance(self.frac_bits, int) and 0 <= self.frac_bits <= 15):
                raise WireError(f"frac_bits={self.frac_bits!r} outside 0..15 for an int16 payload")
        elif arr.dtype == np.float16:
            dtype = PayloadDType.FLOAT16
            if self.frac_bits != 0:
                raise WireError(f"frac_bits must be 0 for a float16 payload, got {self.frac_bits!r}")
            if not np.isfinite(arr).all():
                raise WireError("float16 payload holds NaN or inf (overflowed conversion?)")
        else:
            raise WireError(f"payload dtype must be int16 or float16, got {arr.dtype}")
        arr = arr.astype(_NUMPY_DTYPE[dtype], copy=True)
        arr.flags.writeable = False
        object.__setattr__(self, "payload", arr)
        object.__setattr__(self, "dtype", dtype)

    @classmethod
    def from_float(
        cls,
        seq: int,
        device_time_us: int,
        encoder_generation: int,
        values: np.ndarray,
        dtype: PayloadDType | str = PayloadDType.FLOAT16,
        frac_bits: int = 0,
    ) -> StateFrame:
        """Build a frame from a float state vector, refusing (not clipping) out-of-range values.

        ``dtype`` "float16" rounds to binary16 (|x| must stay <= 65504); "int16" quantises to
        round(x * 2**frac_bits), which must fit in int16.
        """
        dtype = PayloadDType[dtype.upper()] if isinstance(dtype, str) else PayloadDType(dtype)
        x = np.asarray(values, dtype=np.float64).reshape(-1)
        if not np.isfinite(x).all():
            raise WireError("state vector holds NaN or inf")
        if dtype is PayloadDType.FLOAT16:
            if np.abs(x).max(initial=0.0) > float(np.finfo(np.float16).max):
                raise WireError(f"state value {np.abs(x).max():.6g} overflows float16 (max 65504)")
            payload = x.astype(np.float16)
        else:
            if not (isinstance(frac_bits, int) and 0 <= frac_bits <= 15):
                raise WireError(f"frac_bits={frac_bits!r} outside 0..15")
            q = np.rint(x * (1 << frac_bits))
            if q.size and (q.max() > 32767 or q.min() < -32768):
                raise WireError(
                    f"state range [{x.min():.6g}, {x.max():.6g}] does not fit int16 "
                    f"with frac_bits={frac_bits}"
                )
            payload = q.astype(np.int16)
        return cls(seq, device_time_us, encoder_generation, payload, frac_bits)

    def values(self) -> np.ndarray:
        """The state vector as float32, shape (n,), in the encoder's units."""
        if self.dtype is PayloadDType.INT16:
            return self.payload.astype(np.float32) * np.float32(2.0**-self.frac_bits)
        return self.payload.astype(np.float32)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, StateFrame):
            return NotImplemented
        return (
            self.seq == other.seq
            and self.device_time_us == other.device_time_us
            and self.encoder_generation == other.encoder_generation
            and self.dtype == other.dtype
            and self.frac_bits == other.frac_bits
            and self.payload.tobytes() == other.payload.tobytes()
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return (
            f"StateFrame(seq={self.seq}, device_time_us={self.device_time_us}, "
            f"encoder_generation={self.encoder_generation}, dtype={self.dtype.name}, n={self.payload.size})"
        )


def _check_uint(name: str, value: object, bits: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value < (1 << bits):
        raise WireError(f"{name}={value!r} must be an integer in 0..2**{bits}-1")


def encode_body(frame: StateFrame) -> bytes:
    """The un-stuffed body (header, payload, CRC-32) of ``frame``; see the module docstring."""
    head = HEADER.pack(
        WIRE_VERSION,
        int(frame.dtype),
        frame.frac_bits,
        0,
        int(frame.seq),
        int(frame.device_time_us),
        int(frame.encoder_generation),
        frame.payload.size,
    )
    data = head + frame.payload.tobytes()
    return data + struct.pack("<I", zlib.crc32(data))


def encode_frame(frame) -> bytes:
    """Wire bytes of one frame of any type: ``COBS(body) + b"\\x00"``."""
    body = encode_body(frame) if isinstance(frame, StateFrame) else frame.to_body()
    return cobs.encode(body) + DELIMITER


def _with_crc(data: bytes) -> bytes:
    return data + struct.pack("<I", zlib.crc32(data))


SAMPLE_HEADER = struct.Struct("<BBBBIQIHH")      # 24 bytes
COMMAND_HEADER = struct.Struct("<BBHI")          # 8 bytes
COUNTERS_HEADER = struct.Struct("<BBBBIQHH")     # 20 bytes
_SAMPLE_DTYPE = {SampleUnit.ADC_COUNTS: np.dtype("<i4"), SampleUnit.NEWTONS: np.dtype("<f4")}


@dataclass(frozen=True, eq=False)
class RawSampleFrame:
    """Force samples as the sensor produced them (frame type 2).

    ``samples`` is (S, C): S samples of C channels, int32 ADC counts or float32 newtons (the dtype picks the
    unit; a 1-D array is one sample of C channels). The first sample was taken at ``device_time_us``, the
    next ones ``sample_period_us`` microseconds apart. Stored as a read-only copy.
    """

    seq: int
    device_time_us: int
    samples: np.ndarray
    sample_period_us: int = 0
    unit: SampleUnit = field(init=False)

    def __post_init__(self) -> None:
        _check_uint("seq", self.seq, 32)
        _check_uint("device_time_us", self.device_time_us, 64)
        _check_uint("sample_period_us", self.sample_period_us, 32)
        arr = np.asarray(self.samples)
        if arr.ndim == 1:
            arr = arr[None, :]
        if arr.ndim != 2:
            raise WireError(f"samples must be (S, C), got shape {arr.shape}")
        s_, c_ = arr.shape
        if not 1 <= c_ <= MAX_SAMPLE_CHANNELS:
            raise WireError(f"samples have {c_} channels, expected 1..{MAX_SAMPLE_CHANNELS}")
        if not 1 <= s_ or s_ * c_ > MAX_SAMPLE_VALUES:
            raise WireError(f"{s_} samples x {c_} channels outside 1..{MAX_SAMPLE_VALUES} values per frame")
        if arr.dtype == np.int32:
            unit = SampleUnit.ADC_COUNTS
        elif arr.dtype == np.float32:
            unit = SampleUnit.NEWTONS
            if not np.isfinite(arr).all():
                raise WireError("newton samples hold NaN or inf")
        else:
            raise WireError(f"samples dtype must be int32 (ADC counts) or float32 (newtons), got {arr.dtype}")
        arr = arr.astype(_SAMPLE_DTYPE[unit], copy=True)
        arr.flags.writeable = False
        object.__setattr__(self, "samples", arr)
        object.__setattr__(self, "unit", unit)

    @property
    def n_samples(self) -> int:
        """S, the samples per channel in this frame."""
        return int(self.samples.shape[0])

    @property
    def n_channels(self) -> int:
        """C, the channels of each sample."""
        return int(self.samples.shape[1])

    def to_body(self) -> bytes:
        """The un-stuffed body: header, samples, CRC-32 (see the module docstring)."""
        head = SAMPLE_HEADER.pack(FrameType.RAW_SAMPLES, int(self.unit), self.n_channels, 0, int(self.seq),
                                  int(self.device_time_us), int(self.sample_period_us), self.n_samples, 0)
        return _with_crc(head + self.samples.tobytes())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RawSampleFrame):
            return NotImplemented
        return self.to_body() == other.to_body()

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return (f"RawSampleFrame(seq={self.seq}, device_time_us={self.device_time_us}, unit={self.unit.name}, "
                f"samples={self.n_samples}x{self.n_channels})")


@dataclass(frozen=True)
class CommandFrame:
    """A host -> device command (frame type 3); ``seq`` is echoed by the device's counters frame."""

    seq: int
    command: Command
    argument: int = 0

    def __post_init__(self) -> None:
        _check_uint("seq", self.seq, 32)
        try:
            object.__setattr__(self, "command", Command(self.command))
        except ValueError:
            raise WireError(f"command={self.command!r} must be one of {[c.value for c in Command]}") from None
        _check_uint("argument", self.argument, 16)
        if self.command is Command.SET_STREAM and self.argument not in (1, 2, 3):
            raise WireError(f"SET_STREAM argument={self.argument} must be 1 (states), 2 (raw) or 3 (both)")
        if self.command is not Command.SET_STREAM and self.argument != 0:
            raise WireError(f"{self.command.name} takes no argument, got {self.argument}")

    def to_body(self) -> bytes:
        """The 12-byte un-stuffed body."""
        return _with_crc(COMMAND_HEADER.pack(FrameType.COMMAND, int(self.command), int(self.argument),
                                             int(self.seq)))


@dataclass(frozen=True)
class CountersFrame:
    """The device's counters (frame type 4): its answer to the command ``seq``.

    ``counters`` maps COUNTER_NAMES (in that order, a prefix of it or more) to uint32 values.
    """

    seq: int
    device_time_us: int
    encoder_generation: int
    stream: Stream
    counters: dict

    def __post_init__(self) -> None:
        _check_uint("seq", self.seq, 32)
        _check_uint("device_time_us", self.device_time_us, 64)
        _check_uint("encoder_generation", self.encoder_generation, 16)
        try:
            object.__setattr__(self, "stream", Stream(self.stream))
        except ValueError:
            raise WireError(f"stream={self.stream!r} must be 1, 2 or 3") from None
        if not 1 <= len(self.counters) <= MAX_COUNTERS:
            raise WireError(f"{len(self.counters)} counters, expected 1..{MAX_COUNTERS}")
        # The wire carries values by position only, so the keys must be exactly the names of those positions.
        expected = counter_names(len(self.counters))
        if list(self.counters) != expected:
            raise WireError(f"counter names {list(self.counters)} must be the first {len(expected)} of "
                            f"COUNTER_NAMES in order: {expected}")
        for k, v in self.counters.items():
            _check_uint(f"counter {k}", v, 32)
        object.__setattr__(self, "counters", dict(self.counters))

    def to_body(self) -> bytes:
        """The un-stuffed body: header, counters, CRC-32."""
        values = list(self.counters.values())
        head = COUNTERS_HEADER.pack(FrameType.COUNTERS, len(values), int(self.stream), 0, int(self.seq),
                                    int(self.device_time_us), int(self.encoder_generation), 0)
        return _with_crc(head + struct.pack(f"<{len(values)}I", *values))


def counter_names(n: int) -> list[str]:
    """Names of the first `n` counters: COUNTER_NAMES, then ``counter_<i>`` for ones a newer device appended."""
    return [COUNTER_NAMES[i] if i < len(COUNTER_NAMES) else f"counter_{i}" for i in range(n)]


class BodyError(ValueError):
    """Why one delimited chunk was rejected; ``kind`` names the decoder counter it increments."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def decode_body(body: bytes) -> StateFrame:
    """Parse one un-stuffed body; raises BodyError(kind) on any length, CRC or field violation."""
    if len(body) < MIN_BODY_BYTES:
        raise BodyError("length_errors", f"body of {len(body)} bytes is shorter than {MIN_BODY_BYTES}")
    version, dtype, frac_bits, reserved, seq, t_us, gen, n = HEADER.unpack_from(body, 0)
    expected = HEADER_BYTES + 2 * n + CRC_BYTES
    if n == 0 or n > MAX_PAYLOAD_ELEMENTS or len(body) != expected:
        raise BodyError("length_errors", f"body of {len(body)} bytes does not match n={n} (needs {expected})")
    (crc,) = struct.unpack_from("<I", body, expected - CRC_BYTES)
    if zlib.crc32(memoryview(body)[: expected - CRC_BYTES]) != crc:
        raise BodyError("crc_errors", "CRC-32 mismatch")
    # Fields are only interpreted after the CRC passed: a CRC-valid frame with bad fields is a
    # device bug or a future version, not line noise.
    if version != WIRE_VERSION:
        raise BodyError("format_errors", f"wire version {version}, this reader understands {WIRE_VERSION}")
    bad_frac = frac_bits > 15 or (dtype == PayloadDType.FLOAT16 and frac_bits != 0)
    if reserved != 0 or dtype not in (1, 2) or bad_frac:
        raise BodyError(
            "format_errors", f"bad header fields dtype={dtype} frac_bits={frac_bits} reserved={reserved}"
        )
    kind = PayloadDType(dtype)
    payload = np.frombuffer(body, dtype=_NUMPY_DTYPE[kind], count=n, offset=HEADER_BYTES)
    if kind is PayloadDType.FLOAT16 and not np.isfinite(payload).all():
        raise BodyError("format_errors", "float16 payload holds NaN or inf")
    return StateFrame(seq, t_us, gen, payload, frac_bits)


def _crc_ok(body: bytes, end: int) -> None:
    (crc,) = struct.unpack_from("<I", body, end)
    if zlib.crc32(memoryview(body)[:end]) != crc:
        raise BodyError("crc_errors", "CRC-32 mismatch")


def _decode_samples(body: bytes) -> RawSampleFrame:
    if len(body) < SAMPLE_HEADER.size + 4 + CRC_BYTES:
        raise BodyError("length_errors", f"raw-sample body of {len(body)} bytes is too short")
    _, unit, c_, res1, seq, t_us, period, s_, res2 = SAMPLE_HEADER.unpack_from(body, 0)
    n = s_ * c_
    expected = SAMPLE_HEADER.size + 4 * n + CRC_BYTES
    if n == 0 or n > MAX_SAMPLE_VALUES or c_ > MAX_SAMPLE_CHANNELS or len(body) != expected:
        raise BodyError("length_errors", f"raw-sample body of {len(body)} bytes does not match {s_}x{c_} samples")
    _crc_ok(body, expected - CRC_BYTES)
    if unit not in (1, 2) or res1 or res2:
        raise BodyError("format_errors", f"bad raw-sample header fields unit={unit} reserved={res1},{res2}")
    dt = _SAMPLE_DTYPE[SampleUnit(unit)]
    values = np.frombuffer(body, dtype=dt, count=n, offset=SAMPLE_HEADER.size).reshape(s_, c_)
    if unit == SampleUnit.NEWTONS and not np.isfinite(values).all():
        raise BodyError("format_errors", "newton samples hold NaN or inf")
    return RawSampleFrame(seq, t_us, values, period)


def _decode_command(body: bytes) -> CommandFrame:
    if len(body) != COMMAND_HEADER.size + CRC_BYTES:
        raise BodyError("length_errors", f"command body of {len(body)} bytes, expected 12")
    _crc_ok(body, COMMAND_HEADER.size)
    _, command, argument, seq = COMMAND_HEADER.unpack_from(body, 0)
    try:
        return CommandFrame(seq, command, argument)
    except WireError as exc:
        raise BodyError("format_errors", str(exc)) from None


def _decode_counters(body: bytes) -> CountersFrame:
    if len(body) < COUNTERS_HEADER.size + 4 + CRC_BYTES:
        raise BodyError("length_errors", f"counters body of {len(body)} bytes is too short")
    _, n, stream, res1, seq, t_us, gen, res2 = COUNTERS_HEADER.unpack_from(body, 0)
    expected = COUNTERS_HEADER.size + 4 * n + CRC_BYTES
    if n == 0 or n > MAX_COUNTERS or len(body) != expected:
        raise BodyError("length_errors", f"counters body of {len(body)} bytes does not match n={n}")
    _crc_ok(body, expected - CRC_BYTES)
    if stream not in (1, 2, 3) or res1 or res2:
        raise BodyError("format_errors", f"bad counters header fields stream={stream} reserved={res1},{res2}")
    values = struct.unpack_from(f"<{n}I", body, COUNTERS_HEADER.size)
    return CountersFrame(seq, t_us, gen, stream, dict(zip(counter_names(n), values)))


def decode_any_body(body: bytes):
    """Parse one un-stuffed body of any frame type; raises BodyError(kind) on any length, CRC or field violation."""
    if not body:
        raise BodyError("length_errors", "empty body")
    kind = body[0]
    if kind == FrameType.RAW_SAMPLES:
        return _decode_samples(body)
    if kind == FrameType.COMMAND:
        return _decode_command(body)
    if kind == FrameType.COUNTERS:
        return _decode_counters(body)
    return decode_body(body)


@dataclass
class DecoderCounters:
    """Running counts of a FrameDecoder. All counts are since construction (or ``reset_counters``).

    frames_ok: frames that passed every check. crc_errors: chunks whose CRC-32 did not match.
    cobs_errors: chunks that were not valid COBS. length_errors: chunks whose length does not fit
    the header. format_errors: CRC-valid chunks with unknown version/dtype or non-finite payload.
    oversize_drops: runs longer than MAX_ENCODED_BYTES without a delimiter (discarded).
    empty_chunks: consecutive delimiters (harmless idle filler). bytes_discarded: bytes in rejected
    chunks. resyncs: times the decoder re-locked onto a good frame after rejecting data (including
    the first frame if the stream was joined mid-frame). seq_gaps: discontinuities in ``seq`` within
    one encoder generation; frames_missing: sum of the forward jumps (frames lost in those gaps);
    generation_changes: frames whose encoder_generation differs from the previous good frame.
    ignored_frames: valid frames of a type the decoder was not asked for (e.g. counters frames on a
    states-only reader). raw_seq_gaps / raw_frames_missing: the same as seq_gaps / frames_missing for
    raw-sample frames. The seq counters above count state frames only.
    """

    frames_ok: int = 0
    crc_errors: int = 0
    cobs_errors: int = 0
    length_errors: int = 0
    format_errors: int = 0
    oversize_drops: int = 0
    empty_chunks: int = 0
    bytes_discarded: int = 0
    resyncs: int = 0
    seq_gaps: int = 0
    frames_missing: int = 0
    generation_changes: int = 0
    ignored_frames: int = 0
    raw_seq_gaps: int = 0
    raw_frames_missing: int = 0

    def as_dict(self) -> dict[str, int]:
        """Every counter by name."""
        return dict(self.__dict__)


class FrameDecoder:
    """Incremental stream decoder: ``feed(bytes) -> list[frame]``; never raises on bad input.

    ``accept`` names the frame classes to yield (default: state frames only, what a host of revision 1
    expects); valid frames of other types are counted in ``ignored_frames`` and dropped.

    Bytes may arrive in any fragmentation. A chunk is everything between two 0x00 delimiters; a
    chunk that fails any check is dropped and counted (see DecoderCounters). Memory is bounded:
    a run without a delimiter longer than MAX_ENCODED_BYTES is discarded until the next 0x00.

    ``synced_at_start=False`` (default) treats the bytes before the first delimiter as a possibly
    partial frame: a reader that opens a serial port mid-stream sees a frame tail first.
    """

    def __init__(self, synced_at_start: bool = False, accept: tuple[type, ...] = (StateFrame,)) -> None:
        self.accept = tuple(accept)
        self.counters = DecoderCounters()
        self._last_raw_seq: int | None = None
        self._buf = bytearray()
        self._overflowing = False
        self._in_sync = synced_at_start
        self._lost_sync = False
        self._last_seq: int | None = None
        self._last_gen: int | None = None

    def reset_stream(self) -> None:
        """Forget partial data and sequence history (new connection); counters are kept."""
        self._buf.clear()
        self._overflowing = False
        self._in_sync = False
        self._lost_sync = False
        self._last_seq = None
        self._last_gen = None
        self._last_raw_seq = None

    def feed(self, data: bytes) -> list:
        """Decode `data` (any fragment of the stream); the frames it completed, in order (never raises)."""
        if not isinstance(data, (bytes, bytearray)):
            data = bytes(data)
        frames: list[StateFrame] = []
        start = 0
        mv = memoryview(data)
        while True:
            end = data.find(0, start)
            if end < 0:
                self._append(mv[start:])
                break
            self._append(mv[start:end])
            self._chunk_done(frames)
            start = end + 1
        return frames

    def _append(self, part: memoryview) -> None:
        if self._overflowing:
            self.counters.bytes_discarded += len(part)
            return
        self._buf += part
        if len(self._buf) > MAX_ENCODED_BYTES:
            self.counters.oversize_drops += 1
            self.counters.bytes_discarded += len(self._buf)
            self._buf.clear()
            self._overflowing = True
            self._lost_sync = True

    def _chunk_done(self, frames: list) -> None:
        c = self.counters
        if self._overflowing:
            self._overflowing = False
            self._in_sync = True
            return
        chunk = bytes(self._buf)
        self._buf.clear()
        first_chunk = not self._in_sync
        self._in_sync = True
        if not chunk:
            if not first_chunk:
                c.empty_chunks += 1
            return
        try:
            frame = decode_any_body(cobs.decode(chunk))
        except cobs.DecodeError:
            c.cobs_errors += 1
            c.bytes_discarded += len(chunk) + 1
            self._lost_sync = True
            return
        except BodyError as err:
            setattr(c, err.kind, getattr(c, err.kind) + 1)
            c.bytes_discarded += len(chunk) + 1
            self._lost_sync = True
            return
        if self._lost_sync:
            c.resyncs += 1
            self._lost_sync = False
        if not isinstance(frame, self.accept):
            c.ignored_frames += 1
            return
        c.frames_ok += 1
        if isinstance(frame, RawSampleFrame):
            if self._last_raw_seq is not None:
                jump = (frame.seq - self._last_raw_seq) % (1 << 32)
                if jump != 1:
                    c.raw_seq_gaps += 1
                    if 1 < jump < (1 << 31):
                        c.raw_frames_missing += jump - 1
            self._last_raw_seq = frame.seq
            frames.append(frame)
            return
        if not isinstance(frame, StateFrame):
            frames.append(frame)
            return
        if self._last_gen is not None and frame.encoder_generation != self._last_gen:
            c.generation_changes += 1
        elif self._last_seq is not None:
            jump = (frame.seq - self._last_seq) % (1 << 32)
            if jump != 1:
                c.seq_gaps += 1
                if 1 < jump < (1 << 31):  # forward jump; 0 = duplicate, huge = went backwards
                    c.frames_missing += jump - 1
        self._last_seq = frame.seq
        self._last_gen = frame.encoder_generation
        frames.append(frame)
