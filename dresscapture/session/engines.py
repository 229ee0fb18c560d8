"""The MCAP writers under a :class:`~dresscapture.session.writer.SessionWriter`.

Two engines write the same file format into a :class:`~dresscapture.session.sink.FileSink`:

* :class:`FoxgloveEngine` — foxglove-sdk's Rust MCAP writer (``foxglove.open_mcap``), the
  default. Messages are logged on one ``foxglove.Channel`` per topic in a context of the
  writer's own, so nothing else logged in the process reaches the file. Compression runs on the
  calling thread (``compression_threads=0``: no hidden threads competing with the recording on
  a small machine, and the writer thread's CPU time is what the file costs), chunks are built
  in memory and written whole when closed (``disable_seeking``), and every chunk is followed by
  its message indexes.
* :class:`McapEngine` — the ``mcap`` package's Python writer with every index, the writer
  used before; kept as the reference the tests compare files against and that
  ``benchmarks/bench_recording.py`` reports beside the Rust writer.

Both take already serialized messages: ``engine.loggers[topic](data, log_time, None)``, and
close a chunk only when told to (``flush``).
Write errors come out as :class:`OSError` (the sink remembers the one that stopped it).
"""

from __future__ import annotations

import contextlib
import enum
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from dresscapture.session import schemas as sc
from dresscapture.session.sink import FileSink

#: ``logger(data, log_time_ns, sink_id)``; the last argument is always None here.
Logger = Callable[[bytes, int, None], None]


class Engine(enum.Enum):
    """Which MCAP writer writes the file."""

    FOXGLOVE = "foxglove"
    """foxglove-sdk's Rust writer (the default)."""
    MCAP = "mcap"
    """The ``mcap`` package's Python writer (the reference)."""


def _sink_error(sink: FileSink, error: Exception) -> OSError:
    """The OSError behind a failed engine call (the sink's own, when it caused it)."""
    if sink.failure is not None:
        return sink.failure
    if isinstance(error, OSError):
        return error
    return OSError(f"the MCAP writer failed: {error}")


class FoxgloveEngine:
    """foxglove-sdk's MCAP writer on a :class:`FileSink`."""

    def __init__(
        self,
        sink: FileSink,
        topics: Iterable[sc.Topic],
        *,
        compression_level: int = 1,
    ) -> None:
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        self._sink = sink
        self.context = foxglove.Context()
        options = MCAPWriteOptions(
            compression=MCAPCompression.Zstd,
            compression_level=compression_level,
            compression_threads=0,
            chunk_size=None,  # chunks end at flush(), where the caller knows the file's end
            disable_seeking=True,
            profile="",
        )
        try:
            self._writer: Any = foxglove.open_mcap(
                sink, context=self.context, writer_options=options
            )
        except RuntimeError as error:
            raise _sink_error(sink, error) from error
        self.channels: dict[str, Any] = {}
        for topic in topics:
            schema = foxglove.Schema(
                name=topic.schema_name, encoding="protobuf", data=sc.schema_data(topic.schema_name)
            )
            self.channels[topic.name] = foxglove.Channel(
                topic.name, schema=schema, message_encoding="protobuf", context=self.context
            )
        # BaseChannel.log(data, log_time, sink_id): the binding itself, without the wrapper's
        # per-call type dispatch (the hot path calls it a thousand times a second).
        self.loggers: dict[str, Logger] = {
            name: channel.base.log for name, channel in self.channels.items()
        }

    def _call(self, func: Callable[..., None], *args: Any) -> None:
        try:
            func(*args)
        except RuntimeError as error:  # FoxgloveError: the sink's OSError is behind it
            raise _sink_error(self._sink, error) from error
        if self._sink.failure is not None:  # failed inside a log call, which reports nothing
            raise self._sink.failure
        self._sink.flush()  # records written without a flush of the writer's own (metadata)

    def flush(self) -> None:
        """Close the open chunk and write it, with its message indexes, to the sink."""
        self._call(self._writer.flush)

    def metadata(self, name: str, values: Mapping[str, str]) -> None:
        self._call(self._writer.write_metadata, name, dict(values))

    def finish(self) -> None:
        """Write the summary section and the footer."""
        self._call(self._writer.close)
        self._close_channels()

    def abandon(self) -> None:
        """Drop the writer after a failure (safe to call twice). The sink must refuse writes
        by now (it does after its first failed write); whatever the writer still tries to
        write on closing is refused."""
        self._sink.refuse_writes()
        with contextlib.suppress(RuntimeError):  # expected: the writer stopped at the failure
            self._writer.close()
        self._close_channels()

    def _close_channels(self) -> None:
        for channel in self.channels.values():
            channel.close()
        self.channels = {}


class McapEngine:
    """The ``mcap`` package's Python writer on a :class:`FileSink` (every index)."""

    def __init__(self, sink: FileSink, topics: Iterable[sc.Topic]) -> None:
        from mcap.well_known import MessageEncoding, SchemaEncoding
        from mcap.writer import CompressionType, Writer

        from dresscapture import __version__

        self._sink = sink
        self._writer = Writer(
            sink,  # type: ignore[arg-type]  # a file-like object with write/tell/flush
            chunk_size=1 << 62,  # chunks end at flush(), as with the Rust writer
            compression=CompressionType.ZSTD,
        )
        self._writer.start(profile="", library=f"dresscapture {__version__}")
        schema_ids: dict[str, int] = {}
        self.loggers: dict[str, Logger] = {}
        for topic in topics:
            name = topic.schema_name
            if name not in schema_ids:
                schema_ids[name] = self._writer.register_schema(
                    name, SchemaEncoding.Protobuf, sc.schema_data(name)
                )
            channel = self._writer.register_channel(
                topic.name, MessageEncoding.Protobuf, schema_ids[name]
            )
            self.loggers[topic.name] = self._logger(channel)

    def _logger(self, channel: int) -> Logger:
        add = self._writer.add_message

        def log(data: bytes, log_time: int, _sink: None = None) -> None:
            add(channel, log_time, data, log_time)

        return log

    def flush(self) -> None:
        self._writer.flush()
        self._sink.flush()

    def metadata(self, name: str, values: Mapping[str, str]) -> None:
        self._writer.add_metadata(name, dict(values))
        self._sink.flush()

    def finish(self) -> None:
        self._writer.finish()
        self._sink.flush()

    def abandon(self) -> None:
        pass  # the Python writer holds nothing but memory


def open_engine(
    engine: Engine, sink: FileSink, topics: Iterable[sc.Topic]
) -> FoxgloveEngine | McapEngine:
    """Start writing an MCAP file on ``sink`` with ``engine``. Chunks end only at
    ``flush()``: the caller closes them (by time and by size) where it knows the file ends at a
    record boundary."""
    if engine is Engine.FOXGLOVE:
        return FoxgloveEngine(sink, topics)
    return McapEngine(sink, topics)
