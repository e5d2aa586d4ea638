"""Remote access: a non-loopback page needs an opt-in and a token; loopback stays token-free."""

from __future__ import annotations

import socket
import urllib.error
import urllib.request

import pytest
from in_process import run_cli

from workbench.panels.gate import COOKIE, TokenGate, is_loopback, new_token


@pytest.fixture
def gated():
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    server.scene.add_frame("/probe")
    token = new_token()
    gate = TokenGate("127.0.0.1", 0, server.get_port(), token).start()
    yield server, gate, token
    gate.stop()
    server.stop()


def _get(url: str, cookie: str | None = None):
    req = urllib.request.Request(url, headers={"Cookie": cookie} if cookie else {})
    try:
        with urllib.request.urlopen(req, timeout=20) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers), e.read()


def test_the_page_and_its_websocket_need_the_token(gated):
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    server, gate, token = gated
    base = f"http://127.0.0.1:{gate.port}"
    assert _get(base + "/")[0] == 403
    assert _get(base + "/?token=wrong")[0] == 403
    status, headers, body = _get(f"{base}/?token={token}")
    assert status == 200 and b"<html" in body.lower() and f"{COOKIE}={token}" in headers.get("Set-Cookie", "")
    assert _get(base + "/", cookie=f"{COOKIE}={token}")[0] == 200  # the cookie serves later loads
    ws = f"ws://127.0.0.1:{gate.port}/"
    with pytest.raises(InvalidStatus):
        connect(ws, subprotocols=["viser-v1.1.1"], open_timeout=10).close()
    with connect(
        ws,
        subprotocols=["viser-v1.1.1"],
        additional_headers={"Cookie": f"{COOKIE}={token}"},
        open_timeout=10,
        max_size=None,
    ) as conn:
        assert conn.subprotocol == "viser-v1.1.1"
        assert conn.recv(timeout=10)  # viser's scene state arrives through the gate


def test_loopback_addresses():
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5") and not is_loopback("example.org")


def _serve(*flags):
    return run_cli("serve", *flags)


def test_serve_refuses_a_public_host_without_opt_in_and_a_busy_port(tmp_path):
    out = _serve("--run-dir", str(tmp_path / "run"), "--host", "0.0.0.0", "--port", "18765")
    assert out.returncode == 2 and "--allow-remote" in out.stderr and not (tmp_path / "run").exists()
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        out = _serve("--run-dir", str(tmp_path / "run"), "--port", str(port))
    assert out.returncode == 2 and f"--port {port}: cannot listen" in out.stderr
    assert out.stderr.strip().splitlines()[-1].startswith("workbench: error:")
