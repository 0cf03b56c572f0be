"""``vla_adapter serve`` over a pty with the stand-in device and policy server, the exclusive port, and the
device-to-host clock offset estimate."""

import numpy as np
import pytest
import serial
import torch

from tacwire.pty_device import PtyDevice
from vla_adapter.cli import main
from vla_adapter.clock_offset import ClockOffsetEstimator
from vla_adapter.device_standin import DeviceLoop, RampSource
from vla_adapter.host_serve import save_projector
from vla_adapter.policy_server_standin import PolicyServerStandIn, TactileEchoPolicy
from vla_adapter.projector import ProjectorConfig, TactileProjector


@pytest.fixture()
def device(tmp_path):
    port = tmp_path / "ttyACM0"
    dev = PtyDevice(link_path=port)
    loop = DeviceLoop(dev, RampSource(16)).start()
    yield str(port)
    loop.stop()
    dev.close()


def test_serve_runs_the_token_path_and_prints_link_health(device, tmp_path, capsys):
    torch.manual_seed(0)
    proj_file = tmp_path / "projector.pt"
    save_projector(TactileProjector(ProjectorConfig(state_dim=16, embed_width=64, hidden_dim=32)), proj_file)
    policy = TactileEchoPolicy(state_dim=16, token_width=64)
    with PolicyServerStandIn(policy) as server:
        assert main(["serve", "--port", device, "--policy-host", "127.0.0.1", "--policy-port", str(server.port),
                     "--policy-hz", "20", "--steps", "3", "--projector", str(proj_file)]) == 0
    out = capsys.readouterr().out
    assert f"projector {proj_file} (16 -> 1 x 64)" in out
    steps = [line for line in out.splitlines() if line.startswith("step ")]
    assert len(steps) == 3 and all("state ok" in s and "clock offset" in s for s in steps)
    assert out.splitlines()[-1].startswith("3 policy steps; link: 1 connects, 0 CRC errors")
    assert len(policy.seen) == 3 and policy.seen[0]["observation/tactile_token"].shape == (1, 64)


def test_a_device_that_vanishes_is_counted_and_said(tmp_path, capsys):
    port = tmp_path / "ttyACM0"
    dev = PtyDevice(link_path=port)
    loop = DeviceLoop(dev, RampSource(16)).start()

    class UnplugOnSecondCall(TactileEchoPolicy):
        def infer(self, obs):
            if len(self.seen) == 1:  # the device goes away while the policy works on step 1
                loop.stop()
                dev.close()
            return super().infer(obs)

    try:
        with PolicyServerStandIn(UnplugOnSecondCall(state_dim=16, token_width=64)) as server:
            assert main(["serve", "--port", str(port), "--policy-host", "127.0.0.1", "--policy-port",
                         str(server.port), "--policy-hz", "5", "--steps", "4", "--embed-width", "64"]) == 0
    finally:
        loop.stop()
        dev.close()
    last = capsys.readouterr().out.splitlines()[-1]
    assert "1 disconnects" in last and "WARNING: 2 step(s) sent without a valid tactile state" in last, last


def test_serve_refuses_a_server_with_another_token_width(device, capsys):
    with PolicyServerStandIn(TactileEchoPolicy(state_dim=16, token_width=2048)) as server:
        assert main(["serve", "--port", device, "--policy-host", "127.0.0.1", "--policy-port", str(server.port),
                     "--steps", "1", "--embed-width", "64", "--quiet"]) == 3
    assert "token_width is 2048, this client sends 64" in capsys.readouterr().err


def test_a_port_held_by_another_program_is_a_named_error(device, capsys):
    with serial.Serial(device, exclusive=True):
        assert main(["serve", "--port", device, "--policy-host", "127.0.0.1", "--policy-port", "9",
                     "--connect-timeout", "0.5", "--quiet"]) == 3
    err = capsys.readouterr().err
    assert err.startswith(f"error: serial port {device}: not connected after 0.5 s") and "lock" in err


def test_clock_offset_and_drift_from_one_way_timestamps():
    rng = np.random.default_rng(0)
    est = ClockOffsetEstimator(window_s=1.0)
    offset_s, drift = 1234.5, 40e-6        # the device clock runs 40 ppm slow against the host's
    for k in range(6000):                  # 60 s at 100 Hz
        host_sample = 10.0 + k * 0.01
        device_us = int((host_sample - 10.0) * (1 - drift) * 1e6)
        delay = 0.001 + rng.exponential(0.002)  # at least 1 ms on the wire
        est.add(device_us, host_sample + delay + offset_s)
    e = est.estimate()
    assert e.drift_ppm == pytest.approx(40.0, abs=2.0)
    # offset of "now" = offset + 10 s start + the minimum delay + the accumulated drift
    expected = offset_s + 10.0 + 0.001 + 59.99 * drift
    assert e.offset_s == pytest.approx(expected, abs=3e-4)
    est.add(0, 99.0)                       # the device rebooted: its clock restarted
    assert est.estimate().frames == 1 and est.estimate().drift_ppm is None


def test_a_backlog_burst_at_connect_does_not_tilt_the_clock_estimate():
    """Frames queued while nobody read the port arrive in one burst: late, so above the envelope, not a drift."""
    est = ClockOffsetEstimator(window_s=1.0)
    for k in range(2000):                  # 20 s of frames delivered within 2 ms at host time 100 s
        est.add(int((80.0 + k * 0.01) * 1e6), 100.0 + k * 1e-6)
    for k in range(1000):                  # then live frames, 1 ms on the wire, same clock
        est.add(int((100.01 + k * 0.01) * 1e6), 100.011 + k * 0.01)
    e = est.estimate()
    assert e.drift_ppm == pytest.approx(0.0, abs=1.0)
    assert e.offset_s == pytest.approx(0.001, abs=1e-5)


def test_a_broken_projector_file_is_named(device, tmp_path, capsys):
    bad = tmp_path / "projector.pt"
    bad.write_bytes(b"not a torch file")
    with PolicyServerStandIn(TactileEchoPolicy(state_dim=16, token_width=64)) as server:
        assert main(["serve", "--port", device, "--policy-host", "127.0.0.1", "--policy-port", str(server.port),
                     "--steps", "1", "--projector", str(bad), "--quiet"]) == 3
    err = capsys.readouterr().err
    assert err.startswith(f"error: --projector {bad}: not a readable torch state dict") and err.count("\n") == 1


def test_policy_server_on_a_busy_port_is_named(capsys):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["policy-server", "--port", str(port)]) == 3
    assert f"cannot listen on 127.0.0.1:{port}" in capsys.readouterr().err
