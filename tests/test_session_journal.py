"""The state journal: rows as the capture thread writes them, what recovery reads back, and the
rows' serialization against the per-state encoder."""

from __future__ import annotations

import errno
import logging
import shutil
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dresscapture.errors import SessionError
from dresscapture.robots.base import ArmState, RobotState
from dresscapture.session import wire
from dresscapture.session import writer as writer_module
from dresscapture.session.journal import (
    HEADER_BYTES,
    Appended,
    StateJournal,
    journal_path,
    read_journal,
    row_width,
    state_from_row,
)
from dresscapture.session.reader import read_session
from dresscapture.session.records import EndReason, RecordingStats
from dresscapture.session.recover import recover_session
from dresscapture.session.wire import state_row
from dresscapture.session.writer import WriterConfig
from tests.session_files import BACKEND, make_states, open_writer


def _same_state(a: RobotState, b: RobotState) -> None:
    assert (a.seq, a.time) == (b.seq, b.time)
    for x, y in zip(a.arms, b.arms, strict=True):
        for name in ("q", "dq", "tau", "ee_pose"):
            np.testing.assert_array_equal(getattr(x, name), getattr(y, name))
        assert x.gripper_width == y.gripper_width


def test_rows_hold_the_states_and_read_back_oldest_first_after_the_ring_wraps(tmp_path):
    states = make_states(25, seed=3)
    journal = StateJournal(tmp_path / "j", n_arms=2, capacity=10)
    for i, state in enumerate(states):
        assert journal.append(state) is Appended.STORED
        journal.durable = i + 1  # the writer closed it into a chunk: its slot may be reused
    rows = read_journal(tmp_path / "j")
    assert rows.n_arms == 2 and rows.rows.shape == (10, row_width(2))
    assert rows.seq.tolist() == [s.seq for s in states[-10:]]
    for row, state in zip(rows.rows, states[-10:], strict=True):
        _same_state(state_from_row(row), state)
    journal.close(delete=True)
    assert not (tmp_path / "j").exists()


def test_a_full_ring_refuses_rows_the_writer_has_not_closed_and_takes_them_after(tmp_path):
    states = make_states(6, seed=1)
    journal = StateJournal(tmp_path / "j", n_arms=2, capacity=4)
    assert [journal.append(s) for s in states[:5]] == [Appended.STORED] * 4 + [Appended.FULL]
    journal.durable = 2
    assert journal.append(states[4]) is Appended.STORED
    assert read_journal(tmp_path / "j").seq.tolist() == [s.seq for s in states[1:5]]


def test_states_the_rows_cannot_hold_are_refused_and_leave_no_row(tmp_path):
    base = make_states(1, seed=2)[0]
    arm = base.arms[0]
    misfits = [
        RobotState(base.seq, base.time, (arm,)),  # one arm in a two-arm journal
        RobotState(base.seq, base.time, (ArmState(arm.q.astype(np.float32), arm.dq, arm.tau,
                                                  arm.ee_pose, 0.04), base.arms[1])),
        RobotState(base.seq, base.time, (ArmState(arm.q.astype(np.int64), arm.dq, arm.tau,
                                                  arm.ee_pose, 0.04), base.arms[1])),
        RobotState(base.seq, base.time, (ArmState(arm.q, arm.dq, arm.tau,
                                                  np.asfortranarray(arm.ee_pose), 0.04),
                                         base.arms[1])),
        RobotState(base.seq, base.time, (ArmState(arm.q[:6], arm.dq, arm.tau, arm.ee_pose,
                                                  0.04), base.arms[1])),
        RobotState(2**63, base.time, base.arms),  # beyond int64
    ]  # fmt: skip
    journal = StateJournal(tmp_path / "j", n_arms=2, capacity=4)
    for state in misfits:
        assert journal.append(state) is Appended.MISFIT
    assert journal.count == 0 and read_journal(tmp_path / "j").rows.shape[0] == 0


