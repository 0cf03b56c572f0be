"""The device-to-host clock offset and its drift, estimated from frame timestamps rather than assumed shared.

A frame stamped ``device_time_us`` on the device arrives at host time ``t_rx``; ``t_rx - device_time`` is the
clock offset plus the transport delay of that frame. Delays vary but never go below the link's minimum, so the
lower envelope of these differences is offset + minimum delay: the estimator keeps the minimum per window of host
time (a burst of frames queued while nobody read the port lands in one window, whose minimum is its freshest
frame) and fits the line that lies below every window minimum and closest to them (the linear program of Moon,
Skelly and Towsley, "Estimation and removal of clock skew from network delay measurements", 1999), whose slope
is the drift of the device clock against the host's [ppm] and whose value now is the offset [s]. Unlike a least
squares fit, a few windows of delayed frames only lie above that line instead of tilting it. What no one-way
timestamp can tell apart is the constant minimum delay from the offset, so latencies measured with this offset
are *excess* latencies over the fastest frame, not absolute ones; the in-process demo, whose device stamps with
the host's own clock, measures absolute ones.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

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

    window_s: host time per lower-envelope window [s]; max_windows: windows kept for the drift fit (a ring
    buffer: memory is fixed)."""

    def __init__(self, window_s: float = 1.0, max_windows: int = 600) -> None:
        if not 0.01 <= window_s <= 3600 or not 2 <= max_windows <= 100_000:
            raise VlaAdapterError(f"window_s must be in [0.01, 3600] s and max_windows in 2..100000, got "
                                  f"{window_s}, {max_windows}")
        self.window_s = window_s
        self._minima: collections.deque[tuple[float, float]] = collections.deque(maxlen=max_windows)
        self._cur: tuple[float, float] | None = None  # (host time, host - device) of the current window's minimum
        self._cur_start = 0.0  # host time of the current window's first frame [s]
        self.frames = 0
        self._last_device_us: int | None = None

    def add(self, device_time_us: int, host_rx_time_s: float) -> None:
        """One frame: its device timestamp [us] and its host receive time (time.monotonic()) [s]."""
        if self._last_device_us is not None and device_time_us < self._last_device_us:
            self.reset()  # the device rebooted (its clock restarted): earlier samples describe another clock
        self._last_device_us = device_time_us
        if self._cur is not None and host_rx_time_s - self._cur_start >= self.window_s:
            self._minima.append(self._cur)
            self._cur = None
        diff = host_rx_time_s - device_time_us * 1e-6
        if self._cur is None:
            self._cur, self._cur_start = (host_rx_time_s, diff), host_rx_time_s
        elif diff < self._cur[1]:
            self._cur = (host_rx_time_s, diff)
        self.frames += 1

    def reset(self) -> None:
        """Forget every sample (a new device clock: reboot or reconnect)."""
        self._minima.clear()
        self._cur, self.frames, self._last_device_us = None, 0, None

    def estimate(self) -> ClockOffset | None:
        """The current estimate, or None before the first frame."""
        points = list(self._minima) + ([self._cur] if self._cur is not None else [])
        if not points:
            return None
        if len(self._minima) < 2:
            return ClockOffset(min(d for _, d in points), None, self.frames)
        t = np.array([p[0] for p in self._minima])
        t = t - t[-1]
        d = np.array([p[1] for p in self._minima])
        d_ms = (d - d.min()) * 1e3  # milliseconds above the lowest minimum: well scaled for the solver
        # line a + b t [ms] below every minimum, minimising the summed gap: max n a + b sum(t)
        res = linprog([-len(t), -t.sum()], A_ub=np.column_stack([np.ones_like(t), t]), b_ub=d_ms,
                      bounds=[(None, None), (None, None)], method="highs")
        if res.status != 0:
            return ClockOffset(float(d[-1]), None, self.frames)
        a_ms, b_ms_per_s = res.x
        return ClockOffset(float(d.min() + a_ms * 1e-3), float(b_ms_per_s * 1e3), self.frames)
