"""Rebuilding a session file whose writer died, or that was cut or damaged.

mcap's seeking reader refuses a file without footer outright; reading the records in order
instead gets every complete chunk back. :func:`recover_session` does that and writes a new, valid
and indexed MCAP file: every complete chunk whose CRC holds, every metadata record, the robot
states of the recording's state journal (``<name>.mcap.journal``, when the writer died before
deleting it: :mod:`dresscapture.session.journal`) that are newer than the file's last, and a
``dresscapture.recovery`` record saying what happened. A damaged chunk is skipped and counted;
reading stops at the first record that cannot be framed (a cut file ends there). Nothing is
skipped silently: the :class:`RecoveryReport` says what was salvaged and what was lost.
"""

from __future__ import annotations

import datetime as dt
import os
import struct
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import zstandard
from mcap.exceptions import McapError
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer

from dresscapture.errors import SessionError
from dresscapture.session import schemas as sc
from dresscapture.session import wire
from dresscapture.session.journal import journal_path, read_journal
from dresscapture.session.metadata import META_RECOVERY, META_SESSION, ClockOrigin
from dresscapture.session.summary import BrokenSessionError

_DAMAGE = (
    McapError,
    CRCValidationError,
    zstandard.ZstdError,
    struct.error,
    ValueError,
    UnicodeDecodeError,
    EOFError,
)


@dataclass(frozen=True)
class RecoveryReport:
    """What :func:`recover_session` salvaged."""

    source: Path
    output: Path
    chunks: int
    """Complete chunks copied."""
    damaged_chunks: int
    """Chunks skipped because their CRC or compression was broken."""
    messages: int
    metadata: int
    stopped_at: int
    """Byte offset where reading ended (the file size when it was read to the end)."""
    size: int
    complete: bool
    """True when the source was a whole file (footer and magic present): nothing was lost."""
    problem: str
    """Why reading stopped early, or ``""``."""
    first_time_ns: int | None
    last_time_ns: int | None
    journal_states: int = 0
    """Robot states added from the state journal (newer than the file's last)."""
    journal_problem: str = ""
    """Why the journal beside the file was not used, or ``""``."""

    @property
    def corrupt(self) -> bool:
        """True when data was damaged, not merely cut off."""
        return self.damaged_chunks > 0 or (not self.complete and "truncated" not in self.problem)

    def summary_line(self) -> str:
        span = ""
        if self.first_time_ns is not None and self.last_time_ns is not None:
            span = f", {(self.last_time_ns - self.first_time_ns) / 1e9:.3f} s of messages"
        state = (
            "complete file"
            if self.complete
            else f"stopped at byte {self.stopped_at} of {self.size}"
        )
        damaged = f", {self.damaged_chunks} damaged chunk(s) skipped" if self.damaged_chunks else ""
        problem = f" ({self.problem})" if self.problem else ""
        journal = f", {self.journal_states} states from the journal" if self.journal_states else ""
        if self.journal_problem:
            journal += f" (journal not used: {self.journal_problem})"
        return (
            f"{self.source.name} -> {self.output.name}: {self.chunks} chunks, {self.messages} "
            f"messages{span}{damaged}{journal}; {state}{problem}"
        )


