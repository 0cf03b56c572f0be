"""The discrete-event firmware loop: deadlines, overrun policies (counted, never silent), ADC, link, profiles."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.adc_model import ADCConfig
from firmware_sim.errors import FirmwareSimError
from firmware_sim.firmware_loop import KernelTick, LoopConfig, simulate
from firmware_sim.mcu_profiles import PROFILES, Cost, get_profile
from firmware_sim.state_link import LinkConfig
from tacwire import FrameDecoder


class FixedCostKernel:
    """A stand-in kernel whose step costs `cycles[k % len]` cycles; output = a running tick counter."""

    name = "fixed"
    n_out = 4
    frac_bits = 0
    flash_weight_bytes = 0
    ram_state_bytes = 8

    def __init__(self, cycles):
        self.cycles = list(cycles)
        self.k = 0
        self.seen: list[int] = []

    def reset(self):
        self.k = 0
        self.seen = []

    def tick(self, code):
        self.seen.append(int(code))
        c = self.cycles[self.k % len(self.cycles)]
        self.k += 1
        return KernelTick(out=np.full(4, self.k, np.int16), model_cycles=float(c))


M4 = get_profile("cortex-m4f-168")
PERIOD = 1_680_000


def test_profiles_cover_the_issue_targets_and_cite_sources():
    assert {"cortex-m4f-168", "cortex-m7-480", "esp32-s3-240", "cortex-m0plus-64"} <= set(PROFILES)
    for p in PROFILES.values():
        for name, c in p.costs.items():
            assert c.source and c.low <= c.nominal <= c.high, (p.name, name)
        assert p.reference
    assert not get_profile("esp32-s3-240").emulated
    with pytest.raises(FirmwareSimError, match="unknown MCU profile"):
        get_profile("cortex-m99")
    with pytest.raises(FirmwareSimError, match="low <= nominal <= high"):
        Cost(2, 3, 1, "bad")


def test_on_budget_no_overruns_and_periodic_frames():
    k = FixedCostKernel([100_000])
    res = simulate(k, np.arange(300), M4, LoopConfig())
    assert res.period_cycles == PERIOD
    assert res.overruns == 0 and res.skipped_ticks == 0 and res.held_frames == 0
    assert k.seen == list(range(300))
    frames = FrameDecoder(synced_at_start=True).feed(bytes(res.link.wire))
    assert [f.seq for f in frames] == list(range(300))
    assert [f.device_time_us for f in frames[:3]] == [0, 10_000, 20_000]
    assert (res.start == res.release).all()


def test_skip_policy_drops_samples_and_counts_them():
    # Every third step takes 1.5 periods, so the sample after it is skipped: per 4 ticks 3 steps + 1 skip.
    k = FixedCostKernel([100_000, 100_000, int(1.5 * PERIOD)])
    res = simulate(k, np.arange(90), M4, LoopConfig(overrun_policy="skip"))
    assert res.skipped_ticks == 22
    assert res.overruns == 22 + 22            # 22 late steps + 22 skipped samples
    assert len(k.seen) == 68                   # the encoder never saw the skipped samples
    assert 3 not in k.seen and 7 not in k.seen
    assert (res.action == 2).sum() == 22 and (res.action == 1).sum() == 22
    frames = FrameDecoder(synced_at_start=True).feed(bytes(res.link.wire))
    assert len(frames) == 68


def test_hold_policy_resends_the_last_state_and_runs_the_sample_late():
    k = FixedCostKernel([int(1.2 * PERIOD)])
    res = simulate(k, np.arange(20), M4, LoopConfig(overrun_policy="hold"))
    assert res.held_frames > 0
    assert res.held_frames + len(k.seen) >= 20
    assert res.dropped_samples > 0             # a kernel slower than the tick cannot keep up: latest wins
    frames = FrameDecoder(synced_at_start=True).feed(bytes(res.link.wire))
    # The host still gets one frame per tick slot, with consecutive seq numbers.
    assert [f.seq for f in frames] == list(range(len(frames)))
    assert len(frames) >= 20


def test_link_rate_and_overflow_are_counted():
    k = FixedCostKernel([1000])
    slow = LoopConfig(link=LinkConfig(baud=9600, tx_ring_bytes=256))
    res = simulate(k, np.arange(200), M4, slow)
    assert res.link.frames_dropped > 0        # 9600 baud cannot carry ~3.2 kB/s of frames
    every = LoopConfig(link=LinkConfig(every_n_ticks=10))
    res = simulate(k, np.arange(200), M4, every)
    assert res.link.frames_sent == 20


def test_adc_model_resolution_noise_and_saturation():
    adc = ADCConfig(bits=12, min_N=-2.0, max_N=20.0, noise_lsb_rms=0.0)
    f = np.array([-5.0, -2.0, 0.0, 5.0, 20.0, 30.0])
    codes = adc.sample(f)
    assert codes[0] == 0 and codes[-1] == 4095 and codes[-2] == 4095
    back = adc.to_newtons(codes[1:5])
    assert np.abs(back - f[1:5]).max() <= adc.lsb_N / 2 + 1e-12
    q = adc.to_q12(codes)
    assert np.abs(q[1:5] / 4096 - f[1:5]).max() < adc.lsb_N
    noisy = ADCConfig(noise_lsb_rms=2.0, seed=1).sample(np.full(20000, 5.0))
    assert 1.8 < noisy.std() < 2.2
    with pytest.raises(FirmwareSimError, match="bits"):
        ADCConfig(bits=20)
    with pytest.raises(FirmwareSimError, match="non-finite"):
        adc.sample(np.array([1.0, np.nan]))


def test_loop_config_validation():
    with pytest.raises(FirmwareSimError, match="overrun_policy"):
        LoopConfig(overrun_policy="ignore")
    with pytest.raises(FirmwareSimError, match="baud"):
        LinkConfig(baud=10)


def test_two_channel_samples_reach_the_kernel_as_rows():
    k = FixedCostKernel([1000])
    codes = np.stack([np.arange(10), 100 + np.arange(10)], axis=1)
    seen = []
    inner = k.tick

    def tick(sample):
        seen.append(np.asarray(sample).tolist())
        return inner(0)

    k.tick = tick
    res = simulate(k, codes, M4, LoopConfig())
    assert res.ticks == 10 and seen[3] == [3, 103]


def test_frames_reach_a_host_reader_through_the_tacwire_pty(tmp_path):
    import serial

    from tacwire.pty_device import PtyDevice, stream_frames

    k = FixedCostKernel([1000])
    res = simulate(k, np.arange(40), M4, LoopConfig())
    with PtyDevice(link_path=tmp_path / "ttyFINGER") as dev:
        # the host opens the port before the device writes, as a host holding /dev/ttyACM0 open does
        port = serial.Serial(dev.port, timeout=0.05)
        try:
            assert stream_frames(dev, bytes(res.link.wire)) == 40
            dec = FrameDecoder(synced_at_start=True)
            frames = []
            for _ in range(400):               # until all 40 frames arrived; the bound only stops a broken run
                frames += dec.feed(port.read(4096))
                if len(frames) >= 40:
                    break
        finally:
            port.close()
    assert [f.seq for f in frames] == list(range(40))
    assert dec.counters.crc_errors == 0
