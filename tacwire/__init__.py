"""TacWire: the wire frames shared by the fingertip firmware and the host.

Public API (kept small and stable; ``firmware_sim``, ``vla_adapter`` and the recorder import it):

- ``StateFrame``: one tick (seq, device_time_us, encoder_generation, int16/float16 payload).
- ``RawSampleFrame``: force samples (S, C) in ADC counts (int32) or newtons (float32), seq, device time.
- ``CommandFrame`` (host -> device: reset the encoder, choose the stream, report) and ``CountersFrame``
  (the device's answer: its counters, named by ``COUNTER_NAMES``).
- ``encode_frame(frame) -> bytes``: COBS-stuffed, CRC-32-protected, 0x00-delimited wire bytes of any type.
- ``FrameDecoder(accept=...).feed(bytes) -> list[frame]`` with ``.counters`` (CRC errors, gaps, resyncs...).
- ``PtyDevice``: the device end of a pseudo-terminal link (tacwire.pty_device), the transport the
  simulated firmware writes frames into and the host reads with pyserial like /dev/ttyACM0.

The byte layouts are documented in ``tacwire.frame``; ``tacwire/c/`` holds the firmware's C codec.
"""

from tacwire.frame import (
    COUNTER_NAMES,
    MAX_PAYLOAD_ELEMENTS,
    WIRE_REVISION,
    WIRE_VERSION,
    Command,
    CommandFrame,
    CountersFrame,
    DecoderCounters,
    FrameDecoder,
    FrameType,
    PayloadDType,
    RawSampleFrame,
    SampleUnit,
    StateFrame,
    Stream,
    WireError,
    decode_any_body,
    decode_body,
    encode_body,
    encode_frame,
)

__all__ = [
    "COUNTER_NAMES",
    "MAX_PAYLOAD_ELEMENTS",
    "WIRE_REVISION",
    "WIRE_VERSION",
    "Command",
    "CommandFrame",
    "CountersFrame",
    "DecoderCounters",
    "FrameDecoder",
    "FrameType",
    "PayloadDType",
    "RawSampleFrame",
    "SampleUnit",
    "StateFrame",
    "Stream",
    "WireError",
    "decode_any_body",
    "decode_body",
    "encode_body",
    "encode_frame",
]
