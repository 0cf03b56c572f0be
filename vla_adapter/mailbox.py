"""Latest-state mailbox between the 100 Hz link thread and a ~1 Hz policy.

Design: the writer builds an immutable ``Snapshot`` (state copy + all metadata of one frame) and
publishes it with a single reference assignment; a reader takes the reference once and reads
everything from that one object. In CPython a reference store/load is atomic, so a read can never
mix fields of two frames (no torn reads), and neither side takes a lock: the writer never waits
for a slow reader (a seqlock would be the equivalent in C on shared memory; here the object is the
sequence number).

Validity: a read is invalid when the mailbox is empty, when the newest state is older than
``staleness_limit_s`` (host receive time, monotonic clock), or when the snapshot belongs to an
older mailbox generation. ``bump_generation()`` (called on reconnect and on encoder reset) clears
the mailbox and raises the generation, so a state received before the reset is never served, even
if a publish from before the bump lands after it.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from tacwire import StateFrame
from vla_adapter.errors import VlaAdapterError


@dataclass(frozen=True)
class MailboxConfig:
    """staleness_limit_s: a state older than this (host receive time) is served as invalid [s].
    Default 0.05 s = 5 missed ticks at 100 Hz."""

    staleness_limit_s: float = 0.05

    def __post_init__(self) -> None:
        if not (self.staleness_limit_s > 0 and np.isfinite(self.staleness_limit_s)):
            raise VlaAdapterError(
                f"staleness_limit_s must be a finite value > 0 s, got {self.staleness_limit_s!r}"
            )


@dataclass(frozen=True)
class Snapshot:
    """Everything about one received frame; ``state`` is float32 (n,), read-only."""

    state: np.ndarray
    seq: int
    device_time_us: int
    encoder_generation: int
    host_rx_time_s: float  # time.monotonic() when the frame was decoded on the host
    mailbox_generation: int


@dataclass(frozen=True)
class MailboxRead:
    """Result of one read. ``valid`` is False with ``reason`` in {"empty", "stale", "reset"}.
    A stale read still carries the (too old) state for diagnostics; a "reset" read never carries
    the pre-reset state (``state`` is None), only its metadata."""

    valid: bool
    reason: str
    state: np.ndarray | None
    seq: int | None
    device_time_us: int | None
    encoder_generation: int | None
    host_rx_time_s: float | None
    age_s: float | None
    mailbox_generation: int


class StateMailbox:
    """Single-slot latest-value mailbox. One writer thread (``publish``), any number of readers."""

    def __init__(self, config: MailboxConfig | None = None) -> None:
        self.config = config or MailboxConfig()
        self._generation = 0
        self._snap: Snapshot | None = None
        self.published = 0
        self.rejected_old_encoder_generation = 0
        self._bump_lock = threading.Lock()  # serialises bump callers only; publish/read never take it
        self._min_encoder_generation: int | None = None
        self._blocked_encoder_generation: int | None = None

    @property
    def generation(self) -> int:
        """The mailbox generation (raised by every reconnect or reset)."""
        return self._generation

    def publish(self, frame: StateFrame, host_rx_time_s: float | None = None) -> bool:
        """Store ``frame`` as the newest state. Never blocks. False if the frame is from an encoder
        generation that ``bump_generation(reject_encoder_generation=...)`` retired."""
        if self._blocked_encoder_generation is not None:
            if frame.encoder_generation == self._blocked_encoder_generation:
                self.rejected_old_encoder_generation += 1
                return False
            self._blocked_encoder_generation = None
        state = frame.values()
        state.flags.writeable = False
        self._snap = Snapshot(
            state=state,
            seq=frame.seq,
            device_time_us=frame.device_time_us,
            encoder_generation=frame.encoder_generation,
            host_rx_time_s=time.monotonic() if host_rx_time_s is None else host_rx_time_s,
            mailbox_generation=self._generation,
        )
        self.published += 1
        return True

    def bump_generation(self, reject_encoder_generation: int | None = None) -> int:
        """Invalidate everything received so far (reconnect or reset); returns the new generation.

        ``reject_encoder_generation``: frames still in flight that carry this encoder generation are
        refused until a frame of another generation arrives (host-requested encoder reset: the
        device bumps its generation, the old one must not resurface).
        """
        with self._bump_lock:
            self._blocked_encoder_generation = reject_encoder_generation
            self._generation += 1
            self._snap = None
            return self._generation

    def read(self, now_s: float | None = None) -> MailboxRead:
        """The newest state with its validity; `now_s`: the read time on time.monotonic()'s clock [s] (default now)."""
        snap = self._snap  # the one load every field below comes from
        gen = self._generation
        if snap is None:
            return MailboxRead(False, "empty", None, None, None, None, None, None, gen)
        now = time.monotonic() if now_s is None else now_s
        age = now - snap.host_rx_time_s
        if snap.mailbox_generation != gen:
            reason = "reset"
        elif age > self.config.staleness_limit_s:
            reason = "stale"
        else:
            reason = "ok"
        return MailboxRead(
            reason == "ok",
            reason,
            None if reason == "reset" else snap.state,
            snap.seq,
            snap.device_time_us,
            snap.encoder_generation,
            snap.host_rx_time_s,
            age,
            gen,
        )
