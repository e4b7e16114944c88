"""The web page's access token: the reverse proxy in front of a real viser server.

Requests are raw HTTP over TCP on 127.0.0.1 so status lines, headers and the
WebSocket handshake are seen exactly as a browser would see them.
"""

from __future__ import annotations

import base64
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import viser
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.access import COOKIE_NAME, TokenError, TokenProxy, check_token, resolve_token

ROOT = Path(__file__).resolve().parents[1]
TOKEN = "s3cret-Token_42"
IO_TIMEOUT_S = 5.0


@pytest.fixture(scope="module")
def upstream() -> Iterator[viser.ViserServer]:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture
def proxy(upstream: viser.ViserServer) -> Iterator[TokenProxy]:
    p = TokenProxy(TOKEN, upstream.get_port(), host="127.0.0.1", port=0)
    p.start()
    try:
        yield p
    finally:
        p.close()


def _exchange(port: int, request: bytes, read_all: bool = True) -> bytes:
    """Send ``request``; read until the server closes (or the head, for upgrades)."""
    with socket.create_connection(("127.0.0.1", port), timeout=IO_TIMEOUT_S) as s:
        s.sendall(request)
        data = b""
        deadline = time.monotonic() + IO_TIMEOUT_S
        while time.monotonic() < deadline:
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
            if not read_all and b"\r\n\r\n" in data:
                break
        return data


def _get(port: int, target: str, headers: dict[str, str] | None = None) -> bytes:
    lines = [f"GET {target} HTTP/1.1", f"Host: 127.0.0.1:{port}", "Connection: close"]
    lines += [f"{k}: {v}" for k, v in (headers or {}).items()]
    return _exchange(port, ("\r\n".join(lines) + "\r\n\r\n").encode())


def _status(response: bytes) -> int:
    return int(response.split(b"\r\n", 1)[0].split(b" ")[1])


def _header(response: bytes, name: str) -> str | None:
    head = response.split(b"\r\n\r\n", 1)[0].decode("latin-1")
    for line in head.split("\r\n")[1:]:
        key, _, value = line.partition(":")
        if key.strip().lower() == name.lower():
            return value.strip()
    return None


def _cookie() -> dict[str, str]:
    return {"Cookie": f"theme=dark; {COOKIE_NAME}={TOKEN}"}


def _upgrade(port: int, headers: dict[str, str]) -> bytes:
    key = base64.b64encode(os.urandom(16)).decode()
    lines = [
        "GET / HTTP/1.1",
        f"Host: 127.0.0.1:{port}",
        "Upgrade: websocket",
        "Connection: Upgrade",
        f"Sec-WebSocket-Key: {key}",
        "Sec-WebSocket-Version: 13",
        f"Sec-WebSocket-Protocol: viser-v{viser.__version__}",
    ]
    lines += [f"{k}: {v}" for k, v in headers.items()]
    return _exchange(port, ("\r\n".join(lines) + "\r\n\r\n").encode(), read_all=False)


# -- HTTP --------------------------------------------------------------------------------


def test_no_token_gets_401_with_a_page_that_says_so(proxy: TokenProxy) -> None:
    r = _get(proxy.port, "/")
    assert _status(r) == 401
    assert b"token" in r.split(b"\r\n\r\n", 1)[1].lower()
    assert _header(r, "Set-Cookie") is None


@given(wrong=st.text(st.characters(codec="ascii", exclude_characters="\r\n&#%+ ;"), max_size=40))
@settings(max_examples=15, deadline=None)
def test_wrong_token_gets_401_in_query_and_in_cookie(upstream: viser.ViserServer, wrong) -> None:
    if wrong == TOKEN:
        return
    p = TokenProxy(TOKEN, upstream.get_port(), port=0)
    p.start()
    try:
        assert _status(_get(p.port, f"/?token={wrong}")) == 401
        assert _status(_get(p.port, "/", {"Cookie": f"{COOKIE_NAME}={wrong}"})) == 401
        # A prefix of the real token is not enough either.
        assert _status(_get(p.port, f"/?token={TOKEN[:-1]}")) == 401
    finally:
        p.close()


def test_token_in_query_redirects_without_it_and_sets_the_cookie(proxy: TokenProxy) -> None:
    r = _get(proxy.port, f"/some/path?a=1&token={TOKEN}&b=2")
    assert _status(r) == 302
    assert _header(r, "Location") == "/some/path?a=1&b=2"
    cookie = _header(r, "Set-Cookie")
    assert cookie is not None
    parts = [p.strip() for p in cookie.split(";")]
    assert parts[0] == f"{COOKIE_NAME}={TOKEN}"
    assert {"HttpOnly", "SameSite=Strict", "Path=/"} <= set(parts[1:])
    assert _status(_get(proxy.port, f"/?token={TOKEN}")) == 302
    assert _header(_get(proxy.port, f"/?token={TOKEN}"), "Location") == "/"


def test_redirect_never_leaves_the_page(proxy: TokenProxy) -> None:
    r = _get(proxy.port, f"//evil.example/x?token={TOKEN}")
    location = _header(r, "Location")
    assert _status(r) == 302 and location is not None and not location.startswith("//")


def test_cookie_gets_the_viser_page(proxy: TokenProxy, upstream: viser.ViserServer) -> None:
    direct = _get(upstream.get_port(), "/")
    via = _get(proxy.port, "/", _cookie())
    assert _status(via) == 200 == _status(direct)
    body = via.split(b"\r\n\r\n", 1)[1]
    assert b"<html" in body.lower()
    # Byte for byte: the same page as straight from viser.
    assert body == direct.split(b"\r\n\r\n", 1)[1]


# -- WebSocket ---------------------------------------------------------------------------


