"""A token gate in front of the viser server, for a page exposed beyond loopback.

viser 1.1 has no authentication hook: its HTTP handler and websocket endpoint are one closure.
So, as Jupyter does, the page reached over the network needs a secret token: this gate listens
on the public address, checks the token (``?token=`` in the URL, then an HttpOnly cookie it
sets) before it serves a page file or accepts the websocket, and forwards both to the viser
server bound to 127.0.0.1. Loopback use (SSH port-forwarding, the intended way) has no gate.
"""

from __future__ import annotations

import asyncio
import hmac
import http.client
import ipaddress
import secrets
import threading
from http import HTTPStatus
from urllib.parse import parse_qs, urlsplit

COOKIE = "workbench_token"
_HOP_HEADERS = {
    "connection",
    "keep-alive",
    "transfer-encoding",
    "upgrade",
    "content-length",
    "set-cookie",
    "server",
    "date",
}
MAX_MESSAGE = 50 * 1024 * 1024  # as viser allows


def new_token() -> str:
    return secrets.token_urlsafe(24)


def is_loopback(host: str) -> bool:

    if host in ("localhost", "localhost."):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class TokenGate:
    """Listen on ``host:port``; forward authorised HTTP requests and websockets to
    ``127.0.0.1:upstream_port``. ``start()`` returns once the socket is bound."""

    def __init__(self, host: str, port: int, upstream_port: int, token: str):
        self.host, self.port, self.upstream_port, self.token = host, int(port), int(upstream_port), token
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    # ------------------------------------------------------------------ checks
    def authorised(self, path: str, cookie_header: str | None) -> tuple[bool, bool]:
        """(allowed, token came in the URL) for a request line's path and its Cookie header."""
        query = parse_qs(urlsplit(path).query)
        given = (query.get("token") or [""])[0]
        if given and hmac.compare_digest(given, self.token):
            return True, True
        for part in (cookie_header or "").split(";"):
            name, _, value = part.strip().partition("=")
            if name == COOKIE and hmac.compare_digest(value, self.token):
                return True, False
        return False, False

    # ------------------------------------------------------------------ server
    async def _process_request(self, connection, request):
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        allowed, from_url = self.authorised(request.path, request.headers.get("Cookie"))
        if not allowed:
            body = b"workbench: this page needs its token: open the URL that `workbench serve` printed\n"
            return Response(
                HTTPStatus.FORBIDDEN.value,
                "Forbidden",
                Headers({"Content-Type": "text/plain", "Content-Length": str(len(body))}),
                body,
            )
        if request.headers.get("Upgrade", "").lower() == "websocket":
            return None  # the handshake goes on; _forward_socket pipes it to viser
        status, reason, headers, body = await asyncio.to_thread(self._fetch, request.path)
        out = Headers()
        for k, v in headers:
            if k.lower() not in _HOP_HEADERS:
                out[k] = v
        out["Content-Length"] = str(len(body))
        if from_url:
            out["Set-Cookie"] = f"{COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/"
        return Response(status, reason, out, body)

    def _fetch(self, path: str):
        conn = http.client.HTTPConnection("127.0.0.1", self.upstream_port, timeout=30)
        try:
            conn.request("GET", path)
            resp = conn.getresponse()
            return resp.status, resp.reason, resp.getheaders(), resp.read()
        finally:
            conn.close()

    async def _forward_socket(self, client) -> None:
        import websockets.asyncio.client

        sub = [client.subprotocol] if client.subprotocol else None
        async with websockets.asyncio.client.connect(
            f"ws://127.0.0.1:{self.upstream_port}{urlsplit(client.request.path).path}",
            subprotocols=sub,
            max_size=MAX_MESSAGE,
            compression=None,
        ) as upstream:

            async def pipe(src, dst):
                async for message in src:
                    await dst.send(message)

            tasks = [asyncio.ensure_future(pipe(client, upstream)), asyncio.ensure_future(pipe(upstream, client))]
            _, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for t in pending:
                t.cancel()

    def _run(self, ready: threading.Event) -> None:
        import websockets.asyncio.server
        from websockets.typing import Subprotocol

        async def main():
            self._stop = asyncio.Event()
            try:
                async with websockets.asyncio.server.serve(
                    self._forward_socket,
                    self.host,
                    self.port,
                    process_request=self._process_request,
                    max_size=MAX_MESSAGE,
                    compression=None,
                    select_subprotocol=lambda _, offered: next(
                        (Subprotocol(p) for p in offered if p.startswith("viser-v")), None
                    ),
                ) as server:
                    self.port = server.sockets[0].getsockname()[1] if server.sockets else self.port
                    ready.set()
                    await self._stop.wait()
            except BaseException as exc:  # noqa: BLE001 - reported by start()
                self._error = exc
                ready.set()

        self._loop = asyncio.new_event_loop()
        self._loop.run_until_complete(main())

    def start(self) -> "TokenGate":
        ready = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(ready,), daemon=True, name="token-gate")
        self._thread.start()
        ready.wait(30)
        if self._error is not None:
            raise OSError(f"--host {self.host} --port {self.port}: cannot listen ({self._error})")
        return self

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(timeout=5)


__all__ = ["COOKIE", "TokenGate", "is_loopback", "new_token"]
