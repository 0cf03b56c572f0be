"""What the monitor knows about the stream: fixed-size ring buffers, link counters, the host-side encoder.

A stream source calls :meth:`MonitorState.on_frame` for every decoded frame (from its reader thread); the server
reads :meth:`~MonitorState.status` (``GET /api/status``) and :meth:`~MonitorState.delta` (the websocket pushes)
from another thread. Memory is fixed at construction: ``window_s`` of samples for the page, ``record_s`` of force
for the record button, whatever the stream does for however long it runs.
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
from tacwire import MAX_PAYLOAD_ELEMENTS, StateFrame

from .errors import MonitorError
from .host_encoder import HostEncoder

SAMPLES = "force samples"   # the frames carry force [N], the host runs the encoder
STATES = "encoder states"   # the frames carry the device's encoder state, shown as received
PHASE_NAMES = ("free", "loading", "hold", "unloading")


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
    """Fixed-capacity ring of rows, shape (capacity, *row_shape); rows are numbered 0, 1, 2, ... by arrival."""

    def __init__(self, capacity: int, row_shape: tuple[int, ...] = (), dtype=np.float32) -> None:
        self.capacity = int(capacity)
        self.buf = np.zeros((self.capacity, *row_shape), dtype=dtype)
        self.count = 0

    def append(self, row) -> None:
        self.buf[self.count % self.capacity] = row
        self.count += 1

    def since(self, n: int) -> tuple[int, np.ndarray]:
        """(number of the first row returned, a copy of the rows numbered >= n that are still held)."""
        first = max(int(n), self.count - self.capacity, 0)
        idx = np.arange(first, self.count) % self.capacity
        return first, self.buf[idx].copy()

    def last(self, k: int) -> np.ndarray:
        return self.since(self.count - k)[1]


class MonitorState:
    """The stream as the page shows it. ``kind`` is :data:`SAMPLES` (the host runs ``host``'s encoder on each
    frame's force values, (C,) N) or :data:`STATES` (the frames are the device's encoder state; ``host``, if given,
    only adds its readout's count when the widths match).

    The source sets the callables ``link_counters`` (the decoder's and the link's counters), ``device_counters``
    (the device's own counters, or None), ``is_connected`` and ``last_error``, and calls :meth:`on_stream_restart`
    when the connection is (re)opened or lost.
    """

    def __init__(self, config: MonitorConfig, kind: str, host: HostEncoder | None, source: str,
                 record_dir: str | Path | None = None) -> None:
        if kind not in (SAMPLES, STATES):
            raise MonitorError(f"stream kind {kind!r} must be {SAMPLES!r} or {STATES!r}")
        if kind == SAMPLES and host is None:
            raise MonitorError("a stream of force samples needs a host encoder")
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
        self._frames = 0
        self._width_changes = 0
        w = config.window_ticks
        self._seq = Ring(w, (), np.int64)
        self._rx = Ring(w, (), np.float64)
        self._count = Ring(w, (), np.int16)   # -1: no readout
        self._phase = Ring(w, (), np.int8)    # -1: no readout
        self._force: Ring | None = None       # (C,) per tick, allocated at the first frame
        self._state: Ring | None = None       # (min(F, heat_rows),) per tick
        self._rec_force: Ring | None = None   # (C,) per tick, record_s of them
        self._rec_t = Ring(config.record_ticks, (), np.float64)
        self._state_width = 0
        self._seg_at = -1.0
        self._seg_bounds: list[int] = []
        self._seg_phase: int | None = None

    # -- writer side (the source's thread) -------------------------------------------------------
    def on_stream_restart(self) -> None:
        """A new or lost connection: the host encoder starts from a fresh state (what came before is not this
        stream's past)."""
        if self.host is not None:
            self.host.reset()

    def on_frame(self, frame: StateFrame, rx_time_s: float | None = None) -> None:
        """One decoded frame: run the encoder (samples) or take the state as it is (states)."""
        values = frame.values()
        count = phase = None
        if self.kind == SAMPLES:
            if values.size != self.host.n_channels:
                raise MonitorError(f"sample frame seq {frame.seq} has {values.size} force channel(s), the encoder "
                                   f"expects {self.host.n_channels}")
            force = values
            state, count, phase = self.host.step(values)
        else:
            force = None
            state = values
            if self.host is not None:
                count, phase = self.host.read_state(values)
        rx = time.monotonic() if rx_time_s is None else rx_time_s
        with self._lock:
            self._alloc(force, state)
            self._frames += 1
            self._seq.append(frame.seq)
            self._rx.append(rx)
            self._count.append(-1 if count is None else count)
            self._phase.append(-1 if phase is None else phase)
            self._state.append(state[: self._state.buf.shape[1]])
            if force is not None:
                self._force.append(force)
                self._rec_force.append(force)
                self._rec_t.append(frame.device_time_us * 1e-6)

    def _alloc(self, force: np.ndarray | None, state: np.ndarray) -> None:
        cfg = self.config
        if force is not None and self._force is None:
            self._force = Ring(cfg.window_ticks, (force.size,))
            self._rec_force = Ring(cfg.record_ticks, (force.size,))
        if state.size != self._state_width:
            if self._state is not None:
                self._width_changes += 1
            self._state_width = int(state.size)
            self._state = Ring(cfg.window_ticks, (min(state.size, cfg.heat_rows, MAX_PAYLOAD_ELEMENTS),))

    # -- reader side (the server) ----------------------------------------------------------------
    def status(self, now_s: float | None = None) -> dict:
        """The JSON of ``GET /api/status``: link counters, the newest seq and prediction, staleness, device."""
        self._maybe_segment()
        now = time.monotonic() if now_s is None else now_s
        link = dict(self.link_counters())
        device = self.device_counters()
        with self._lock:
            n = self._seq.count
            last = (n - 1) % self._seq.capacity if n else None
            rx = self._rx.last(self._rx.capacity) if n else np.zeros(0)
            seq = int(self._seq.buf[last]) if n else None
            count = int(self._count.buf[last]) if n else -1
            phase = int(self._phase.buf[last]) if n else -1
            frames, width, width_changes = self._frames, self._state_width, self._width_changes
            seg_phase = self._seg_phase
        connected = bool(self.is_connected())
        staleness = float(now - rx[-1]) if rx.size else None
        if phase < 0 and seg_phase is not None:
            phase, phase_source = seg_phase, "segmentation"
        else:
            phase_source = "readout" if phase >= 0 else None
        if not connected:
            link_state = "no device"
        elif staleness is None:
            link_state = "waiting for the first frame"
        elif staleness > self.config.stale_after_s:
            link_state = "stale"
        else:
            link_state = "receiving"
        return {
            "frames": int(link.get("frames_ok", frames)),
            "frames_received": frames,
            "crc_errors": int(link.get("crc_errors", 0)),
            "cobs_errors": int(link.get("cobs_errors", 0)),
            "length_errors": int(link.get("length_errors", 0)),
            "format_errors": int(link.get("format_errors", 0)),
            "drops": int(link.get("frames_missing", 0)),
            "seq_gaps": int(link.get("seq_gaps", 0)),
            "reconnects": int(link.get("reconnects", 0)),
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
            "stream": self.kind,
            "encoder": None if self.host is None else self.host.description,
            "has_readout": bool(self.host is not None and self.host.has_readout),
            "state_width": width,
            "state_width_changes": width_changes,
            "record_enabled": self.record_dir is not None and self.kind == SAMPLES,
        }

    def delta(self, since: int) -> dict:
        """The samples numbered >= ``since`` still held (at most one window) and the phase boundaries in the window,
        for one websocket push. ``next`` is the ``since`` of the following push."""
        self._maybe_segment()
        with self._lock:
            first, seq = self._seq.since(since)
            _, count = self._count.since(since)
            _, phase = self._phase.since(since)
            state = self._state.since(since)[1] if self._state is not None else np.zeros((0, 0))
            force = self._force.since(since)[1] if self._force is not None else None
            n = self._seq.count
            bounds = self._bounds_locked()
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
        """[[sample number, phase after it], ...] in the window: from the readout's phase when there is one."""
        if self.host is not None and self.host.has_readout:
            first, ph = self._phase.since(self._phase.count - self._phase.capacity)
            return [[first + int(b), int(ph[b])] for b in boundaries(ph)]
        return self._seg_bounds

    def _maybe_segment(self) -> None:
        # Without a readout, the phase comes from the offline segmentation run on the recent window, a few times a
        # second (it costs ~ms per 1000 ticks); its boundaries may shift as the window slides.
        if self.kind != SAMPLES or (self.host is not None and self.host.has_readout):
            return
        now = time.monotonic()
        if now - self._seg_at < self.config.segment_every_s:
            return
        self._seg_at = now
        with self._lock:
            if self._force is None:
                return
            first, force = self._force.since(self._force.count - self._force.capacity)
        try:
            ph = segment_phases(force)
        except TactileDataError:   # fewer samples than the smoothing window: no phase yet
            return
        bounds = [[first + int(b), int(ph[b])] for b in boundaries(ph)]
        with self._lock:
            self._seg_bounds = bounds
            self._seg_phase = int(ph[-1])

    # -- record button ---------------------------------------------------------------------------
    def save(self) -> dict:
        """Write the force held (up to record_s, since the last reconnect) as a recording NPZ in record_dir.

        Timestamps are the device's: a frame lost on the link leaves a gap in ``t_s`` rather than a made-up sample
        (``load_recording(..., timing_policy="mask")`` resamples it and marks the lost ticks invalid). Returns
        {"path": str, "samples": n, "missing": ticks lost inside the recording}.
        """
        if self.record_dir is None:
            raise MonitorError("recording is off: start the monitor with --out DIR to record")
        if self.kind != SAMPLES:
            raise MonitorError("this stream carries encoder states, not force samples: nothing to record")
        with self._lock:
            if self._rec_force is None or self._rec_force.count < 2:
                raise MonitorError("fewer than 2 force samples received: nothing to record yet")
            _, t = self._rec_t.since(0)
            _, force = self._rec_force.since(0)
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
