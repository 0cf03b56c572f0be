"""A stand-in for openpi's ``WebsocketPolicyServer`` so the client path can be tested without openpi
(JAX, checkpoints, GPU).

It speaks the protocol of ``openpi.serving.websocket_policy_server``: after the websocket handshake the server
sends one msgpack(-numpy) message with its metadata; then every binary message from the client is a msgpack
observation dict, answered with a msgpack action dict that carries ``server_timing`` (``infer_ms``, the time in
``policy.infer`` [ms], and from the second request on ``prev_total_ms``, the previous request's whole cycle from
waiting for it to sending its answer [ms]). An exception inside the policy is sent back as a text frame with the
traceback (the client raises on text), then the connection is closed with code 1011 (internal error).
``GET /healthz`` answers 200 ``OK``. The wire encoding is ``openpi_client.msgpack_numpy``, so arrays round-trip
exactly as with the real server.

It binds to loopback (127.0.0.1, ::1, localhost) unless ``allow_remote`` is set (``--host`` on the command line):
the stand-in has no authentication.
"""

from __future__ import annotations

import http
import logging
import threading
import time
import traceback

import numpy as np

from tacbase.errors import require_module
from vla_adapter.errors import VlaAdapterError
from vla_adapter.openpi_adapter import (
    TACTILE_MASK_KEY,
    TACTILE_METADATA_KEY,
    TACTILE_SEQ_KEY,
    TACTILE_TOKEN_KEY,
    tactile_metadata,
)

base_policy = require_module("openpi_client.base_policy", "pip install 'openpi-client>=0.1'")
msgpack_numpy = require_module("openpi_client.msgpack_numpy", "pip install 'openpi-client>=0.1'")
_ws_server = require_module("websockets.sync.server", "pip install 'websockets>=12'")
ConnectionClosed = require_module("websockets.exceptions", "pip install 'websockets>=12'").ConnectionClosed

LOOPBACK_HOSTS = ("127.0.0.1", "::1", "localhost")
INTERNAL_ERROR = 1011  # RFC 6455 close code: the server hit an unexpected condition
HEALTH_PATH = "/healthz"
log = logging.getLogger(__name__)


def _health_check(connection, request):
    """Answer ``GET /healthz`` with 200 before any websocket handshake; other paths go on to the handshake."""
    if request.path == HEALTH_PATH:
        return connection.respond(http.HTTPStatus.OK, "OK\n")
    return None


