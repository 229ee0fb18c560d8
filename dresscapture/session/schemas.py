"""The session file format: topics, message schemas and the format version.

Every session is one MCAP file. Custom messages are protobuf (package
``dresscapture.session.v1``); their descriptors are built here in code, so no ``protoc`` step
and no generated modules exist. They reuse Foxglove's types (``foxglove.Point3``,
``foxglove.Vector3``, ``foxglove.Pose``, ``foxglove.KeyValuePair``) so tools that know those
show them. The visualisation channels use Foxglove's own messages unchanged
(:mod:`dresscapture.session.foxglove`), so a session opens in Foxglove's 3-D panel.

docs/sessions.md documents the same topics for people; keep them in step.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

from foxglove_schemas_protobuf import (  # imported for their descriptors in the default pool
    FrameTransforms_pb2,
    KeyValuePair_pb2,
    Point3_pb2,
    Pose_pb2,
    PoseInFrame_pb2,
    SceneUpdate_pb2,
    Vector3_pb2,
)
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap_protobuf.schema import build_file_descriptor_set

#: Version of the file format as a whole (topics, metadata records, message schemas). A reader
#: opens files of this version and older; a newer file is refused with a message to upgrade.
FORMAT_VERSION = 1

#: Protobuf package of the custom messages; its ``v1`` changes only with an incompatible schema.
PACKAGE = "dresscapture.session.v1"

_FILE_NAME = "dresscapture/session/v1.proto"

_F = descriptor_pb2.FieldDescriptorProto
_SCALARS = {
    "double": _F.TYPE_DOUBLE,
    "uint64": _F.TYPE_UINT64,
    "uint32": _F.TYPE_UINT32,
    "int32": _F.TYPE_INT32,
    "bool": _F.TYPE_BOOL,
    "string": _F.TYPE_STRING,
}

# message name -> fields (name, type, repeated). Field numbers follow the order, from 1; append
# new fields at the end only, never renumber (that would break every recorded file).
_MESSAGES: dict[str, list[tuple[str, str, bool]]] = {
    "ArmState": [
        ("arm", "uint32", False),  # 0 or 1
        ("q", "double", True),  # joint positions, rad, (7,)
        ("dq", "double", True),  # joint velocities, rad/s, (7,)
        ("tau", "double", True),  # measured joint torques, N m, (7,)
        ("ee_pose", "double", True),  # T_world_ee, 4x4 column-major (Franka's O_T_EE layout)
        ("gripper_width", "double", False),  # m
    ],
    "RobotState": [
        ("seq", "uint64", False),  # control cycle counter of the backend, +1 per cycle
        ("time", "double", False),  # backend clock, s since connect
        ("arms", ".dresscapture.session.v1.ArmState", True),  # one per arm, in arm order
    ],
    "Keypoint": [
        ("name", "string", False),  # wrist | elbow | shoulder
        ("position", ".foxglove.Point3", False),  # world, m
        ("arm", "int32", False),  # arm whose end effector touched it, -1 if none
        ("method", "string", False),  # end_effector | scripted | typed
        ("tool_offset", ".foxglove.Vector3", False),  # in the end-effector frame, m
        ("time", "double", False),  # backend clock when confirmed, s
    ],
    "KeypointSet": [
        ("time", "double", False),
        ("wrist", ".dresscapture.session.v1.Keypoint", False),
        ("elbow", ".dresscapture.session.v1.Keypoint", False),
        ("shoulder", ".dresscapture.session.v1.Keypoint", False),
        ("psi", "double", False),  # elbow angle, rad
        ("frame", ".foxglove.Pose", False),  # dressing frame {O} in world (origin, axes)
        ("forearm_length", "double", False),  # |P_wrist - P_elbow|, m
        ("upper_arm_length", "double", False),  # |P_shoulder - P_elbow|, m
    ],
    "Event": [
        ("time", "double", False),
        ("kind", "string", False),  # see dresscapture.session.records.EventKind
        ("message", "string", False),
        ("fields", ".foxglove.KeyValuePair", True),
    ],
    "GarmentState": [
        ("time", "double", False),
        ("armscye", ".foxglove.Point3", True),  # armscye ring, world, m
        ("fell_off", "bool", False),
        ("held", "bool", True),  # per gripper
        ("strain", "double", True),  # per armscye edge (point i to i+1): length / rest - 1
    ],
    "ArmPath": [
        ("arm", "uint32", False),
        ("positions", ".foxglove.Point3", True),  # world, m
    ],
    "GeneratedPath": [
        ("time", "double", False),  # backend clock when the path was handed to the backend
        ("source", "string", False),  # e.g. the policy file and its provenance digest
        ("times", "double", True),  # s from the start of the motion
        ("arms", ".dresscapture.session.v1.ArmPath", True),
    ],
    "CaptureStatus": [
        ("time", "double", False),
        ("elapsed", "double", False),  # s of backend time since the recording started
        ("samples", "uint64", False),  # control cycles written
        ("dropped_queue", "uint64", False),  # cycles lost because the writer queue was full
        ("missing_cycles", "uint64", False),  # cycles missing from the backend (seq gaps)
        ("max_gap", "double", False),  # largest time between consecutive samples, s
        ("writer_cpu", "double", False),  # CPU time writing the file took so far, s
    ],
    "SphericalState": [
        ("time", "double", False),  # backend clock, s
        ("r1", "double", False),  # arm 1's end effector in the dressing frame: radius, m
        ("theta1", "double", False),  # polar angle from the frame's z axis, rad, [0, pi]
        ("phi1", "double", False),  # azimuth from the x axis (towards the elbow), rad, [-pi, pi)
        ("r2", "double", False),  # the same for arm 2
        ("theta2", "double", False),
        ("phi2", "double", False),
    ],
}


def _file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    fdp = descriptor_pb2.FileDescriptorProto(
        name=_FILE_NAME,
        package=PACKAGE,
        syntax="proto3",
        dependency=[
            Point3_pb2.DESCRIPTOR.name,
            Vector3_pb2.DESCRIPTOR.name,
            Pose_pb2.DESCRIPTOR.name,
            KeyValuePair_pb2.DESCRIPTOR.name,
        ],
    )
    for name, fields in _MESSAGES.items():
        message = fdp.message_type.add(name=name)
        for number, (field_name, kind, repeated) in enumerate(fields, start=1):
            field = message.field.add(
                name=field_name,
                number=number,
                label=_F.LABEL_REPEATED if repeated else _F.LABEL_OPTIONAL,
            )
            if kind in _SCALARS:
                field.type = _SCALARS[kind]
            else:
                field.type = _F.TYPE_MESSAGE
                field.type_name = kind
    return fdp


def _message_classes() -> dict[str, Any]:
    pool = descriptor_pool.Default()
    try:
        pool.FindFileByName(_FILE_NAME)
    except KeyError:
        pool.Add(_file_descriptor())
    return {
        name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{PACKAGE}.{name}"))
        for name in _MESSAGES
    }


_CLASSES = _message_classes()

ArmStateMsg: Any = _CLASSES["ArmState"]
RobotStateMsg: Any = _CLASSES["RobotState"]
KeypointMsg: Any = _CLASSES["Keypoint"]
KeypointSetMsg: Any = _CLASSES["KeypointSet"]
EventMsg: Any = _CLASSES["Event"]
GarmentStateMsg: Any = _CLASSES["GarmentState"]
ArmPathMsg: Any = _CLASSES["ArmPath"]
GeneratedPathMsg: Any = _CLASSES["GeneratedPath"]
CaptureStatusMsg: Any = _CLASSES["CaptureStatus"]
SphericalStateMsg: Any = _CLASSES["SphericalState"]

PoseInFrame: Any = PoseInFrame_pb2.PoseInFrame
FrameTransforms: Any = FrameTransforms_pb2.FrameTransforms
SceneUpdate: Any = SceneUpdate_pb2.SceneUpdate


@dataclass(frozen=True)
class Topic:
    """One channel of the file format: its topic name and the protobuf message it carries."""

    name: str
    message: Any
    """The protobuf message class."""
    description: str

    @property
    def schema_name(self) -> str:
        """Fully qualified protobuf name, the MCAP schema name of the channel."""
        return str(self.message.DESCRIPTOR.full_name)


#: Both arms' states, one message per control cycle.
ROBOT_STATE = "/robot/state"
#: Both end effectors in the dressing frame (r, theta, phi per arm) once the keypoints are set.
SPHERICAL = "/spherical"


@functools.cache
def schema_data(schema_name: str) -> bytes:
    """The serialized ``FileDescriptorSet`` of a topic's message (computed once per process)."""
    message = next(t.message for t in TOPICS.values() if t.schema_name == schema_name)
    data: bytes = build_file_descriptor_set(message).SerializeToString()
    return data


