"""Where the monitor's frames come from. Every source puts wire bytes through a tacwire ``FrameDecoder`` (so the
page's CRC, COBS and gap counters are the link's own) and hands each decoded frame to a ``MonitorState``.

* :class:`RecordingReplay`: a recording (CSV/NPZ, newtons) played at 100 Hz, one tacwire raw-sample frame (float32
  newtons) per sample; the host runs the encoder on it.
* :class:`CaptureReplay`: the frames ``python -m firmware_sim run`` recorded (``DIR/states.tacwire``), replayed at
  100 Hz with fresh seq numbers; encoder states, shown as received.
* :class:`SerialSource`: a serial port (a real fingertip, or any pty) read by ``vla_adapter.serial_link``; it
  reconnects by itself when the device vanishes and comes back. State, raw-sample and counters frames are shown.
* :class:`StandinSource`: the Python stand-in device (``vla_adapter.device_standin``: a 100 Hz loop stepping an
  encoder on a generated button episode) behind a pty, read by the same serial link.
* ``qemu_device.QemuSource``: the board firmware booted in QEMU, read by the same serial link.
"""

from __future__ import annotations

import shutil
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from tactile_data.recordings import Recording, load_recording, resample
from tactile_data.task_generators import GeneratorConfig, generate_batch
from tacwire import CountersFrame, FrameDecoder, RawSampleFrame, StateFrame, encode_body
from tacwire.frame import DELIMITER
from vla_adapter.mailbox import StateMailbox
from vla_adapter.serial_link import LinkConfig, SerialLink

from .errors import MonitorError
from .monitor_state import MONITOR_FRAMES, SAMPLES, STATES, MonitorState

STANDIN_SEED = 0   # the stand-in's generated button episode