class _Copier:
    """Copies records into a new MCAP writer, mapping schema and channel ids."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.schemas: dict[int, int] = {}
        self.channels: dict[int, int] = {}
        self.pending_channels: dict[int, Channel] = {}
        self.messages = 0
        self.first: int | None = None
        self.last: int | None = None
        self.topics: dict[int, str] = {}
        """Topic of each source channel id."""
        self.last_state: tuple[int, bytes] | None = None
        """Log time and data of the newest ``/robot/state`` message copied."""
        self.session: dict[str, str] = {}
        """The ``dresscapture.session`` metadata record."""

    def schema(self, schema: Schema) -> None:
        if schema.id not in self.schemas:
            self.schemas[schema.id] = self.writer.register_schema(
                schema.name, schema.encoding, schema.data
            )

    def channel(self, channel: Channel) -> None:
        self.topics[channel.id] = channel.topic
        if channel.id in self.channels:
            return
        schema_id = 0
        if channel.schema_id != 0:
            if channel.schema_id not in self.schemas:
                self.pending_channels[channel.id] = channel
                return
            schema_id = self.schemas[channel.schema_id]
        self.channels[channel.id] = self.writer.register_channel(
            channel.topic, channel.message_encoding, schema_id, dict(channel.metadata)
        )

    def message(self, message: Message) -> bool:
        if message.channel_id not in self.channels:
            pending = self.pending_channels.pop(message.channel_id, None)
            if pending is not None:
                self.channel(pending)
            if message.channel_id not in self.channels:
                return False
        self.writer.add_message(
            self.channels[message.channel_id],
            message.log_time,
            message.data,
            message.publish_time,
            message.sequence,
        )
        self.counted(message.log_time)
        if self.topics.get(message.channel_id) == sc.ROBOT_STATE and (
            self.last_state is None or message.log_time >= self.last_state[0]
        ):
            self.last_state = (message.log_time, message.data)
        return True

    def counted(self, log_time: int) -> None:
        """Count one message written to the output (and its time in the span)."""
        self.messages += 1
        self.first = log_time if self.first is None else min(self.first, log_time)
        self.last = log_time if self.last is None else max(self.last, log_time)

    def metadata(self, record: Metadata) -> None:
        self.writer.add_metadata(record.name, dict(record.metadata))
        if record.name == META_SESSION:
            self.session = dict(record.metadata)

    def state_channel(self) -> int:
        """The output's ``/robot/state`` channel (registered when no chunk brought it)."""
        for source_id, topic in self.topics.items():
            if topic == sc.ROBOT_STATE and source_id in self.channels:
                return self.channels[source_id]
        name = sc.RobotStateMsg.DESCRIPTOR.full_name
        schema = self.writer.register_schema(name, "protobuf", sc.schema_data(name))
        return self.writer.register_channel(sc.ROBOT_STATE, "protobuf", schema)


def _salvage(stream: IO[bytes], size: int, copier: _Copier) -> tuple[int, int, int, int, bool, str]:
    """Copy every readable record; returns (chunks, damaged, metadata, offset, complete, why)."""
    chunks = damaged = metadata = 0
    good_offset = 0
    complete = False
    problem = ""
    reader = StreamReader(stream, emit_chunks=True, record_size_limit=size)
    records = reader.records
    while True:
        try:
            record = next(records)
        except StopIteration:
            complete = True
            good_offset = size
            break
        except _DAMAGE as error:
            at_end = stream.tell() >= size or "EndOfFile" in type(error).__name__
            problem = (
                f"truncated: the last record is incomplete ({type(error).__name__})"
                if at_end
                else f"unreadable record after byte {good_offset}: {error or type(error).__name__}"
            )
            break
        good_offset = stream.tell()
        if isinstance(record, Chunk):
            try:
                inner = breakup_chunk(record, validate_crc=True)
            except _DAMAGE:
                damaged += 1
                continue
            chunks += 1
            for item in inner:
                if isinstance(item, Schema):
                    copier.schema(item)
                elif isinstance(item, Channel):
                    copier.channel(item)
                elif isinstance(item, Message):
                    copier.message(item)
        elif isinstance(record, Schema):
            copier.schema(record)
        elif isinstance(record, Channel):
            copier.channel(record)
        elif isinstance(record, Message):
            copier.message(record)
        elif isinstance(record, Metadata):
            copier.metadata(record)
            metadata += 1
        elif isinstance(record, Attachment):
            copier.writer.add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )
    return chunks, damaged, metadata, good_offset, complete, problem


