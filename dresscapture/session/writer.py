"""Writing one session file while it is recorded.

The file is an MCAP file (``mcap`` package) with zstd-compressed, indexed chunks. Chunks are
closed by time — :meth:`SessionWriter.flush`, every ``chunk_interval`` seconds — not only by
size, so a writer killed at any moment (SIGKILL, or power loss after the last fsync) loses about
that interval: everything before the last complete chunk is recovered by
:func:`dresscapture.session.recover.recover_session`.

Write errors (a full disk above all) stop the writer: the file is truncated to the end of the
last complete record, an end record and a footer are appended when the space allows, and
:class:`SessionWriteError` (:class:`DiskFullError` for a full disk) says what happened. The
result is a valid MCAP file holding every complete chunk.

A :class:`SessionWriter` belongs to one thread (the recorder's writer thread); it is not
thread-safe.
"""

from __future__ import annotations

import datetime as dt
import errno
import fcntl
import functools
import json
import logging
import os
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.records import DataEnd, Footer, Metadata
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import MCAP0_MAGIC, CompressionType, IndexType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from dresscapture import __version__
from dresscapture.errors import SessionError
from dresscapture.robots.base import BackendInfo, GarmentState, RobotState, TimedPath
from dresscapture.session import foxglove as fg
from dresscapture.session import schemas as sc
from dresscapture.session.records import (
    KEYPOINT_NAMES,
    EndReason,
    EventKind,
    KeypointSet,
    RecordingStats,
    TrialInfo,
)

_log = logging.getLogger(__name__)

#: Metadata record names (the file format).
META_SESSION = "dresscapture.session"
META_TRIAL = "dresscapture.trial"
META_BACKEND = "dresscapture.backend"
META_KEYPOINTS = "dresscapture.keypoints"
META_RECORDING = "dresscapture.recording"
META_RECOVERY = "dresscapture.recovery"

_DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


class SessionWriteError(SessionError):
    """Writing a session file failed; the file keeps everything up to its last complete chunk."""


class DiskFullError(SessionWriteError):
    """The disk (or quota, or file-size limit) ran out while recording."""


