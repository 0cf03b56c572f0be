"""End to end over a real pty read with pyserial: frames, corruption counters, reconnect."""

import time

import numpy as np

from tacwire import StateFrame, encode_frame
from tacwire.pty_device import PtyDevice
from vla_adapter.mailbox import MailboxConfig, StateMailbox
from vla_adapter.serial_link import LinkConfig, SerialLink


def _frame(seq, gen=1):
    return StateFrame.from_float(seq, int(time.monotonic() * 1e6), gen, np.full(16, seq * 0.25))


def _wait(pred, timeout_s=3.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.005)
    return False


def test_end_to_end_counters_and_reconnect(tmp_path):
    link_path = tmp_path / "ttyACM0"
    mb = StateMailbox(MailboxConfig(staleness_limit_s=0.5))
    with PtyDevice(link_path=link_path) as dev, SerialLink(LinkConfig(port=str(link_path)), mb) as link:
        assert link.wait_connected(3.0)
        gen0 = mb.generation
        for s in range(10):
            dev.write_frame(_frame(s))
        assert _wait(lambda: mb.read().seq == 9)
        r = mb.read()
        assert r.valid and np.allclose(r.state, 9 * 0.25)

        # corruption on the line: a CRC error (flipped payload bit), a lost frame, noise
        bad = bytearray(encode_frame(_frame(10)))
        bad[30] ^= 0x04
        dev.write_bytes(bytes(bad))
        dev.write_bytes(b"\x13\x37" * 20 + b"\x00")
        dev.write_frame(_frame(12))  # seq 10 (corrupted) and 11 never arrive intact
        assert _wait(lambda: mb.read().seq == 12)
        c = link.counters()
        assert c["crc_errors"] + c["cobs_errors"] + c["length_errors"] >= 2
        assert c["seq_gaps"] == 1 and c["frames_missing"] == 2
        assert c["resyncs"] >= 1

        # unplug: the pre-disconnect state must stop being served at once
        dev.unplug()
        assert _wait(lambda: link.counters()["disconnects"] == 1)
        assert mb.read().state is None and mb.generation > gen0
        assert _wait(lambda: link.counters()["open_failures"] >= 1)  # open attempts fail while the path is gone

        dev.replug()
        assert _wait(lambda: link.counters()["reconnects"] == 1)
        assert link.wait_connected(3.0)
        dev.write_frame(_frame(0, gen=2))
        assert _wait(lambda: mb.read().valid)
        r = mb.read()
        assert r.encoder_generation == 2 and r.seq == 0
        lat = link.latency_stats_ms()
        assert lat["frames"] >= 12
    assert not link_path.exists()
