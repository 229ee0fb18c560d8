"""The recording loop against the synthetic 1 kHz backend, with real files on disk."""

from __future__ import annotations

import contextlib
import logging
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from dresscapture.capture import CaptureConfig, Recorder, raise_process_priority
from dresscapture.errors import GeometryError
from dresscapture.geometry import DressingFrame
from dresscapture.robots.base import Mode
from dresscapture.robots.synthetic import SyntheticBackend, SyntheticConfig
from dresscapture.robots.synthetic_driver import SyntheticDresser, synthetic_posture
from dresscapture.session.live import CaptureState, LiveUpdate
from dresscapture.session.metadata import ClockOrigin
from dresscapture.session.reader import read_session
from dresscapture.session.records import EndReason, EventKind, Garment, RecordingStats, TrialInfo
from dresscapture.session.store import SessionStore
from dresscapture.session.summary import read_summary
from dresscapture.session.writer import DiskFullError, SessionWriter, WriterConfig
from tests.session_files import BACKEND, check_message_indexes, make_states

TRIAL = TrialInfo(garment=Garment(kind="tight", armscye_circumference=0.3), operator="test")


def _record(store, seconds, *, backend_config=None, config=None, driver=None, observer=None):
    with SyntheticBackend(backend_config) as robot:
        robot.set_mode(Mode.GUIDING)
        recorder = Recorder(robot, store, trial=TRIAL, driver=driver, config=config)
        if observer is not None:
            recorder.add_observer(observer)
        with recorder:
            recorder.wait(timeout=seconds)
    return recorder.result


@contextlib.contextmanager
def _recording_priority():
    """Record the way ``dresscapture record`` does: at raised priority where permitted."""
    before = os.getpriority(os.PRIO_PROCESS, 0)
    raise_process_priority()  # threads started inside inherit it
    try:
        yield
    finally:
        os.setpriority(os.PRIO_PROCESS, 0, before)


def _seq_gaps(path):
    seq = read_session(path).arms[0].seq
    return int(np.sum(np.diff(seq) - 1)), seq


def test_twelve_seconds_of_two_arms_at_1khz_lose_nothing(tmp_path, capsys):
    # The keypoints touched, then a demonstration; ten minutes of it are the soak test below.
    store = SessionStore(tmp_path)
    dresser = SyntheticDresser.for_seed(4, demo_duration=8.0)
    updates: list[LiveUpdate] = []
    with _recording_priority():
        result = _record(store, 12.0, driver=dresser, observer=updates.append)
    stats = result.stats
    with capsys.disabled():
        print(f"\n[capture] {result.summary_line()}")
    assert stats.ended is EndReason.COMPLETED
    assert stats.dropped_queue == 0 and stats.missing_cycles == 0
    assert stats.samples >= 11_900
    assert stats.max_gap == pytest.approx(0.001, abs=1e-9)
    session = read_session(result.path)
    check_message_indexes(result.path)
    gaps, seq = _seq_gaps(result.path)
    assert gaps == 0 and seq.size == stats.samples
    keypoints = session.summary.keypoints
    assert keypoints is not None
    captured = [getattr(keypoints, n).position for n in ("wrist", "elbow", "shoulder")]
    assert keypoints.psi == DressingFrame.from_keypoints(*captured).psi
    assert keypoints.psi == pytest.approx(dresser.frame.psi, abs=0.01), "touched within 1 mm"
    for name in ("wrist", "elbow", "shoulder"):
        assert getattr(keypoints, name).method == "end_effector"
        np.testing.assert_allclose(
            getattr(keypoints, name).position, getattr(dresser.frame, name), atol=1e-3
        )
    kinds = [e.kind for e in session.events]
    assert kinds[0] == "start" and kinds[-1] == "stop"
    assert kinds.count("keypoint_captured") == 3 and "demonstration_start" in kinds
    with open(result.path, "rb") as stream:  # counters along the way, the last one final
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        status = [m.decoded_message for m in reader.iter_decoded_messages(["/capture/status"])]
    assert len(status) >= 2 and np.all(np.diff([s.samples for s in status]) >= 0)
    assert status[-1].samples == stats.samples and status[-1].dropped_queue == 0
    # The live feed saw every sample, and phi falls from the wrist side once dressing starts.
    assert sum(len(u.times) for u in updates) == stats.samples
    assert updates[-1].status.state is CaptureState.ENDED
    demo_start = session.event_times(EventKind.DEMONSTRATION_START)[0]
    phi = np.concatenate(
        [u.spherical[:, 0, 2] for u in updates if u.spherical is not None and len(u.times)]
    )
    times = np.concatenate([u.times for u in updates if u.spherical is not None and len(u.times)])
    during = phi[times > demo_start + 0.1]
    assert during[0] == pytest.approx(np.pi / 2, abs=0.05)
    assert np.all(np.diff(during) <= 1e-9), "phi only falls while dressing"


