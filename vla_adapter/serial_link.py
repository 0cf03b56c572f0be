"""Host end of the fingertip link: pyserial reader thread -> FrameDecoder -> StateMailbox.

The reader opens the port path exactly as it would open /dev/ttyACM0 (in tests and the demo the
path is a pty made by ``tacwire.pty_device.PtyDevice``). When the device disappears (read raises,
as it does for a USB unplug or a closed pty), the link closes the port, bumps the mailbox
generation so the pre-disconnect state is never served, and retries opening the same path until the
device is back. Every (re)connect also bumps the generation: a fresh connection may be a rebooted
device whose encoder state has nothing to do with what we held.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass

import numpy as np

from tacbase.errors import require_module
from tacwire import FrameDecoder
from vla_adapter.clock_offset import ClockOffset, ClockOffsetEstimator
from vla_adapter.errors import VlaAdapterError
from vla_adapter.mailbox import StateMailbox

serial = require_module("serial", "pip install 'pyserial>=3.5'")


@dataclass(frozen=True)
class LinkConfig:
    """port: device path (e.g. /dev/ttyACM0 or a pty symlink). baudrate: ignored by USB CDC and
    ptys, kept for real UARTs [bit/s]. read_timeout_s: longest a read waits before the loop checks
    for stop [s]. reconnect_interval_s: wait between open attempts while the device is gone [s].
    timing_log_len: how many per-frame timing records are kept (ring buffer). exclusive: lock the port
    (POSIX flock) so a second program cannot read half the bytes; a port another program holds is then an open
    failure that names it."""

    port: str
    baudrate: int = 921_600
    read_timeout_s: float = 0.02
    reconnect_interval_s: float = 0.05
    timing_log_len: int = 20_000
    exclusive: bool = True

    def __post_init__(self) -> None:
        if not self.port:
            raise VlaAdapterError("port must be a non-empty device path")
        if self.baudrate <= 0:
            raise VlaAdapterError(f"baudrate must be > 0 bit/s, got {self.baudrate}")
        for name in ("read_timeout_s", "reconnect_interval_s"):
            v = getattr(self, name)
            if not (0 < v <= 5.0):
                raise VlaAdapterError(f"{name} must be in (0, 5] s, got {v}")
        if self.timing_log_len < 1:
            raise VlaAdapterError(f"timing_log_len must be >= 1, got {self.timing_log_len}")


@dataclass(frozen=True)
class FrameTiming:
    """One fast-path record: when the frame's bytes were decoded (host monotonic [s]) and how long
    publishing it into the mailbox took [s]."""

    seq: int
    device_time_us: int
    host_rx_time_s: float
    publish_s: float
    mailbox_generation: int


@dataclass
class LinkStats:
    connects: int = 0
    reconnects: int = 0
    disconnects: int = 0
    open_failures: int = 0


class SerialLink:
    """Background reader: ``start()``, ``stop()``; state goes into ``mailbox``.

    ``counters()`` merges link events (connects, reconnects, disconnects) with the decoder's
    counters (crc_errors, seq_gaps, frames_missing, resyncs, ...), which persist across reconnects.
    """

    def __init__(self, config: LinkConfig, mailbox: StateMailbox) -> None:
        self.config = config
        self.mailbox = mailbox
        self.decoder = FrameDecoder()
        self.stats = LinkStats()
        self.timing: collections.deque[FrameTiming] = collections.deque(maxlen=config.timing_log_len)
        self._stop = threading.Event()
        self._connected = threading.Event()
        self._thread: threading.Thread | None = None
        self.last_error: str | None = None
        self.clock = ClockOffsetEstimator()

    # -- control ---------------------------------------------------------------------------------
    def start(self) -> SerialLink:
        if self._thread is not None:
            raise RuntimeError("SerialLink already started")
        self._thread = threading.Thread(target=self._run, name="tacwire-link", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                raise RuntimeError("SerialLink thread did not stop")
            self._thread = None

    def __enter__(self) -> SerialLink:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def wait_connected(self, timeout_s: float = 2.0) -> bool:
        """Block until the port is open or `timeout_s` [s] passed; True when connected."""
        return self._connected.wait(timeout_s)

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    def counters(self) -> dict[str, int]:
        """Link events and decoder counters (counts since the link was made)."""
        out = dict(self.stats.__dict__)
        out.update(self.decoder.counters.as_dict())
        return out

    def clock_offset(self) -> ClockOffset | None:
        """The device-to-host clock offset and drift estimated from the frames so far (None before any)."""
        return self.clock.estimate()

    def latency_stats_ms(self) -> dict[str, float]:
        """Device sample -> mailbox publish latency over the timing log, when device and host share
        a clock (the in-process simulator stamps with time.monotonic()). Units: ms."""
        log = list(self.timing)
        if not log:
            return {}
        lat = np.array([(t.host_rx_time_s + t.publish_s) * 1e3 - t.device_time_us * 1e-3 for t in log])
        pub = np.array([t.publish_s * 1e3 for t in log])
        return {
            "frames": len(log),
            "sample_to_mailbox_ms_p50": float(np.percentile(lat, 50)),
            "sample_to_mailbox_ms_p99": float(np.percentile(lat, 99)),
            "sample_to_mailbox_ms_max": float(lat.max()),
            "publish_ms_max": float(pub.max()),
        }

    # -- thread ----------------------------------------------------------------------------------
    def _run(self) -> None:
        cfg = self.config
        while not self._stop.is_set():
            try:
                port = serial.Serial(cfg.port, cfg.baudrate, timeout=cfg.read_timeout_s, exclusive=cfg.exclusive)
            except (serial.SerialException, OSError, ValueError) as err:
                self.stats.open_failures += 1
                self.last_error = f"open {cfg.port}: {err}"
                self._stop.wait(cfg.reconnect_interval_s)
                continue
            try:
                self._on_connect(port)
                self._read_loop(port)
            except (serial.SerialException, OSError) as err:
                self.last_error = f"read {cfg.port}: {err}"
                self.stats.disconnects += 1
            finally:
                self._connected.clear()
                # the device is gone or we are stopping: nothing held may outlive the connection
                self.mailbox.bump_generation()
                try:
                    port.close()
                except (serial.SerialException, OSError):
                    pass

    def _on_connect(self, port: serial.Serial) -> None:
        # Bytes queued before we connected belong to whoever was on the line before.
        port.reset_input_buffer()
        self.decoder.reset_stream()
        self.mailbox.bump_generation()
        self.stats.connects += 1
        if self.stats.connects > 1:
            self.stats.reconnects += 1
        self.last_error = None  # it described the connection that is now gone
        self.clock.reset()      # a reconnected device may have rebooted: a new clock
        self._connected.set()

    def _read_loop(self, port: serial.Serial) -> None:
        mailbox, timing = self.mailbox, self.timing
        while not self._stop.is_set():
            data = port.read(port.in_waiting or 1)
            if not data:
                continue
            frames = self.decoder.feed(data)
            if not frames:
                continue
            rx = time.monotonic()
            for f in frames:
                t0 = time.perf_counter()
                mailbox.publish(f, rx)
                self.clock.add(f.device_time_us, rx)
                timing.append(FrameTiming(f.seq, f.device_time_us, rx, time.perf_counter() - t0,
                                          mailbox.generation))
