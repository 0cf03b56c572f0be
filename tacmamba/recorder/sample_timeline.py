"""Where each incoming sample sits in the episode, from the device's clock: gaps, duplicates and restarts.

Samples are placed one after another at the nominal rate; the device clock is consulted between consecutive
samples only. An interval longer than GAP_PERIODS periods is a gap of ``round(interval * rate) - 1`` missing
samples (recorded as invalid, never interpolated); one shorter than half a period repeats samples already
recorded (the overlap is dropped and counted). Comparing neighbours rather than an absolute grid lets a
sensor's clock run a little off its nominal rate (an HX711's 80 Hz is set by an RC oscillator) without turning
the drift into a gap or a duplicate every hundred samples. A clock that jumps back by more than RESTART_BACK_S
or forward by more than MAX_GAP_S is a device restart: the episode ends and placement starts over. Without a
device clock (text lines of force only) gaps cannot be seen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

RESTART_BACK_S = 1.0
MAX_GAP_S = 10.0
GAP_PERIODS = 1.5     # as tactile_data's recording validation: a longer interval is a gap


@dataclass(frozen=True)
class Placement:
    """``gap`` missing samples before the block, ``skip`` leading samples to drop, ``restart`` the clock jumped."""

    gap: int = 0
    skip: int = 0
    restart: bool = False


class SampleTimeline:
    def __init__(self, rate_in_hz: float) -> None:
        self.rate_in_hz = float(rate_in_hz)
        self.last_t_s: float | None = None   # device time of the last sample placed
        self.next_index = 0
        self.missing = 0
        self.duplicates = 0
        self.restarts = 0

    def anchor(self) -> None:
        """Start over (a new connection, or after a restart): the next block is placed without a look back."""
        self.last_t_s = None
        self.next_index = 0

    def place(self, t_s: float | None, n: int, period_s: float | None = None) -> Placement:
        """Place a block of `n` samples, the first taken at device time `t_s` (None: no clock), spaced
        `period_s` (default 1 / rate_in)."""
        period = 1.0 / self.rate_in_hz
        spacing = period if period_s is None else period_s
        if t_s is None or self.last_t_s is None:
            self.last_t_s = None if t_s is None else t_s + (n - 1) * spacing
            self.next_index += n
            return Placement()
        dt = t_s - self.last_t_s
        if dt < -RESTART_BACK_S or dt > MAX_GAP_S:
            self.restarts += 1
            return Placement(restart=True)
        last = t_s + (n - 1) * spacing
        if dt < 0.5 * period:
            skip = min(n, math.floor(-dt / spacing + 0.5) + 1)
            self.duplicates += skip
            self.next_index += n - skip
            self.last_t_s = max(self.last_t_s, last)
            return Placement(skip=skip)
        gap = round(dt * self.rate_in_hz) - 1 if dt > GAP_PERIODS * period else 0
        self.missing += gap
        self.next_index += gap + n
        self.last_t_s = last
        return Placement(gap=gap)