def test_keypoints_with_a_tool_offset_give_the_frame_at_once(tmp_path):
    store = SessionStore(tmp_path)
    dresser = SyntheticDresser.for_seed(5)
    offset = np.array([0.0, 0.0, 0.1])  # the tool tip, 10 cm along the end effector's z
    with (
        SyntheticBackend(SyntheticConfig(max_speed=5.0)) as robot,
        Recorder(robot, store, trial=TRIAL) as recorder,
    ):
        robot.set_mode(Mode.GUIDING)
        for name in ("wrist", "elbow", "shoulder"):
            point = getattr(dresser.frame, name)
            robot.guide({0: point + np.array([0.0, 0.0, 0.1])})  # z of the EE points down
            time.sleep(0.25)
            keypoint = recorder.capture_keypoint(name, arm=0, tool_offset=offset)
            np.testing.assert_allclose(keypoint.position, point, atol=1e-9)
        assert recorder.keypoints is not None
        assert recorder.status().psi == pytest.approx(dresser.frame.psi, abs=1e-9)
    summary = read_summary(recorder.result.path)
    assert summary.keypoints is not None
    np.testing.assert_allclose(summary.keypoints.elbow.tool_offset, offset)
    assert summary.psi == pytest.approx(dresser.frame.psi, abs=1e-9)


def test_degenerate_keypoints_are_rejected_and_never_stored(tmp_path):
    store = SessionStore(tmp_path)
    with SyntheticBackend() as robot, Recorder(robot, store, trial=TRIAL) as recorder:
        time.sleep(0.05)
        recorder.capture_keypoint("wrist")
        recorder.capture_keypoint("elbow")
        with pytest.raises(GeometryError, match="capture them again"):
            recorder.capture_keypoint("shoulder")
        assert recorder.keypoints is None
    session = read_session(recorder.result.path)
    assert session.summary.keypoints is None
    rejected = [e for e in session.events if e.kind == "keypoints_rejected"]
    assert len(rejected) == 1 and "mm apart" in rejected[0].message


def test_marks_carry_the_robot_clock_when_they_are_made_not_the_last_drain(tmp_path):
    """The operator's marks (a demonstration's start and end) are stamped with the backend's
    newest state, so the span between two marks is the robot time between them, however far
    behind the capture loop's last drain is."""
    store = SessionStore(tmp_path)
    spans = []
    with (
        SyntheticBackend() as robot,
        Recorder(robot, store, trial=TRIAL) as recorder,
    ):
        robot.set_mode(Mode.GUIDING)
        time.sleep(0.2)
        for _ in range(20):
            before = robot.read_state().time
            recorder.mark(EventKind.DEMONSTRATION_START, "operator guides both arms")
            after = robot.read_state().time
            spans.append((before, after))
            time.sleep(0.013)  # out of step with the capture loop's drains
    session = read_session(recorder.result.path)
    stamped = session.event_times(EventKind.DEMONSTRATION_START)
    assert len(stamped) == len(spans)
    for time_, (before, after) in zip(stamped, spans, strict=True):
        assert before <= time_ <= after


def test_a_robot_error_closes_the_recording_cleanly_and_marks_it(tmp_path):
    store = SessionStore(tmp_path)
    started = time.monotonic()
    result = _record(store, 10.0, backend_config=SyntheticConfig(fail_after=0.5))
    assert time.monotonic() - started < 3.0, "the recorder stops at once"
    assert result.stats.ended is EndReason.BACKEND_ERROR and "reflex" in result.stats.message
    summary = read_summary(result.path)
    assert summary.ended is EndReason.BACKEND_ERROR
    session = read_session(result.path)
    times = session.arms[0].time
    assert summary.samples == times.size > 0 and times[-1] < 0.5, "every cycle before the error"
    assert np.all(np.diff(session.arms[0].seq) == 1)
    assert "backend_error" in [e.kind for e in session.events]
    entry = store.entry(result.session_id)
    assert entry.broken is None and not entry.kept, "kept only if someone decides so"


