"""Writing session files: round trips through real files, Foxglove channels, chunking."""

from __future__ import annotations

import os

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from scipy.spatial.transform import Rotation

from dresscapture.errors import SessionError
from dresscapture.robots.base import GarmentState, TimedPath
from dresscapture.session import schemas as sc
from dresscapture.session import sink
from dresscapture.session.engines import Engine
from dresscapture.session.export import export_session
from dresscapture.session.metadata import ClockOrigin
from dresscapture.session.reader import read_session
from dresscapture.session.records import EndReason, EventKind, RecordingStats
from dresscapture.session.recover import recover_session
from dresscapture.session.summary import read_summary
from dresscapture.session.writer import SessionWriteError, SessionWriter, WriterConfig
from tests.session_files import (
    BACKEND,
    OLD_WRITER_FILE,
    check_message_indexes,
    keypoints,
    make_states,
    open_writer,
    trial,
    write_session,
)


def test_every_state_round_trips_exactly(tmp_path):
    path = tmp_path / "s.mcap"
    states = write_session(path, n=800, seed=3)
    session = read_session(path)
    for arm in range(2):
        series = session.arms[arm]
        np.testing.assert_array_equal(series.seq, [s.seq for s in states])
        np.testing.assert_array_equal(series.time, [s.time for s in states])
        np.testing.assert_array_equal(series.q, [s.arms[arm].q for s in states])
        np.testing.assert_array_equal(series.dq, [s.arms[arm].dq for s in states])
        np.testing.assert_array_equal(series.tau, [s.arms[arm].tau for s in states])
        np.testing.assert_array_equal(series.ee_pose, [s.arms[arm].ee_pose for s in states])
        np.testing.assert_array_equal(
            series.gripper_width, [s.arms[arm].gripper_width for s in states]
        )


def test_metadata_keypoints_and_events_round_trip(tmp_path):
    path = tmp_path / "s.mcap"
    write_session(path, n=300, seed=1)
    summary = read_summary(path)
    assert summary.session_id == "s" and summary.format_version == sc.FORMAT_VERSION
    assert summary.trial == trial()
    assert summary.backend["kind"] == "real"
    assert summary.backend["arm1_serial"] == "295341-1325481"
    assert summary.backend["extra_host0"] == "172.16.0.2"
    expected = keypoints(1)
    assert summary.keypoints is not None
    assert summary.psi == pytest.approx(expected.psi, abs=1e-15)
    np.testing.assert_array_equal(summary.keypoints.elbow.position, expected.elbow.position)
    assert summary.stats is not None and summary.stats.ended is EndReason.COMPLETED
    assert summary.samples == 300 and summary.message_counts[sc.ROBOT_STATE] == 300
    kinds = [e.kind for e in read_session(path).events]
    assert kinds == ["start", "keypoints_set", "demonstration_start", "stop"]


def test_garment_path_and_status_channels(tmp_path):
    path = tmp_path / "s.mcap"
    writer = SessionWriter(
        path, session_id="s", trial=trial(), backend=BACKEND, origin=ClockOrigin(0.0, 10**18)
    )
    for state in make_states(10):
        writer.write_state(state)
    ring = np.column_stack([np.cos(np.arange(8)), np.sin(np.arange(8)), np.ones(8)]) * 0.05
    writer.write_garment(GarmentState(time=0.005, armscye=ring, fell_off=False, held=(True, True)))
    path_positions = np.linspace([0.4, -0.3, 0.4], [0.5, -0.2, 0.3], 5)[None]
    writer.write_path(0.009, TimedPath(np.linspace(0, 1, 5), path_positions, (0,)), "policy.npz")
    writer.write_status(0.009, {"elapsed": 0.009, "samples": 10, "dropped_queue": 0})
    writer.close(RecordingStats(EndReason.STOPPED, "", 10, 0, 0, 0.001, 0.009, 0.0))
    session = read_session(path)
    assert session.garment_times.tolist() == [0.005]
    np.testing.assert_allclose(session.garment_armscye[0], ring)
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded = {m.channel.topic: m.decoded_message for m in reader.iter_decoded_messages()}
    generated = decoded["/path/generated"]
    assert generated.source == "policy.npz" and len(generated.arms[0].positions) == 5
    assert decoded["/capture/status"].samples == 10


