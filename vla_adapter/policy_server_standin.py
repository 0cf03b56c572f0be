"""A localhost stand-in for openpi's ``WebsocketPolicyServer`` so the client path can be tested
without openpi (JAX, checkpoints, GPU).

It speaks the same protocol as ``openpi.serving.websocket_policy_server``: after the websocket
handshake the server sends one msgpack(-numpy) message with its metadata; then every binary
message from the client is a msgpack observation dict, answered with a msgpack action dict that
carries ``server_timing.infer_ms``; an exception inside the policy is sent back as a text frame
(the client raises on text). The wire encoding is ``openpi_client.msgpack_numpy`` so arrays
round-trip exactly as with the real server.

It binds to loopback only (127.0.0.1, ::1 or localhost); any other host is refused.
"""

from __future__ import annotations

import threading
import time
import traceback

import numpy as np

from tacbase.errors import require_module
from vla_adapter.errors import VlaAdapterError
from vla_adapter.openpi_adapter import TACTILE_MASK_KEY, TACTILE_SEQ_KEY, TACTILE_TOKEN_KEY

base_policy = require_module("openpi_client.base_policy", "pip install 'openpi-client>=0.1'")
msgpack_numpy = require_module("openpi_client.msgpack_numpy", "pip install 'openpi-client>=0.1'")
_ws_server = require_module("websockets.sync.server", "pip install 'websockets>=12'")
ConnectionClosed = require_module("websockets.exceptions", "pip install 'websockets>=12'").ConnectionClosed

LOOPBACK_HOSTS = ("127.0.0.1", "::1", "localhost")


class PolicyServerStandIn:
    """Serve ``policy.infer`` on ws://127.0.0.1:<port> in a background thread.

    ``port=0`` picks a free port; read it from ``.port`` after ``start()``.
    """

    def __init__(self, policy: base_policy.BasePolicy, host: str = "127.0.0.1", port: int = 0,
                 metadata: dict | None = None) -> None:
        if host not in LOOPBACK_HOSTS:
            raise VlaAdapterError(f"host must be a loopback address {LOOPBACK_HOSTS}, got {host!r}")
        if not 0 <= port <= 65535:
            raise VlaAdapterError(f"port must be in 0..65535, got {port}")
        self.policy = policy
        self.host = host
        self.metadata = metadata or {}
        self._requested_port = port
        self._server = None
        self._thread: threading.Thread | None = None
        self.requests = 0

    @property
    def port(self) -> int:
        if self._server is None:
            raise RuntimeError("server not started")
        return self._server.socket.getsockname()[1]

    @property
    def uri(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def start(self) -> PolicyServerStandIn:
        self._server = _ws_server.serve(self._handle, self.host, self._requested_port, compression=None, max_size=None)
        self._thread = threading.Thread(target=self._server.serve_forever, name="policy-standin", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            if self._thread is not None:
                self._thread.join(5.0)
            self._server = None
            self._thread = None

    def __enter__(self) -> PolicyServerStandIn:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _handle(self, ws) -> None:
        packer = msgpack_numpy.Packer()
        ws.send(packer.pack(self.metadata))
        while True:
            try:
                obs = msgpack_numpy.unpackb(ws.recv())
            except ConnectionClosed:
                return
            try:
                t0 = time.monotonic()
                action = self.policy.infer(obs)
                action["server_timing"] = {"infer_ms": (time.monotonic() - t0) * 1e3}
                self.requests += 1
                ws.send(packer.pack(action))
            except ConnectionClosed:
                return
            except Exception:
                ws.send(traceback.format_exc())
                return


class TactileEchoPolicy(base_policy.BasePolicy):
    """Stand-in VLA: returns an action chunk of zeros plus what it saw of the tactile keys, so a
    test can check that every documented key crossed the wire intact."""

    def __init__(self, action_horizon: int = 10, action_dim: int = 8, compute_ms: float = 0.0) -> None:
        """compute_ms: spend about this long in numpy matmuls per call, a stand-in for the VLA's
        forward pass (numpy releases the GIL like a real model runtime does)."""
        if compute_ms < 0:
            raise VlaAdapterError(f"compute_ms must be >= 0, got {compute_ms}")
        self.action_horizon = action_horizon
        self.action_dim = action_dim
        self.compute_ms = compute_ms
        self.seen: list[dict] = []
        self._w = np.random.default_rng(0).standard_normal((256, 256)).astype(np.float32)

    def _compute(self) -> None:
        t_end = time.perf_counter() + self.compute_ms * 1e-3
        x = self._w
        while time.perf_counter() < t_end:
            x = np.tanh(x @ self._w)

    def infer(self, obs: dict) -> dict:
        self.seen.append(obs)
        if self.compute_ms:
            self._compute()
        out = {
            "actions": np.zeros((self.action_horizon, self.action_dim), np.float32),
            "received_keys": sorted(obs.keys()),
        }
        if TACTILE_TOKEN_KEY in obs:
            tok = np.asarray(obs[TACTILE_TOKEN_KEY])
            out["tactile_token_shape"] = list(tok.shape)
            out["tactile_token_sum"] = float(tok.astype(np.float64).sum())
        if TACTILE_MASK_KEY in obs:
            out["tactile_mask"] = np.asarray(obs[TACTILE_MASK_KEY])
        if TACTILE_SEQ_KEY in obs:
            out["tactile_seq"] = int(obs[TACTILE_SEQ_KEY])
        return out
