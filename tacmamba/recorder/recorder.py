"""The recording loop: bytes from the port -> samples on the device-clock grid -> episodes -> 100 Hz NPZ files.

An episode ends after ``seconds`` of device time, after ``idle_split_s`` of idle force following contact, on
Enter (when stdin is a terminal), when the port vanishes, when the device clock restarts, or at
MAX_EPISODE_SAMPLES input samples (the documented bound on what one episode holds in memory). Ctrl-C writes the
current episode, marked incomplete, and re-raises; every earlier episode is already a complete file.
"""

from __future__ import annotations

import select
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np

from tacbase.progress import progress_enabled

from . import serial_link
from .episode_writer import next_episode_index, tool_version, write_episode
from .errors import RecorderError
from .line_parser import TIME_UNITS_S, LineParser
from .resampling import RATE_OUT_HZ, polyphase_factors, resample_episode
from .sample_timeline import SampleTimeline
from .wire_source import SampleBlock, WireSource

FORMATS = ("tacwire", "lines")
MAX_EPISODE_SAMPLES = 10_000_000   # input samples in memory per episode (2.8 h at 1 kHz, 80 MB per channel)
STATUS_PERIOD_S = 0.25
PERIOD_TOLERANCE = 0.02            # a device's declared sample period vs 1 / --rate-in, relative
RATE_TOLERANCE = 0.02              # the device clock's rate over an episode vs --rate-in, as tactile_data's check


@contextmanager
def sigint_deferred() -> Iterator[None]:
    """Hold a Ctrl-C that arrives inside the block until the block is done, then raise it.

    An episode file is written whole either way (atomically), but an interrupt landing inside the write would
    discard that episode's samples; deferred, the episode is written and the interrupt then ends the next one.
    Only the main thread receives signals, so elsewhere this is a no-op.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


@dataclass(frozen=True)
class RecordConfig:
    """One recording session. Rates in Hz, durations in s; ``idle_threshold`` in the recorded unit (N)."""

    port: str
    out_dir: Path
    fmt: str = "tacwire"
    rate_in_hz: float = 100.0
    seconds: float | None = None
    idle_split_s: float | None = None
    idle_threshold: float = 0.05
    episodes: int | None = None
    baud: int = 115200
    reconnect_timeout_s: float = 60.0
    time_unit: str = "s"
    newtons_per_count: float | None = None
    quiet: bool = False

    def __post_init__(self) -> None:
        if self.fmt not in FORMATS:
            raise RecorderError(f"--format {self.fmt!r}: expected one of {FORMATS}")
        if self.time_unit not in TIME_UNITS_S:
            raise RecorderError(f"--time-unit {self.time_unit!r}: expected one of {sorted(TIME_UNITS_S)}")
        polyphase_factors(self.rate_in_hz)
        if self.seconds is not None and self.seconds * self.rate_in_hz > MAX_EPISODE_SAMPLES:
            raise RecorderError(f"--seconds {self.seconds:g} at {self.rate_in_hz:g} Hz is more than "
                                f"{MAX_EPISODE_SAMPLES} samples per episode (MAX_EPISODE_SAMPLES)")


@dataclass
class EpisodeBuffer:
    """The current episode's input samples: chunks of values (n, C) and valid (n,), ``start`` its grid index."""

    start: int = 0
    started_utc: datetime | None = None
    device_t0_s: float | None = None      # device time of the episode's first sample
    device_t_last_s: float | None = None  # and of its last one
    values: list = field(default_factory=list)
    valid: list = field(default_factory=list)
    n: int = 0
    had_contact: bool = False
    idle_run: int = 0
    f_min: float = np.inf
    f_max: float = -np.inf

    def append(self, values: np.ndarray, valid: np.ndarray) -> None:
        self.values.append(values)
        self.valid.append(valid)
        self.n += values.shape[0]
        if valid.any():
            v = values[valid]
            self.f_min, self.f_max = min(self.f_min, float(v.min())), max(self.f_max, float(v.max()))

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate(self.values), np.concatenate(self.valid)

    def keep_last(self, n: int, rate_in_hz: float) -> None:
        """Drop all but the last `n` samples (idle lead-in before the first contact)."""
        values, valid = self.arrays()
        drop = self.n - n
        self.values, self.valid, self.n = [values[drop:]], [valid[drop:]], n
        self.start += drop
        if self.started_utc is not None:
            self.started_utc += timedelta(seconds=drop / rate_in_hz)


