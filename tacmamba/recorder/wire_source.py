"""Raw-sample frames (tacwire frame type 2) from a byte stream, decoded by tacwire's own decoder.

Counters frames (the device's answer to a command) are kept for the device's own drop counts; state frames are
ignored (counted by the decoder). CRC and framing errors drop one frame and are counted, never fatal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tacwire.frame import (
    Command,
    CommandFrame,
    CountersFrame,
    FrameDecoder,
    RawSampleFrame,
    SampleUnit,
    Stream,
    encode_frame,
)

UNIT_NAMES = {SampleUnit.ADC_COUNTS: "adc_counts", SampleUnit.NEWTONS: "N"}


@dataclass(frozen=True)
class SampleBlock:
    """S samples of C channels: ``values`` (S, C) float64 in ``unit``; the first taken at ``t_s`` on the device
    clock [s] (None when the source has no clock); ``seq`` the frame's sequence number (None for text);
    ``period_s`` the sample spacing the device declares (None when it does not: one sample per frame, text)."""

    t_s: float | None
    values: np.ndarray
    unit: str
    seq: int | None = None
    period_s: float | None = None


class WireSource:
    """``feed(bytes) -> [SampleBlock]``; ``crc_errors`` / ``bad_frames`` / ``frames_missing`` from the decoder."""

    def __init__(self) -> None:
        self.decoder = FrameDecoder(accept=(RawSampleFrame, CountersFrame))
        self.device_counters: dict[str, int] = {}

    @staticmethod
    def start_command() -> bytes:
        """The command asking a device to stream raw samples (a device already streaming just answers it)."""
        return encode_frame(CommandFrame(seq=1, command=Command.SET_STREAM, argument=int(Stream.RAW)))

    def reset_stream(self) -> None:
        self.decoder.reset_stream()

    def feed(self, data: bytes) -> list[SampleBlock]:
        out = []
        for frame in self.decoder.feed(data):
            if isinstance(frame, CountersFrame):
                self.device_counters = dict(frame.counters)
                continue
            out.append(SampleBlock(frame.device_time_us * 1e-6, frame.samples.astype(np.float64),
                                   UNIT_NAMES[frame.unit], frame.seq,
                                   frame.sample_period_us * 1e-6 if frame.n_samples > 1 else None))
        return out

    @property
    def crc_errors(self) -> int:
        return self.decoder.counters.crc_errors

    @property
    def bad_frames(self) -> int:
        c = self.decoder.counters
        return c.cobs_errors + c.length_errors + c.format_errors + c.oversize_drops

    @property
    def frames_missing(self) -> int:
        return self.decoder.counters.raw_frames_missing
