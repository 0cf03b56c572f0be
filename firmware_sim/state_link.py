"""The state link to the host: tacwire frames over a UART (or USB CDC) at a configurable frame rate.

The firmware hands each frame to a DMA-driven TX ring and never waits. The link model charges the
wire time of every byte (UART 8N1: 10 bit times per byte; USB full-speed CDC: one 64-byte bulk
packet per 1 ms frame at best, i.e. <= 64 kB/s usable here) and drops a frame, counted, when the
ring cannot take it. The frame format is tacwire's (COBS + CRC-32), not defined here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tacwire import StateFrame, encode_frame

from .errors import FirmwareSimError

LINKS = ("uart", "usb-fs")
STREAMS = ("states", "raw", "both")


@dataclass(frozen=True)
class LinkConfig:
    """kind: "uart" or "usb-fs"; baud: UART bit rate; every_n_ticks: one frame per n ticks;
    tx_ring_bytes: DMA ring size; encoder_generation: put in every frame; stream: what goes out, "states" (state
    frames), "raw" (raw-sample frames of the ADC counts) or "both"."""

    kind: str = "uart"
    baud: int = 921_600
    every_n_ticks: int = 1
    tx_ring_bytes: int = 1024
    encoder_generation: int = 0
    stream: str = "states"

    def __post_init__(self) -> None:
        if self.stream not in STREAMS:
            raise FirmwareSimError(f"LinkConfig.stream={self.stream!r} must be one of {STREAMS}")
        if self.kind not in LINKS:
            raise FirmwareSimError(f"LinkConfig.kind={self.kind!r} must be one of {LINKS}")
        if not isinstance(self.baud, int) or not 1200 <= self.baud <= 12_000_000:
            raise FirmwareSimError(f"LinkConfig.baud={self.baud!r} must be an integer in [1200, 12000000]")
        if not isinstance(self.every_n_ticks, int) or not 1 <= self.every_n_ticks <= 1000:
            raise FirmwareSimError(f"LinkConfig.every_n_ticks={self.every_n_ticks!r} must be an integer in [1, 1000]")
        if not isinstance(self.tx_ring_bytes, int) or self.tx_ring_bytes < 64:
            raise FirmwareSimError(f"LinkConfig.tx_ring_bytes={self.tx_ring_bytes!r} must be an integer >= 64")

    @property
    def sends_states(self) -> bool:
        return self.stream in ("states", "both")

    @property
    def sends_raw(self) -> bool:
        return self.stream in ("raw", "both")

    @property
    def bytes_per_s_capacity(self) -> float:
        """Usable link throughput [bytes/s]: baud / 10 for UART 8N1, 64 kB/s for USB full-speed CDC."""
        return self.baud / 10.0 if self.kind == "uart" else 64_000.0


class StateLink:
    """TX side: `send(t_s, frame)` queues the frame's wire bytes at device time t_s; counts drops."""

    def __init__(self, cfg: LinkConfig):
        self.cfg = cfg
        self.frames_sent = 0
        self.frames_dropped = 0
        self.bytes_sent = 0
        self._busy_until_s = 0.0
        self._backlog_bytes = 0.0
        self._last_t = 0.0
        self.max_backlog_bytes = 0.0
        self.wire = bytearray()

    def _drain(self, t_s: float) -> None:
        dt = max(0.0, t_s - self._last_t)
        self._backlog_bytes = max(0.0, self._backlog_bytes - dt * self.cfg.bytes_per_s_capacity)
        self._last_t = t_s

    def send(self, t_s: float, frame) -> int:
        """Queue one frame (a state or raw-sample frame) at device time `t_s` [s]; returns its wire length in bytes
        (0 if it was dropped because the ring is full)."""
        self._drain(t_s)
        data = encode_frame(frame)
        if self._backlog_bytes + len(data) > self.cfg.tx_ring_bytes:
            self.frames_dropped += 1
            return 0
        self._backlog_bytes += len(data)
        self.max_backlog_bytes = max(self.max_backlog_bytes, self._backlog_bytes)
        self.frames_sent += 1
        self.bytes_sent += len(data)
        self.wire += data
        return len(data)


def make_frame(seq: int, t_us: int, generation: int, out_q: np.ndarray, frac_bits: int) -> StateFrame:
    """A state frame of the (n_out,) int16 wire payload `out_q` (value = raw * 2^-frac_bits), stamped `t_us`
    microseconds of device time; `seq` wraps modulo 2^32."""
    return StateFrame(seq=seq % (1 << 32), device_time_us=int(t_us), encoder_generation=generation,
                      payload=np.asarray(out_q, dtype=np.int16), frac_bits=frac_bits)
