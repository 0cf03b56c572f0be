"""The tactile openpi client as an openpi policy: ``infer(obs) -> dict`` and ``reset()``, like openpi-client's
``WebsocketClientPolicy``, so it sits under ``ActionChunkBroker`` or a ``PolicyAgent`` unchanged.

Each ``infer`` reads the mailbox once, projects h_t to the soft-prompt token and merges the tactile keys
(``openpi_adapter.TACTILE_KEYS``) into a copy of the observation before sending it. What differs from the stock
client, and why:

- connecting is retried a bounded number of times, then a named error (the stock client waits forever);
- the server's metadata must declare the tactile token (``openpi_adapter.tactile_metadata``) with this
  projector's width, token count and state length: a stock pi0.5 server accepts the request and silently drops
  the tactile keys, which only the metadata can reveal. By flag this is a warning instead, counted in
  ``metadata_warnings``;
- a server-side failure (traceback text frame, close 1011) is a :class:`PolicyServerError` carrying the
  server's traceback, not a bare RuntimeError;
- ``api_key`` goes in the ``Authorization: Api-Key ...`` header, as the stock client sends it.
"""

from __future__ import annotations

import threading
import warnings

from tacbase.errors import require_module
from vla_adapter.errors import VlaAdapterError
from vla_adapter.mailbox import StateMailbox
from vla_adapter.openpi_adapter import TACTILE_METADATA_KEY, TactileObservation, tactile_entries
from vla_adapter.projector import TactileProjector

_HINT_OPENPI = "pip install 'openpi-client>=0.1'"
base_policy = require_module("openpi_client.base_policy", _HINT_OPENPI)
msgpack_numpy = require_module("openpi_client.msgpack_numpy", _HINT_OPENPI)
_ws_client = require_module("websockets.sync.client", "pip install 'websockets>=12'")
_ws_exceptions = require_module("websockets.exceptions", "pip install 'websockets>=12'")

MAX_CONNECT_ATTEMPTS = 1000


class PolicyServerError(VlaAdapterError):
    """No policy server, a server without (or with another) tactile input, or a failure inside the server.
    ``server_traceback`` holds the server's traceback text when it sent one."""

    def __init__(self, message: str, server_traceback: str | None = None) -> None:
        super().__init__(message)
        self.server_traceback = server_traceback


class TactileMetadataWarning(UserWarning):
    """The server does not declare the tactile input this client sends (the request still goes through)."""


def metadata_problems(metadata: dict, state_dim: int, token_width: int | None, n_tokens: int) -> list[str]:
    """What is wrong with a server's metadata for a client sending h_t (state_dim,) and a token
    (n_tokens, token_width) (token_width None: no token is sent, only the state); empty when nothing is."""
    tac = metadata.get(TACTILE_METADATA_KEY) if isinstance(metadata, dict) else None
    if not isinstance(tac, dict):
        return [f"the server metadata has no {TACTILE_METADATA_KEY!r} entry: it does not declare tactile input "
                "(a stock openpi server accepts the tactile keys and ignores them)"]
    expected = {"state_dim": state_dim, "n_tokens": n_tokens}
    if token_width is not None:
        expected["token_width"] = token_width
    return [f"server metadata {TACTILE_METADATA_KEY}.{k} is {tac.get(k)!r}, this client sends {v}"
            for k, v in expected.items() if tac.get(k) != v]


