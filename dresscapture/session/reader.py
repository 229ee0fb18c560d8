"""Reading session files: a cheap summary for listing, the whole recording for training/export.

:func:`read_summary` reads only the MCAP footer, summary section and metadata records (a few
seeks, no chunk is decompressed), so listing a store does not read the recordings.
:func:`read_session` decodes every message into arrays.

Files that are not sessions of this format raise :class:`BrokenSessionError`, whose ``kind``
names what is wrong (``empty``, ``not_mcap``, ``truncated``, ``recording``, ``corrupt``,
``not_session``, ``wrong_schema``, ``newer_format``) and whose message says what to do.
"""

from __future__ import annotations

import datetime as dt
import fcntl
import os
import struct
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Literal

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import MCAP0_MAGIC
from numpy.typing import NDArray

from dresscapture.errors import DresscaptureError, SessionError
from dresscapture.session import schemas as sc
from dresscapture.session.records import (
    EndReason,
    EventKind,
    KeypointSet,
    RecordingStats,
    TrialInfo,
)
from dresscapture.session.writer import (
    META_BACKEND,
    META_KEYPOINTS,
    META_RECORDING,
    META_RECOVERY,
    META_SESSION,
    META_TRIAL,
)

FloatArray = NDArray[np.float64]
BrokenKind = Literal[
    "empty",
    "not_mcap",
    "truncated",
    "recording",
    "corrupt",
    "not_session",
    "wrong_schema",
    "newer_format",
]


class BrokenSessionError(SessionError):
    """A file in a store that cannot be used as a session; ``kind`` says why."""

    def __init__(self, path: Path, kind: BrokenKind, detail: str) -> None:
        super().__init__(f"{path.name} {detail}")
        self.path = path
        self.kind: BrokenKind = kind


def _recover_hint(path: Path) -> str:
    return f"`dresscapture sessions recover {path} --out FILE`"


