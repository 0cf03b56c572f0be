"""Frames through a real pseudo-terminal, read with pyserial like /dev/ttyACM0."""

import numpy as np
import serial

from tacwire import FrameDecoder, StateFrame
from tacwire.pty_device import PtyDevice


def _read_frames(port, dec, want, max_reads=200):
    """Read until `want` frames arrived (each read waits for data up to the port timeout; the bound only ends a
    broken run)."""
    got = []
    for _ in range(max_reads):
        got += dec.feed(port.read(4096))
        if len(got) >= want:
            break
    return got


def test_pyserial_reads_frames_from_pty(tmp_path):
    frames = [StateFrame.from_float(s, s * 10_000, 1, np.arange(32) * 0.1 * s) for s in range(50)]
    with PtyDevice(link_path=tmp_path / "ttyACM0") as dev:
        port = serial.Serial(dev.port, 115200, timeout=0.05)
        try:
            for f in frames:
                assert dev.write_frame(f)
            got = _read_frames(port, FrameDecoder(synced_at_start=True), len(frames))
        finally:
            port.close()
    assert got == frames
    assert not (tmp_path / "ttyACM0").exists()


def test_unplug_raises_on_host_and_replug_keeps_path(tmp_path):
    link = tmp_path / "ttyACM0"
    with PtyDevice(link_path=link) as dev:
        port = serial.Serial(dev.port, timeout=0.05)
        dev.unplug()
        try:
            raised = False
            for _ in range(20):
                try:
                    port.read(100)
                except serial.SerialException:
                    raised = True
                    break
            assert raised
        finally:
            port.close()
        dev.replug()
        assert link.is_symlink() and dev.slave_path is not None
        port = serial.Serial(dev.port, timeout=0.05)
        try:
            f = StateFrame.from_float(0, 0, 2, np.ones(4))
            dev.write_frame(f)
            assert _read_frames(port, FrameDecoder(synced_at_start=True), 1) == [f]
        finally:
            port.close()
        assert dev.counters.replugs == 1


def test_writer_never_blocks_when_nobody_reads():
    import threading

    results = []
    with PtyDevice(max_pending_bytes=4096) as dev:
        f = StateFrame.from_float(0, 0, 0, np.ones(512))
        # The writes run in a thread so that a blocking write shows up as a failed join, not a hung suite.
        writer = threading.Thread(target=lambda: results.extend(dev.write_frame(f) for _ in range(2000)))
        writer.start()
        writer.join(timeout=60)
        assert not writer.is_alive(), "PtyDevice.write_frame blocked on a pty nobody reads"
        assert len(dev._pending) <= dev.max_pending_bytes
    assert len(results) == 2000 and not all(results) and dev.counters.frames_dropped > 0
