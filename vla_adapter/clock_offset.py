"""The device-to-host clock offset and its drift, estimated from frame timestamps rather than assumed shared.

A frame stamped ``device_time_us`` on the device arrives at host time ``t_rx``; ``t_rx - device_time`` is the
clock offset plus the transport delay of that frame. Delays vary but never go below the link's minimum, so the
lower envelope of these differences is offset + minimum delay: the estimator keeps the minimum per window of
frames and fits a line through the window minima (least squares), whose slope is the drift of the device clock
against the host's [ppm] and whose value now is the offset [s]. What no one-way timestamp can tell apart is the
constant minimum delay from the offset, so latencies measured with this offset are *excess* latencies over the
fastest frame, not absolute ones; the in-process demo, whose device stamps with the host's own clock, measures
absolute ones.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np

from vla_adapter.errors import VlaAdapterError


@dataclass(frozen=True)
class ClockOffset:
    """offset_s: host time minus device time at the fastest frames, now [s]; drift_ppm: how fast that offset
    grows (> 0: the device clock runs slow against the host's; None until two windows are full) [ppm];
    frames: samples the estimate rests on."""

    offset_s: float
    drift_ppm: float | None
    frames: int

    def device_to_host_s(self, device_time_us: int) -> float:
        """A recent device timestamp [us] on the host's clock [s]."""
        return device_time_us * 1e-6 + self.offset_s


class ClockOffsetEstimator:
    """Feed ``add(device_time_us, host_rx_time_s)`` per frame; ``estimate()`` at any time.

    window_frames: frames per lower-envelope window (100 = 1 s at 100 Hz); max_windows: windows kept for the
    drift fit (a ring buffer: memory is fixed)."""

    def __init__(self, window_frames: int = 100, max_windows: int = 600) -> None:
        if not 2 <= window_frames <= 100_000 or not 2 <= max_windows <= 100_000:
            raise VlaAdapterError(f"window_frames and max_windows must be in 2..100000, got {window_frames}, "
                                  f"{max_windows}")
        self.window_frames = window_frames
        self._minima: collections.deque[tuple[float, float]] = collections.deque(maxlen=max_windows)
        self._cur: tuple[float, float] | None = None  # (host time, host - device) of the current window's minimum
        self._cur_n = 0
        self.frames = 0
        self._last_device_us: int | None = None

    def add(self, device_time_us: int, host_rx_time_s: float) -> None:
        """One frame: its device timestamp [us] and its host receive time (time.monotonic()) [s]."""
        if self._last_device_us is not None and device_time_us < self._last_device_us:
            self.reset()  # the device rebooted (its clock restarted): earlier samples describe another clock
        self._last_device_us = device_time_us
        diff = host_rx_time_s - device_time_us * 1e-6
        if self._cur is None or diff < self._cur[1]:
            self._cur = (host_rx_time_s, diff)
        self._cur_n += 1
        self.frames += 1
        if self._cur_n >= self.window_frames:
            self._minima.append(self._cur)
            self._cur, self._cur_n = None, 0

    def reset(self) -> None:
        """Forget every sample (a new device clock: reboot or reconnect)."""
        self._minima.clear()
        self._cur, self._cur_n, self.frames, self._last_device_us = None, 0, 0, None

    def estimate(self) -> ClockOffset | None:
        """The current estimate, or None before the first frame."""
        points = list(self._minima) + ([self._cur] if self._cur is not None else [])
        if not points:
            return None
        if len(self._minima) < 2:
            return ClockOffset(min(d for _, d in points), None, self.frames)
        t = np.array([p[0] for p in self._minima])
        d = np.array([p[1] for p in self._minima])
        slope, intercept = np.polyfit(t - t[-1], d, 1)
        # the envelope never sits above a window's true minimum: shift the line down onto the lowest one
        intercept -= max(0.0, float(np.max(intercept + slope * (t - t[-1]) - d)))
        return ClockOffset(float(intercept), float(slope * 1e6), self.frames)