def test_foxglove_channels_show_arms_end_effectors_paths_and_the_person(tmp_path):
    path = tmp_path / "s.mcap"
    states = write_session(path, n=3000, seed=2)
    by_time = {round(s.time * 1e9): s for s in states}
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        schema_of = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert schema_of["/tf"] == "foxglove.FrameTransforms"
        assert schema_of["/arm0/ee_pose"] == "foxglove.PoseInFrame"
        assert schema_of["/scene/arm"] == schema_of["/scene/paths"] == "foxglove.SceneUpdate"
        t0 = min(m.log_time for _, _, m in reader.iter_messages(topics=["/robot/state"]))
        tf_count = 0
        children: set[str] = set()
        for _, channel, message, decoded in reader.iter_decoded_messages(
            topics=["/tf", "/arm1/ee_pose", "/scene/arm", "/scene/paths"]
        ):
            state = by_time[message.log_time - t0]
            if channel.topic == "/tf":
                tf_count += 1
                for tf in decoded.transforms:
                    children.add(tf.child_frame_id)
                    if tf.child_frame_id == "arm0_ee":
                        pose = state.arms[0].ee_pose
                        t = tf.translation
                        np.testing.assert_allclose([t.x, t.y, t.z], pose[:3, 3])
                        r = tf.rotation
                        matrix = Rotation.from_quat([r.x, r.y, r.z, r.w]).as_matrix()
                        np.testing.assert_allclose(matrix, pose[:3, :3], atol=1e-12)
            elif channel.topic == "/arm1/ee_pose":
                assert decoded.frame_id == "world"
                p = decoded.pose.position
                np.testing.assert_allclose([p.x, p.y, p.z], state.arms[1].ee_pose[:3, 3])
            elif channel.topic == "/scene/arm":
                spheres = decoded.entities[0].spheres
                centres = [
                    [s.pose.position.x, s.pose.position.y, s.pose.position.z] for s in spheres
                ]
                expected = keypoints(2)
                np.testing.assert_allclose(
                    centres,
                    [expected.wrist.position, expected.elbow.position, expected.shoulder.position],
                )
            else:
                line = decoded.entities[0].lines[0]
                assert len(line.points) >= 2
    assert {"arm0_base", "arm1_base", "arm0_ee", "arm1_ee", "dressing_frame"} <= children
    assert 55 <= tf_count <= 62, "the Foxglove view at 20 Hz over 3 s"


def test_files_are_chunked_zstd_indexed_and_each_chunk_spans_one_flush(tmp_path):
    path = tmp_path / "s.mcap"
    write_session(path, n=1000, flush_every=25)
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and len(summary.chunk_indexes) >= 40
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert all(c.chunk_length > 0 for c in summary.chunk_indexes)
    spans = [(c.message_end_time - c.message_start_time) / 1e9 for c in summary.chunk_indexes]
    assert max(spans) <= 0.025
    assert sum(c.compressed_size for c in summary.chunk_indexes) < sum(
        c.uncompressed_size for c in summary.chunk_indexes
    )


@pytest.mark.parametrize("engine", list(Engine))
def test_each_chunk_close_is_one_write_and_nothing_reaches_the_file_between(
    tmp_path, monkeypatch, engine
):
    path = tmp_path / "s.mcap"
    writer = open_writer(path, config=WriterConfig(engine=engine))
    writes = []
    write = os.write
    monkeypatch.setattr(
        sink.os, "write", lambda fd, data: writes.append(len(data)) or write(fd, data)
    )
    states = make_states(100)
    for start in range(0, 100, 25):
        size = path.stat().st_size
        writer.write_states(states[start : start + 25])
        assert writes == [] and path.stat().st_size == size  # the open chunk stays in memory
        writer.flush()
        assert len(writes) == 1 and path.stat().st_size == size + writes[0]
        writes.clear()
    writer.close(RecordingStats(EndReason.COMPLETED, "", 100, 0, 0, 0.001, 0.099, 0.0))
    assert read_session(path).arms[0].seq.tolist() == list(range(100))