def test_websocket_upgrade_with_the_cookie_reaches_viser(proxy: TokenProxy) -> None:
    r = _upgrade(proxy.port, _cookie())
    assert _status(r) == 101, r[:200]
    assert (_header(r, "Upgrade") or "").lower() == "websocket"


def test_websocket_upgrade_without_the_cookie_gets_401(proxy: TokenProxy) -> None:
    assert _status(_upgrade(proxy.port, {})) == 401


def test_viser_streams_websocket_frames_through_the_proxy(proxy: TokenProxy) -> None:
    key = base64.b64encode(os.urandom(16)).decode()
    request = (
        f"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
        f"Sec-WebSocket-Protocol: viser-v{viser.__version__}\r\n"
        f"Cookie: {COOKIE_NAME}={TOKEN}\r\n\r\n"
    ).encode()
    with socket.create_connection(("127.0.0.1", proxy.port), timeout=IO_TIMEOUT_S) as s:
        s.sendall(request)
        data = b""
        deadline = time.monotonic() + IO_TIMEOUT_S
        while b"\r\n\r\n" not in data and time.monotonic() < deadline:
            data += s.recv(4096)
        head, _, rest = data.partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 101")
        # viser sends its scene state at once: binary WebSocket frames (FIN + opcode 2).
        while not rest and time.monotonic() < deadline:
            rest += s.recv(65536)
        assert rest and rest[0] == 0x82, rest[:8]


# -- lifecycle and input -----------------------------------------------------------------


def test_close_stops_listening_and_drops_open_connections(upstream) -> None:
    p = TokenProxy(TOKEN, upstream.get_port(), port=0)
    p.start()
    port = p.port
    held = socket.create_connection(("127.0.0.1", port), timeout=IO_TIMEOUT_S)
    piped = socket.create_connection(("127.0.0.1", port), timeout=IO_TIMEOUT_S)
    try:
        piped.sendall(
            f"GET / HTTP/1.1\r\nHost: x\r\nCookie: {COOKIE_NAME}={TOKEN}\r\n\r\n".encode()
        )
        assert piped.recv(64).startswith(b"HTTP/1.1 200")
        held.sendall(b"GET / HTTP/1.1\r\n")  # an unfinished head
        t0 = time.monotonic()
        p.close()
        assert time.monotonic() - t0 < 3.0
        assert not p.running
        for s in (held, piped):
            s.settimeout(IO_TIMEOUT_S)
            while s.recv(65536):  # drains what was in flight, then sees the close
                pass
        with pytest.raises(OSError):
            socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
    finally:
        held.close()
        piped.close()
    p.close()  # twice is harmless


def test_a_taken_port_is_an_oserror_at_start(upstream, proxy: TokenProxy) -> None:
    other = TokenProxy(TOKEN, upstream.get_port(), port=proxy.port)
    with pytest.raises(OSError):
        other.start()
    assert not other.running


def test_garbage_and_oversized_heads_are_answered_not_piped(proxy: TokenProxy) -> None:
    assert _status(_exchange(proxy.port, b"hello\r\n\r\n")) == 400
    huge = b"GET / HTTP/1.1\r\nX: " + b"a" * 40_000 + b"\r\n\r\n"
    assert _status(_exchange(proxy.port, huge)) == 431


@pytest.mark.parametrize("bad", ["", "short", "has space in it", "tok/en/with/slash", "é" * 10])
def test_unusable_tokens_are_refused_with_how_to_make_one(bad: str) -> None:
    with pytest.raises(TokenError, match="token_urlsafe"):
        check_token(bad)


def test_token_sources_and_their_order(tmp_path: Path) -> None:
    f = tmp_path / "token.txt"
    f.write_text("from-the-file\n")
    env = {"GCS_TOKEN": "from-the-env"}
    assert resolve_token("from-the-flag", None, env) == "from-the-flag"
    assert resolve_token(None, f, env) == "from-the-file"
    assert resolve_token(None, None, env) == "from-the-env"
    assert resolve_token(None, None, {}) is None
    with pytest.raises(TokenError, match="not both"):
        resolve_token("from-the-flag", f, {})
    with pytest.raises(TokenError, match=r"missing\.txt"):
        resolve_token(None, tmp_path / "missing.txt", {})


# -- command line ------------------------------------------------------------------------


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_gcs_prints_the_token_url_once_and_serves_behind_it(tmp_path: Path) -> None:
    port = _free_tcp_port()
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    udp_port = udp.getsockname()[1]
    udp.close()
    env = dict(os.environ, GCS_TOKEN=TOKEN)
    cmd = [
        sys.executable, "-m", "gcs.cli", "--connect", f"udpin://127.0.0.1:{udp_port}",
        "--port", str(port), "--no-log", "--duration", "30",
    ]  # fmt: skip
    proc = subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None
        line = ""
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and f"token={TOKEN}" not in line:
            line = proc.stdout.readline()
            if not line:
                break
        assert f"http://127.0.0.1:{port}/?token={TOKEN}" in line, line
        assert _status(_get(port, "/")) == 401
        assert _status(_get(port, f"/?token={TOKEN}")) == 302
        assert _status(_get(port, "/", _cookie())) == 200
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=15)
    assert proc.returncode == 0, err
    assert out.count(f"token={TOKEN}") == 0  # printed once (already read above)


@pytest.mark.parametrize(
    "argv",
    [["--token", "short"], ["replay", "x.tlog", "--token", "a b"], ["demo", "--token", ""]],
)
def test_gcs_refuses_a_bad_token_in_one_line(argv: list[str], capsys) -> None:
    from gcs.cli import main

    assert main([*argv, "--no-log"] if argv[0] != "replay" else argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("gcs: error:") and err.count("\n") == 0 and "token" in err