class TactilePolicyClient(base_policy.BasePolicy):
    """An openpi ``BasePolicy`` that adds the latest tactile state and token to every observation.

    host/port: the policy server (``host`` may be a full ``ws://`` URI). mailbox: the host link's latest-state
    mailbox. projector: h_t (state_dim,) -> token (n_tokens, W); None sends the state and mask only.
    connect_attempts x retry_interval_s [s]: how long to wait for a server before :class:`PolicyServerError`.
    require_tactile: refuse a server whose metadata does not declare this tactile input (False: warn).
    ``last_tactile`` is the :class:`TactileObservation` of the latest ``infer`` (read, token time, projection).
    """

    def __init__(self, host: str, port: int | None, mailbox: StateMailbox, projector: TactileProjector | None,
                 state_dim: int, *, api_key: str | None = None, connect_attempts: int = 5,
                 retry_interval_s: float = 1.0, open_timeout_s: float = 10.0, require_tactile: bool = True) -> None:
        if not 1 <= connect_attempts <= MAX_CONNECT_ATTEMPTS:
            raise VlaAdapterError(f"connect_attempts must be in 1..{MAX_CONNECT_ATTEMPTS}, got {connect_attempts}")
        if not 0 <= retry_interval_s <= 60 or not 0 < open_timeout_s <= 300:
            raise VlaAdapterError(f"retry_interval_s must be in [0, 60] s and open_timeout_s in (0, 300] s, got "
                                  f"{retry_interval_s}, {open_timeout_s}")
        self.uri = host if host.startswith("ws") else f"ws://{host}" + (f":{port}" if port is not None else "")
        self.mailbox = mailbox
        self.projector = projector
        self.state_dim = state_dim
        self.last_tactile: TactileObservation | None = None
        self.metadata_warnings: list[str] = []
        self._packer = msgpack_numpy.Packer()
        self._ws, self._metadata = self._connect(api_key, connect_attempts, retry_interval_s, open_timeout_s)
        cfg = projector.config if projector is not None else None
        problems = metadata_problems(self._metadata, state_dim, cfg.embed_width if cfg else None,
                                     cfg.n_tokens if cfg else 1)
        if problems:
            text = f"policy server {self.uri}: " + "; ".join(problems)
            if require_tactile:
                self.close()
                raise PolicyServerError(text + " (require_tactile=False turns this into a warning)")
            self.metadata_warnings.append(text)
            warnings.warn(text, TactileMetadataWarning, stacklevel=2)

    def _connect(self, api_key, attempts: int, interval_s: float, open_timeout_s: float):
        headers = {"Authorization": f"Api-Key {api_key}"} if api_key else None
        wait = threading.Event()  # never set: its wait() is an interruptible sleep between attempts
        last = None
        for i in range(attempts):
            try:
                ws = _ws_client.connect(self.uri, compression=None, max_size=None, additional_headers=headers,
                                        open_timeout=open_timeout_s)
            except _ws_exceptions.InvalidURI as exc:
                raise PolicyServerError(f"policy server address {self.uri!r}: {exc}") from None
            except (OSError, TimeoutError, _ws_exceptions.InvalidHandshake) as exc:
                last = exc
                if i + 1 < attempts:
                    wait.wait(interval_s)
                continue
            # The connection outlives this call (closed in close()); entering its context is how websockets is
            # told so, instead of a with-block around one request.
            ws.__enter__()
            try:
                metadata = msgpack_numpy.unpackb(ws.recv(timeout=open_timeout_s))
            except (TimeoutError, _ws_exceptions.ConnectionClosed, ValueError) as exc:
                ws.close()
                raise PolicyServerError(f"policy server {self.uri}: no metadata message after the handshake "
                                        f"({type(exc).__name__}: {exc}); is it an openpi policy server?") from None
            return ws, metadata
        raise PolicyServerError(f"no policy server at {self.uri}: {attempts} connection attempt(s) "
                                f"{interval_s:g} s apart failed (last: {type(last).__name__}: {last})")

    def get_server_metadata(self) -> dict:
        """The metadata the server sent after the handshake (the stock client's name for it)."""
        return self._metadata

    def infer(self, obs: dict) -> dict:
        """obs: the robot observation dict (images, state, prompt); returns the server's action dict."""
        tac = tactile_entries(self.mailbox.read(), self.projector, self.state_dim)
        clash = set(obs) & set(tac.entries)
        if clash:
            raise VlaAdapterError(f"observation already has tactile keys {sorted(clash)}: the client adds them")
        self.last_tactile = tac
        try:
            self._ws.send(self._packer.pack({**obs, **tac.entries}))
            response = self._ws.recv()
        except _ws_exceptions.ConnectionClosed as exc:
            raise PolicyServerError(f"policy server {self.uri} closed the connection ({_close_text(exc)})") from None
        if isinstance(response, str):
            last_line = response.strip().splitlines()[-1] if response.strip() else "(empty)"
            raise PolicyServerError(f"policy server {self.uri} failed in infer: {last_line}",
                                    server_traceback=response)
        return msgpack_numpy.unpackb(response)

    def reset(self) -> None:
        """Start a new episode: the server keeps no per-episode state in openpi's protocol; forget the last read."""
        self.last_tactile = None

    def close(self) -> None:
        self._ws.close()

    def __enter__(self) -> TactilePolicyClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _close_text(exc) -> str:
    rcvd = getattr(exc, "rcvd", None)
    if rcvd is None:
        return "no close frame"
    return f"close code {rcvd.code}" + (f": {rcvd.reason}" if rcvd.reason else "")
