"""One asyncio server for the monitor: the static page, ``GET /api/status`` and the ``/ws`` websocket.

Plain HTTP requests are answered from websockets' ``process_request`` hook, so the page, its status endpoint and its
push channel share one port and no web framework. Each websocket client gets ``{"type": "update", "status": ...,
"delta": ...}`` at ``push_hz`` (the samples it has not seen yet, at most one window, so a slow client catches up
instead of queueing) and may send ``{"cmd": "record"}``, answered with ``{"type": "recorded", "path": ...}`` or
``{"type": "error", "message": ...}``.
"""

from __future__ import annotations

import asyncio
import errno
import http
import json
import logging
import threading
from concurrent.futures import Future
from pathlib import Path
from urllib.parse import urlsplit

from tacbase.errors import require_module

from .errors import MonitorError
from .monitor_state import MonitorState

_WEBSOCKETS_HINT = "pip install 'websockets>=13'"   # the asyncio server API arrived in websockets 13
_ws_server = require_module("websockets.asyncio.server", _WEBSOCKETS_HINT)
Headers = require_module("websockets.datastructures", _WEBSOCKETS_HINT).Headers
ConnectionClosed = require_module("websockets.exceptions", _WEBSOCKETS_HINT).ConnectionClosed
_http11 = require_module("websockets.http11", _WEBSOCKETS_HINT)
Request, Response = _http11.Request, _http11.Response

STATIC_DIR = Path(__file__).resolve().parent / "static"
STATIC_FILES = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/monitor.js": ("monitor.js", "text/javascript; charset=utf-8"),
    "/monitor.css": ("monitor.css", "text/css; charset=utf-8"),
}
MAX_COMMAND_BYTES = 1024   # the page only ever sends {"cmd": "record"}
CLOSE_TIMEOUT_S = 1.0      # stop() waits this long for a client that does not close its end (10 s by default)
log = logging.getLogger("vla_adapter.monitor")


def _response(status: http.HTTPStatus, body: bytes, content_type: str) -> Response:
    headers = Headers([("Content-Type", content_type), ("Content-Length", str(len(body))),
                       ("Cache-Control", "no-store"), ("Connection", "close")])
    return Response(status.value, status.phrase, headers, body)


class MonitorServer:
    """Serves ``state`` on ``host:port`` (port 0: any free port; ``port`` holds the bound one after start)."""

    def __init__(self, state: MonitorState, host: str = "127.0.0.1", port: int = 8765, push_hz: float = 25.0) -> None:
        if not 20.0 <= push_hz <= 100.0:
            raise MonitorError(f"push rate {push_hz!r} Hz must be in [20, 100]")
        self.state = state
        self.host = host
        self.port = port
        self.push_period_s = 1.0 / push_hz
        self._static = {path: (STATIC_DIR / name).read_bytes() for path, (name, _) in STATIC_FILES.items()}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopped: asyncio.Event | None = None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    # -- lifecycle -------------------------------------------------------------------------------
    def start(self) -> MonitorServer:
        """Bind and serve from a background thread; raises MonitorError when the port cannot be bound."""
        ready: Future = Future()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main(ready)), name="monitor-http",
                                        daemon=True)
        self._thread.start()
        ready.result(timeout=30)
        return self

    def stop(self) -> None:
        """Close the server and every connection; a second call does nothing."""
        if self._thread is None:
            return
        if self._loop is not None and self._stopped is not None:
            self._loop.call_soon_threadsafe(self._stopped.set)
        self._thread.join(10)
        if self._thread.is_alive():
            raise MonitorError("the monitor's HTTP server did not stop within 10 s")
        self._thread = self._loop = None

    async def _main(self, ready: Future) -> None:
        self._loop = asyncio.get_running_loop()
        self._stopped = asyncio.Event()
        try:
            server = await _ws_server.serve(self._client, self.host, self.port, process_request=self._http,
                                 logger=log, max_size=MAX_COMMAND_BYTES, close_timeout=CLOSE_TIMEOUT_S)
        except OSError as err:
            if err.errno == errno.EADDRINUSE:
                ready.set_exception(MonitorError(
                    f"--http-port {self.port}: address {self.host}:{self.port} is in use (another monitor?); "
                    "choose another port with --http-port"))
            else:
                ready.set_exception(MonitorError(f"--host {self.host} --http-port {self.port}: cannot listen: "
                                                 f"{err.strerror or err}"))
            return
        self.port = server.sockets[0].getsockname()[1]
        ready.set_result(self.port)
        async with server:
            await self._stopped.wait()

    # -- HTTP ------------------------------------------------------------------------------------
    def _http(self, connection, request: Request) -> Response | None:
        path = request.path.split("?", 1)[0]
        if path == "/ws" and request.headers.get("Upgrade", "").lower() == "websocket":
            # Only the monitor's own page may open the push channel (it can also make the server write a
            # recording): a page from another site that the browser runs must not.
            origin = request.headers.get("Origin")
            if origin is not None and urlsplit(origin).netloc != request.headers.get("Host"):
                return _response(http.HTTPStatus.FORBIDDEN, f"origin {origin} is not this monitor\n".encode(),
                                 "text/plain; charset=utf-8")
            return None   # go on with the websocket handshake
        if path == "/api/status":
            body = json.dumps(self.state.status(), allow_nan=False).encode()
            return _response(http.HTTPStatus.OK, body, "application/json")
        if path in self._static:
            return _response(http.HTTPStatus.OK, self._static[path], STATIC_FILES[path][1])
        return _response(http.HTTPStatus.NOT_FOUND, f"no such page: {path}\n".encode(), "text/plain; charset=utf-8")

    # -- websocket -------------------------------------------------------------------------------
    async def _client(self, connection) -> None:
        pusher = asyncio.create_task(self._push(connection))
        try:
            async for message in connection:
                await connection.send(json.dumps(await self._command(message)))
        except ConnectionClosed:
            pass
        finally:
            pusher.cancel()

    async def _push(self, connection) -> None:
        since = 0
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        try:
            while True:
                delta = self.state.delta(since)
                since = delta["next"]
                msg = {"type": "update", "status": self.state.status(), "delta": delta}
                await connection.send(json.dumps(msg, allow_nan=False))
                # on a fixed schedule, so the time spent above does not lower the rate; never a burst to catch up
                next_t = max(next_t + self.push_period_s, loop.time())
                await asyncio.sleep(next_t - loop.time())
        except ConnectionClosed:
            pass

    async def _command(self, message: str | bytes) -> dict:
        try:
            cmd = json.loads(message).get("cmd")
        except (ValueError, AttributeError):
            return {"type": "error", "message": "commands are JSON objects like {\"cmd\": \"record\"}"}
        if cmd != "record":
            return {"type": "error", "message": f"unknown command {cmd!r} (the page knows only 'record')"}
        try:
            saved = await asyncio.get_running_loop().run_in_executor(None, self.state.save)
        except (MonitorError, OSError) as err:
            return {"type": "error", "message": f"record: {err}"}
        return {"type": "recorded", **saved}