class PolicyServerStandIn:
    """Serve ``policy.infer`` on ws://host:port in a background thread.

    ``port=0`` picks a free port; read it from ``.port`` after ``start()``. ``metadata``: sent after the handshake
    (default: the policy's ``server_metadata()`` if it has one, else ``{}``). ``request_headers`` keeps the
    HTTP headers of each connection (e.g. ``Authorization``) for tests; ``policy_errors`` counts 1011 closes.
    """

    def __init__(self, policy, host: str = "127.0.0.1", port: int = 0, metadata: dict | None = None,
                 allow_remote: bool = False) -> None:
        if host not in LOOPBACK_HOSTS and not allow_remote:
            raise VlaAdapterError(f"host must be a loopback address {LOOPBACK_HOSTS}, got {host!r} "
                                  "(binding beyond loopback needs allow_remote / --host)")
        if not 0 <= port <= 65535:
            raise VlaAdapterError(f"port must be in 0..65535, got {port}")
        self.policy = policy
        self.host = host
        if metadata is None:
            metadata = policy.server_metadata() if hasattr(policy, "server_metadata") else {}
        self.metadata = metadata
        self._requested_port = port
        self._server = None
        self._thread: threading.Thread | None = None
        self.requests = 0
        self.policy_errors = 0
        self.request_headers: list[dict] = []

    @property
    def port(self) -> int:
        if self._server is None:
            raise RuntimeError("server not started")
        return self._server.socket.getsockname()[1]

    @property
    def uri(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def start(self) -> PolicyServerStandIn:
        try:
            self._server = _ws_server.serve(self._handle, self.host, self._requested_port, compression=None,
                                            max_size=None, process_request=_health_check)
        except OSError as exc:
            raise VlaAdapterError(f"cannot listen on {self.host}:{self._requested_port}: "
                                  f"{exc.strerror or exc}") from None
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
        self.request_headers.append(dict(ws.request.headers.raw_items()) if ws.request is not None else {})
        packer = msgpack_numpy.Packer()
        ws.send(packer.pack(self.metadata))
        prev_total_ms = None
        while True:
            t_cycle = time.monotonic()  # the cycle includes waiting for the request, as openpi's server counts it
            try:
                message = ws.recv()
            except ConnectionClosed:
                return
            try:
                payload = self._answer(message, prev_total_ms, packer)
            except Exception:  # the policy's failure is the client's to see: traceback frame, then 1011
                self.policy_errors += 1
                log.exception("policy stand-in: infer failed")
                try:
                    ws.send(traceback.format_exc())
                    ws.close(INTERNAL_ERROR, "Internal server error. Traceback included in previous frame.")
                except ConnectionClosed:
                    pass
                return
            try:
                ws.send(payload)
            except ConnectionClosed:
                return
            self.requests += 1
            prev_total_ms = (time.monotonic() - t_cycle) * 1e3

    def _answer(self, message, prev_total_ms: float | None, packer) -> bytes:
        obs = msgpack_numpy.unpackb(message)
        t0 = time.monotonic()
        action = self.policy.infer(obs)
        timing = {"infer_ms": (time.monotonic() - t0) * 1e3}
        if prev_total_ms is not None:
            timing["prev_total_ms"] = prev_total_ms
        action["server_timing"] = timing
        return packer.pack(action)


class TactileEchoPolicy(base_policy.BasePolicy):
    """Stand-in VLA: returns an action chunk of zeros plus what it saw of the tactile keys, so a test can check
    that every documented key crossed the wire intact.

    Every array in the answer has the chunk length ``action_horizon`` as its first dimension (``actions``
    (H, action_dim) float32, ``tactile_mask`` (H, n_tokens) bool), so openpi-client's ``ActionChunkBroker`` can
    slice it step by step; the other entries are plain numbers and lists, which the broker passes through.
    """

    def __init__(self, action_horizon: int = 10, action_dim: int = 8, compute_ms: float = 0.0,
                 state_dim: int | None = None, token_width: int | None = None, n_tokens: int = 1) -> None:
        """compute_ms: spend about this long in numpy matmuls per call, a stand-in for the VLA's forward pass
        (numpy releases the GIL like a real model runtime does) [ms]. state_dim / token_width / n_tokens: the
        tactile input it declares in its server metadata (None: it declares no tactile support, like a stock
        openpi server)."""
        if not 1 <= action_horizon <= 1000 or not 1 <= action_dim <= 1000:
            raise VlaAdapterError(f"action_horizon and action_dim must be in 1..1000, got {action_horizon}, "
                                  f"{action_dim}")
        if not 0 <= compute_ms <= 10_000:
            raise VlaAdapterError(f"compute_ms must be in [0, 10000] ms, got {compute_ms}")
        if (state_dim is None) != (token_width is None):
            raise VlaAdapterError("state_dim and token_width declare the tactile input together: give both or none")
        self.action_horizon = action_horizon
        self.action_dim = action_dim
        self.compute_ms = compute_ms
        self.state_dim = state_dim
        self.token_width = token_width
        self.n_tokens = n_tokens
        self.seen: list[dict] = []
        self._w = np.random.default_rng(0).standard_normal((256, 256)).astype(np.float32)

    def server_metadata(self) -> dict:
        """What a server running this policy sends after the handshake."""
        meta = {"policy": "tactile_echo", "action_horizon": self.action_horizon, "action_dim": self.action_dim}
        if self.token_width is not None:
            meta[TACTILE_METADATA_KEY] = tactile_metadata(self.state_dim, self.token_width, self.n_tokens)
        return meta

    def _compute(self) -> None:
        t_end = time.perf_counter() + self.compute_ms * 1e-3
        x = self._w
        while time.perf_counter() < t_end:
            x = np.tanh(x @ self._w)

    def infer(self, obs: dict) -> dict:
        """The zero action chunk (H, action_dim) and the echo of the tactile keys (see the class docstring)."""
        self.seen.append(obs)
        if self.compute_ms:
            self._compute()
        H = self.action_horizon
        out = {
            "actions": np.zeros((H, self.action_dim), np.float32),
            "received_keys": sorted(obs.keys()),
        }
        if TACTILE_TOKEN_KEY in obs:
            tok = np.asarray(obs[TACTILE_TOKEN_KEY])
            out["tactile_token_shape"] = list(tok.shape)
            out["tactile_token_sum"] = float(tok.astype(np.float64).sum())
        if TACTILE_MASK_KEY in obs:
            mask = np.asarray(obs[TACTILE_MASK_KEY], bool).reshape(-1)
            out["tactile_mask"] = np.repeat(mask[None], H, axis=0)
        if TACTILE_SEQ_KEY in obs:
            out["tactile_seq"] = int(obs[TACTILE_SEQ_KEY])
        return out
