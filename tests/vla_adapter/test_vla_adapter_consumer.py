"""Slow consumer vs the 100 Hz link over a real pty, and a short run of the closed-loop demo."""

import json
import time

import numpy as np

from tacwire.pty_device import PtyDevice
from vla_adapter.closed_loop_demo import DemoConfig, run_demo
from vla_adapter.device_standin import DeviceLoop, RampSource
from vla_adapter.mailbox import MailboxConfig, StateMailbox
from vla_adapter.openpi_adapter import TactileOpenpiClient
from vla_adapter.policy_server_standin import PolicyServerStandIn, TactileEchoPolicy
from vla_adapter.projector import ProjectorConfig, TactileProjector
from vla_adapter.serial_link import LinkConfig, SerialLink
from vla_adapter.slow_consumer import fast_path_report, run_consumer


def _wait_valid(mailbox, timeout_s=5.0):
    """Wait until the link has published a state (an event, not a guessed delay)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if mailbox.read().valid:
            return True
        time.sleep(0.005)
    return False


def test_link_keeps_running_while_consumer_is_busy(tmp_path):
    port = tmp_path / "ttyACM0"
    mb = StateMailbox(MailboxConfig(staleness_limit_s=0.1))
    proj = TactileProjector(ProjectorConfig(state_dim=16, embed_width=256, hidden_dim=32))
    device = PtyDevice(link_path=port)
    loop = DeviceLoop(device, RampSource(16))
    link = SerialLink(LinkConfig(port=str(port)), mb)
    reads = []
    with PolicyServerStandIn(TactileEchoPolicy(compute_ms=120)) as server:
        try:
            link.start()
            assert link.wait_connected(3.0)
            loop.start()
            client = TactileOpenpiClient("127.0.0.1", server.port, mb, proj, 16)

            def step():
                act, tac = client.infer({"prompt": "x"})
                reads.append(tac.read)
                return dict(valid=tac.read.valid, reason=tac.read.reason, seq=tac.read.seq or -1,
                            state_age_ms=0.0, project_ms=0.0, infer_ms=0.0, sample_to_token_ms=0.0,
                            sample_to_mailbox_ms=0.0)

            assert _wait_valid(mb)
            ticks = run_consumer(step, period_s=0.25, n_ticks=4)
            client.close()
        finally:
            loop.stop()
            link.stop()
            device.close()
    rep = fast_path_report(list(link.timing), ticks)
    # Each busy window is >= 120 ms of policy work. A link blocked by the consumer would receive
    # nothing inside the windows (and catch up after them); an unblocked one keeps its own rate.
    # Compared with the link's rate over the whole run, so machine load does not decide the test.
    assert rep["consumer_busy_ms_total"] >= 4 * 120
    expected_at_link_rate = rep["rx_rate_hz"] * rep["consumer_busy_ms_total"] * 1e-3
    assert rep["frames_received_while_consumer_busy"] >= 0.5 * expected_at_link_rate, rep
    for r in reads:
        assert r.valid and np.all(r.state == r.seq % 1000)


def test_closed_loop_demo_runs_and_reports(tmp_path):
    summary = run_demo(DemoConfig(n_policy_steps=4, consumer_period_s=0.4, replug_off_s=0.15, replug_before_step=2,
                                  policy_compute_ms=20, embed_width=512, settle_s=0.1), tmp_path, verbose=False)
    data = json.loads((tmp_path / "closed_loop.json").read_text())
    assert data["token_shape"] == [1, 512]
    ticks = data["consumer_ticks"]
    assert [t["valid"] for t in ticks] == [True, True, False, True]  # the replug tick sees no state
    assert ticks[2]["reason"] in ("empty", "reset")
    assert data["link_counters"]["reconnects"] == 1
    assert summary["sample_to_token_ms"]["valid_ticks"] == 3
    assert all(t["sample_to_token_ms"] > 0 for t in ticks if t["valid"])


def test_wire_replay_source_keeps_firmware_payload_bit_exact():
    import pytest

    from tacwire import StateFrame, encode_frame
    from vla_adapter.device_standin import WireReplaySource

    frames = [StateFrame(s, 10_000 * s, 3, np.arange(16, dtype=np.int16) * s, frac_bits=13) for s in range(5)]
    src = WireReplaySource(b"".join(encode_frame(f) for f in frames))
    assert src.feature_dim == 16
    out = src.next_frame(7, 123)
    assert out.seq == 7 and out.device_time_us == 123 and out.frac_bits == 13 and out.encoder_generation == 3
    assert out.payload.tobytes() == frames[2].payload.tobytes()
    with pytest.raises(ValueError, match="no valid tacwire frame"):
        WireReplaySource(b"\x01\x02\x00")