def arm_pose_topic(arm: int) -> str:
    """Topic of one arm's end-effector pose for Foxglove (decimated)."""
    return f"/arm{arm}/ee_pose"


def _topics() -> dict[str, Topic]:
    topics = [
        Topic(ROBOT_STATE, RobotStateMsg, "both arms' states, one message per control cycle"),
        Topic("/keypoints", KeypointSetMsg, "wrist, elbow, shoulder, psi and the dressing frame"),
        Topic("/events", EventMsg, "start, stop, keypoint captured, discard, stop button, ..."),
        Topic("/garment", GarmentStateMsg, "garment state from the twin"),
        Topic("/path/generated", GeneratedPathMsg, "the path a replay executes"),
        Topic("/capture/status", CaptureStatusMsg, "recording counters, once per second"),
        Topic("/tf", FrameTransforms, "world -> arm bases, end effectors, dressing frame"),
        Topic(arm_pose_topic(0), PoseInFrame, "arm 0 end-effector pose (Foxglove)"),
        Topic(arm_pose_topic(1), PoseInFrame, "arm 1 end-effector pose (Foxglove)"),
        Topic("/scene/arm", SceneUpdate, "the person's arm: keypoints, segments, frame"),
        Topic("/scene/paths", SceneUpdate, "end-effector paths and the generated path"),
        Topic("/scene/garment", SceneUpdate, "the armscye ring (twin)"),
        Topic(SPHERICAL, SphericalStateMsg, "both end effectors' r, theta, phi (paper's curves)"),
    ]
    return {topic.name: topic for topic in topics}


#: Every topic of the format by name.
TOPICS: dict[str, Topic] = _topics()