def test_a_row_cut_off_by_a_kill_is_not_read_back(tmp_path):
    states = make_states(3, seed=5)
    path = tmp_path / "j"
    journal = StateJournal(path, n_arms=2, capacity=8)
    for state in states[:2]:
        journal.append(state)
    with open(path, "r+b") as f:  # half of a third row, as a kill mid-append leaves it
        f.seek(HEADER_BYTES + 2 * 8 * row_width(2))
        f.write(np.full(row_width(2) // 2, 7.0).tobytes())
    assert read_journal(path).seq.tolist() == [states[0].seq, states[1].seq]


def test_a_file_that_is_not_a_journal_or_is_cut_short_says_so(tmp_path):
    (tmp_path / "other").write_bytes(b"MCAP" * 40)
    with pytest.raises(SessionError, match="not a dresscapture state journal"):
        read_journal(tmp_path / "other")
    journal = StateJournal(tmp_path / "j", n_arms=2, capacity=8)
    journal.append(make_states(1)[0])
    journal.close(delete=False)
    data = (tmp_path / "j").read_bytes()
    (tmp_path / "cut").write_bytes(data[: len(data) // 2])
    with pytest.raises(SessionError, match="cut short"):
        read_journal(tmp_path / "cut")


doubles = st.floats(width=64) | st.sampled_from([0.0, -0.0, 1e-300, float("nan")])


@settings(max_examples=200, deadline=None)
@given(
    seqs=st.lists(
        st.integers(0, 2**63 - 1) | st.sampled_from([0, 1, 127, 128, 16383, 16384, 2**21]),
        min_size=1,
        max_size=12,
    ),
    times=st.lists(doubles, min_size=12, max_size=12),
    grippers=st.lists(doubles, min_size=36, max_size=36),
    n_arms=st.integers(1, 3),
    seed=st.integers(0, 2**32 - 1),
)
def test_rows_serialize_byte_for_byte_as_each_state_does(seqs, times, grippers, n_arms, seed):
    rng = np.random.default_rng(seed)
    states = [
        RobotState(
            seq,
            times[i],
            tuple(
                ArmState(
                    q=rng.normal(size=7),
                    dq=rng.normal(size=7),
                    tau=rng.normal(size=7),
                    ee_pose=rng.normal(size=(4, 4)),
                    gripper_width=grippers[12 * k + i],
                )
                for k in range(n_arms)
            ),
        )
        for i, seq in enumerate(seqs)
    ]
    rows = np.array([state_row(state) for state in states])
    assert rows.shape == (len(seqs), row_width(n_arms))
    encoded = wire.encode_state_rows(rows)
    assert encoded == [wire.encode_robot_state(state) for state in states]
    for row in rows:  # every value back as it was, NaN payloads included
        assert state_row(state_from_row(row)).tobytes() == row.tobytes()


def test_recorded_rows_serialize_as_the_states_do_in_one_layout_and_across_a_varint_step(tmp_path):
    states = make_states(400, seed=6, start_seq=16384 - 200)  # seq's varint grows a byte
    journal = StateJournal(tmp_path / "j", n_arms=2, capacity=512)
    for state in states:
        journal.append(state)
    (rows,) = journal.rows(0, journal.count)
    assert wire.encode_state_rows(rows) == [wire.encode_robot_state(s) for s in states]
    assert wire.encode_state_rows(rows[:150]) == [wire.encode_robot_state(s) for s in states[:150]]


def _killed_copy(tmp_path, name, written, journaled):
    """A session whose writer wrote ``written`` states into closed chunks and appended
    ``journaled`` to its journal, copied as a kill leaves it (file and journal, no end)."""
    states = make_states(journaled, seed=8, start_seq=1)
    writer = open_writer(tmp_path / f"{name}-live.mcap", journal=True)
    for state in states:
        assert writer.journal.append(state) is Appended.STORED
    if written:
        writer.write_states(states[:written])
        writer.flush()
    killed = tmp_path / f"{name}.mcap"
    shutil.copy(writer.path, killed)
    shutil.copy(writer.journal.path, journal_path(killed))
    return killed, states


def test_recovery_adds_the_journals_states_after_the_files_last_chunk(tmp_path):
    killed, states = _killed_copy(tmp_path, "killed", written=300, journaled=450)
    report = recover_session(killed, tmp_path / "out.mcap")
    assert report.journal_states == 150 and not report.journal_problem
    assert "150 states from the journal" in report.summary_line()
    session = read_session(report.output)
    arm = session.arms[0]
    assert arm.seq.tolist() == [s.seq for s in states]  # nothing twice, nothing missing
    np.testing.assert_array_equal(arm.q[-1], states[-1].arms[0].q)
    assert session.summary.ended is EndReason.INTERRUPTED


def test_recovery_takes_every_state_from_the_journal_when_no_chunk_of_states_closed(tmp_path):
    killed, states = _killed_copy(tmp_path, "early", written=0, journaled=40)
    report = recover_session(killed, tmp_path / "out.mcap")
    assert report.journal_states == 40
    assert read_session(report.output).arms[1].seq.tolist() == [s.seq for s in states]


def _version_1_journal(path, states, capacity):
    """A journal as version 1 wrote it: each row seq, time, and per arm q, dq, tau, the pose
    (row-major) and the gripper width, one after the other."""
    rows = np.zeros((capacity, 2 + 38 * len(states[0].arms)))
    for i, state in enumerate(states):
        row = rows[i % capacity]
        row[0] = np.array([state.seq], dtype=np.int64).view(np.float64)[0]
        row[1] = state.time
        for k, arm in enumerate(state.arms):
            b = 2 + 38 * k
            row[b : b + 37] = np.concatenate([arm.q, arm.dq, arm.tau, arm.ee_pose.ravel()])
            row[b + 37] = arm.gripper_width
    header = struct.pack("<8sIIQQ", b"DCJRNL\0\0", 1, len(states[0].arms), capacity, len(states))
    path.write_bytes(header.ljust(HEADER_BYTES, b"\0") + rows.tobytes())


def test_a_version_1_journal_left_by_a_kill_is_still_recovered(tmp_path):
    killed, states = _killed_copy(tmp_path, "old", written=100, journaled=130)
    _version_1_journal(journal_path(killed), states, capacity=64)  # holds the last 64
    report = recover_session(killed, tmp_path / "out.mcap")
    assert report.journal_states == 30 and not report.journal_problem
    session = read_session(report.output)
    assert session.arms[0].seq.tolist() == [s.seq for s in states]
    np.testing.assert_array_equal(session.arms[1].ee_pose[-1], states[-1].arms[1].ee_pose)
    assert session.arms[1].gripper_width[-1] == states[-1].arms[1].gripper_width


def test_a_damaged_journal_is_reported_and_the_chunks_are_still_recovered(tmp_path):
    killed, states = _killed_copy(tmp_path, "bad", written=100, journaled=120)
    journal_path(killed).write_bytes(b"garbage")
    report = recover_session(killed, tmp_path / "out.mcap")
    assert (
        report.journal_states == 0 and "not a dresscapture state journal" in report.journal_problem
    )
    assert "journal not used" in report.summary_line()
    assert read_session(report.output).arms[0].seq.tolist() == [s.seq for s in states[:100]]


def test_the_writer_deletes_its_journal_when_it_closes_the_file(tmp_path):
    writer = open_writer(tmp_path / "s.mcap", journal=True)
    assert writer.journal is not None
    assert writer.journal.capacity == 2000  # WriterConfig.journal_span at BACKEND's 1 kHz
    assert journal_path(writer.path).exists()
    assert writer.wake_interval == WriterConfig().chunk_interval == 0.5
    stats = RecordingStats(EndReason.COMPLETED, "", 0, 0, 0, 0.0, 0.0, 0.0)
    writer.close(stats)
    assert not journal_path(writer.path).exists()


def test_a_file_system_that_cannot_map_the_journal_records_with_short_chunks(
    tmp_path, monkeypatch, caplog
):
    def no_mapping(path, n_arms, capacity):
        raise OSError(errno.ENODEV, "No such device")  # mmap's error where it is unsupported

    monkeypatch.setattr(writer_module, "StateJournal", no_mapping)
    with caplog.at_level(logging.WARNING):
        writer = open_writer(tmp_path / "s.mcap", journal=True)
    assert writer.journal is None
    assert writer.wake_interval == WriterConfig().unjournaled_chunk_interval == 0.02
    assert "no state journal" in caplog.text and "chunks closed every 20 ms" in caplog.text
    assert open_writer(tmp_path / "t.mcap", journal=False).wake_interval == 0.02


class _StartsAtZero:
    """What a replay recording asks of its backend: who it is, and the clock at the start."""

    info = BACKEND

    def read_state(self) -> RobotState:
        return make_states(1)[0]  # seq 0 at t = 0 s, where the states below go on from


def test_a_killed_replay_recording_is_recovered_with_every_state_it_was_handed(tmp_path):
    from dresscapture.replay.recording import ReplayRecording
    from dresscapture.robots.base import TimedPath
    from dresscapture.session.store import SessionStore
    from tests.session_files import trial

    states = make_states(1300, seed=10, start_seq=1)  # 1.3 s of backend time
    recording = ReplayRecording(SessionStore(tmp_path / "store"), _StartsAtZero(), trial())
    points = np.zeros((2, 2, 3))
    recording.start(TimedPath(times=np.array([0.0, 1.0]), positions=points, arms=(0, 1)))
    for first in range(0, len(states), 10):
        recording.write_states(states[first : first + 10])
    killed = tmp_path / "killed.mcap"  # as a kill leaves it: no end, the journal beside it
    shutil.copy(recording.path, killed)
    shutil.copy(journal_path(recording.path), journal_path(killed))
    recording.close()
    assert not journal_path(recording.path).exists()
    report = recover_session(killed, tmp_path / "out.mcap")
    # Chunks closed at 0.5 and 1.0 s of the backend's clock; the last 0.3 s only journaled.
    assert report.chunks == 2 and report.journal_states == 300
    assert read_session(report.output).arms[0].seq.tolist() == [s.seq for s in states]