def is_being_written(path: Path) -> bool:
    """True while a :class:`SessionWriter` holds the file (its lock dies with the process)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        os.close(fd)
    return False


def check_file(path: Path, stream: IO[bytes]) -> None:
    """Raise :class:`BrokenSessionError` unless ``stream`` starts and ends like a closed MCAP."""
    size = os.fstat(stream.fileno()).st_size
    if size == 0:
        raise BrokenSessionError(path, "empty", "is empty (0 bytes): nothing was recorded")
    stream.seek(0)
    if stream.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
        raise BrokenSessionError(
            path, "not_mcap", "is not an MCAP file (no MCAP magic at its start)"
        )
    stream.seek(max(0, size - len(MCAP0_MAGIC)))
    if size < 2 * len(MCAP0_MAGIC) or stream.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
        if is_being_written(path):
            raise BrokenSessionError(path, "recording", "is being recorded right now")
        raise BrokenSessionError(
            path,
            "truncated",
            "ends without an MCAP footer (its writer was killed, or the file was cut); "
            f"rebuild it with {_recover_hint(path)}",
        )


@dataclass(frozen=True)
class SessionSummary:
    """What a session is, from its metadata and MCAP summary (no recording decoded)."""

    path: Path
    session_id: str
    format_version: int
    created_at: dt.datetime
    software_version: str
    trial: TrialInfo
    backend: Mapping[str, str]
    keypoints: KeypointSet | None
    stats: RecordingStats | None
    """``None`` when the file has no end record (recovered after its writer was killed)."""
    message_counts: Mapping[str, int]
    recovery: Mapping[str, str] | None = None

    @property
    def ended(self) -> EndReason:
        return self.stats.ended if self.stats is not None else EndReason.INTERRUPTED

    @property
    def psi(self) -> float | None:
        return None if self.keypoints is None else self.keypoints.psi

    @property
    def samples(self) -> int:
        return self.message_counts.get(sc.ROBOT_STATE, 0)


def _check_channels(
    path: Path, channels: Mapping[int, Channel], schemas: Mapping[int, Schema]
) -> None:
    for channel in channels.values():
        topic = sc.TOPICS.get(channel.topic)
        if topic is None:
            continue  # extra channels are allowed
        schema = schemas.get(channel.schema_id)
        found = f"{schema.encoding}:{schema.name}" if schema else "no schema"
        expected = f"protobuf:{topic.schema_name}"
        if found != expected or channel.message_encoding != "protobuf":
            raise BrokenSessionError(
                path,
                "wrong_schema",
                f"has channel {channel.topic} with {found}, expected {expected}: it is not a "
                "session of this format",
            )


def _check_session(path: Path, metadata: Mapping[str, Mapping[str, str]]) -> None:
    session = metadata.get(META_SESSION)
    if session is None:
        raise BrokenSessionError(
            path,
            "not_session",
            f"is an MCAP file but not a dresscapture session (no '{META_SESSION}' metadata record)",
        )
    try:
        version = int(session.get("format_version", ""))
    except ValueError as error:
        raise BrokenSessionError(
            path, "corrupt", f"has an invalid format version ({error}); it cannot be used"
        ) from error
    if version > sc.FORMAT_VERSION:
        raise BrokenSessionError(
            path,
            "newer_format",
            f"uses session format {version}, newer than this dresscapture reads "
            f"({sc.FORMAT_VERSION}); upgrade dresscapture",
        )


def _summary_from(
    path: Path, metadata: Mapping[str, Mapping[str, str]], counts: Mapping[str, int]
) -> SessionSummary:
    session = metadata[META_SESSION]
    try:
        version = int(session["format_version"])
        keypoints = metadata.get(META_KEYPOINTS)
        recording = metadata.get(META_RECORDING)
        return SessionSummary(
            path=path,
            session_id=session["session_id"],
            format_version=version,
            created_at=dt.datetime.fromisoformat(session["created_at"]),
            software_version=session.get("software_version", ""),
            trial=TrialInfo.from_metadata(metadata.get(META_TRIAL, {})),
            backend=dict(metadata.get(META_BACKEND, {})),
            keypoints=KeypointSet.from_metadata(keypoints) if keypoints else None,
            stats=RecordingStats.from_metadata(recording) if recording else None,
            message_counts=dict(counts),
            recovery=metadata.get(META_RECOVERY),
        )
    except (DresscaptureError, KeyError, ValueError) as error:
        raise BrokenSessionError(
            path, "corrupt", f"has invalid session metadata ({error}); it cannot be used"
        ) from error


def read_summary(path: str | os.PathLike[str]) -> SessionSummary:
    """The summary of a session file without decoding its recording.

    Raises
    ------
    BrokenSessionError
        If the file is empty, not MCAP, unfinished, corrupt, not a session, or of another
        schema or a newer format.
    """
    path = Path(path)
    try:
        with open(path, "rb") as stream:
            check_file(path, stream)
            stream.seek(0)
            reader = SeekingReader(stream)
            summary = reader.get_summary()
            if summary is None:  # closed after a write error: a footer without a summary
                return _summary_by_scan(path, stream)
            metadata = {m.name: m.metadata for m in reader.iter_metadata()}
            _check_session(path, metadata)
            _check_channels(path, summary.channels, summary.schemas)
            stats = summary.statistics
            per_channel = stats.channel_message_counts if stats else {}
            counts = {
                channel.topic: per_channel.get(cid, 0) for cid, channel in summary.channels.items()
            }
    except BrokenSessionError:
        raise
    except OSError as error:
        raise SessionError(f"cannot read {path}: {error}") from error
    except (McapError, ValueError, struct.error, UnicodeDecodeError, KeyError) as error:
        raise BrokenSessionError(
            path, "corrupt", f"is corrupt ({error}); {_recover_hint(path)} salvages what it can"
        ) from error
    return _summary_from(path, metadata, counts)


def _summary_by_scan(path: Path, stream: IO[bytes]) -> SessionSummary:
    stream.seek(0)
    metadata: dict[str, dict[str, str]] = {}
    counts: dict[int, int] = {}
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    for record in StreamReader(stream).records:
        if isinstance(record, Message):
            counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
        elif isinstance(record, Metadata):
            metadata[record.name] = record.metadata
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Schema):
            schemas[record.id] = record
    _check_session(path, metadata)
    _check_channels(path, channels, schemas)
    topic_counts = {channels[c].topic: n for c, n in counts.items() if c in channels}
    return _summary_from(path, metadata, topic_counts)


@dataclass(frozen=True)
class ArmSeries:
    """One arm's recorded states, one row per control cycle.

    Attributes: ``seq`` (N,) int, ``time`` (N,) s, ``q``/``dq``/``tau`` (N, 7) in rad, rad/s,
    N m, ``ee_pose`` (N, 4, 4) world transforms, ``gripper_width`` (N,) m.
    """

    seq: NDArray[np.int64]
    time: FloatArray
    q: FloatArray
    dq: FloatArray
    tau: FloatArray
    ee_pose: FloatArray
    gripper_width: FloatArray

    @property
    def ee_position(self) -> FloatArray:
        """End-effector positions in world, (N, 3), m."""
        return self.ee_pose[:, :3, 3]

    def __len__(self) -> int:
        return int(self.seq.size)


@dataclass(frozen=True)
class Event:
    """One ``/events`` message."""

    time: float
    kind: str
    message: str
    fields: Mapping[str, str]


@dataclass(frozen=True)
class Session:
    """A whole session: summary, both arms' series, events and garment states."""

    summary: SessionSummary
    arms: tuple[ArmSeries, ...]
    events: tuple[Event, ...]
    garment_times: FloatArray
    """Times of the garment states, (M,) s (empty when the backend has no garment)."""
    garment_armscye: tuple[FloatArray, ...]
    """Armscye points of each garment state, each (K, 3) m."""

    def event_times(self, kind: EventKind) -> list[float]:
        return [e.time for e in self.events if e.kind == kind.value]

    def demonstration_span(self) -> tuple[float, float]:
        """Backend-time span of the demonstration, s.

        From the ``demonstration_start`` to the ``demonstration_end`` event when present, else
        from the keypoints being set (the motion before it is the measuring of the arm) to the
        end of the recording.
        """
        times = self.arms[0].time
        if times.size == 0:
            raise SessionError(f"{self.summary.path.name} holds no robot states")
        start = self.event_times(EventKind.DEMONSTRATION_START)
        end = self.event_times(EventKind.DEMONSTRATION_END)
        keypoints = self.event_times(EventKind.KEYPOINTS_SET)
        t0 = start[-1] if start else (keypoints[-1] if keypoints else float(times[0]))
        later_ends = [t for t in end if t > t0]
        t1 = later_ends[0] if later_ends else float(times[-1])
        return t0, t1


