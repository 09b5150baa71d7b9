"""The live view's web server: ``companion run --view HOST:PORT``.

The server runs in its own thread with its own asyncio loop (aiohttp), so that the
companion's loop never waits on a browser.  The loop calls :meth:`ViewServer.publish`
once per step with the step's plain values: that stores them in a "latest value" slot
(one reference assignment) and, only while a browser watches, wakes the server's loop.
The server builds the snapshot (:func:`companion.view.snapshot.build_snapshot`) and
encodes it once per step in its own thread; each browser gets the newest one when it is
ready for more, so a slow browser skips snapshots and holds nothing up.

Routes: ``/`` the page (``static/index.html``), ``/state.json`` the newest snapshot,
``/events`` a Server-Sent Events stream of snapshots (at most ``MAX_STREAM_HZ``).

Security: by default only loopback addresses may be bound.  With a token (``--view-token
FILE``) any address may, and every request must carry it, as ``?token=`` or an
``Authorization: Bearer`` header (compared with :func:`hmac.compare_digest`); otherwise
401.
"""
from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from importlib import resources
from typing import Any

from aiohttp import web

from companion.view.snapshot import build_snapshot

logger = logging.getLogger(__name__)

MAX_STREAM_HZ = 30.0  # a faster loop (a --speedup SITL) is thinned for the browser
KEEPALIVE_S = 10.0  # a comment on the stream while nothing new comes (a stopped loop)
TRAIL_STEP_M = 0.3  # a trail point each time the boat moved this far ...
TRAIL_POINTS = 1000  # ... keeping this many (300 m of track): a few kB, and cheap to encode
START_TIMEOUT_S = 10.0


class ViewError(ValueError):
    """The view cannot start: a bad address, a missing token, a port in use."""