def test_a_full_queue_drops_cycles_counts_them_and_the_file_shows_the_gaps(tmp_path):
    # A writer that wakes every 0.4 s with room for 50 cycles must drop most of each interval.
    config = CaptureConfig(queue_capacity=50, writer=WriterConfig(chunk_interval=0.4))
    result = _record(SessionStore(tmp_path), 1.2, config=config)
    stats = result.stats
    assert stats.dropped_queue > 500 and stats.missing_cycles == 0
    gaps, seq = _seq_gaps(result.path)
    assert seq.size == stats.samples
    assert 0 < gaps <= stats.dropped_queue, "dropped after the last written cycle: no gap"
    with open(result.path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        *_, last = reader.iter_decoded_messages(topics=["/capture/status"])
    handed = last.decoded_message.samples
    assert handed == stats.samples + stats.dropped_queue, "every cycle is written or counted"
    assert stats.max_gap > 0.1


def test_cycles_the_backend_lost_are_counted_as_missing(tmp_path):
    config = CaptureConfig(poll_interval=0.02)
    backend_config = SyntheticConfig(buffer_cycles=5)
    result = _record(SessionStore(tmp_path), 1.0, backend_config=backend_config, config=config)
    gaps, _ = _seq_gaps(result.path)
    assert result.stats.missing_cycles == gaps > 500
    assert result.stats.dropped_queue == 0


def test_a_failing_observer_is_unsubscribed_and_the_recording_goes_on(tmp_path):
    calls = {"bad": 0, "good": 0}

    def bad(update: LiveUpdate) -> None:
        calls["bad"] += 1
        raise RuntimeError("plot crashed")

    def good(update: LiveUpdate) -> None:
        calls["good"] += 1
        assert update.ee_positions.shape == (len(update.times), 2, 3)

    store = SessionStore(tmp_path)
    with SyntheticBackend() as robot, Recorder(robot, store, trial=TRIAL) as recorder:
        recorder.add_observer(bad)
        unsubscribe = recorder.add_observer(good)
        deadline = time.monotonic() + 10.0
        while calls["good"] < 5 and time.monotonic() < deadline:
            time.sleep(0.01)
        unsubscribe()
        seen = calls["good"]
        time.sleep(0.3)
    assert calls["bad"] == 1 and seen >= 5
    assert calls["good"] <= seen + 1, "at most the update already under way"
    assert recorder.result.dropped == 0


def _mount_tmpfs(target, size: str) -> bool:
    if os.geteuid() != 0:
        return False
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(target)],
        capture_output=True,
    )
    return done.returncode == 0


def test_a_full_disk_stops_the_recorder_with_a_valid_file(tmp_path):
    mount = tmp_path / "small"
    mount.mkdir()
    if not _mount_tmpfs(mount, "3m"):  # the 2 s state journal takes 1.36 MB of it
        pytest.skip("mounting a size-limited tmpfs needs root; the RLIMIT_FSIZE test covers it")
    try:
        store = SessionStore(mount)
        started = time.monotonic()
        result = _record(store, 30.0, driver=SyntheticDresser.for_seed(1, demo_duration=30))
        assert time.monotonic() - started < 15.0
        assert result.stats.ended is EndReason.DISK_FULL
        assert "is full" in result.stats.message and "Free some space" in result.stats.message
        summary = read_summary(result.path)
        assert summary.ended is EndReason.DISK_FULL
        gaps, seq = _seq_gaps(result.path)
        assert gaps == 0 and seq.size > 100
        with open(result.path, "rb") as stream:  # closed normally: summary and indexes
            reader = make_reader(stream)
            assert reader.get_summary() is not None
            count = sum(1 for _ in reader.iter_messages(topics=["/robot/state"]))
        assert count == seq.size
    finally:
        subprocess.run(["umount", str(mount)], check=False)