class PacedWire:
    """An in-process device: ``make_frame(seq, device_time_us)`` once per tick at ``rate_hz``, its wire bytes fed
    through this source's own decoder, the decoded frames into ``state``. The device clock counts ticks from 0.

    ``pause()`` / ``resume()`` hold the stream (the page then shows it stale); ``inject_corrupt_frame()`` flips one
    payload bit of the next frame after its CRC was computed, as line noise would (the decoder drops it: one CRC
    error, and one frame missing in the sequence once the next frame arrives).
    """

    def __init__(self, make_frame: Callable[[int, int], StateFrame | RawSampleFrame], rate_hz: float = 100.0) -> None:
        if not 1.0 <= rate_hz <= 10_000.0:
            raise MonitorError(f"replay rate {rate_hz!r} Hz must be in [1, 10000]")
        self.make_frame = make_frame
        self.period_s = 1.0 / rate_hz
        self.decoder = FrameDecoder(synced_at_start=True, accept=MONITOR_FRAMES)
        self.state: MonitorState | None = None
        self.seq = 0
        self._corrupt_next = threading.Event()
        self._running = threading.Event()
        self._running.set()
        self._idle = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def attach(self, state: MonitorState) -> None:
        self.state = state
        state.link_counters = self.counters
        state.on_stream_restart()

    def counters(self) -> dict[str, int]:
        return self.decoder.counters.as_dict()

    def pause(self, timeout_s: float = 5.0) -> None:
        """Hold the stream; returns once the thread (if running) has finished its current tick."""
        self._running.clear()
        if self._thread is not None and not self._idle.wait(timeout_s):
            raise MonitorError(f"the replay did not pause within {timeout_s} s")

    def resume(self) -> None:
        self._running.set()

    def inject_corrupt_frame(self) -> None:
        self._corrupt_next.set()

    def start(self) -> PacedWire:
        if self.state is None:
            raise MonitorError("attach a MonitorState before starting the stream")
        self._thread = threading.Thread(target=self._run, name="monitor-replay", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._running.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None

    def wire_bytes(self, frame: StateFrame | RawSampleFrame, corrupt: bool = False) -> bytes:
        from cobs import cobs

        body = bytearray(encode_body(frame) if isinstance(frame, StateFrame) else frame.to_body())
        if corrupt:
            body[-5] ^= 0x01   # the last payload byte; the CRC-32 after it still describes the original
        return cobs.encode(bytes(body)) + DELIMITER

    def tick(self) -> None:
        """Send one frame now (the thread calls this at ``rate_hz``; a test may call it directly)."""
        frame = self.make_frame(self.seq, int(round(self.seq * self.period_s * 1e6)))
        corrupt = self._corrupt_next.is_set()
        self._corrupt_next.clear()
        rx = time.monotonic()
        for f in self.decoder.feed(self.wire_bytes(frame, corrupt)):
            self.state.on_frame(f, rx)
        self.seq += 1

    def _run(self) -> None:
        import torch

        # The intra-op thread count is per thread: one thread for the tiny per-tick steps (see device_standin).
        torch.set_num_threads(1)
        next_t = time.monotonic()
        while not self._stop.is_set():
            if not self._running.is_set():
                self._idle.set()
                self._running.wait()
                self._idle.clear()
                next_t = time.monotonic()
                continue
            self.tick()
            next_t += self.period_s
            delay = next_t - time.monotonic()
            if delay < 0:
                next_t = time.monotonic()   # behind: do not burst to catch up
            else:
                self._stop.wait(delay)


class RecordingReplay(PacedWire):
    """A recording's force (T, C) [N], resampled to ``rate_hz`` if needed, looped, one raw-sample frame per tick."""

    kind = SAMPLES

    def __init__(self, rec: Recording, rate_hz: float = 100.0) -> None:
        if abs(rec.sample_rate_hz - rate_hz) > 1e-6 * rate_hz:
            rec = resample(rec, rate_hz)
        self.force = np.ascontiguousarray(rec.force_N, dtype=np.float32)
        self.recording = rec
        self.description = f"replay of {rec.source} ({rec.n_samples} samples, {rec.n_channels} channel(s))"
        super().__init__(self._frame, rate_hz)
        self.sample_period_us = int(round(self.period_s * 1e6))

    @classmethod
    def from_file(cls, path: str | Path, rate_hz: float = 100.0) -> RecordingReplay:
        return cls(load_recording(path), rate_hz)

    @property
    def n_channels(self) -> int:
        return int(self.force.shape[1])

    def wire_force(self) -> np.ndarray:
        """The force the host receives, (T, C) float32 [N] (the recording, as float32)."""
        return self.force

    def _frame(self, seq: int, device_time_us: int) -> RawSampleFrame:
        return RawSampleFrame(seq % (1 << 32), device_time_us, self.force[seq % len(self.force)],
                              self.sample_period_us)


class CaptureReplay(PacedWire):
    """The frames of a ``.tacwire`` capture (firmware_sim's DIR/states.tacwire), looped at ``rate_hz``."""

    kind = STATES

    def __init__(self, path: str | Path, rate_hz: float = 100.0) -> None:
        from vla_adapter.device_standin import WireReplaySource

        p = Path(path)
        if p.is_dir():
            p = p / "states.tacwire"
        try:
            blob = p.read_bytes()
        except OSError as err:
            raise MonitorError(f"{p}: cannot read the capture: {err.strerror}") from None
        try:
            self.replay = WireReplaySource(blob, name=str(p))
        except ValueError as err:   # no valid frame, or frames of different widths
            raise MonitorError(str(err)) from None
        self.description = f"replay of {p} ({len(self.replay.frames)} frames of {self.replay.feature_dim} elements)"
        super().__init__(self.replay.next_frame, rate_hz)


class _MonitorMailbox(StateMailbox):
    """The serial link's mailbox, which also hands every frame to the monitor (the link publishes each one)."""

    def __init__(self, state: MonitorState) -> None:
        super().__init__()
        self.monitor = state
        self.newest_device_time_us: int | None = None   # of the newest state frame
        self.counters_frames = 0

    def publish(self, frame, host_rx_time_s: float | None = None) -> bool:
        # the mailbox holds the latest encoder state; raw-sample and counters frames only go to the monitor
        ok = super().publish(frame, host_rx_time_s) if isinstance(frame, StateFrame) else True
        if ok and isinstance(frame, StateFrame):
            self.newest_device_time_us = frame.device_time_us
        elif isinstance(frame, CountersFrame):
            self.counters_frames += 1
        if ok:
            self.monitor.on_frame(frame, host_rx_time_s)
        return ok

    def bump_generation(self, reject_encoder_generation: int | None = None) -> int:
        # the link bumps on every connect and disconnect: the stream restarts either way
        self.monitor.on_stream_restart()
        return super().bump_generation(reject_encoder_generation)


class SerialSource:
    """A serial port read by ``SerialLink`` (reconnecting); a device streams encoder states unless told otherwise."""

    kind = STATES

    def __init__(self, port: str, baudrate: int = 921_600) -> None:
        if not port:
            raise MonitorError("--port: empty device path")
        self.config = LinkConfig(port=port, baudrate=baudrate)
        self.description = f"serial port {port} at {baudrate} bit/s"
        self.link: SerialLink | None = None

    def attach(self, state: MonitorState) -> None:
        self.link = SerialLink(self.config, _MonitorMailbox(state))
        self.link.decoder = FrameDecoder(accept=MONITOR_FRAMES)
        state.link_counters = self.link.counters
        state.is_connected = lambda: self.link.connected
        state.last_error = lambda: None if self.link.connected else self.link.last_error

    def start(self) -> SerialSource:
        self.link.start()
        return self

    def stop(self) -> None:
        if self.link is not None:
            self.link.stop()


class _RawForceSource:
    """A device that streams its force samples (one raw-sample frame per tick, newtons) instead of states."""

    def __init__(self, force_N: np.ndarray, sample_period_us: int) -> None:
        self.force = np.asarray(force_N, np.float32).reshape(-1, 1)
        self.sample_period_us = sample_period_us

    def next_frame(self, seq: int, device_time_us: int) -> RawSampleFrame:
        return RawSampleFrame(seq % (1 << 32), device_time_us, self.force[seq % len(self.force)],
                              self.sample_period_us)


class StandinSource(SerialSource):
    """The Python stand-in device behind a pty, on a generated button episode at 100 Hz: ``stream="states"`` steps
    its own encoder and sends the states (as the firmware does by default), ``"raw"`` sends the force samples."""

    def __init__(self, encoder, rate_hz: float = 100.0, stream: str = "states") -> None:
        from tacwire.pty_device import PtyDevice
        from vla_adapter.device_standin import DeviceLoop, EncoderStepSource

        if stream not in ("states", "raw"):
            raise MonitorError(f"stand-in stream {stream!r} must be 'states' or 'raw'")
        force, _ = generate_batch(GeneratorConfig(task="button", length_ticks=6000), 1, STANDIN_SEED)
        if stream == "states":
            frames = EncoderStepSource(encoder, force[0, :, 0])
        else:
            frames = _RawForceSource(force[0, :, 0], int(round(1e6 / rate_hz)))
        self._dir = Path(tempfile.mkdtemp(prefix="tacmamba-monitor-"))
        self.device = PtyDevice(link_path=self._dir / "standin")
        self.loop = DeviceLoop(self.device, frames, rate_hz)
        super().__init__(self.device.port)
        self.kind = STATES if stream == "states" else SAMPLES
        what = "its encoder's states" if stream == "states" else "its force samples"
        self.description = f"Python stand-in device (generated button episode, {what} at 100 Hz) over a pty"

    def attach(self, state: MonitorState) -> None:
        super().attach(state)
        state.device_counters = self.device_counters

    def device_counters(self) -> dict[str, int]:
        c = self.device.counters
        return {"overruns": self.loop.overruns, "frames_dropped": c.frames_dropped, "replugs": self.loop.replugs}

    def replug(self, off_s: float = 0.3) -> None:
        """Unplug the device for ``off_s`` seconds, then plug it back (it reboots: seq from 0, new generation)."""
        self.loop.request_replug(off_s)

    def start(self) -> StandinSource:
        self.loop.start()
        super().start()
        return self

    def stop(self) -> None:
        try:
            super().stop()
        finally:
            self.loop.stop()
            self.device.close()
            shutil.rmtree(self._dir, ignore_errors=True)
