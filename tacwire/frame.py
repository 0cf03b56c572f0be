"""TacWire state frame: the one wire format between the fingertip firmware and the host.

The device sends one frame per encoder tick (100 Hz): the encoder's state vector ``h_t`` together
with the tick's sequence number, the device timestamp of the force sample that produced it, and the
encoder generation (bumped by the device whenever it resets its encoder state). This module is
imported by both ends (``firmware_sim`` writes frames, ``vla_adapter`` reads them), so it must stay
small and import nothing above the wire.

Wire format, version 1
======================

A frame on the wire is ``COBS(body) || 0x00``. Every multi-byte integer in ``body`` is
little-endian; there is no padding.

Body (before COBS), ``20 + 2*n + 4`` bytes::

    offset size type     field
    ------ ---- -------- -----------------------------------------------------------------
    0      1    uint8    version             always 1 for this layout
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
"""

from __future__ import annotations

import enum
import struct
import zlib
from dataclasses import dataclass, field

import numpy as np
from cobs import cobs

from tacbase.errors import ToolkitError

WIRE_VERSION = 1
MAX_PAYLOAD_ELEMENTS = 4096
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


class PayloadDType(enum.IntEnum):
    INT16 = 1
    FLOAT16 = 2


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


def encode_frame(frame: StateFrame) -> bytes:
    """Wire bytes of one frame: ``COBS(body) + b"\\x00"``."""
    return cobs.encode(encode_body(frame)) + DELIMITER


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

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


class FrameDecoder:
    """Incremental stream decoder: ``feed(bytes) -> list[StateFrame]``; never raises on bad input.

    Bytes may arrive in any fragmentation. A chunk is everything between two 0x00 delimiters; a
    chunk that fails any check is dropped and counted (see DecoderCounters). Memory is bounded:
    a run without a delimiter longer than MAX_ENCODED_BYTES is discarded until the next 0x00.

    ``synced_at_start=False`` (default) treats the bytes before the first delimiter as a possibly
    partial frame: a reader that opens a serial port mid-stream sees a frame tail first.
    """

    def __init__(self, synced_at_start: bool = False) -> None:
        self.counters = DecoderCounters()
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

    def feed(self, data: bytes) -> list[StateFrame]:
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

    def _chunk_done(self, frames: list[StateFrame]) -> None:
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
            frame = decode_body(cobs.decode(chunk))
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
        c.frames_ok += 1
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