def test_a_file_size_limit_ends_the_cli_recording_with_a_clear_message(tmp_path):
    # RLIMIT_FSIZE makes the kernel refuse writes past 1.6 MB (EFBIG): a full disk without root.
    # (The limit is per file: the 1.25 MB state journal fits under it.)
    script = (
        "import resource, signal, sys;"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN);"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (1_600_000, 1_600_000));"
        "from dresscapture.cli import main;"
        "sys.exit(main(sys.argv[1:]))"
    )
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            script,
            "record",
            "--backend",
            "synthetic",
            "--store",
            str(tmp_path),
            "--duration",
            "20",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 1, done.stderr
    assert "file-size limit" in done.stderr and "closed normally" in done.stderr
    (path,) = tmp_path.glob("*.mcap")
    assert path.stat().st_size <= 1_600_000
    summary = read_summary(path)
    assert summary.ended is EndReason.DISK_FULL and summary.samples > 100
    assert _seq_gaps(path)[0] == 0
    with open(path, "rb") as stream:  # closed normally, under the limit
        reader = make_reader(stream)
        assert reader.get_summary() is not None
        count = sum(1 for _ in reader.iter_messages(topics=["/robot/state"]))
    assert count == summary.samples


def test_no_room_for_the_state_journal_refuses_to_start_and_leaves_no_file(tmp_path):
    # 300 kB allowed per file: the session file starts, its 2 s journal (1.25 MB) cannot.
    script = (
        "import resource, signal, sys;"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN);"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000));"
        "from dresscapture.cli import main;"
        "sys.exit(main(sys.argv[1:]))"
    )
    done = subprocess.run(
        [sys.executable, "-c", script, "record", "--backend", "synthetic", "--store",
         str(tmp_path), "--duration", "5", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=60,
    )  # fmt: skip
    assert done.returncode != 0
    assert "no room for the recording's state journal" in done.stderr, done.stderr
    assert "file-size limit" in done.stderr
    assert not list(tmp_path.glob("*.mcap*")), "a half-made file or journal was left behind"


@pytest.mark.soak
def test_ten_minutes_of_two_arms_at_1khz_lose_nothing(tmp_path, capsys):
    store = SessionStore(tmp_path)
    with _recording_priority():
        result = _record(store, 600.0, driver=SyntheticDresser.for_seed(6, demo_duration=600.0))
    stats = result.stats
    with capsys.disabled():
        print(f"\n[capture soak] {result.summary_line()}")
    assert stats.ended is EndReason.COMPLETED
    assert stats.dropped == 0 and stats.samples >= 599_000
    assert stats.max_gap == pytest.approx(0.001, abs=1e-9)
    gaps, seq = _seq_gaps(result.path)
    assert gaps == 0 and seq.size == stats.samples


def test_a_write_that_fails_past_the_reserve_leaves_a_valid_file(tmp_path):
    # The writer keeps room reserved for the file's end, so a full disk normally stops it
    # cleanly; here one big chunk outgrows the reserve on a nearly full disk, so the write
    # itself fails, and the file is cut back to its last complete chunk and closed without
    # summary.
    mount = tmp_path / "tiny"
    mount.mkdir()
    if not _mount_tmpfs(mount, "1m"):
        pytest.skip("mounting a size-limited tmpfs needs root")
    try:
        (mount / "filler").write_bytes(bytes(1024 * 1024 - 400 * 1024))
        path = mount / "s.mcap"
        writer = SessionWriter(
            path,
            session_id="s",
            trial=TRIAL,
            backend=BACKEND,
            origin=ClockOrigin(0.0, time.time_ns()),
            config=WriterConfig(chunk_size=64 << 20),  # chunks end where this test flushes
        )
        states = make_states(20_000)
        try:
            for start in range(0, 300, 100):
                writer.write_states(states[start : start + 100])
                writer.flush()
            with pytest.raises(DiskFullError, match="last complete chunk"):
                writer.write_states(states[300:])  # ~12 MB: far more than the disk has left
                writer.flush()
        finally:
            stats = RecordingStats(EndReason.COMPLETED, "", writer.samples, 0, 0, 0.0, 0.0, 0.0)
            writer.close(stats)
        summary = read_summary(path)
        assert summary.ended is EndReason.DISK_FULL and summary.samples == 300
        assert _seq_gaps(path)[0] == 0
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            assert reader.get_summary() is None, "footer without summary"
            count = sum(1 for _ in reader.iter_messages(topics=["/robot/state"]))
        assert count == summary.samples
    finally:
        subprocess.run(["umount", str(mount)], check=False)


def test_an_event_is_written_to_the_file_at_once_not_at_the_chunk_interval(tmp_path):
    # Chunks close every 600 s here, and no status records come: only the event can wake the
    # writer before the stop. The file must grow by the event's chunk while still recording.
    config = CaptureConfig(status_interval=600.0, writer=WriterConfig(chunk_interval=600.0))
    with SyntheticBackend() as robot:
        robot.set_mode(Mode.GUIDING)
        recorder = Recorder(robot, SessionStore(tmp_path), trial=TRIAL, config=config)
        with recorder:
            recorder.wait(timeout=1.0)
            before = recorder.path.stat().st_size
            recorder.mark(EventKind.NOTE, "operator note")
            deadline = time.monotonic() + 60.0  # a bound, not a wait: it passes when it grows
            while recorder.path.stat().st_size == before and time.monotonic() < deadline:
                time.sleep(0.01)
            during = recorder.path.stat().st_size
    assert during > before, "the event waited for the chunk interval (600 s)"
    with open(recorder.result.path, "rb") as stream:
        events = [m.data for _, _, m in make_reader(stream).iter_messages(topics=["/events"])]
    assert sum(b"operator note" in data for data in events) == 1


def _writer_and_handoff(tmp_path, name, journal_rows):
    """A session writer and a hand-off with a journal of ``journal_rows``, driven by hand (no
    recorder threads)."""
    from dresscapture.capture.handoff import Handoff
    from dresscapture.session.journal import StateJournal

    writer = SessionWriter(
        tmp_path / f"{name}.mcap",
        session_id=name,
        trial=TRIAL,
        backend=BACKEND,
        origin=ClockOrigin(backend_time=0.0, unix_ns=time.time_ns()),
    )
    handoff = Handoff(capacity=1000)
    handoff.attach(StateJournal(tmp_path / f"{name}.journal", n_arms=2, capacity=journal_rows))
    return writer, handoff


def test_cycles_a_held_up_writer_leaves_outside_the_full_journal_are_still_written(
    tmp_path, caplog
):
    states = make_states(50, seed=9, start_seq=1)
    writer, handoff = _writer_and_handoff(tmp_path, "held", journal_rows=20)
    with caplog.at_level(logging.WARNING):
        handoff.offer_all(states)  # the writer is not running: the journal fills after 20
    assert caplog.text.count("not in the state journal") == 1
    assert "the writer is held up and the journal is full" in caplog.text
    handoff.close()
    assert handoff.run_writer(writer, interval=1.0) is None
    assert handoff.unjournaled == 30 and handoff.dropped_queue == 0
    writer.close(handoff.stats(writer, EndReason.COMPLETED, ""))
    assert read_session(writer.path).arms[0].seq.tolist() == [s.seq for s in states]


def test_a_cycle_without_a_time_is_left_out_with_a_warning_and_the_rest_is_written(
    tmp_path, caplog
):
    states = make_states(30, seed=3, start_seq=1)
    s = states[10]
    states[10] = type(s)(s.seq, float("nan"), s.arms)  # a backend's clock gave no time
    writer, handoff = _writer_and_handoff(tmp_path, "nan", journal_rows=100)
    with caplog.at_level(logging.WARNING):
        handoff.offer_all(states)
    assert f"backend cycle {s.seq} has the time nan; ignored" in caplog.text
    handoff.close()
    assert handoff.run_writer(writer, interval=1.0) is None
    writer.close(handoff.stats(writer, EndReason.COMPLETED, ""))
    kept = [x.seq for x in states if x is not states[10]]
    assert read_session(writer.path).arms[0].seq.tolist() == kept
    assert handoff.missing_cycles == 1  # the cycle after it counts the one left out


def test_an_update_without_new_samples_keeps_the_arms_in_its_shapes():
    # The live feed also publishes when the capture thread brought nothing since the last
    # update (a busy machine): consumers index arms, so the shapes keep them.
    from dresscapture.session.live import CaptureStatus, LiveFeed

    status = CaptureStatus(
        state=CaptureState.RECORDING, elapsed=0.0, samples=0, written=0, dropped_queue=0,
        missing_cycles=0, max_gap=0.0, writer_cpu=0.0,
    )  # fmt: skip
    frame = DressingFrame.from_keypoints(*synthetic_posture(0))
    for n_arms in (1, 2):
        update = LiveFeed.make_update([], frame, status, n_arms)
        assert update.times.shape == (0,) and update.ee_positions.shape == (0, n_arms, 3)
        assert update.gripper_widths.shape == (0, n_arms)
        assert update.spherical is not None and update.spherical.shape == (0, n_arms, 3)
    full = LiveFeed.make_update(make_states(4), frame, status, n_arms=1)  # the states' own count
    assert full.ee_positions.shape == (4, 2, 3)
