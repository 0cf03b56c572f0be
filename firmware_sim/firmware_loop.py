"""Discrete-event simulation of the fingertip firmware's 100 Hz loop on one MCU profile.

Per tick k the hardware timer fires at release r_k = k * P (P = clock_hz / tick_rate_hz cycles).
Its ISR reads the ADC (adc_model), then the main context runs the encoder step on the sample
(streaming normalisation + Mamba step, the kernel) and hands the state frame to the UART/USB DMA
ring (state_link); with the link's stream "raw" or "both" the tick's ADC counts go out too, as a tacwire
raw-sample frame. The CPU's busy time for a tick is

    irq entry/exit + ADC read + kernel cycles + frame encoding (CRC + COBS per byte),

the kernel cycles coming from the emulator's per-tick instruction mix (or the cycle model), all
converted with the MCU profile. The deadline of tick k is r_{k+1}.

Overrun policy when a timer edge finds the previous step still running (never silent, counted):
  skip: the new sample is discarded (the encoder never sees it) and no frame goes out for it.
  hold: the host gets the previous state again in that tick's slot (a held frame, same payload,
        new seq) and the sample runs as soon as the CPU is free; if a newer edge arrives first,
        the older pending sample is dropped (counted) -- latest sample wins.
`overruns` counts ticks whose sample was not processed within its own period (late or never).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from tacwire import RawSampleFrame

from .errors import FirmwareSimError
from .mcu_profiles import MCUProfile
from .state_link import LinkConfig, StateLink, make_frame

POLICIES = ("skip", "hold")


@dataclass
class KernelTick:
    """One kernel step: `out` the (n_out,) int16 output, and either the emulated counts (instructions, taken
    branches, per-class counts) or `model_cycles`, cycles of the profile clock from the MAC model."""

    out: np.ndarray
    instructions: int | None = None
    taken_branches: int = 0
    classes: dict[str, int] = field(default_factory=dict)
    model_cycles: float | None = None


class TickKernel(Protocol):
    """One step of the encoder per tick: `tick(sample)` takes the tick's input (an int, or a (C,) array of C
    channels) and returns the (n_out,) int16 output with its cost; `to_wire` (optional) maps an output onto
    tacwire's 2^-frac_bits grid."""

    name: str
    n_out: int
    frac_bits: int
    flash_weight_bytes: int
    ram_state_bytes: int

    def reset(self) -> None:
        """Zero the encoder state (the firmware's fw_init)."""

    def tick(self, code) -> KernelTick:
        """One step on this tick's input; returns the (n_out,) int16 output and its cost."""



@dataclass(frozen=True)
class LoopConfig:
    """tick_rate_hz: timer rate [Hz]; overrun_policy: "skip" | "hold"; bound: the cycle-model bound used
    ("nominal", "low", "high"); link: the state link."""

    tick_rate_hz: float = 100.0
    overrun_policy: str = "skip"
    bound: str = "nominal"
    link: LinkConfig = field(default_factory=LinkConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.tick_rate_hz, (int, float)) or not math.isfinite(self.tick_rate_hz) \
                or not 1 <= self.tick_rate_hz <= 10_000:
            raise FirmwareSimError(f"LoopConfig.tick_rate_hz={self.tick_rate_hz!r} must be in [1, 10000] Hz")
        if self.overrun_policy not in POLICIES:
            raise FirmwareSimError(f"LoopConfig.overrun_policy={self.overrun_policy!r} must be one of {POLICIES}")


@dataclass
class LoopResult:
    """Per-tick arrays (length = ticks) and totals. Times in cycles of the profile clock."""

    profile: MCUProfile
    period_cycles: int
    release: np.ndarray
    start: np.ndarray          # -1 when the sample never ran (skipped / dropped)
    finish: np.ndarray
    busy_cycles: np.ndarray    # ISR + ADC + kernel + frame of the step run for this sample (0 if not run)
    kernel_cycles: np.ndarray
    instructions: np.ndarray   # emulated kernel instructions (-1 when modelled)
    action: np.ndarray         # 0 ran on time, 1 ran late, 2 skipped, 3 dropped (hold: superseded)
    outputs: np.ndarray        # (ticks, n_out) int16, the state after this sample (last state if not run)
    cpi: np.ndarray            # cycles / instruction of the kernel, NaN when modelled
    held_frames: int
    skipped_ticks: int
    dropped_samples: int
    link: StateLink
    instruction_source: str

    @property
    def ticks(self) -> int:
        """Number of timer ticks simulated (samples offered)."""
        return int(self.release.size)

    @property
    def overruns(self) -> int:
        """Ticks whose sample was not processed within its own period (late, skipped or dropped)."""
        return int(np.count_nonzero(self.action != 0))


