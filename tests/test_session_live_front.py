"""The live view's public port (``dresscapture.session.live_front``): both names of the Foxglove
WebSocket protocol let in, handshakes that go wrong, and stopping with clients connected.
(Decoding the recording through it: tests/test_session_live_server.py.)"""

from __future__ import annotations

import contextlib
import socket
import time

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from dresscapture.session.live_front import (
    LEGACY_SUBPROTOCOL,
    SDK_SUBPROTOCOL,
    offered_subprotocols,
    with_subprotocol,
)
from dresscapture.session.live_server import LiveServer

REQUEST = (
    b"GET / HTTP/1.1\r\nHost: localhost:8765\r\nUpgrade: websocket\r\n"
    b"sec-websocket-protocol: foxglove.websocket.v1 , other\r\n"
    b"Sec-WebSocket-Protocol: third\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n"
)


def test_the_offered_names_are_read_from_every_protocol_header_whatever_its_case():
    assert offered_subprotocols(REQUEST) == [LEGACY_SUBPROTOCOL, b"other", b"third"]
    assert offered_subprotocols(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n") == []


def test_a_rewritten_head_names_one_protocol_and_keeps_every_other_header():
    rewritten = with_subprotocol(REQUEST, SDK_SUBPROTOCOL)
    assert offered_subprotocols(rewritten) == [SDK_SUBPROTOCOL]
    assert rewritten.startswith(b"GET / HTTP/1.1\r\n") and rewritten.endswith(b"\r\n\r\n")
    lines = rewritten[:-4].split(b"\r\n")
    assert b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==" in lines
    assert b"Upgrade: websocket" in lines and len(lines) == 5


def test_a_client_that_breaks_off_its_handshake_leaves_the_port_serving():
    with LiveServer(port=0) as live:
        for garbage in (b"GET / HTTP/1.1\r\nHost: local", b"", b"not http at all\r\n\r\n"):
            with socket.create_connection(("127.0.0.1", live.port)) as raw:
                raw.sendall(garbage)
        with connect(f"ws://127.0.0.1:{live.port}", subprotocols=["foxglove.websocket.v1"]) as ws:  # type: ignore[list-item]
            assert ws.subprotocol == "foxglove.websocket.v1"


def test_stopping_the_server_disconnects_clients_of_either_name():
    live = LiveServer(port=0)
    with contextlib.ExitStack() as stack:
        clients = [
            stack.enter_context(connect(f"ws://127.0.0.1:{live.port}", subprotocols=[name]))  # type: ignore[list-item]
            for name in ("foxglove.websocket.v1", "foxglove.sdk.v1")
        ]
        for ws in clients:
            ws.recv(timeout=10.0)  # serverInfo: connected through to the SDK server
        live.stop()
        live.stop()  # safe twice
        for ws in clients:
            with pytest.raises(ConnectionClosed):
                deadline = time.monotonic() + 10.0
                while time.monotonic() < deadline:
                    ws.recv(timeout=deadline - time.monotonic())
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", live.port), timeout=2.0)