def _add_journal(source: Path, copier: _Copier) -> tuple[int, str]:
    """Add the journal's states newer than the last one copied; returns (states, problem)."""
    path = journal_path(source)
    if not path.exists():
        return 0, ""
    try:
        journal = read_journal(path)
    except SessionError as error:
        return 0, str(error)
    try:
        origin = ClockOrigin(
            backend_time=float(copier.session["clock_origin_backend_s"]),
            unix_ns=int(copier.session["clock_origin_unix_ns"]),
        )
    except (KeyError, ValueError):
        return 0, "the file has no readable dresscapture.session record to place its states by"
    last_seq = -1
    if copier.last_state is not None:
        try:
            last_seq = sc.RobotStateMsg.FromString(copier.last_state[1]).seq
        except Exception as error:  # protobuf's DecodeError: a damaged message
            return 0, f"the file's last robot state does not decode ({error})"
    rows = journal.rows[journal.seq > last_seq]
    if rows.shape[0] == 0:
        return 0, ""
    channel = copier.state_channel()
    for row, data in zip(rows, wire.encode_state_rows(rows), strict=True):
        log_time = origin.log_time(float(row[1]))
        copier.writer.add_message(channel, log_time, data, log_time)
        copier.counted(log_time)
    return rows.shape[0], ""


def recover_session(
    source: str | os.PathLike[str], output: str | os.PathLike[str]
) -> RecoveryReport:
    """Write every complete chunk of ``source`` into a new valid MCAP file ``output``.

    Raises
    ------
    SessionError
        If ``output`` exists or is ``source``, or the files cannot be read or written.
    BrokenSessionError
        If ``source`` is empty or not an MCAP file (nothing can be recovered).
    """
    source, output = Path(source), Path(output)
    if output.exists():
        raise SessionError(f"{output} exists; recover into a new file (--out another name)")
    try:
        stream = open(source, "rb")  # noqa: SIM115 - closed by the with-block just below
    except OSError as error:
        raise SessionError(f"cannot read {source}: {error}") from error
    with stream:
        size = os.fstat(stream.fileno()).st_size
        if size == 0:
            raise BrokenSessionError(source, "empty", "is empty (0 bytes): nothing to recover")
        if stream.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
            raise BrokenSessionError(
                source, "not_mcap", "is not an MCAP file (no MCAP magic): nothing to recover"
            )
        stream.seek(0)
        output.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{output.name}.", suffix=".tmp", dir=output.parent)
        tmp = Path(tmp_name)
        try:
            with os.fdopen(fd, "wb") as out:
                writer = Writer(out, compression=CompressionType.ZSTD)
                writer.start(profile="", library=_library(stream))
                copier = _Copier(writer)
                chunks, damaged, metadata, offset, complete, problem = _salvage(
                    stream, size, copier
                )
                journal_states, journal_problem = (
                    (0, "") if complete else _add_journal(source, copier)
                )
                writer.add_metadata(
                    META_RECOVERY,
                    {
                        "source": source.name,
                        "recovered_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
                        "complete": str(complete).lower(),
                        "chunks": str(chunks),
                        "damaged_chunks": str(damaged),
                        "messages": str(copier.messages),
                        "stopped_at_byte": str(offset),
                        "source_size": str(size),
                        "problem": problem,
                        "journal_states": str(journal_states),
                        "journal_problem": journal_problem,
                    },
                )
                writer.finish()
                out.flush()
                os.fsync(out.fileno())
            os.replace(tmp, output)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    return RecoveryReport(
        source=source,
        output=output,
        chunks=chunks,
        damaged_chunks=damaged,
        messages=copier.messages,
        metadata=metadata,
        stopped_at=offset,
        size=size,
        complete=complete,
        problem=problem,
        first_time_ns=copier.first,
        last_time_ns=copier.last,
        journal_states=journal_states,
        journal_problem=journal_problem,
    )


def _library(stream: IO[bytes]) -> str:
    """The source's header library, marked as recovered."""
    try:
        header = next(StreamReader(stream).records)
        library = header.library if isinstance(header, Header) else ""
    except _DAMAGE:
        library = ""
    finally:
        stream.seek(0)
    return f"{library} (recovered by dresscapture)".strip()
