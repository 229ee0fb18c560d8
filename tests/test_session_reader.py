"""Reading sessions: every kind of broken file is named, never misread."""

from __future__ import annotations

import time

import pytest
from mcap.writer import Writer

from dresscapture.session.metadata import META_SESSION, ClockOrigin
from dresscapture.session.reader import read_session
from dresscapture.session.records import EventKind
from dresscapture.session.summary import BrokenSessionError, read_summary
from dresscapture.session.writer import SessionWriter
from tests.session_files import BACKEND, trial, write_session


def _mcap(path, *, metadata=None, schema_name="foo.Bar", topic="/robot/state"):
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema(schema_name, "protobuf", b"")
        channel = writer.register_channel(topic, "protobuf", schema)
        writer.add_message(channel, 1, b"", 1)
        if metadata is not None:
            writer.add_metadata(META_SESSION, metadata)
        writer.finish()


SESSION_META = {
    "format_version": "1",
    "session_id": "x",
    "created_at": "2025-01-01T00:00:00+00:00",
}


@pytest.mark.parametrize(
    ("make", "kind", "says"),
    [
        (lambda p: p.write_bytes(b""), "empty", "empty"),
        (lambda p: p.write_text("timestamp,q0\n0.0,1.0\n"), "not_mcap", "not an MCAP"),
        (lambda p: _mcap(p), "not_session", "not a dresscapture session"),
        (lambda p: _mcap(p, metadata=SESSION_META), "wrong_schema", "foo.Bar"),
        (
            lambda p: _mcap(
                p,
                metadata={**SESSION_META, "format_version": "99"},
                schema_name="x.Y",
                topic="/other",
            ),
            "newer_format",
            "upgrade",
        ),
    ],
)
def test_broken_files_are_named_with_what_to_do(tmp_path, make, kind, says):
    path = tmp_path / "bad.mcap"
    make(path)
    with pytest.raises(BrokenSessionError, match=says) as info:
        read_summary(path)
    assert info.value.kind == kind
    with pytest.raises(BrokenSessionError):
        read_session(path)


def test_a_truncated_file_is_refused_and_points_to_recover(tmp_path):
    path = tmp_path / "cut.mcap"
    write_session(path, n=400)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(BrokenSessionError, match="sessions recover") as info:
        read_summary(path)
    assert info.value.kind == "truncated"


def test_a_damaged_summary_is_reported_as_corrupt(tmp_path):
    path = tmp_path / "s.mcap"
    write_session(path, n=400)
    data = bytearray(path.read_bytes())
    footer = len(data) - 8 - 29  # the footer record: opcode, length, summary_start, ...
    summary_start = int.from_bytes(data[footer + 9 : footer + 17], "little")
    data[summary_start : summary_start + 64] = b"\xff" * 64
    path.write_bytes(bytes(data))
    with pytest.raises(BrokenSessionError) as info:
        read_summary(path)
    assert info.value.kind == "corrupt"


def test_a_file_being_recorded_is_not_called_broken(tmp_path):
    path = tmp_path / "live.mcap"
    writer = SessionWriter(
        path,
        session_id="live",
        trial=trial(),
        backend=BACKEND,
        origin=ClockOrigin(0.0, time.time_ns()),
    )
    try:
        with pytest.raises(BrokenSessionError) as info:
            read_summary(path)
        assert info.value.kind == "recording"
    finally:
        from dresscapture.session.records import EndReason, RecordingStats

        writer.close(RecordingStats(EndReason.STOPPED, "", 0, 0, 0, 0.0, 0.0, 0.0))
    assert read_summary(path).session_id == "live"


def test_demonstration_span_follows_the_events(tmp_path):
    path = tmp_path / "s.mcap"
    states = write_session(path, n=1000)
    session = read_session(path)
    start = session.event_times(EventKind.DEMONSTRATION_START)[0]
    assert session.demonstration_span() == (start, states[-1].time)
    path2 = tmp_path / "k.mcap"
    write_session(path2, n=100, with_keypoints=True)
    assert read_session(path2).summary.keypoints is not None
