"""Where each incoming sample sits on the input grid, from the device's clock: gaps, duplicates and restarts.

Sample k of an episode is at device time ``t0 + k / rate_in``. A block whose first sample lands later than the
next free index leaves a gap (missing samples, recorded as invalid, never interpolated); one that lands earlier
repeats samples already recorded (the overlap is dropped and counted). A clock that jumps back by more than
RESTART_BACK_S or forward by more than MAX_GAP_S is a device restart: the episode ends and the grid re-anchors.
Without a device clock (text lines of force only) samples are placed one after another: gaps cannot be seen.
"""

from __future__ import annotations

from dataclasses import dataclass

RESTART_BACK_S = 1.0
MAX_GAP_S = 10.0


@dataclass(frozen=True)
class Placement:
    """``gap`` missing samples before the block, ``skip`` leading samples to drop, ``restart`` the clock jumped."""

    gap: int = 0
    skip: int = 0
    restart: bool = False


class SampleTimeline:
    def __init__(self, rate_in_hz: float) -> None:
        self.rate_in_hz = float(rate_in_hz)
        self.t0_s: float | None = None
        self.next_index = 0
        self.missing = 0
        self.duplicates = 0
        self.restarts = 0

    def anchor(self, t_s: float | None) -> None:
        """Start a new grid at device time `t_s` (a new episode)."""
        self.t0_s = t_s
        self.next_index = 0

    def place(self, t_s: float | None, n: int) -> Placement:
        """Place a block of `n` samples whose first was taken at `t_s` (None: right after the previous one)."""
        if t_s is None or self.t0_s is None:
            if self.t0_s is None and t_s is not None and self.next_index == 0:
                self.t0_s = t_s
            self.next_index += n
            return Placement()
        k = round((t_s - self.t0_s) * self.rate_in_hz)
        delta = k - self.next_index
        if delta < -RESTART_BACK_S * self.rate_in_hz or delta > MAX_GAP_S * self.rate_in_hz:
            self.restarts += 1
            return Placement(restart=True)
        if delta < 0:
            skip = min(n, -delta)
            self.duplicates += skip
            self.next_index = max(self.next_index, k + n)
            return Placement(skip=skip)
        self.missing += delta
        self.next_index = k + n
        return Placement(gap=delta)
