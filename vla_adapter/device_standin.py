"""The device side of the host demo: a 100 Hz loop that asks a frame source for one state per tick and writes
it as a tacwire frame into a ``tacwire.pty_device.PtyDevice``.

Sources: ``EncoderStepSource`` takes one force sample and steps the TacMamba encoder once (O(1), through
``tacmamba.packed_step.PackedStep``, the fastest float step, float16 payload); ``WireReplaySource`` replays what
``firmware_sim run`` recorded, bit-exact; ``RampSource`` is a torch-free pattern for tests. Any object with
``next_frame(seq, device_time_us) -> StateFrame`` can drive the loop. The device clock
is ``time.monotonic()`` in microseconds, shared with the host in this single-process demo, which is
what makes the sample -> token latency measurable end to end.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol

import numpy as np
import torch

from tacmamba.packed_step import PackedStep
from tacwire import StateFrame
from tacwire.pty_device import PtyDevice
from vla_adapter.errors import VlaAdapterError


class FrameSource(Protocol):
    def next_frame(self, seq: int, device_time_us: int) -> StateFrame: ...


class EncoderStepSource:
    """Replays a force trace [N] through the encoder's packed step, one sample per tick."""

    step_name = "packed float step (tacmamba.packed_step.PackedStep)"

    def __init__(self, encoder: torch.nn.Module, force_N: np.ndarray, encoder_generation: int = 0) -> None:
        force = np.asarray(force_N, np.float32)
        if force.ndim != 1 or force.size == 0 or not np.isfinite(force).all():
            raise VlaAdapterError(f"force_N must be a finite 1-D trace, got shape {force.shape}")
        self.encoder = encoder.eval()
        self.step = PackedStep(self.encoder)
        self.force = force
        self.encoder_generation = encoder_generation
        self.state = encoder.init_state(1)
        self.step_s: list[float] = []

    def reset(self) -> None:
        """Device-side encoder reset: fresh state, bumped generation (wraps at 2**16)."""
        self.state = self.encoder.init_state(1)
        self.encoder_generation = (self.encoder_generation + 1) % (1 << 16)

    def next_frame(self, seq: int, device_time_us: int) -> StateFrame:
        """Step the encoder on force sample ``seq`` (wrapping) [N]; the frame carries the (D,) feature as float16."""
        x = torch.tensor([[self.force[seq % self.force.size]]])
        t0 = time.perf_counter()
        with torch.no_grad():
            feat, self.state = self.step(x, self.state)
        self.step_s.append(time.perf_counter() - t0)
        return StateFrame.from_float(seq % (1 << 32), device_time_us, self.encoder_generation,
                                     feat[0].numpy(), dtype="float16")


class RampSource:
    """Torch-free source for tests: state = seq % 1000 in every element (lets a reader check that all
    fields of a frame belong together)."""

    def __init__(self, n: int = 16, encoder_generation: int = 0) -> None:
        self.n = n
        self.encoder_generation = encoder_generation

    def reset(self) -> None:
        self.encoder_generation = (self.encoder_generation + 1) % (1 << 16)

    def next_frame(self, seq: int, device_time_us: int) -> StateFrame:
        """A frame whose (n,) state is seq % 1000 everywhere, stamped `device_time_us` [us]."""
        return StateFrame.from_float(seq, device_time_us, self.encoder_generation, np.full(self.n, seq % 1000))


class WireReplaySource:
    """Replays the frames ``firmware_sim run`` recorded (DIR/states.tacwire, the exact UART bytes):
    payload, frac_bits and encoder generation are kept bit-exact; seq and device_time_us are
    re-stamped at send time with this process's clock, so the host can measure sample -> token
    latency (the firmware's own timestamps are on its simulated MCU clock)."""

    def __init__(self, wire: bytes, name: str = "states.tacwire") -> None:
        from tacwire import FrameDecoder

        dec = FrameDecoder(synced_at_start=True)
        self.frames = dec.feed(bytes(wire))
        if not self.frames:
            raise VlaAdapterError(f"{name}: no valid tacwire frame in {len(wire)} bytes ({dec.counters.as_dict()})")
        sizes = {f.payload.size for f in self.frames}
        if len(sizes) != 1:
            raise VlaAdapterError(f"{name}: frames have different state sizes {sorted(sizes)}")
        self.feature_dim = sizes.pop()
        self.decoder_counters = dec.counters.as_dict()
        self.generation_offset = 0

    def reset(self) -> None:
        self.generation_offset += 1

    def next_frame(self, seq: int, device_time_us: int) -> StateFrame:
        """Recorded frame `seq` (wrapping), payload bit-exact, re-stamped `device_time_us` [us]."""
        f = self.frames[seq % len(self.frames)]
        gen = (f.encoder_generation + self.generation_offset) % (1 << 16)
        return StateFrame(seq % (1 << 32), device_time_us, gen, f.payload, f.frac_bits)


class DeviceLoop:
    """Runs ``source`` at ``rate_hz`` in a thread, writing each frame into ``device`` without waiting."""

    def __init__(self, device: PtyDevice, source: FrameSource, rate_hz: float = 100.0) -> None:
        if not 0 < rate_hz <= 10_000:
            raise VlaAdapterError(f"rate_hz must be in (0, 10000], got {rate_hz}")
        self.device = device
        self.source = source
        self.period_s = 1.0 / rate_hz
        self.seq = 0
        self.overruns = 0   # ticks whose work finished after the next tick was due
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._replug_off_s: float | None = None
        self.replugs = 0

    def request_replug(self, off_s: float = 0.2) -> None:
        """Simulate a USB unplug/replug with a device reboot (encoder reset, generation bump). It is
        carried out by the loop thread itself, so the pty is never closed under a write."""
        self._replug_off_s = off_s

    def start(self) -> DeviceLoop:
        self._thread = threading.Thread(target=self._run, name="device-loop", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    def _run(self) -> None:
        # The intra-op thread setting is per thread in torch: without this, a thread that sleeps
        # between tiny ops pays an OpenMP pool wake-up per op (measured: 0.8 ms -> ~60 ms per step
        # on this 2-core machine), which would make the 100 Hz loop miss every deadline.
        torch.set_num_threads(1)
        next_t = time.monotonic()
        while not self._stop.is_set():
            if self._replug_off_s is not None:
                off, self._replug_off_s = self._replug_off_s, None
                self.device.unplug()
                self._stop.wait(off)
                self.device.replug()
                if hasattr(self.source, "reset"):
                    self.source.reset()
                self.seq = 0  # a rebooted device counts from 0 again
                self.replugs += 1
                next_t = time.monotonic()
            sample_us = int(time.monotonic() * 1e6)  # the force sample is taken now
            frame = self.source.next_frame(self.seq, sample_us)
            if self.device.plugged:
                self.device.write_frame(frame)
            self.seq += 1
            next_t += self.period_s
            delay = next_t - time.monotonic()
            if delay < 0:
                self.overruns += 1
                next_t = time.monotonic()
            else:
                self._stop.wait(delay)