def parse_view_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[v6]:PORT`` for IPv6) into (host, port); ValueError names the problem."""
    host, sep, port_text = text.rpartition(":")
    if not sep or not host:
        raise ViewError(f"--view {text!r}: expected HOST:PORT, e.g. 127.0.0.1:8080")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    try:
        port = int(port_text)
    except ValueError:
        raise ViewError(f"--view {text!r}: port {port_text!r} is not a number") from None
    if not 0 <= port <= 65535:
        raise ViewError(f"--view {text!r}: port {port} outside 0..65535")
    return host, port


def is_loopback(host: str) -> bool:
    """Whether ``host`` names only loopback addresses (``localhost``, 127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to anything


def read_token(path: str) -> str:
    """The token in ``path`` (its first line, stripped); ViewError when missing or empty."""
    try:
        with open(path, encoding="utf-8") as fh:
            token = fh.readline().strip()
    except OSError as exc:
        raise ViewError(f"--view-token {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ViewError(f"--view-token {path}: not UTF-8 text") from None
    if not token:
        raise ViewError(f"--view-token {path}: the file is empty")
    return token


class ViewServer:
    """The live view, served from its own thread.  ``start()``, then ``publish()`` per step."""

    def __init__(self, host: str, port: int, token: str | None = None,
                 build: Callable[..., dict[str, Any]] = build_snapshot) -> None:
        """``build`` turns :meth:`publish`'s keyword arguments (and ``trail``) into the
        snapshot: :func:`~companion.view.snapshot.build_snapshot` unless told otherwise
        (``boat-sitl --view`` builds the ground truth's)."""
        if token is None and not is_loopback(host):
            raise ViewError(f"--view {host}:{port}: a non-loopback address needs --view-token FILE")
        self.host, self.port = host, port
        self._build = build
        self._token = token.encode("utf-8") if token is not None else None
        self._slot: tuple[int, dict[str, Any] | None] = (0, None)  # (version, the step's values)
        self._trail: deque[tuple[float, float]] = deque(maxlen=TRAIL_POINTS)
        self._encoded: tuple[int, bytes] = (-1, b"{}")  # cache: (version, JSON) -- server thread only
        self._watchers = 0  # streams open (written by the server thread, read by the loop)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._changed: asyncio.Event | None = None
        self._stopping = False
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._runner: web.AppRunner | None = None
        self._page = resources.files("companion.view").joinpath("static/index.html").read_bytes()
        self.snapshots_sent = 0

    # -- the loop's side ---------------------------------------------------------------
    def publish(self, **values: Any) -> None:
        """Hand over one step's values (the keyword arguments of ``build_snapshot``).

        Cheap and never blocking: a reference assignment, a trail point, and a wake-up of
        the server's loop only while a browser watches.
        """
        n, e = values.get("north_m"), values.get("east_m")
        if n is not None and e is not None:
            last = self._trail[-1] if self._trail else None
            if last is None or (n - last[0]) ** 2 + (e - last[1]) ** 2 >= TRAIL_STEP_M * TRAIL_STEP_M:
                self._trail.append((round(n, 2), round(e, 2)))
        self._slot = (self._slot[0] + 1, values)
        loop = self._loop
        if self._watchers and loop is not None:
            try:
                loop.call_soon_threadsafe(self._wake)
            except RuntimeError:  # the server's loop has closed
                pass

    # -- life cycle ----------------------------------------------------------------------
    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def start(self) -> None:
        """Bind and serve in a daemon thread; ViewError when the address cannot be bound."""
        self._thread = threading.Thread(target=self._serve, name="view-server", daemon=True)
        self._thread.start()
        if not self._ready.wait(START_TIMEOUT_S):
            raise ViewError(f"--view {self.host}:{self.port}: the server did not start")
        if self._error is not None:
            err = self._error
            self._thread.join(timeout=2.0)
            if isinstance(err, OSError):
                raise ViewError(f"--view {self.host}:{self.port}: {err.strerror or err}") from None
            raise ViewError(f"--view {self.host}:{self.port}: {err}") from None
        logger.info("live view on %s", self.url)

    def stop(self) -> None:
        """Close the streams and the listening socket, and end the thread."""
        loop, thread = self._loop, self._thread
        if loop is not None and thread is not None and thread.is_alive():
            try:
                fut = asyncio.run_coroutine_threadsafe(self._close(), loop)
                fut.result(timeout=5.0)
            except (RuntimeError, TimeoutError, OSError) as exc:  # pragma: no cover - already closing
                logger.warning("live view did not close cleanly: %s", exc)
        if thread is not None:
            thread.join(timeout=5.0)
        self._thread = None

    # -- the server's thread ---------------------------------------------------------------
    def _serve(self) -> None:
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(self._open())
        except BaseException as exc:  # noqa: BLE001 - handed to start(), which raises it
            self._error = exc
            self._ready.set()
            loop.close()
            return
        self._loop = loop
        self._ready.set()
        try:
            loop.run_forever()
        finally:
            loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()

    async def _open(self) -> None:
        self._changed = asyncio.Event()
        app = web.Application(middlewares=[self._auth])
        app.router.add_get("/", self._index)
        app.router.add_get("/state.json", self._state)
        app.router.add_get("/events", self._events)
        runner = web.AppRunner(app, access_log=None, handle_signals=False, shutdown_timeout=1.0)
        await runner.setup()
        self._runner = runner
        site = web.TCPSite(runner, self.host, self.port, reuse_address=True)
        try:
            await site.start()
        except BaseException:
            await runner.cleanup()
            raise
        if self.port == 0 and runner.addresses:  # an ephemeral port: say which one
            self.port = int(runner.addresses[0][1])

    async def _close(self) -> None:
        self._stopping = True
        self._wake()
        if self._runner is not None:
            await self._runner.cleanup()
        assert self._loop is not None
        self._loop.call_soon(self._loop.stop)

    def _wake(self) -> None:
        ev, self._changed = self._changed, asyncio.Event()
        if ev is not None:
            ev.set()

    def _snapshot_bytes(self) -> bytes:
        version, values = self._slot
        if self._encoded[0] != version:
            snap = self._build(**values, trail=tuple(self._trail)) if values is not None else {}
            self._encoded = (version, json.dumps(snap, separators=(",", ":"), allow_nan=False).encode("utf-8"))
        return self._encoded[1]

    @web.middleware
    async def _auth(self, request: web.Request, handler: Any) -> web.StreamResponse:
        if self._token is not None:
            given = request.query.get("token")
            header = request.headers.get("Authorization", "")
            if given is None and header.startswith("Bearer "):
                given = header[len("Bearer "):].strip()
            if given is None or not hmac.compare_digest(given.encode("utf-8"), self._token):
                return web.Response(status=401, text="401: a token is needed (?token= or Authorization: Bearer)\n",
                                    headers={"WWW-Authenticate": "Bearer"})
        return await handler(request)

    async def _index(self, request: web.Request) -> web.Response:  # noqa: ARG002
        return web.Response(body=self._page, content_type="text/html", charset="utf-8",
                            headers={"Cache-Control": "no-cache"})

    async def _state(self, request: web.Request) -> web.Response:  # noqa: ARG002
        return web.Response(body=self._snapshot_bytes(), content_type="application/json",
                            headers={"Cache-Control": "no-store"})

    async def _events(self, request: web.Request) -> web.StreamResponse:
        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream", "Cache-Control": "no-store",
                                           "X-Accel-Buffering": "no"})
        await resp.prepare(request)
        self._watchers += 1
        seen = -1
        period = 1.0 / MAX_STREAM_HZ
        try:
            while not self._stopping:
                changed = self._changed
                assert changed is not None
                if self._slot[0] == seen or self._slot[1] is None:
                    try:
                        await asyncio.wait_for(changed.wait(), KEEPALIVE_S)
                    except asyncio.TimeoutError:
                        await resp.write(b": keepalive\n\n")
                    continue
                seen = self._slot[0]
                started = time.monotonic()
                await resp.write(b"data: " + self._snapshot_bytes() + b"\n\n")  # waits while the browser is slow
                self.snapshots_sent += 1
                rest = period - (time.monotonic() - started)
                if rest > 0.0:
                    await asyncio.sleep(rest)
        except ConnectionResetError:  # the browser went away
            pass
        finally:
            self._watchers -= 1
        return resp