def test_chunks_closed_by_size_inside_a_batch_keep_every_count(tmp_path):
    path = tmp_path / "s.mcap"
    writer = open_writer(
        path, config=WriterConfig(chunk_size=4096)
    )  # a chunk every six states or so
    states = make_states(300)
    states = states[:100] + states[101:]  # one cycle lost: a 2 ms gap
    writer.write_states(states[:150])
    assert writer.samples == 150 and writer._open_bytes < 4096
    writer.write_states(states[150:])
    writer.flush()
    assert writer.samples == 299 and writer.first_time == 0.0
    assert writer.last_time == states[-1].time
    assert writer.max_gap == pytest.approx(0.002)
    writer.close(RecordingStats(EndReason.COMPLETED, "", 299, 0, 1, 0.002, 0.299, 0.0))
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and len(summary.chunk_indexes) >= 40
    assert read_session(path).arms[0].seq.tolist() == [s.seq for s in states]


def _messages_and_chunks(path):
    """Every message (topic, log time, data) and the first log time of each chunk."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        messages = [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages()]
    return messages, sorted(index.message_start_time for index in summary.chunk_indexes)


@pytest.mark.parametrize("clock", ["steady", "a step back", "a repeated time"])
def test_a_batch_writes_what_one_state_at_a_time_writes_view_and_chunk_closes_included(
    tmp_path, clock
):
    states = make_states(600, seed=4)
    if clock != "steady":  # the batch is then not in time order, or has a zero step
        s = states[300]
        time = s.time - 0.05 if clock == "a step back" else states[299].time
        states[300] = type(s)(s.seq, time, s.arms)
    files = {}
    for way in ("one at a time", "batches"):
        path = tmp_path / f"{way}.mcap"
        config = WriterConfig(chunk_size=20_000)  # a chunk closed by size every ~30 states
        writer = open_writer(path, config=config, created_ns=10**18)
        writer.write_keypoints(keypoints(), 0.0)  # the view's /spherical at 100 Hz, /tf at 20
        if way == "batches":
            for start in (0, 250, 251, 420):
                writer.write_states(states[start : {0: 250, 250: 251, 251: 420}.get(start, 600)])
        else:
            for state in states:
                writer.write_state(state)
        assert writer.samples == 600
        files[way] = (writer.max_gap, writer.first_time)
        writer.close(RecordingStats(EndReason.COMPLETED, "", 600, 0, 0, 0.001, 0.6, 0.0))
        files[way] += _messages_and_chunks(path)
    one, batched = files["one at a time"], files["batches"]
    assert batched[0] == one[0] and batched[1] == one[1]  # max gap, first time
    topics = {topic for topic, _, _ in one[2]}
    assert {"/robot/state", "/spherical", "/tf"} <= topics
    assert batched[2] == one[2]  # the same messages, in the same order
    assert batched[3] == one[3] and len(one[3]) > 15  # chunks closed at the same states


def test_a_state_without_a_time_is_a_clear_error_and_the_states_before_it_stay(tmp_path):
    states = make_states(20)
    s = states[12]
    states[12] = type(s)(s.seq, float("nan"), s.arms)
    writer = open_writer(tmp_path / "s.mcap")
    writer.write_states(states[:10])
    with pytest.raises(SessionError, match="cycle 12 has the time nan"):
        writer.write_states(states[10:])
    writer.close(RecordingStats(EndReason.COMPLETED, "", 10, 0, 0, 0.001, 0.01, 0.0))
    assert read_session(tmp_path / "s.mcap").arms[0].seq.tolist() == list(range(10))


def test_close_twice_is_safe_and_writing_after_close_is_refused(tmp_path):
    path = tmp_path / "s.mcap"
    writer = SessionWriter(
        path, session_id="s", trial=trial(), backend=BACKEND, origin=ClockOrigin(0.0, 10**18)
    )
    stats = RecordingStats(EndReason.COMPLETED, "", 0, 0, 0, 0.0, 0.0, 0.0)
    writer.close(stats)
    writer.close(stats)
    with pytest.raises(SessionWriteError, match="closed"):
        writer.write_event(0.0, EventKind.NOTE)
    assert read_summary(path).samples == 0
    with pytest.raises(SessionWriteError, match="already exists"):
        SessionWriter(
            path, session_id="s", trial=trial(), backend=BACKEND, origin=ClockOrigin(0.0, 10**18)
        )


def test_writer_config_is_validated():
    with pytest.raises(ValueError, match="chunk_interval"):
        WriterConfig(chunk_interval=0)
    with pytest.raises(ValueError, match="chunk_size"):
        WriterConfig(chunk_size=10)


@pytest.mark.parametrize("engine", list(Engine))
def test_every_chunk_carries_message_indexes_pointing_at_its_messages(tmp_path, engine):
    path = tmp_path / "s.mcap"
    write_session(path, n=1000, flush_every=25, config=WriterConfig(engine=engine))
    assert check_message_indexes(path) >= 40


def _messages(path):
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        messages = sorted(
            (channel.topic, message.log_time, message.data)
            for _, channel, message in reader.iter_messages(log_time_order=False)
        )
    return metadata, messages


def test_the_rust_and_the_python_writer_write_the_same_session(tmp_path):
    files = {}
    for engine in Engine:
        files[engine] = tmp_path / f"{engine.value}.mcap"
        write_session(
            files[engine],
            n=700,
            seed=4,
            session_id="s",
            created_ns=10**18,
            config=WriterConfig(engine=engine),
        )
    rust, python = _messages(files[Engine.FOXGLOVE]), _messages(files[Engine.MCAP])
    assert rust[0] == python[0], "metadata records"
    assert len(rust[1]) == len(python[1]) > 700
    assert rust[1] == python[1], "every message, byte for byte"


def test_spherical_channel_gives_each_arm_r_theta_phi_in_the_dressing_frame(tmp_path):
    path = tmp_path / "s.mcap"
    states = write_session(path, n=2000, seed=6)  # keypoints set at cycle 400
    by_time = {round(s.time * 1e9): s for s in states}
    frame = keypoints(6).frame
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        t0 = min(m.log_time for _, _, m in reader.iter_messages(topics=["/robot/state"]))
        rows = [
            (by_time[m.log_time - t0], d)
            for _, _, m, d in reader.iter_decoded_messages(topics=[sc.SPHERICAL])
        ]
    assert 155 <= len(rows) <= 162, "100 Hz over the 1.6 s after the keypoints"
    assert min(state.time for state, _ in rows) >= states[400].time
    for state, message in rows:
        assert message.time == state.time
        positions = np.array([arm.ee_pose[:3, 3] for arm in state.arms])
        expected = frame.to_spherical(positions)
        got = [
            [message.r1, message.theta1, message.phi1],
            [message.r2, message.theta2, message.phi2],
        ]
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


def test_a_file_from_the_previous_writer_still_reads_exports_and_recovers(tmp_path):
    with open(OLD_WRITER_FILE, "rb") as stream:
        old = make_reader(stream).get_summary()
    assert old is not None and all(not c.message_index_offsets for c in old.chunk_indexes)
    summary = read_summary(OLD_WRITER_FILE)
    assert summary.samples == 150 and summary.format_version == sc.FORMAT_VERSION
    assert summary.keypoints is not None and summary.stats is not None
    session = read_session(OLD_WRITER_FILE)
    expected = make_states(150, seed=5)
    np.testing.assert_array_equal(session.arms[1].q, [s.arms[1].q for s in expected])
    assert session.events[0].kind == "start"
    for suffix in (".csv", ".parquet"):
        export_session(OLD_WRITER_FILE, tmp_path / f"old{suffix}")
        assert (tmp_path / f"old{suffix}").stat().st_size > 0
    report = recover_session(OLD_WRITER_FILE, tmp_path / "indexed.mcap")
    assert report.complete and report.messages > 150
    check_message_indexes(report.output)
    np.testing.assert_array_equal(read_session(report.output).arms[0].tau, session.arms[0].tau)
