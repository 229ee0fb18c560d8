"""Helpers for the session tests: real session files written through the real writer.

States are the protocol's own value types, built from seeded arrays, so files are written in a
tight loop without waiting for a 1 kHz clock (the recorder tests cover the real-time path).
"""

from __future__ import annotations

import io
import struct
import time
from pathlib import Path

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.reader import SeekingReader
from mcap.records import Chunk, MessageIndex

from dresscapture.robots.base import ArmInfo, ArmState, BackendInfo, RobotState
from dresscapture.robots.synthetic_driver import synthetic_posture
from dresscapture.session.keypoints import KeypointSet
from dresscapture.session.metadata import ClockOrigin
from dresscapture.session.records import (
    EndReason,
    EventKind,
    Garment,
    RecordingStats,
    Subject,
    TrialInfo,
)
from dresscapture.session.writer import SessionWriter, WriterConfig


def _base(y: float) -> np.ndarray:
    pose = np.eye(4)
    pose[1, 3] = y
    return pose


BACKEND = BackendInfo(
    kind="real",
    control_rate_hz=1000.0,
    arms=(
        ArmInfo("left", np.eye(4), serial="295341-1325480", version="5.7.2"),
        ArmInfo("right", _base(0.9), serial="295341-1325481", version="5.7.2"),
    ),
    library="franky 1.0.0",
    extra={"host0": "172.16.0.2"},
)


def make_states(n: int, seed: int = 0, start_seq: int = 0) -> list[RobotState]:
    """``n`` consecutive control cycles of two arms moving smoothly (seeded)."""
    rng = np.random.default_rng(seed)
    states = []
    phase = rng.uniform(0, 2 * np.pi, size=(2, 7))
    for k in range(n):
        seq = start_seq + k
        t = seq / 1000.0
        arms = []
        for a in range(2):
            q = np.sin(t + phase[a])
            angle = 0.3 * np.sin(t + a)
            pose = np.eye(4)
            pose[:3, :3] = [
                [np.cos(angle), -np.sin(angle), 0],
                [np.sin(angle), np.cos(angle), 0],
                [0, 0, 1],
            ]
            pose[:3, 3] = [0.4 + 0.1 * np.sin(t), (-0.3 if a == 0 else 0.3) + 0.05 * t, 0.4]
            arms.append(
                ArmState(
                    q=q,
                    dq=np.cos(t + phase[a]),
                    tau=rng.normal(size=7),
                    ee_pose=pose,
                    gripper_width=0.04 + 0.001 * a,
                )
            )
        states.append(RobotState(seq=seq, time=t, arms=tuple(arms)))
    return states


def trial(garment: str = "tight", operator: str = "ana", kind: str = "demonstration") -> TrialInfo:
    return TrialInfo(
        garment=Garment(kind=garment, armscye_circumference=0.31, name="M"),  # type: ignore[arg-type]
        subject=Subject(id="S07", forearm_length=0.26, upper_arm_length=0.3),
        operator=operator,
        kind=kind,  # type: ignore[arg-type]
    )


def keypoints(seed: int = 0) -> KeypointSet:
    return KeypointSet.from_points(*synthetic_posture(seed), method="typed")


def open_writer(
    path: Path,
    *,
    garment: str = "tight",
    config: WriterConfig | None = None,
    session_id: str | None = None,
    created_ns: int | None = None,
    journal: bool = False,
) -> SessionWriter:
    """A :class:`SessionWriter` on ``path`` for the test trial and backend."""
    return SessionWriter(
        path,
        session_id=session_id or path.stem,
        trial=trial(garment),
        backend=BACKEND,
        origin=ClockOrigin(backend_time=0.0, unix_ns=created_ns or time.time_ns()),
        config=config,
        journal=journal,
    )


def write_session(
    path: Path,
    n: int = 500,
    *,
    seed: int = 0,
    garment: str = "tight",
    with_keypoints: bool = True,
    ended: EndReason = EndReason.COMPLETED,
    flush_every: int = 25,
    config: WriterConfig | None = None,
    session_id: str | None = None,
    created_ns: int | None = None,
) -> list[RobotState]:
    """Write a closed session file of ``n`` cycles; returns the states written."""
    states = make_states(n, seed)
    writer = open_writer(
        path, garment=garment, config=config, session_id=session_id, created_ns=created_ns
    )
    writer.write_event(0.0, EventKind.START, "recording")
    for k, state in enumerate(states):
        writer.write_state(state)
        if with_keypoints and k == n // 5:
            writer.write_keypoints(keypoints(seed), state.time)
            writer.write_event(state.time, EventKind.KEYPOINTS_SET)
        if k == n // 2:
            writer.write_event(state.time, EventKind.DEMONSTRATION_START)
        if (k + 1) % flush_every == 0:
            writer.flush()
    writer.write_event(states[-1].time, EventKind.STOP)
    writer.close(
        RecordingStats(
            ended=ended,
            message="",
            samples=n,
            dropped_queue=0,
            missing_cycles=0,
            max_gap=writer.max_gap,
            duration=states[-1].time - states[0].time,
            writer_cpu=0.0,
        )
    )
    return states


