"""What the monitor knows about the stream: fixed-size ring buffers, link counters, the host-side encoder.

A stream source calls :meth:`MonitorState.on_frame` for every decoded frame (from its reader thread); the server
reads :meth:`~MonitorState.status` (``GET /api/status``) and :meth:`~MonitorState.delta` (the websocket pushes)
from another thread. Memory is fixed at construction: ``window_s`` of samples for the page, ``record_s`` of force
for the record button, whatever the stream does for however long it runs.

Frame kinds (tacwire): a raw-sample frame in newtons is force the host steps its encoder on, one row per sample;
a state frame is the device's encoder state, one row shown as received; a counters frame updates the device
counters. Once a stream has carried force samples, state frames alongside them are counted but not drawn (the host's
own states are). Raw samples in ADC counts have no calibration on the host and are counted, not used.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from tactile_data.errors import TactileDataError
from tactile_data.phase_segmentation import boundaries, segment_phases
from tactile_data.recordings import from_arrays, save_recording
from tacwire import CountersFrame, RawSampleFrame, SampleUnit, StateFrame

from .errors import MonitorError
from .host_encoder import HostEncoder

SAMPLES = "force samples"   # the frames carry force [N], the host runs the encoder
STATES = "encoder states"   # the frames carry the device's encoder state, shown as received
PHASE_NAMES = ("free", "loading", "hold", "unloading")
MONITOR_FRAMES = (StateFrame, RawSampleFrame, CountersFrame)   # what the monitor's decoders accept


@dataclass(frozen=True)
class MonitorConfig:
    """rate_hz: stream tick rate [Hz]. window_s: span of the trace and heat strip [s]. record_s: most of the
    stream the record button saves [s]. stale_after_s: no frame for this long and the page says the link is stale
    [s]. heat_rows: state elements shown in the heat strip (the first ones, when the state is wider).
    segment_every_s: how often phase boundaries are re-detected on the window when no readout gives the phase [s].
    """

    rate_hz: float = 100.0
    window_s: float = 10.0
    record_s: float = 600.0
    stale_after_s: float = 0.5
    heat_rows: int = 64
    segment_every_s: float = 0.25

    def __post_init__(self) -> None:
        if not 1.0 <= self.rate_hz <= 10_000.0:
            raise MonitorError(f"MonitorConfig.rate_hz={self.rate_hz!r} must be in [1, 10000] Hz")
        if not 1.0 <= self.window_s <= 60.0:
            raise MonitorError(f"MonitorConfig.window_s={self.window_s!r} must be in [1, 60] s")
        if not self.window_s <= self.record_s <= 3600.0:
            raise MonitorError(f"MonitorConfig.record_s={self.record_s!r} must be in [window_s, 3600] s")
        if not 0.0 < self.stale_after_s <= 60.0:
            raise MonitorError(f"MonitorConfig.stale_after_s={self.stale_after_s!r} must be in (0, 60] s")
        if not 1 <= self.heat_rows <= 256:
            raise MonitorError(f"MonitorConfig.heat_rows={self.heat_rows!r} must be in [1, 256]")
        if not 0.0 < self.segment_every_s <= 10.0:
            raise MonitorError(f"MonitorConfig.segment_every_s={self.segment_every_s!r} must be in (0, 10] s")

    @property
    def window_ticks(self) -> int:
        return int(round(self.window_s * self.rate_hz))

    @property
    def record_ticks(self) -> int:
        return int(round(self.record_s * self.rate_hz))


class Ring:
    """Fixed-capacity ring of rows, shape (capacity, *row_shape); rows are numbered by arrival, the first one
    ``start`` (rows before it were never held)."""

    def __init__(self, capacity: int, row_shape: tuple[int, ...] = (), dtype=np.float32, start: int = 0) -> None:
        self.capacity = int(capacity)
        self.buf = np.zeros((self.capacity, *row_shape), dtype=dtype)
        self.start = self.count = int(start)

    def append(self, row) -> None:
        self.buf[self.count % self.capacity] = row
        self.count += 1

    def since(self, n: int) -> tuple[int, np.ndarray]:
        """(number of the first row returned, a copy of the rows numbered >= n that are still held)."""
        first = max(int(n), self.count - self.capacity, self.start)
        idx = np.arange(first, self.count) % self.capacity
        return first, self.buf[idx].copy()

    def held(self) -> tuple[int, np.ndarray]:
        return self.since(self.start)


class _Rows:
    """The page's rows since the stream's shape last changed: one Ring per quantity, all numbered alike."""

    def __init__(self, cfg: MonitorConfig, start: int, channels: int, width: int) -> None:
        w = cfg.window_ticks
        self.channels, self.width = channels, width
        self.seq = Ring(w, (), np.int64, start)
        self.rx = Ring(w, (), np.float64, start)
        self.count = Ring(w, (), np.int16, start)   # -1: no readout
        self.phase = Ring(w, (), np.int8, start)    # -1: no readout
        self.state = Ring(w, (min(width, cfg.heat_rows),), np.float32, start)
        self.force = Ring(w, (channels,), np.float32, start) if channels else None

    def append(self, seq: int, rx: float, force, state: np.ndarray, count, phase) -> None:
        self.seq.append(seq)
        self.rx.append(rx)
        self.count.append(-1 if count is None else count)
        self.phase.append(-1 if phase is None else phase)
        self.state.append(state[: self.state.buf.shape[1]])
        if self.force is not None:
            self.force.append(force)


class MonitorState:
    """The stream as the page shows it. ``host`` steps its encoder on force samples and reads its readout (when the
    checkpoint has one) on every state; ``kind`` is what the source expects (:data:`SAMPLES` or :data:`STATES`)
    until the first frame says otherwise.

    The source sets the callables ``link_counters`` (the decoder's and the link's counters), ``device_counters``
    (counters of an in-process device, or None), ``is_connected`` and ``last_error``, and calls
    :meth:`on_stream_restart` when the connection is (re)opened or lost.
    """

    def __init__(self, config: MonitorConfig, kind: str, host: HostEncoder, source: str,
                 record_dir: str | Path | None = None) -> None:
        if kind not in (SAMPLES, STATES):
            raise MonitorError(f"stream kind {kind!r} must be {SAMPLES!r} or {STATES!r}")
        self.config = config
        self.kind = kind
        self.host = host
        self.source = source
        self.record_dir = None if record_dir is None else Path(record_dir)
        self.link_counters: Callable[[], dict[str, int]] = dict
        self.device_counters: Callable[[], dict[str, int] | None] = lambda: None
        self.last_error: Callable[[], str | None] = lambda: None
        self.is_connected: Callable[[], bool] = lambda: True
        self._lock = threading.Lock()
        self._rows = _Rows(config, 0, 0, 0)
        self._rows_total = 0
        self._shape_changes = 0
        self._unused = {"adc_count_frames": 0, "channel_mismatch_frames": 0, "states_beside_samples": 0}
        self._device_reported: dict[str, int] | None = None
        self._rec_force: Ring | None = None      # (C,) per sample, record_s of them
        self._rec_t = Ring(config.record_ticks, (), np.float64)
        self._seg_at = -1.0
        self._seg_bounds: list[list[int]] = []
        self._seg_phase: int | None = None

    # -- writer side (the source's thread) -------------------------------------------------------
    def on_stream_restart(self) -> None:
        """A new or lost connection: the host encoder starts from a fresh state (what came before is not this
        stream's past)."""
        self.host.reset()

    def on_frame(self, frame, rx_time_s: float | None = None) -> None:
        """One decoded tacwire frame of any kind the monitor accepts (:data:`MONITOR_FRAMES`)."""
        rx = time.monotonic() if rx_time_s is None else rx_time_s
        if isinstance(frame, CountersFrame):
            with self._lock:
                self._device_reported = dict(frame.counters)
        elif isinstance(frame, RawSampleFrame):
            self._on_samples(frame, rx)
        elif isinstance(frame, StateFrame):
            self._on_state(frame, rx)

    def _on_samples(self, frame: RawSampleFrame, rx: float) -> None:
        if frame.unit is not SampleUnit.NEWTONS or frame.n_channels != self.host.n_channels:
            key = "adc_count_frames" if frame.unit is not SampleUnit.NEWTONS else "channel_mismatch_frames"
            with self._lock:
                self._unused[key] += 1
            return
        for k in range(frame.n_samples):
            force = frame.samples[k]
            state, count, phase = self.host.step(force)
            with self._lock:
                self._reshape(SAMPLES, force.size, state.size)
                self._rows.append(frame.seq, rx, force, state, count, phase)
                if self._rec_force is None:
                    self._rec_force = Ring(self.config.record_ticks, (force.size,))
                self._rec_force.append(force)
                self._rec_t.append((frame.device_time_us + k * frame.sample_period_us) * 1e-6)

    def _on_state(self, frame: StateFrame, rx: float) -> None:
        if self.kind == SAMPLES and self._rows_total:
            with self._lock:
                self._unused["states_beside_samples"] += 1
            return
        state = frame.values()
        count, phase = self.host.read_state(state)
        with self._lock:
            self._reshape(STATES, 0, state.size)
            self._rows.append(frame.seq, rx, None, state, count, phase)

    def _reshape(self, kind: str, channels: int, width: int) -> None:
        # caller holds the lock; a new kind or width starts fresh rings, numbered on from the rows so far
        r = self._rows
        if kind != self.kind or channels != r.channels or width != r.width:
            if self._rows_total:
                self._shape_changes += 1
            self.kind = kind
            self._rows = _Rows(self.config, r.seq.count, channels, width)
            self._seg_bounds, self._seg_phase = [], None
        self._rows_total += 1

    # -- reader side (the server) ----------------------------------------------------------------
    def status(self, now_s: float | None = None) -> dict:
        """The JSON of ``GET /api/status``: link counters, the newest seq and prediction, staleness, device."""
        self._maybe_segment()
        now = time.monotonic() if now_s is None else now_s
        link = dict(self.link_counters())
        device = self.device_counters()
        with self._lock:
            r = self._rows
            n = r.seq.count - r.seq.start
            last = (r.seq.count - 1) % r.seq.capacity
            rx = r.rx.held()[1]
            seq = int(r.seq.buf[last]) if n else None
            count = int(r.count.buf[last]) if n else -1
            phase = int(r.phase.buf[last]) if n else -1
            rows, width, shape_changes, unused = self._rows_total, r.width, self._shape_changes, dict(self._unused)
            seg_phase, reported, kind = self._seg_phase, self._device_reported, self.kind
        if reported is not None:
            device = {**(device or {}), **reported}
        staleness = float(now - rx[-1]) if rx.size else None
        if phase < 0 and seg_phase is not None:
            phase, phase_source = seg_phase, "segmentation"
        else:
            phase_source = "readout" if phase >= 0 else None
        connected = bool(self.is_connected())
        if not connected:
            link_state = "no device"
        elif staleness is None:
            link_state = "waiting for the first frame"
        elif staleness > self.config.stale_after_s:
            link_state = "stale"
        else:
            link_state = "receiving"
        return {
            "frames": int(link.get("frames_ok", 0)),
            "rows": rows,
            "crc_errors": int(link.get("crc_errors", 0)),
            "cobs_errors": int(link.get("cobs_errors", 0)),
            "length_errors": int(link.get("length_errors", 0)),
            "format_errors": int(link.get("format_errors", 0)),
            "drops": int(link.get("frames_missing", 0)) + int(link.get("raw_frames_missing", 0)),
            "seq_gaps": int(link.get("seq_gaps", 0)) + int(link.get("raw_seq_gaps", 0)),
            "reconnects": int(link.get("reconnects", 0)),
            "ignored_frames": int(link.get("ignored_frames", 0)),
            "unused_frames": unused,
            "seq": seq,
            "pred_count": count if count >= 0 else None,
            "pred_phase": PHASE_NAMES[phase] if phase >= 0 else None,
            "phase_source": phase_source,
            "frames_per_s": float(np.count_nonzero(rx > now - 1.0)),
            "staleness_s": staleness,
            "connected": connected,
            "link_state": link_state,
            "last_error": self.last_error(),
            "device": device,
            "source": self.source,
            "stream": kind,
            "encoder": self.host.description,
            "has_readout": self.host.has_readout,
            "state_width": width,
            "shape_changes": shape_changes,
            "record_enabled": self.record_dir is not None and kind == SAMPLES,
        }

    def delta(self, since: int) -> dict:
        """The rows numbered >= ``since`` still held (at most one window) and the phase boundaries in the window,
        for one websocket push. ``next`` is the ``since`` of the following push."""
        self._maybe_segment()
        with self._lock:
            r = self._rows
            first, seq = r.seq.since(since)
            count = r.count.since(since)[1]
            phase = r.phase.since(since)[1]
            state = r.state.since(since)[1]
            force = r.force.since(since)[1] if r.force is not None else None
            bounds = self._bounds_locked()
            n = r.seq.count
        return {
            "first": first,
            "next": n,
            "window": self.config.window_ticks,
            "rate_hz": self.config.rate_hz,
            "seq": seq.tolist(),
            "force": None if force is None else np.round(force, 5).tolist(),
            "state": np.round(state, 4).tolist(),
            "count": count.tolist(),
            "phase": phase.tolist(),
            "boundaries": bounds,
        }

    def _bounds_locked(self) -> list[list[int]]:
        """[[row number, phase after it], ...] in the window: from the readout's phase when there is one."""
        if self.host.has_readout:
            first, ph = self._rows.phase.held()
            return [[first + int(b), int(ph[b])] for b in boundaries(ph)]
        return self._seg_bounds

    def _maybe_segment(self) -> None:
        # Without a readout, the phase comes from the offline segmentation run on the recent window, a few times a
        # second (it costs ~ms per 1000 ticks); its boundaries may shift as the window slides.
        if self.host.has_readout:
            return
        now = time.monotonic()
        if now - self._seg_at < self.config.segment_every_s:
            return
        self._seg_at = now
        with self._lock:
            rows = self._rows
            if rows.force is None:
                return
            first, force = rows.force.held()
        try:
            ph = segment_phases(force)
        except TactileDataError:   # fewer samples than the smoothing window: no phase yet
            return
        bounds = [[first + int(b), int(ph[b])] for b in boundaries(ph)]
        with self._lock:
            if self._rows is rows:
                self._seg_bounds, self._seg_phase = bounds, int(ph[-1])

    # -- record button ---------------------------------------------------------------------------
    def save(self) -> dict:
        """Write the force held (up to record_s, since the last reconnect) as a recording NPZ in record_dir.

        Timestamps are the device's: a frame lost on the link leaves a gap in ``t_s`` rather than a made-up sample
        (``load_recording(..., timing_policy="mask")`` resamples it and marks the lost ticks invalid). Returns
        {"path": str, "samples": n, "missing": ticks lost inside the recording}.
        """
        if self.record_dir is None:
            raise MonitorError("recording is off: start the monitor with --out DIR to record")
        with self._lock:
            if self._rec_force is None:
                raise MonitorError("this stream has carried no force samples (only encoder states): nothing to "
                                   "record")
            t = self._rec_t.held()[1]
            force = self._rec_force.held()[1]
        # A reconnect restarts the device clock: keep the stretch after the last time the clock went back.
        back = np.flatnonzero(np.diff(t) <= 0)
        start = int(back[-1]) + 1 if back.size else 0
        t, force = t[start:], force[start:]
        if t.size < 2:
            raise MonitorError("fewer than 2 force samples since the last reconnect: nothing to record yet")
        rec = from_arrays(force, sample_rate_hz=self.config.rate_hz)
        rec.t_s = t - t[0]
        self.record_dir.mkdir(parents=True, exist_ok=True)
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        path = self.record_dir / f"monitor_{stamp}.npz"
        k = 1
        while path.exists():   # never replace an earlier recording
            k += 1
            path = self.record_dir / f"monitor_{stamp}_{k}.npz"
        save_recording(path, rec)
        missing = int(np.rint(np.diff(t) * self.config.rate_hz).astype(np.int64).sum()) - (t.size - 1)
        return {"path": str(path), "samples": int(t.size), "missing": max(missing, 0)}