@dataclass(frozen=True)
class WriterConfig:
    """How a session file is written."""

    chunk_interval: float = 0.02
    """Seconds between chunk closes (:meth:`SessionWriter.flush`); bounds what a killed writer
    loses."""
    chunk_size: int = 1 << 20
    """Also close a chunk once it holds this many uncompressed bytes."""
    fsync_interval: float = 1.0
    """fsync the file this often (on a thread of its own), s; bounds what a power loss
    loses."""
    viz_rate_hz: float = 20.0
    """Rate of the Foxglove channels (``/tf``, end-effector poses), Hz."""
    path_rate_hz: float = 10.0
    """Points per second of the end-effector paths drawn in ``/scene/paths``."""
    path_block: float = 5.0
    """Seconds of path per scene entity (see :func:`foxglove.path_segment`)."""
    path_update: float = 0.5
    """How often the newest path block is rewritten, s."""

    def __post_init__(self) -> None:
        for name in (
            "chunk_interval",
            "fsync_interval",
            "viz_rate_hz",
            "path_rate_hz",
            "path_block",
            "path_update",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.chunk_size < 1024:
            raise ValueError(f"chunk_size must be at least 1024 bytes, got {self.chunk_size}")


def _raise(error: OSError) -> None:
    raise error


class _Syncer:
    """fsyncs a file every ``interval`` seconds on its own thread.

    fsync can block for hundreds of milliseconds on a busy disk; done by the writer thread it
    would hold up chunk closes, and a kill meanwhile would lose all of that time.
    """

    def __init__(self, fd: int, interval: float) -> None:
        self.error: OSError | None = None
        self._fd = fd
        self._interval = interval
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name="dresscapture-fsync", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stopped.wait(self._interval):
            try:
                os.fsync(self._fd)
            except OSError as error:
                self.error = error
                return

    def stop(self) -> None:
        self._stopped.set()
        self._thread.join()


class _FileSink:
    """The file under the MCAP writer: remembers where the last complete write ended.

    The ``mcap`` writer hands over whole records in every ``write`` call, so the offset after a
    successful call is a record boundary; a failed call is undone by truncating back to it.
    """

    def __init__(self, path: Path) -> None:
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
        self.offset = 0
        self.good = 0
        try:  # held while recording: readers tell "being recorded" from "killed"
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            _log.warning("could not lock %s; listing may not tell it is being recorded", path)

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            self.offset += n
            view = view[n:]
        self.good = self.offset
        return len(data)

    def tell(self) -> int:
        return self.offset

    def flush(self) -> None:
        pass  # every write() already went to the OS

    def truncate(self, offset: int) -> None:
        os.ftruncate(self.fd, offset)
        os.lseek(self.fd, offset, os.SEEK_SET)
        self.offset = self.good = offset


@dataclass(frozen=True)
class ClockOrigin:
    """Maps the backend clock to MCAP log times (nanoseconds since the Unix epoch)."""

    backend_time: float
    unix_ns: int

    def log_time(self, backend_time: float) -> int:
        return self.unix_ns + round((backend_time - self.backend_time) * 1e9)


def backend_metadata(info: BackendInfo) -> dict[str, str]:
    """The ``dresscapture.backend`` record of a backend."""
    data = {
        "kind": info.kind,
        "control_rate_hz": repr(info.control_rate_hz),
        "library": info.library,
        "can_guide_by_targets": str(info.can_guide_by_targets).lower(),
        "arms": str(len(info.arms)),
    }
    for i, arm in enumerate(info.arms):
        data[f"arm{i}_name"] = arm.name
        data[f"arm{i}_serial"] = arm.serial or ""
        data[f"arm{i}_version"] = arm.version or ""
        data[f"arm{i}_base_pose"] = json.dumps(np.asarray(arm.base_pose).ravel().tolist())
    for key, value in info.extra.items():
        data[f"extra_{key}"] = str(value)
    return data


@functools.cache
def _schema_data(schema_name: str) -> bytes:
    """The serialized ``FileDescriptorSet`` of a topic's message (computed once per process)."""
    message = next(t.message for t in sc.TOPICS.values() if t.schema_name == schema_name)
    data: bytes = build_file_descriptor_set(message).SerializeToString()
    return data


def _pack(message: Any) -> bytes:
    data: bytes = message.SerializeToString()
    return data


class SessionWriter:
    """Write one session file; use as a context manager or call :meth:`close`."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        session_id: str,
        trial: TrialInfo,
        backend: BackendInfo,
        origin: ClockOrigin,
        config: WriterConfig | None = None,
    ) -> None:
        self.path = Path(path)
        self.config = config or WriterConfig()
        self.origin = origin
        self._backend = backend
        try:
            self._sink = _FileSink(self.path)
        except FileExistsError as error:
            raise SessionWriteError(
                f"{self.path} already exists; a session file is never overwritten"
            ) from error
        except OSError as error:
            raise SessionWriteError(
                f"cannot create {self.path} ({error.strerror}); check the store folder"
            ) from error
        self._closed = False
        self.error: SessionWriteError | None = None
        self.samples = 0
        self.max_gap = 0.0
        self.first_time: float | None = None
        self.last_time: float | None = None
        self._next_viz = -np.inf
        self._next_path = -np.inf
        self._path_points: list[list[list[float]]] = [[] for _ in backend.arms]
        self._path_block = 0
        self._block_start: float | None = None
        self._last_path_update = 0.0
        self._pose_topics = [sc.arm_pose_topic(i) for i in range(len(backend.arms))]
        self._ee_frames = [(fg.WORLD, fg.ee_frame(i)) for i in range(len(backend.arms))]
        self._set_static_frames(None)
        self._mcap = Writer(
            self._sink,  # type: ignore[arg-type]  # a file-like object with write/tell/flush
            chunk_size=self.config.chunk_size,
            compression=CompressionType.ZSTD,
            index_types=IndexType.ALL,
        )
        self._channels: dict[str, int] = {}
        try:
            self._guard(self._start, session_id, trial)
        except SessionWriteError:  # nothing recorded yet: leave no half-made file behind
            os.close(self._sink.fd)
            self.path.unlink(missing_ok=True)
            raise
        self._state_channel = self._channels[sc.ROBOT_STATE]
        self._syncer = _Syncer(self._sink.fd, self.config.fsync_interval)

    # -- setup -------------------------------------------------------------------------------

    def _start(self, session_id: str, trial: TrialInfo) -> None:
        self._mcap.start(profile="", library=f"dresscapture {__version__}")
        schema_ids: dict[str, int] = {}
        for topic in sc.TOPICS.values():
            name = topic.schema_name
            if name not in schema_ids:
                data = _schema_data(name)
                schema_ids[name] = self._mcap.register_schema(name, SchemaEncoding.Protobuf, data)
            self._channels[topic.name] = self._mcap.register_channel(
                topic.name, MessageEncoding.Protobuf, schema_ids[name]
            )
        created = dt.datetime.fromtimestamp(self.origin.unix_ns / 1e9, dt.UTC)
        self._mcap.add_metadata(
            META_SESSION,
            {
                "format_version": str(sc.FORMAT_VERSION),
                "schema_package": sc.PACKAGE,
                "session_id": session_id,
                "software_version": __version__,
                "created_at": created.isoformat(),
                "clock_origin_unix_ns": str(self.origin.unix_ns),
                "clock_origin_backend_s": repr(self.origin.backend_time),
            },
        )
        self._mcap.add_metadata(META_TRIAL, trial.to_metadata())
        self._mcap.add_metadata(META_BACKEND, backend_metadata(self._backend))
        os.fsync(self._sink.fd)

    def _guard(self, func: Any, *args: Any) -> None:
        """Run a write; turn an OSError into a :class:`SessionWriteError` and stop writing."""
        if self.error is not None:
            raise self.error
        if self._closed:
            raise SessionWriteError(f"{self.path.name} is already closed")
        try:
            func(*args)
        except OSError as error:
            at = f"t = {self.last_time:.3f} s" if self.last_time is not None else "the start"
            if error.errno in _DISK_FULL_ERRNOS:
                self.error = DiskFullError(
                    f"the disk holding {self.path.parent} is full ({error.strerror}); recording "
                    f"stopped at {at} and {self.path.name} keeps everything up to its last "
                    "complete chunk. Free some space (or record into another --store) and "
                    "record again."
                )
            else:
                self.error = SessionWriteError(
                    f"writing {self.path} failed at {at}: {error}; the file keeps everything "
                    "up to its last complete chunk. Check the disk, then record again."
                )
            raise self.error from error

    def _put(self, topic: str, log_time: int, data: bytes, sequence: int = 0) -> None:
        self._mcap.add_message(self._channels[topic], log_time, data, log_time, sequence)

    # -- messages ----------------------------------------------------------------------------

    def write_state(self, state: RobotState) -> None:
        """One control cycle of both arms (and, decimated, its Foxglove view)."""
        self._guard(self._write_state, state)

    def _write_state(self, state: RobotState) -> None:
        t = state.time
        log_time = self.origin.log_time(t)
        message = sc.RobotStateMsg(seq=state.seq, time=t)
        add = message.arms.add
        for i, arm in enumerate(state.arms):
            add(
                arm=i,
                q=arm.q.tolist(),
                dq=arm.dq.tolist(),
                tau=arm.tau.tolist(),
                ee_pose=arm.ee_pose.T.ravel().tolist(),  # column-major
                gripper_width=arm.gripper_width,
            )
        self._mcap.add_message(
            self._state_channel,
            log_time,
            message.SerializeToString(),
            log_time,
            state.seq & 0xFFFFFFFF,
        )
        if self.last_time is not None:
            self.max_gap = max(self.max_gap, t - self.last_time)
        else:
            self.first_time = t
        self.last_time = t
        self.samples += 1
        if t >= self._next_viz:
            self._next_viz = t + 1.0 / self.config.viz_rate_hz
            self._write_viz(state, log_time)
        if t >= self._next_path:
            self._next_path = t + 1.0 / self.config.path_rate_hz
            self._extend_paths(state, log_time)

    def _write_viz(self, state: RobotState, log_time: int) -> None:
        rotations = [arm.ee_pose[:3, :3] for arm in state.arms]
        positions = [arm.ee_pose[:3, 3].tolist() for arm in state.arms]
        quats = fg.quaternions_xyzw(np.array(rotations))
        transforms = fg.frame_transforms(
            log_time,
            self._static_frames + self._ee_frames,
            self._static_positions + positions,
            self._static_quats + quats,
        )
        self._put("/tf", log_time, _pack(transforms))
        for topic, position, quat in zip(self._pose_topics, positions, quats, strict=True):
            self._put(topic, log_time, _pack(fg.pose_in_frame(log_time, position, quat)))

    def _set_static_frames(self, keypoints: KeypointSet | None) -> None:
        """Frames that do not move: arm bases and, once known, the dressing frame."""
        frames = [(fg.WORLD, fg.base_frame(i)) for i in range(len(self._backend.arms))]
        poses = [np.asarray(info.base_pose) for info in self._backend.arms]
        if keypoints is not None:
            frames.append((fg.WORLD, fg.DRESSING_FRAME))
            poses.append(fg.dressing_frame_transform(keypoints))
        self._static_frames = frames
        self._static_positions = [pose[:3, 3].tolist() for pose in poses]
        self._static_quats = fg.quaternions_xyzw(np.array([pose[:3, :3] for pose in poses]))

    def _extend_paths(self, state: RobotState, log_time: int) -> None:
        if self._block_start is None:
            self._block_start = self._last_path_update = state.time
        for i, arm in enumerate(state.arms):
            self._path_points[i].append(arm.ee_position.tolist())
        new_block = state.time - self._block_start >= self.config.path_block
        if new_block or state.time - self._last_path_update >= self.config.path_update:
            self._last_path_update = state.time
            for i, points in enumerate(self._path_points):
                if len(points) >= 2:
                    segment = fg.path_segment(log_time, i, self._path_block, np.array(points))
                    self._put("/scene/paths", log_time, _pack(segment))
        if new_block:
            self._path_block += 1
            self._block_start = state.time
            self._path_points = [points[-1:] for points in self._path_points]

    def write_event(
        self, time_s: float, kind: EventKind, message: str = "", **fields: object
    ) -> None:
        """An event on ``/events`` (extra ``fields`` are stored as text key/value pairs)."""

        def write() -> None:
            event = sc.EventMsg(time=time_s, kind=kind.value, message=message)
            for key, value in fields.items():
                event.fields.add(key=key, value=str(value))
            self._put("/events", self.origin.log_time(time_s), event.SerializeToString())

        self._guard(write)

    def write_keypoints(self, keypoints: KeypointSet, time_s: float) -> None:
        """The keypoints, ψ and dressing frame (channel, metadata record and 3-D scene)."""
        self._guard(self._write_keypoints, keypoints, time_s)

    def _write_keypoints(self, keypoints: KeypointSet, time_s: float) -> None:
        log_time = self.origin.log_time(time_s)
        message = sc.KeypointSetMsg(
            time=time_s,
            psi=keypoints.psi,
            forearm_length=float(np.linalg.norm(keypoints.frame.v_fore)),
            upper_arm_length=float(np.linalg.norm(keypoints.frame.v_upper)),
        )
        for name in KEYPOINT_NAMES:
            kp = getattr(keypoints, name)
            target = getattr(message, name)
            target.name, target.method, target.time = kp.name, kp.method, kp.time
            target.arm = -1 if kp.arm is None else kp.arm
            target.position.x, target.position.y, target.position.z = kp.position.tolist()
            offset = kp.tool_offset.tolist()
            target.tool_offset.x, target.tool_offset.y, target.tool_offset.z = offset
        frame = fg.dressing_frame_transform(keypoints)
        quat = fg.quaternions_xyzw(frame[None, :3, :3])[0]
        message.frame.CopyFrom(fg.pose_in_frame(log_time, frame[:3, 3].tolist(), quat).pose)
        self._put("/keypoints", log_time, message.SerializeToString())
        self._put("/scene/arm", log_time, _pack(fg.arm_scene(log_time, keypoints)))
        self._mcap.add_metadata(META_KEYPOINTS, keypoints.to_metadata())
        self._set_static_frames(keypoints)

    def write_garment(self, garment: GarmentState) -> None:
        """The twin's garment state (channel and armscye ring in the 3-D scene)."""

        def write() -> None:
            log_time = self.origin.log_time(garment.time)
            message = sc.GarmentStateMsg(
                time=garment.time, fell_off=garment.fell_off, held=list(garment.held)
            )
            for x, y, z in np.asarray(garment.armscye, dtype=np.float64).tolist():
                message.armscye.add(x=x, y=y, z=z)
            self._put("/garment", log_time, message.SerializeToString())
            if len(garment.armscye) >= 2:
                self._put(
                    "/scene/garment", log_time, _pack(fg.garment_scene(log_time, garment.armscye))
                )

        self._guard(write)

    def write_path(self, time_s: float, path: TimedPath, source: str) -> None:
        """The path a replay executes (``/path/generated`` and a line per arm in the scene)."""

        def write() -> None:
            log_time = self.origin.log_time(time_s)
            message = sc.GeneratedPathMsg(time=time_s, source=source, times=path.times.tolist())
            for arm in path.arms:
                entry = message.arms.add(arm=arm)
                for x, y, z in path.positions_of(arm).tolist():
                    entry.positions.add(x=x, y=y, z=z)
            self._put("/path/generated", log_time, message.SerializeToString())
            lines = [(arm, path.positions_of(arm)) for arm in path.arms]
            self._put("/scene/paths", log_time, _pack(fg.generated_path_scene(log_time, lines)))

        self._guard(write)

    def write_status(self, time_s: float, counters: Mapping[str, float]) -> None:
        """Recording counters on ``/capture/status`` (fields of ``CaptureStatus``)."""
        message = sc.CaptureStatusMsg(time=time_s, **counters)
        self._guard(self._put, "/capture/status", self.origin.log_time(time_s), _pack(message))

    # -- chunks, durability, end -------------------------------------------------------------

    def flush(self) -> None:
        """Close the open chunk: everything written so far is then recoverable after a kill.
        The recorder calls it every ``chunk_interval``."""
        self._guard(self._mcap.flush)
        if self._syncer.error is not None:  # e.g. ENOSPC reported at writeback
            self._guard(_raise, self._syncer.error)

    def close(self, stats: RecordingStats) -> None:
        """Write the end record and the summary, fsync and close. Safe to call twice.

        After a write error the file is cut back to its last complete record and closed with
        an end record and a footer (without summary) when there is room for them.
        """
        if self._closed:
            return
        self._syncer.stop()
        try:
            if self.error is None:
                self._guard(self._mcap.flush)  # the last chunk first: kept even if the end fails
                before = self._sink.good
                try:
                    self._guard(self._mcap.add_metadata, META_RECORDING, stats.to_metadata())
                    self._guard(self._mcap.finish)
                    os.fsync(self._sink.fd)
                except SessionWriteError:
                    self._sink.truncate(before)
                    raise
            else:
                self._finish_after_error(stats)
        except SessionWriteError:
            self._finish_after_error(stats)
        finally:
            self._closed = True
            os.close(self._sink.fd)
            _fsync_dir(self.path.parent)

    def _finish_after_error(self, stats: RecordingStats) -> None:
        error = self.error
        ended = EndReason.DISK_FULL if isinstance(error, DiskFullError) else EndReason.WRITE_ERROR
        if stats.ended in (EndReason.DISK_FULL, EndReason.WRITE_ERROR, EndReason.BACKEND_ERROR):
            ended = stats.ended
        end = RecordingStats(
            ended=ended,
            message=str(error) if error else stats.message,
            samples=stats.samples,
            dropped_queue=stats.dropped_queue,
            missing_cycles=stats.missing_cycles,
            max_gap=stats.max_gap,
            duration=stats.duration,
            writer_cpu=stats.writer_cpu,
        )
        good = self._sink.good
        self._sink.truncate(good)
        builder = RecordBuilder()
        Metadata(name=META_RECORDING, metadata=end.to_metadata()).write(builder)
        DataEnd(data_section_crc=0).write(builder)
        Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(builder)
        try:
            self._sink.write(builder.end() + MCAP0_MAGIC)
            os.fsync(self._sink.fd)
        except OSError as tail_error:
            self._sink.truncate(good)
            _log.error(
                "%s: no room for the end record (%s); the file ends after its last complete "
                "chunk — `dresscapture sessions recover` rebuilds it",
                self.path.name,
                tail_error,
            )


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