def _arm_series(rows: list[Any], arm: int) -> ArmSeries:
    """One arm's series from decoded ``RobotState`` messages."""
    n = len(rows)
    seq = np.fromiter((m.seq for m in rows), dtype=np.int64, count=n)
    time = np.fromiter((m.time for m in rows), dtype=np.float64, count=n)
    try:
        arms = [m.arms[arm] for m in rows]

        def stack(field: str, width: int) -> FloatArray:
            flat = np.fromiter(
                (v for a in arms for v in getattr(a, field)), dtype=np.float64, count=n * width
            )
            return flat.reshape(n, width)

        pose = stack("ee_pose", 16).reshape(n, 4, 4).transpose(0, 2, 1)  # column-major in file
        return ArmSeries(
            seq=seq,
            time=time,
            q=stack("q", 7),
            dq=stack("dq", 7),
            tau=stack("tau", 7),
            ee_pose=np.ascontiguousarray(pose),
            gripper_width=np.fromiter((a.gripper_width for a in arms), np.float64, count=n),
        )
    except (IndexError, ValueError) as error:
        raise SessionError(f"robot states of inconsistent size ({error})") from error


def _messages(stream: IO[bytes], topics: list[str]) -> Iterator[tuple[str, bytes]]:
    reader = SeekingReader(stream)
    for _, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
        yield channel.topic, message.data


def read_session(
    path: str | os.PathLike[str], progress: Callable[[int], None] | None = None
) -> Session:
    """Decode a whole session. ``progress`` is called with the number of messages read so far
    (every 10 000 messages), for progress bars.

    Raises
    ------
    BrokenSessionError
        As :func:`read_summary`.
    """
    summary = read_summary(path)
    n_arms = int(summary.backend.get("arms", "2") or 2)
    rows: list[Any] = []
    events: list[Event] = []
    garment_times: list[float] = []
    armscye: list[FloatArray] = []
    decode_state = sc.RobotStateMsg.FromString
    try:
        with open(summary.path, "rb") as stream:
            topics = [sc.ROBOT_STATE, "/events", "/garment"]
            for count, (topic, data) in enumerate(_messages(stream, topics), start=1):
                if topic == sc.ROBOT_STATE:
                    rows.append(decode_state(data))
                elif topic == "/events":
                    e = sc.EventMsg.FromString(data)
                    fields = {kv.key: kv.value for kv in e.fields}
                    events.append(Event(e.time, e.kind, e.message, fields))
                else:
                    g = sc.GarmentStateMsg.FromString(data)
                    garment_times.append(g.time)
                    armscye.append(np.array([[p.x, p.y, p.z] for p in g.armscye]).reshape(-1, 3))
                if progress is not None and count % 10_000 == 0:
                    progress(count)
    except (McapError, ValueError, struct.error) as error:
        raise BrokenSessionError(
            summary.path, "corrupt", f"cannot be decoded ({error}); {_recover_hint(summary.path)}"
        ) from error
    arms = tuple(_arm_series(rows, arm) for arm in range(n_arms))
    return Session(
        summary=summary,
        arms=arms,
        events=tuple(sorted(events, key=lambda e: e.time)),
        garment_times=np.asarray(garment_times, dtype=np.float64),
        garment_armscye=tuple(armscye),
    )