def write_demo_session(
    path: Path, seed: int, n: int = 1500, kind: str = "demonstration", garment: str = "tight"
) -> None:
    """A session made from the synthetic dresser's path (keypoints included); ``kind`` is the
    trial's (a ``"replay"`` looks the same, and is told apart by its metadata alone)."""
    from dresscapture.robots.synthetic_driver import SyntheticDresser

    dresser = SyntheticDresser.for_seed(seed)
    points = dresser.path(np.linspace(0.0, 1.0, n))
    template = make_states(n, seed)
    writer = SessionWriter(
        path,
        session_id=path.stem,
        trial=trial(garment, kind=kind),
        backend=BACKEND,
        origin=ClockOrigin(backend_time=0.0, unix_ns=time.time_ns()),
    )
    frame = dresser.frame
    writer.write_keypoints(
        KeypointSet.from_points(frame.wrist, frame.elbow, frame.shoulder, method="scripted"), 0.0
    )
    writer.write_event(0.0, EventKind.KEYPOINTS_SET)
    writer.write_event(0.0, EventKind.DEMONSTRATION_START)
    for k, state in enumerate(template):
        arms = []
        for a, arm in enumerate(state.arms):
            pose = arm.ee_pose.copy()
            pose[:3, 3] = points[k, a]
            arms.append(ArmState(arm.q, arm.dq, arm.tau, pose, arm.gripper_width))
        writer.write_state(RobotState(state.seq, state.time, tuple(arms)))
        if (k + 1) % 20 == 0:
            writer.flush()
    writer.write_event(template[-1].time, EventKind.DEMONSTRATION_END)
    writer.close(RecordingStats(EndReason.COMPLETED, "", n, 0, 0, 0.001, template[-1].time, 0.0))


#: A session file as the writer before foxglove-sdk wrote it (the ``mcap`` package, chunk and
#: metadata indexes, no message indexes): 150 cycles, keypoints, events; made by
#: ``write_session(path, 150, seed=5, flush_every=50)`` of that version.
OLD_WRITER_FILE = Path(__file__).parent / "data" / "old-writer.mcap"


def _records(data: bytes, start: int) -> list[tuple[int, Chunk | MessageIndex]]:
    """The chunk and message index records in ``data`` (read at file offset ``start``)."""
    out: list[tuple[int, Chunk | MessageIndex]] = []
    offset = 0
    while offset < len(data):
        opcode, length = struct.unpack_from("<BQ", data, offset)
        content = ReadDataStream(io.BytesIO(data[offset + 9 : offset + 9 + length]))
        kind = {0x06: Chunk, 0x07: MessageIndex}[opcode]
        out.append((start + offset, kind.read(content)))
        offset += 9 + length
    assert offset == len(data), "the chunk index's lengths end at a record boundary"
    return out


def check_message_indexes(path: Path) -> int:
    """Assert that every chunk of ``path`` is followed by a message index for each channel it
    holds, and that every index entry points at a message of that channel with that log time
    (and every message is indexed); returns the number of chunks.

    Read through mcap's Python reader (summary, chunk index, records), while the messages'
    positions inside each chunk come from walking the decompressed chunk record by record.
    """
    with open(path, "rb") as stream:
        summary = SeekingReader(stream).get_summary()
        assert summary is not None, f"{path.name} has no summary section"
        assert summary.chunk_indexes, f"{path.name} has no chunk index"
        for chunk_index in summary.chunk_indexes:
            stream.seek(chunk_index.chunk_start_offset)
            size = chunk_index.chunk_length + chunk_index.message_index_length
            records = _records(stream.read(size), chunk_index.chunk_start_offset)
            (_, chunk), *rest = records
            assert isinstance(chunk, Chunk)
            indexes = {r.channel_id: r for _, r in rest if isinstance(r, MessageIndex)}
            assert len(indexes) == len(rest), "only message indexes follow a chunk"
            offsets = {r.channel_id: at for at, r in rest}
            assert offsets == chunk_index.message_index_offsets, "the chunk index points at them"
            data = chunk.data
            if chunk.compression == "zstd":
                data = zstandard.ZstdDecompressor().decompress(
                    data, max_output_size=chunk.uncompressed_size
                )
            else:
                assert chunk.compression == "", chunk.compression
            messages: dict[int, tuple[int, int]] = {}
            offset = 0
            while offset < len(data):
                opcode, length = struct.unpack_from("<BQ", data, offset)
                if opcode == 0x05:  # Message: channel id, sequence, log time, ...
                    channel_id, _, log_time = struct.unpack_from("<HIQ", data, offset + 9)
                    messages[offset] = (channel_id, log_time)
                offset += 9 + length
            indexed = {
                entry_offset: (channel_id, log_time)
                for channel_id, index in indexes.items()
                for log_time, entry_offset in index.records
            }
            assert indexed == messages, (
                f"message index of chunk at {chunk_index.chunk_start_offset}"
            )
    return len(summary.chunk_indexes)
