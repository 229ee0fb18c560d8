"""The live view: foxglove-sdk's WebSocket server serving a recording while it is written."""

from __future__ import annotations

import base64
import json
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from dresscapture.capture import Recorder
from dresscapture.robots.base import Mode
from dresscapture.robots.synthetic import SyntheticBackend
from dresscapture.robots.synthetic_driver import SyntheticDresser
from dresscapture.session import schemas as sc
from dresscapture.session.live_server import LiveServer, LiveServerError
from dresscapture.session.records import EndReason, Garment, TrialInfo
from dresscapture.session.store import SessionStore
from tests.session_files import keypoints

TRIAL = TrialInfo(garment=Garment(kind="tight", armscye_circumference=0.3), operator="test")
CLIENT = Path(__file__).parent / "live_client.py"
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]


def _until(ws, predicate, timeout=60.0):
    """The first frame for which ``predicate(frame)`` is true (JSON frames decoded). The
    timeout only guards against a hang: a client on a busy machine reads the stream slowly."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        frame = ws.recv(timeout=deadline - time.monotonic())
        frame = json.loads(frame) if isinstance(frame, str) else frame
        if predicate(frame):
            return frame
    raise AssertionError("the live server never sent it")


def _advertised(ws, *topics):
    """The advertised channels of ``topics`` (from the advertisement that has the first)."""

    def has(frame):
        return (
            isinstance(frame, dict)
            and frame.get("op") == "advertise"
            and any(c["topic"] == topics[0] for c in frame["channels"])
        )

    channels = {c["topic"]: c for c in _until(ws, has)["channels"]}
    return [channels[topic] for topic in topics]


def _message_class(channel):
    """The message class described by an advertised protobuf channel's schema."""
    assert channel["encoding"] == "protobuf" and channel["schemaEncoding"] == "protobuf"
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


def _first_message(ws, subscription):
    def ours(frame):
        return (
            isinstance(frame, bytes)
            and frame[0] == 0x01
            and (struct.unpack_from("<I", frame, 1)[0] == subscription)
        )

    frame = _until(ws, ours)
    (log_time,) = struct.unpack_from("<Q", frame, 5)
    return log_time, frame[13:]


@pytest.mark.parametrize(
    ("offered", "negotiated"),
    [
        (SUBPROTOCOLS, "foxglove.sdk.v1"),  # current Foxglove: both names, the SDK picks its own
        (["foxglove.websocket.v1"], "foxglove.websocket.v1"),  # older clients: the old name only
    ],
)
def test_a_client_subscribes_to_robot_state_and_decodes_it_with_the_advertised_schema(
    tmp_path, offered, negotiated
):
    store = SessionStore(tmp_path)
    with LiveServer(port=0) as live, SyntheticBackend() as robot:
        robot.set_mode(Mode.GUIDING)
        recorder = Recorder(robot, store, trial=TRIAL, keypoints=keypoints(3), live=live)
        recorder.start()
        try:
            time.sleep(0.3)  # the person's arm is written at the start, before anyone watches
            with connect(f"ws://127.0.0.1:{live.port}", subprotocols=offered) as ws:
                assert ws.subprotocol == negotiated
                info = _until(ws, lambda f: isinstance(f, dict) and f.get("op") == "serverInfo")
                assert info["name"] == "dresscapture"
                state_channel, arm_channel = _advertised(ws, sc.ROBOT_STATE, "/scene/arm")
                subscribe = [
                    {"id": 7, "channelId": state_channel["id"]},
                    {"id": 8, "channelId": arm_channel["id"]},
                ]
                ws.send(json.dumps({"op": "subscribe", "subscriptions": subscribe}))
                log_time, payload = _first_message(ws, 7)
                # The rest of the state stream is not needed: the person's arm comes next.
                ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [7]}))
                _, scene = _first_message(ws, 8)
        finally:
            result = recorder.stop()
    state = _message_class(state_channel).FromString(payload)
    assert len(state.arms) == 2 and len(state.arms[1].q) == 7 and len(state.arms[0].ee_pose) == 16
    assert state.time > 0 and state.seq > 0
    arm = _message_class(arm_channel).FromString(scene)
    assert len(arm.entities[0].spheres) == 3, "sent again for a client that came later"
    with open(result.path, "rb") as stream:
        recorded = {
            m.log_time: m.data
            for _, _, m in make_reader(stream).iter_messages(topics=[sc.ROBOT_STATE])
        }
    assert recorded[log_time] == payload, "the live message is the recorded one"


def test_a_client_that_offers_neither_name_of_the_protocol_is_refused():
    with LiveServer(port=0) as live:
        with pytest.raises(InvalidStatus, match="400"):
            connect(f"ws://127.0.0.1:{live.port}", subprotocols=["chat"])  # type: ignore[list-item]
        with connect(f"ws://127.0.0.1:{live.port}", subprotocols=SUBPROTOCOLS) as ws:
            assert ws.subprotocol == "foxglove.sdk.v1", "a refused client leaves the port working"


def test_a_port_in_use_is_a_clear_error():
    with LiveServer(port=0) as live, pytest.raises(LiveServerError, match="--live"):
        LiveServer(port=live.port)


def _client(port, seconds, *extra):
    return subprocess.Popen(
        [sys.executable, str(CLIENT), str(port), str(seconds), *extra],
        stdout=subprocess.PIPE,
        text=True,
    )


def test_subscribed_clients_fast_and_slow_never_cost_the_recording_a_sample(tmp_path, capsys):
    seconds = 8.0
    store = SessionStore(tmp_path)
    with LiveServer(port=0) as live, SyntheticBackend() as robot:
        robot.set_mode(Mode.GUIDING)
        dresser = SyntheticDresser.for_seed(2, demo_duration=seconds)
        recorder = Recorder(robot, store, trial=TRIAL, driver=dresser, live=live)
        recorder.start()
        fast = _client(live.port, seconds + 4)
        slow = _client(live.port, seconds + 4, "--read-delay", "0.02", "--old-name")
        try:
            recorder.wait(timeout=seconds)
        finally:
            result = recorder.stop(EndReason.COMPLETED)
        reports = [json.loads(client.communicate(timeout=60)[0]) for client in (fast, slow)]
    stats = result.stats
    counts = [report["messages"].get(sc.ROBOT_STATE, 0) for report in reports]
    with capsys.disabled():
        print(
            f"\n[live] {result.summary_line()}; clients received {counts[0]} (fast) and "
            f"{counts[1]} (slow) /robot/state messages"
        )
    assert stats.dropped_queue == 0 and stats.missing_cycles == 0, "not one sample lost"
    assert stats.max_gap == pytest.approx(0.001, abs=1e-9)
    assert reports[0]["subprotocol"] == "foxglove.sdk.v1"
    assert reports[1]["subprotocol"] == "foxglove.websocket.v1"
    # How much each client got depends on its own speed on this machine; the recording's
    # samples above must not.
    assert counts[0] > 0 and 0 < counts[1] < counts[0], "the slow client lost its own messages"
    assert {sc.SPHERICAL, "/tf", "/scene/paths"} <= set(reports[0]["messages"])