def simulate(kernel: TickKernel, codes: np.ndarray, profile: MCUProfile, cfg: LoopConfig,
             raw_samples: np.ndarray | None = None) -> LoopResult:
    """Run the loop over the kernel inputs `codes`, (T,) int for one channel or (T, C) for C channels (one row per
    tick, Q12 newtons for the TacMamba kernels). See the module docstring for the event rules.

    `raw_samples` (T, C) int32 ADC counts: what a link with stream "raw" or "both" sends as tacwire raw-sample
    frames, one per step that ran (in the same slot as its state frame)."""
    codes = np.asarray(codes)
    if cfg.link.sends_raw:
        if raw_samples is None:
            raise FirmwareSimError(f"LinkConfig.stream={cfg.link.stream!r} needs the raw ADC samples")
        raw_samples = np.asarray(raw_samples).reshape(codes.shape[0], -1)
    if codes.ndim not in (1, 2) or codes.shape[0] == 0 or codes.size == 0:
        raise FirmwareSimError(f"simulate needs a non-empty (T,) or (T, C) stream of samples, got shape {codes.shape}")
    n = int(codes.shape[0])
    period = int(round(profile.clock_hz / cfg.tick_rate_hz))
    b = cfg.bound
    isr = int(math.ceil(profile.irq_entry_exit_cycles.at(b) + profile.adc_read_cycles.at(b)))
    per_byte = profile.frame_cycles_per_byte.at(b)

    release = np.arange(n, dtype=np.int64) * period
    start = np.full(n, -1, np.int64)
    finish = np.full(n, -1, np.int64)
    busy = np.zeros(n, np.int64)
    kcyc = np.zeros(n, np.int64)
    instr = np.full(n, -1, np.int64)
    cpi = np.full(n, np.nan)
    action = np.zeros(n, np.int8)
    outputs = np.zeros((n, kernel.n_out), np.int16)
    link = StateLink(cfg.link)
    last_out = np.zeros(kernel.n_out, np.int16)
    seq = raw_seq = 0
    held = skipped = dropped = 0
    source = "model"

    kernel.reset()

    def run(k: int, t0: int) -> int:
        nonlocal last_out, seq, raw_seq, source
        res = kernel.tick(int(codes[k]) if codes.ndim == 1 else codes[k])
        if res.instructions is not None:
            c = profile.cycles_for(res.classes, res.taken_branches, kernel.flash_weight_bytes, b)
            instr[k] = res.instructions
            cpi[k] = c / max(res.instructions, 1)
            if profile.emulated:
                source = "emulator"
        elif res.model_cycles is not None:
            c = res.model_cycles
        else:
            raise FirmwareSimError(f"kernel {kernel.name} returned neither instruction counts nor model cycles")
        kc = int(math.ceil(c))
        t = t0 + isr + kc
        frame_bytes = 0
        if k % cfg.link.every_n_ticks == 0 and cfg.link.sends_states:
            # tacwire int16 carries value = raw 2^-frac_bits: kernels with a non-power-of-two feature
            # scale requantise onto that grid first (to_wire); the loop keeps the kernel's own output.
            payload = kernel.to_wire(res.out) if hasattr(kernel, "to_wire") else res.out
            frame = make_frame(seq, release[k] * 1_000_000 // profile.clock_hz, cfg.link.encoder_generation,
                               payload, kernel.frac_bits)
            seq += 1
            frame_bytes = len(frame.payload) * 2 + 24
            t += int(math.ceil(frame_bytes * per_byte))
            link.send(t / profile.clock_hz, frame)
        if k % cfg.link.every_n_ticks == 0 and cfg.link.sends_raw:
            raw = RawSampleFrame(raw_seq % (1 << 32), int(release[k] * 1_000_000 // profile.clock_hz),
                                 np.asarray(raw_samples[k], np.int32).reshape(1, -1))
            raw_seq += 1
            t += int(math.ceil((28 + 4 * raw.n_channels) * per_byte))
            link.send(t / profile.clock_hz, raw)
        start[k], finish[k], kcyc[k] = t0, t, kc
        busy[k] = t - t0
        last_out = np.asarray(res.out, np.int16)
        outputs[k] = last_out
        action[k] = 0 if t <= release[k] + period else 1
        return t

    busy_until = 0
    pending: int | None = None
    k = 0
    while k < n:
        r = int(release[k])
        if pending is not None and busy_until <= r:
            busy_until = run(pending, busy_until)
            pending = None
            continue
        if busy_until > r:
            busy_until += isr                      # the ISR preempts the running step
            if cfg.overrun_policy == "skip":
                action[k] = 2
                skipped += 1
            else:
                if pending is not None:
                    action[pending] = 3
                    dropped += 1
                pending = k
                held += 1
                if k % cfg.link.every_n_ticks == 0 and cfg.link.sends_states:
                    held_payload = kernel.to_wire(last_out) if hasattr(kernel, "to_wire") else last_out
                    link.send(r / profile.clock_hz, make_frame(seq, r * 1_000_000 // profile.clock_hz,
                                                               cfg.link.encoder_generation, held_payload,
                                                               kernel.frac_bits))
                    seq += 1
            outputs[k] = last_out
            k += 1
            continue
        busy_until = run(k, r)
        k += 1
    if pending is not None:
        run(pending, busy_until)
    # Samples that were skipped keep the last state as their output row (what the host holds).
    for i in range(1, n):
        if action[i] >= 2 and start[i] < 0:
            outputs[i] = outputs[i - 1]
    return LoopResult(profile=profile, period_cycles=period, release=release, start=start, finish=finish,
                      busy_cycles=busy, kernel_cycles=kcyc, instructions=instr, action=action, outputs=outputs,
                      cpi=cpi, held_frames=held, skipped_ticks=skipped, dropped_samples=dropped, link=link,
                      instruction_source=source)
