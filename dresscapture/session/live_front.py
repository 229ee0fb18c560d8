"""The live view's public port: both names of the Foxglove WebSocket protocol.

foxglove-sdk's server accepts only clients that offer the subprotocol ``foxglove.sdk.v1`` and
answers any other offer with HTTP 400. That is the protocol of ``foxglove.websocket.v1`` under a
new name (the messages are the same), and many clients still offer only the old name: older
Foxglove Studio and Lichtblick releases and the ws-protocol client libraries.
:class:`ProtocolFront` listens on the port the operator chose and passes every connection
through to the SDK server on an internal localhost port:

* a client that offers ``foxglove.sdk.v1`` is passed through untouched;
* a client that offers only ``foxglove.websocket.v1`` has that offer rewritten to
  ``foxglove.sdk.v1`` in its handshake request, and the server's answer rewritten back, so it
  negotiates the name it asked for (``Sec-WebSocket-Accept`` depends on the key only, so the
  handshake stays valid);
* after the handshake, bytes go both ways unchanged.

Each connection has two threads of its own that block in ``recv``/``sendall`` with the
interpreter lock released; a slow client's socket fills and the SDK server drops that client's
oldest messages, as it does for a client connected directly. Nothing here runs on the SDK
server's threads.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time

_log = logging.getLogger(__name__)

SDK_SUBPROTOCOL = b"foxglove.sdk.v1"
LEGACY_SUBPROTOCOL = b"foxglove.websocket.v1"
_PROTOCOL_HEADER = b"sec-websocket-protocol"
#: Longest handshake head accepted, bytes (a browser's is well under 2 KiB).
MAX_HEAD = 64 * 1024
#: How long a client may take to send its handshake, s.
HANDSHAKE_TIMEOUT = 10.0
#: Pause after each relayed read, s: several of the server's messages then travel in one
#: read and one send (a few milliseconds' delay on a live plot).
RELAY_PAUSE = 0.002
_RECV = 1 << 20


class HandshakeError(Exception):
    """A connection that did not start with a WebSocket handshake head."""


def _read_head(sock: socket.socket) -> tuple[bytes, bytes]:
    """(the HTTP head up to and including its blank line, the bytes read after it)."""
    data = b""
    while (end := data.find(b"\r\n\r\n")) < 0:
        if len(data) > MAX_HEAD:
            raise HandshakeError(f"no end of the handshake head in {MAX_HEAD} bytes")
        chunk = sock.recv(MAX_HEAD)
        if not chunk:
            raise HandshakeError("the connection closed during the handshake")
        data += chunk
    return data[: end + 4], data[end + 4 :]


def _header_lines(head: bytes) -> tuple[bytes, list[bytes]]:
    first, *lines = head[:-4].split(b"\r\n")
    return first, lines


def _is_protocol_header(line: bytes) -> bool:
    name, _, _ = line.partition(b":")
    return name.strip().lower() == _PROTOCOL_HEADER


def offered_subprotocols(head: bytes) -> list[bytes]:
    """The subprotocols a handshake request offers, in order."""
    _, lines = _header_lines(head)
    offered = []
    for line in lines:
        if _is_protocol_header(line):
            offered += [value.strip() for value in line.partition(b":")[2].split(b",")]
    return [value for value in offered if value]


def with_subprotocol(head: bytes, subprotocol: bytes) -> bytes:
    """An HTTP head whose ``Sec-WebSocket-Protocol`` headers are replaced by one naming
    ``subprotocol`` (request or response)."""
    first, lines = _header_lines(head)
    kept = [line for line in lines if not _is_protocol_header(line)]
    return b"\r\n".join([first, *kept, b"Sec-WebSocket-Protocol: " + subprotocol]) + b"\r\n\r\n"


def _shutdown(sock: socket.socket, how: int) -> None:
    with contextlib.suppress(OSError):  # already disconnected
        sock.shutdown(how)


class _Connection:
    """One client passed through to the SDK server."""

    def __init__(self, client: socket.socket, upstream: tuple[str, int]) -> None:
        self.client = client
        self.server: socket.socket | None = None
        self._upstream = upstream
        self._open = 2  # relay directions still running

    def run(self, front: ProtocolFront) -> None:
        try:
            self._handshake()
        except (OSError, HandshakeError) as error:
            _log.info("live view: a connection ended during its handshake (%s)", error)
            self._release(front)
            return
        assert self.server is not None
        back = threading.Thread(
            target=self._relay,
            args=(self.server, self.client, front),
            name="dresscapture-live-relay",
            daemon=True,
        )
        back.start()
        self._relay(self.client, self.server, front)

    def _handshake(self) -> None:
        self.client.settimeout(HANDSHAKE_TIMEOUT)
        request, rest = _read_head(self.client)
        offered = offered_subprotocols(request)
        legacy = LEGACY_SUBPROTOCOL in offered and SDK_SUBPROTOCOL not in offered
        if legacy:
            request = with_subprotocol(request, SDK_SUBPROTOCOL)
        self.server = socket.create_connection(self._upstream, timeout=HANDSHAKE_TIMEOUT)
        self.server.sendall(request + rest)
        if legacy:
            response, rest = _read_head(self.server)
            if response.startswith(b"HTTP/1.1 101"):
                response = with_subprotocol(response, LEGACY_SUBPROTOCOL)
            self.client.sendall(response + rest)
        for sock in (self.client, self.server):
            sock.settimeout(None)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def _relay(self, source: socket.socket, target: socket.socket, front: ProtocolFront) -> None:
        try:
            while data := source.recv(_RECV):
                target.sendall(data)
                time.sleep(RELAY_PAUSE)
            _shutdown(target, socket.SHUT_WR)  # the other direction may still finish
        except OSError:
            _shutdown(source, socket.SHUT_RDWR)
            _shutdown(target, socket.SHUT_RDWR)
        with front._lock:
            self._open -= 1
            done = self._open == 0
        if done:
            self._release(front)

    def disconnect(self) -> None:
        """End both directions (from any thread; the relay threads then close the sockets)."""
        for sock in (self.client, self.server):
            if sock is not None:
                _shutdown(sock, socket.SHUT_RDWR)

    def _release(self, front: ProtocolFront) -> None:
        for sock in (self.client, self.server):
            if sock is not None:
                sock.close()
        front._forget(self)


class ProtocolFront:
    """Listen on ``(host, port)`` and pass connections through to the SDK server at
    ``upstream`` (see the module docstring). ``port`` 0 picks a free port (:attr:`port`).

    Raises OSError when the port cannot be bound.
    """

    def __init__(self, host: str, port: int, upstream: tuple[str, int]) -> None:
        self._upstream = upstream
        self._lock = threading.Lock()
        self._connections: set[_Connection] = set()
        self._stopped = False
        listener = socket.create_server((host, port), reuse_port=False)
        self._listener = listener
        self.port: int = listener.getsockname()[1]
        self._thread = threading.Thread(
            target=self._accept, name="dresscapture-live-front", daemon=True
        )
        self._thread.start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._listener.accept()
            except OSError:  # the listener was closed: stopping
                return
            connection = _Connection(client, self._upstream)
            with self._lock:
                if self._stopped:
                    client.close()
                    return
                self._connections.add(connection)
            threading.Thread(
                target=connection.run,
                args=(self,),
                name="dresscapture-live-client",
                daemon=True,
            ).start()

    def _forget(self, connection: _Connection) -> None:
        with self._lock:
            self._connections.discard(connection)

    def stop(self, *, drain: float = 1.0) -> None:
        """Stop listening, give the connections ``drain`` seconds to end by themselves (the
        SDK server, stopped first, closes each with a close frame), then disconnect the rest.
        Safe to call twice."""
        with self._lock:
            if self._stopped:
                return
            self._stopped = True
        _shutdown(self._listener, socket.SHUT_RDWR)
        self._listener.close()
        self._thread.join(timeout=5.0)
        deadline = time.monotonic() + drain
        while time.monotonic() < deadline:
            with self._lock:
                if not self._connections:
                    return
            time.sleep(0.01)
        with self._lock:
            connections = list(self._connections)
        for connection in connections:
            connection.disconnect()
