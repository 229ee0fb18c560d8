"""A recording served live to Foxglove: foxglove-sdk's WebSocket server on localhost.

:class:`LiveServer` runs foxglove-sdk's ``WebSocketServer`` on a ``foxglove.Context`` of its own,
reached at ``ws://127.0.0.1:8765`` by default through
:class:`~dresscapture.session.live_front.ProtocolFront`, which lets in clients that name the
protocol ``foxglove.websocket.v1`` as well as those that name it ``foxglove.sdk.v1`` (the SDK
server alone refuses the first). While a recording runs, its
:class:`~dresscapture.session.writer.SessionWriter` logs every message a second time on the
server's channels — the same topics, schemas and bytes as in the file, from the writer thread
just after the file got them — so Foxglove shows exactly what is recorded: the arms, the
person's arm and its dressing frame, the garment, ``/spherical`` (φ, r, θ) and the rest.

What the server sends goes out from its own threads. A client that reads too slowly loses its
oldest messages (a queue of ``backlog`` messages per client); the writer never waits for it, so
a live view cannot slow or drop the recording. Messages written once (the keypoints, the
person's arm, a replay's path) are sent again every second on the live channels only, so a
client that connects later shows them too. (No Python callback runs on the server's threads:
one that waits for the interpreter lock while the writer logs stalled the recording.)

Each recording is a new session for the clients (their plots start afresh); between
recordings no channel is advertised.

Example::

    with LiveServer(port=8765) as live:
        recorder = Recorder(backend, store, trial=trial, live=live)
        ...
"""

from __future__ import annotations

import logging
import threading
import time
from types import TracebackType
from typing import Any, Self

from dresscapture.errors import SessionError
from dresscapture.session import schemas as sc
from dresscapture.session.engines import Logger
from dresscapture.session.live_front import ProtocolFront

_log = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"
#: Where foxglove-sdk's server itself listens, on a free port: clients reach it through
#: :class:`~dresscapture.session.live_front.ProtocolFront` on the public port.
INTERNAL_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
#: Messages queued per client before its oldest are dropped: 4 s of the control rate.
DEFAULT_BACKLOG = 4096
#: How often messages written once are sent again for clients that connected since, s.
RESEND_INTERVAL = 1.0


class LiveServerError(SessionError):
    """The live server could not start (e.g. its port is taken)."""


class LiveSession:
    """One recording's channels on a :class:`LiveServer` (the writer's ``live`` argument)."""

    def __init__(self, server: LiveServer, session_id: str) -> None:
        import foxglove

        self.session_id = session_id
        self._server = server
        self._channels: dict[str, Any] = {}
        for topic in sc.TOPICS.values():
            schema = foxglove.Schema(
                name=topic.schema_name, encoding="protobuf", data=sc.schema_data(topic.schema_name)
            )
            self._channels[topic.name] = foxglove.Channel(
                topic.name,
                schema=schema,
                message_encoding="protobuf",
                context=server.context,
                metadata={"dresscapture.session": session_id},
            )
        self.loggers: dict[str, Logger] = {
            name: channel.base.log for name, channel in self._channels.items()
        }
        self._latched: dict[str, tuple[bytes, int]] = {}
        self._next_resend = time.monotonic() + RESEND_INTERVAL
        self._closed = False

    def latch(self, topic: str, data: bytes, log_time: int) -> None:
        """Keep ``topic``'s last message for clients that connect later."""
        self._latched[topic] = (data, log_time)

    def flush(self) -> None:
        """Every second, send the kept messages again (writer thread, at a chunk close)."""
        now = time.monotonic()
        if now < self._next_resend:
            return
        self._next_resend = now + RESEND_INTERVAL
        for topic, (data, log_time) in self._latched.items():
            self.loggers[topic](data, log_time, None)

    def close(self) -> None:
        """Unadvertise this recording's channels. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        for channel in self._channels.values():
            channel.close()
        self._server._session_closed(self)


class LiveServer:
    """foxglove-sdk's WebSocket server for live views of recordings.

    Parameters
    ----------
    port : int
        TCP port, 8765 (Foxglove's default) unless given; 0 picks a free one (see ``port``).
    host : str
        Interface to listen on; localhost only by default. Serving other machines means
        opening the recording to the network: pass an address deliberately.
    backlog : int
        Messages queued per client before its oldest are dropped.
    """

    def __init__(
        self,
        port: int = DEFAULT_PORT,
        *,
        host: str = DEFAULT_HOST,
        backlog: int = DEFAULT_BACKLOG,
    ) -> None:
        if not 0 <= port <= 65535:
            raise LiveServerError(f"the live view's port must be 0-65535, got {port}")
        import foxglove

        self.context = foxglove.Context()
        self._lock = threading.Lock()
        self._session: LiveSession | None = None
        try:
            self._server: Any = foxglove.start_server(
                name="dresscapture",
                host=INTERNAL_HOST,
                port=0,
                context=self.context,
                message_backlog_size=backlog,
            )
        except RuntimeError as error:
            raise LiveServerError(f"the live view's server did not start ({error})") from error
        try:
            self._front = ProtocolFront(host, port, upstream=(INTERNAL_HOST, self._server.port))
        except OSError as error:
            self._server.stop()
            raise LiveServerError(
                f"the live view cannot listen on {host}:{port} ({error.strerror or error}); is "
                "another recording or Foxglove bridge using the port? Choose another, e.g. "
                "--live 8766"
            ) from error
        self.host = host
        self.port: int = self._front.port
        _log.info("live view on %s", self.url)

    @property
    def url(self) -> str:
        """What to open in Foxglove: Open connection → Foxglove WebSocket."""
        return f"ws://{'localhost' if self.host == DEFAULT_HOST else self.host}:{self.port}"

    def open_session(self, session_id: str) -> LiveSession:
        """Channels for one recording (the previous one's must be closed)."""
        with self._lock:
            if self._session is not None:
                raise LiveServerError(
                    f"the live view still serves {self._session.session_id}; one recording at "
                    "a time"
                )
            self._server.clear_session(session_id)
            self._session = LiveSession(self, session_id)
            return self._session

    def _session_closed(self, session: LiveSession) -> None:
        with self._lock:
            if self._session is session:
                self._session = None

    def stop(self) -> None:
        """Stop serving (clients are disconnected). Safe to call twice. A recording that is
        being served goes on; its writer closes its live channels when it ends."""
        self._server.stop()  # closes every client's connection with a close frame
        self._front.stop()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