class Recorder:
    """Run with :meth:`run`; `opener(port, baud)` opens the port (default :func:`serial_link.open_port`),
    `say(message)` prints one, `on_read(recorder)` is called after every read (tests and benchmarks wait on it)."""

    def __init__(self, cfg: RecordConfig, opener: Callable | None = None,
                 say: Callable[[str], None] | None = None, on_read: Callable[[Recorder], None] | None = None):
        self.cfg = cfg
        self.opener = opener
        self.say = say or (lambda msg: None if cfg.quiet else print(msg, file=sys.stderr, flush=True))
        self.on_read = on_read
        self.source = WireSource() if cfg.fmt == "tacwire" else LineParser(TIME_UNITS_S[cfg.time_unit])
        self.timeline = SampleTimeline(cfg.rate_in_hz)
        self.next_index = next_episode_index(cfg.out_dir)
        self.written: list[Path] = []
        self.samples_in = 0
        self.skipped_short = 0
        self.unit: str | None = None
        self.n_channels: int | None = None
        self.device_id: str | None = None
        self.done = False
        self.started = False   # the port opened
        self._ep = EpisodeBuffer()
        self._last = None
        self._status = progress_enabled(cfg.quiet)
        self._status_t = 0.0
        self._rate_window = (time.monotonic(), 0)
        self._rate_hz = 0.0
        self._warned_counts = False

    # -- counts ------------------------------------------------------------------------------------
    @property
    def bad_lines(self) -> int:
        return self.source.counters.bad if isinstance(self.source, LineParser) else 0

    @property
    def crc_errors(self) -> int:
        return self.source.crc_errors if isinstance(self.source, WireSource) else 0

    def counts(self) -> dict:
        """Session counts: input samples, missing (gaps), duplicates, restarts, bad lines/frames, CRC errors."""
        d = {"input_samples": self.samples_in, "missing_samples": self.timeline.missing,
             "duplicate_samples": self.timeline.duplicates, "clock_restarts": self.timeline.restarts,
             "bad_lines": self.bad_lines, "crc_errors": self.crc_errors,
             "episodes_skipped_short": self.skipped_short}
        if isinstance(self.source, WireSource):
            d["bad_frames"] = self.source.bad_frames
            d["raw_frames_missing"] = self.source.frames_missing
            if self.source.device_counters:
                d["device_counters"] = self.source.device_counters
        return d

    # -- the loop ----------------------------------------------------------------------------------
    def run(self) -> int:
        cfg = self.cfg
        port = (self.opener or serial_link.open_port)(cfg.port, cfg.baud)
        self.started = True
        self.device_id = serial_link.device_id(cfg.port)
        self._connected(port)
        keyboard = sys.stdin if (sys.stdin is not None and sys.stdin.isatty()) else None
        if keyboard is not None and not cfg.quiet:
            self.say("recording: Enter ends an episode, Ctrl-C stops")
        try:
            while not self.done:
                if keyboard is not None and select.select([keyboard], [], [], 0)[0]:
                    keyboard.readline()
                    self.end_episode("enter")
                try:
                    data = port.read(max(1, port.in_waiting))
                except serial_link.read_errors():
                    self.end_episode("port_vanished", incomplete=True)
                    port.close()
                    port = serial_link.wait_for_port(cfg.port, cfg.baud, cfg.reconnect_timeout_s, self._say_line)
                    self.say(f"{cfg.port} is back: recording")
                    self._connected(port)
                    continue
                if data:
                    self.ingest(data)
                if self.on_read is not None:
                    self.on_read(self)
                self._show_status()
        except KeyboardInterrupt:
            self.end_episode("interrupt", incomplete=True)
            raise
        finally:
            port.close()
            self._clear_status()
        return 0

    def _connected(self, port) -> None:
        self.source.reset_stream()
        self.timeline.anchor()
        self._ep = EpisodeBuffer()
        if self.cfg.fmt == "tacwire":
            port.write(WireSource.start_command())

    # -- samples -----------------------------------------------------------------------------------
    def ingest(self, data: bytes) -> None:
        """Decode `data` and add its samples to the current episode (ending episodes as they fill)."""
        if isinstance(self.source, WireSource):
            blocks = self.source.feed(data)
        else:
            pairs = self.source.feed(data)
            if not pairs:
                return
            if pairs[0][0] is None:
                blocks = [SampleBlock(None, np.array([[f] for _, f in pairs]), "N")]
            else:
                blocks = [SampleBlock(t, np.array([[f]]), "N") for t, f in pairs]
        for b in blocks:
            if self.done:
                return
            self._ingest_block(b)

    def _ingest_block(self, b: SampleBlock) -> None:
        values, unit = b.values, b.unit
        if b.period_s is not None and abs(b.period_s * self.cfg.rate_in_hz - 1.0) > PERIOD_TOLERANCE:
            raise RecorderError(f"--port {self.cfg.port}: frame seq {b.seq} declares a sample period of "
                                f"{b.period_s * 1e6:.0f} us ({1 / b.period_s:.6g} Hz), --rate-in is "
                                f"{self.cfg.rate_in_hz:g} Hz: give the device's rate")
        if unit == "adc_counts" and self.cfg.newtons_per_count is not None:
            values, unit = values * self.cfg.newtons_per_count, "N"
        elif unit == "adc_counts" and not self._warned_counts:
            self._warned_counts = True
            self.say("the device sends ADC counts: recorded as counts (units 'adc_counts' in the metadata); "
                     "give --newtons-per-count to record newtons")
        if self.unit is not None and (unit != self.unit or values.shape[1] != self.n_channels):
            self.end_episode("format_change")
        self.unit, self.n_channels = unit, values.shape[1]
        self.samples_in += values.shape[0]
        p = self.timeline.place(b.t_s, values.shape[0], b.period_s)
        if p.restart:
            self.end_episode("device_restart")
            self.timeline.anchor()
            p = self.timeline.place(b.t_s, values.shape[0], b.period_s)
        n_kept = values.shape[0] - p.skip
        first = self.timeline.next_index - n_kept          # grid index of the first kept sample
        if p.gap and self._ep.n and self._last is not None:
            self._push(np.repeat(self._last[None, :], p.gap, axis=0), np.zeros(p.gap, bool), first - p.gap)
        if n_kept:
            values = values[p.skip:]
            self._last = values[-1].copy()
            spacing = b.period_s or 1.0 / self.cfg.rate_in_hz
            t_first = None if b.t_s is None else b.t_s + p.skip * spacing
            self._push(values, np.ones(n_kept, bool), first, t_first, spacing)

    def _push(self, values: np.ndarray, valid: np.ndarray, first: int, t_first: float | None = None,
              spacing: float = 0.0) -> None:
        """Append samples whose first sits at index `first` (device time `t_first`, `spacing` s apart; None for
        gap fills and clock-less sources), ending episodes where they fill up."""
        cfg = self.cfg
        limit = round(cfg.seconds * cfg.rate_in_hz) if cfg.seconds is not None else MAX_EPISODE_SAMPLES
        idle_n = round(cfg.idle_split_s * cfg.rate_in_hz) if cfg.idle_split_s is not None else None
        while values.shape[0] and not self.done:
            ep = self._ep
            if ep.n == 0:
                ep.start, ep.started_utc = first, datetime.now(timezone.utc)
            take = min(limit - ep.n, values.shape[0])
            reason = "seconds" if cfg.seconds is not None else "length_limit"
            if idle_n is not None:
                cut = self._idle_cut(values[:take], valid[:take], idle_n)
                if cut is not None:
                    take, reason = cut, "idle"
            if t_first is not None:
                if ep.device_t0_s is None:
                    ep.device_t0_s = t_first - ep.n / cfg.rate_in_hz
                ep.device_t_last_s = t_first + (take - 1) * spacing
                t_first += take * spacing
            ep.append(values[:take], valid[:take])
            values, valid, first = values[take:], valid[take:], first + take
            if ep.n >= limit or reason == "idle":
                self.end_episode(reason)
            elif idle_n is not None and not ep.had_contact and ep.n > 2 * idle_n:
                ep.keep_last(idle_n, cfg.rate_in_hz)

    def _idle_cut(self, values: np.ndarray, valid: np.ndarray, idle_n: int) -> int | None:
        """Samples to take before the episode ends on idle force, or None; updates the idle run."""
        ep = self._ep
        idle = np.abs(values).max(axis=1) <= self.cfg.idle_threshold
        for i in range(values.shape[0]):
            if not valid[i]:
                continue   # a gap neither ends nor extends an idle stretch
            if idle[i]:
                ep.idle_run += 1
                if ep.had_contact and ep.idle_run >= idle_n:
                    return i + 1
            else:
                ep.idle_run = 0
                ep.had_contact = True
        return None

    # -- episodes ----------------------------------------------------------------------------------
    def end_episode(self, reason: str, incomplete: bool = False) -> Path | None:
        """Resample and write the current episode (if it holds at least two valid ticks); start a new one."""
        ep, cfg = self._ep, self.cfg
        self._ep = EpisodeBuffer()
        if ep.n == 0:
            return None
        if cfg.idle_split_s is not None and not ep.had_contact and reason != "enter":
            return None   # idle force only: with idle splitting an episode begins at the first contact
        values, valid = ep.arrays()
        force, tick_valid = resample_episode(values, valid, cfg.rate_in_hz)
        if tick_valid.sum() < 2:
            self.skipped_short += 1
            self.say(f"episode of {ep.n} samples ({reason}) has fewer than 2 valid ticks: not written")
            return None
        path = cfg.out_dir / f"episode_{self.next_index:06d}.npz"
        t0, t1 = ep.device_t0_s, ep.device_t_last_s
        measured = (ep.n - 1) / (t1 - t0) if t0 is not None and t1 is not None and t1 > t0 else None
        if measured is not None and abs(measured / cfg.rate_in_hz - 1.0) > RATE_TOLERANCE:
            self.say(f"the device clock says {measured:.4g} Hz, --rate-in is {cfg.rate_in_hz:g} Hz: the episode's "
                     "time axis is off by that ratio (give the device's rate)")
        up, down = polyphase_factors(cfg.rate_in_hz)
        meta = {
            "tool": "tacmamba record", "tool_version": tool_version(),
            "port": cfg.port, "format": cfg.fmt, "device_id": self.device_id,
            "rate_in_hz": cfg.rate_in_hz, "rate_out_hz": RATE_OUT_HZ,
            "resampling": {"method": "scipy.signal.resample_poly", "up": up, "down": down,
                           "window": "kaiser 5.0", "padtype": "edge", "per": "episode"} if up != down else None,
            "units": self.unit or "N", "n_channels": int(force.shape[1]),
            "start_time_utc": (ep.started_utc or datetime.now(timezone.utc)).isoformat(timespec="milliseconds"),
            "device_time_start_s": t0, "timestamps": "none" if t0 is None else "device",
            "rate_measured_hz": measured,
            "input_samples": int(ep.n), "input_samples_missing": int((~valid).sum()),
            "ticks": int(force.shape[0]), "ticks_masked": int((~tick_valid).sum()),
            "ended_by": reason, "incomplete": bool(incomplete),
            "session_counts": {k: v for k, v in self.counts().items() if k != "device_counters"},
        }
        cfg.out_dir.mkdir(parents=True, exist_ok=True)
        with sigint_deferred():
            written = write_episode(path, force, tick_valid, cfg.rate_in_hz, meta)
        self.next_index += 1
        self.written.append(path)
        self._clear_status()
        self.say(f"wrote {path}: {force.shape[0] / RATE_OUT_HZ:.2f} s, {written} ticks, "
                 f"{force.shape[0] - written} masked, ended by {reason}{' (incomplete)' if incomplete else ''}")
        if cfg.episodes is not None and len(self.written) >= cfg.episodes:
            self.done = True
        return path

    # -- status line -------------------------------------------------------------------------------
    def _say_line(self, msg: str) -> None:
        self._clear_status()
        self.say(msg)

    def _show_status(self) -> None:
        now = time.monotonic()
        t_prev, n_prev = self._rate_window
        if now - t_prev >= 1.0:
            self._rate_hz = (self.samples_in - n_prev) / (now - t_prev)
            self._rate_window = (now, self.samples_in)
        if not self._status or now - self._status_t < STATUS_PERIOD_S:
            return
        self._status_t = now
        ep = self._ep
        rng = f"[{ep.f_min:.3g}, {ep.f_max:.3g}] {self.unit}" if ep.f_max >= ep.f_min else "-"
        line = (f"\r{self._rate_hz:7.1f} Hz | episode {self.next_index} {ep.n / self.cfg.rate_in_hz:6.1f} s | "
                f"drops {self.timeline.missing} | crc {self.crc_errors} | bad lines {self.bad_lines} | force {rng}")
        sys.stderr.write(line[:160] + "\x1b[K")
        sys.stderr.flush()

    def _clear_status(self) -> None:
        if self._status:
            sys.stderr.write("\r\x1b[K")
            sys.stderr.flush()
