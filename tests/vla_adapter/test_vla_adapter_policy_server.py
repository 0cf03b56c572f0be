"""The policy-server stand-in against openpi-client's own WebsocketClientPolicy and ActionChunkBroker."""

import urllib.request

import numpy as np
import pytest
from openpi_client.action_chunk_broker import ActionChunkBroker
from openpi_client.websocket_client_policy import WebsocketClientPolicy
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from vla_adapter.openpi_adapter import TACTILE_MASK_KEY, TACTILE_METADATA_KEY
from vla_adapter.policy_server_standin import PolicyServerStandIn, TactileEchoPolicy


class _Failing(TactileEchoPolicy):
    def infer(self, obs):
        raise ZeroDivisionError("the model fell over")


def test_stock_client_sees_metadata_and_server_timing():
    policy = TactileEchoPolicy(action_horizon=4, action_dim=3, state_dim=16, token_width=32)
    with PolicyServerStandIn(policy) as server:
        client = WebsocketClientPolicy(host="127.0.0.1", port=server.port)
        try:
            meta = client.get_server_metadata()
            assert meta[TACTILE_METADATA_KEY]["token_width"] == 32 and meta[TACTILE_METADATA_KEY]["state_dim"] == 16
            first = client.infer({"prompt": "x"})
            second = client.infer({"prompt": "y"})
        finally:
            client._ws.close()
    assert first["actions"].shape == (4, 3)
    assert set(first["server_timing"]) == {"infer_ms"}           # nothing before the first request
    assert set(second["server_timing"]) == {"infer_ms", "prev_total_ms"}
    assert second["server_timing"]["prev_total_ms"] >= first["server_timing"]["infer_ms"]


def test_action_chunk_broker_slices_every_step():
    policy = TactileEchoPolicy(action_horizon=5, action_dim=2)
    with PolicyServerStandIn(policy) as server:
        client = WebsocketClientPolicy(host="127.0.0.1", port=server.port)
        try:
            broker = ActionChunkBroker(client, action_horizon=5)
            steps = [broker.infer({TACTILE_MASK_KEY: np.array([True]), "prompt": "p"}) for _ in range(12)]
        finally:
            client._ws.close()
    assert all(s["actions"].shape == (2,) and s["tactile_mask"].tolist() == [True] for s in steps)
    assert server.requests == 3 and len(policy.seen) == 3  # 12 steps of a 5-step chunk: 3 server calls


def test_healthz_answers_200():
    with PolicyServerStandIn(TactileEchoPolicy()) as server, \
            urllib.request.urlopen(f"http://127.0.0.1:{server.port}/healthz", timeout=10) as r:
        assert r.status == 200 and r.read() == b"OK\n"


def test_policy_error_sends_traceback_then_closes_1011():
    with PolicyServerStandIn(_Failing()) as server:
        client = WebsocketClientPolicy(host="127.0.0.1", port=server.port)
        with pytest.raises(RuntimeError, match="ZeroDivisionError: the model fell over"):
            client.infer({"prompt": "x"})
        with pytest.raises(ConnectionClosed) as closed:
            client._ws.recv(timeout=10)
        assert closed.value.rcvd.code == 1011
        with connect(server.uri) as ws:  # the server itself keeps serving other connections
            ws.recv(timeout=10)
    assert server.policy_errors == 1


def test_remote_bind_needs_allow_remote():
    with pytest.raises(ValueError, match="loopback"):
        PolicyServerStandIn(TactileEchoPolicy(), host="0.0.0.0")
    server = PolicyServerStandIn(TactileEchoPolicy(), host="0.0.0.0", allow_remote=True)
    assert server.host == "0.0.0.0"


def test_python_m_policy_server_smoke():
    """The command a user runs: it prints its URI, answers /healthz and a stock client, and stops on Ctrl-C."""
    import signal
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "vla_adapter", "policy-server", "--port", "0", "--token-width",
                             "64"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()  # the server is listening once it has said where
        assert line.startswith("serving ws://127.0.0.1:"), (line, proc.stderr.read() if proc.poll() else "")
        port = int(line.split()[1].rsplit(":", 1)[1])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=10) as r:
            assert r.status == 200
        client = WebsocketClientPolicy(host="127.0.0.1", port=port)
        assert client.get_server_metadata()[TACTILE_METADATA_KEY]["token_width"] == 64
        assert client.infer({"prompt": "x"})["actions"].shape == (10, 8)
        client._ws.close()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and err.startswith("interrupted")
    assert "served 1 requests, 0 policy errors" in out
