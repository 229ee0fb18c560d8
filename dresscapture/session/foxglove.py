"""Foxglove messages that make a session show up in Foxglove's 3-D panel.

All in the fixed frame ``world``: the arm bases and end effectors as frame transforms on ``/tf``
(plus the dressing frame once keypoints exist), the end-effector poses as ``PoseInFrame``, and
scene entities for the person's arm (keypoints and segments), the end-effector paths, the
generated path of a replay and the garment's armscye ring. Builders are pure functions from
arrays (metres, radians; poses as 4x4 transforms) to protobuf messages.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from numpy.typing import NDArray

from dresscapture.session.keypoints import KEYPOINT_NAMES, KeypointSet
from dresscapture.session.schemas import FrameTransforms, PoseInFrame, SceneUpdate

FloatArray = NDArray[np.float64]

WORLD = "world"
DRESSING_FRAME = "dressing_frame"

#: Display colours (r, g, b, a) per arm and for the person's arm.
ARM_COLORS = ((1.0, 0.55, 0.1, 1.0), (0.2, 0.55, 1.0, 1.0))
PERSON_COLOR = (0.85, 0.75, 0.65, 1.0)
GENERATED_COLOR = (0.2, 0.8, 0.3, 1.0)
_AXIS_COLORS = ((1.0, 0.0, 0.0, 1.0), (0.0, 0.8, 0.0, 1.0), (0.0, 0.3, 1.0, 1.0))


def base_frame(arm: int) -> str:
    """Frame id of an arm's base."""
    return f"arm{arm}_base"


def ee_frame(arm: int) -> str:
    """Frame id of an arm's end effector."""
    return f"arm{arm}_ee"


def quaternions_xyzw(rotations: FloatArray) -> list[list[float]]:
    """Rotation matrices (K, 3, 3) → unit quaternions ``[x, y, z, w]`` (Foxglove's order).

    Pinocchio's (Eigen's) conversion, about a microsecond per matrix — this runs at the writer's
    rate, where SciPy's ``Rotation.from_matrix`` costs a hundred times more per call.
    """
    matrices = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    quats: list[list[float]] = [pin.Quaternion(m).normalized().coeffs().tolist() for m in matrices]
    return quats


def _set_pose(pose: Any, position: Sequence[float], quat_xyzw: Sequence[float]) -> None:
    pose.position.x, pose.position.y, pose.position.z = position
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = quat_xyzw


def _color(target: Any, rgba: Sequence[float]) -> None:
    target.r, target.g, target.b, target.a = rgba


def frame_transforms(
    time_ns: int,
    frames: Sequence[tuple[str, str]],
    positions: Sequence[Sequence[float]],
    quats_xyzw: Sequence[Sequence[float]],
) -> Any:
    """``FrameTransforms`` for ``(parent, child)`` pairs, positions (K, 3), quaternions (K, 4)."""
    message = FrameTransforms()
    for (parent, child), position, quat in zip(frames, positions, quats_xyzw, strict=True):
        tf = message.transforms.add(parent_frame_id=parent, child_frame_id=child)
        tf.timestamp.FromNanoseconds(time_ns)
        tf.translation.x, tf.translation.y, tf.translation.z = position
        tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = quat
    return message


def pose_in_frame(time_ns: int, position: Sequence[float], quat_xyzw: Sequence[float]) -> Any:
    """A world ``PoseInFrame`` from a position (3,) and a quaternion (x, y, z, w)."""
    message = PoseInFrame(frame_id=WORLD)
    message.timestamp.FromNanoseconds(time_ns)
    _set_pose(message.pose, position, quat_xyzw)
    return message


def dressing_frame_transform(keypoints: KeypointSet) -> FloatArray:
    """``T_world_dressing`` of a keypoint set's frame {O}, shape (4, 4)."""
    transform = np.eye(4)
    transform[:3, :3] = keypoints.frame.rotation
    transform[:3, 3] = keypoints.frame.origin
    return transform


def _entity(update: Any, time_ns: int, entity_id: str, frame_id: str = WORLD) -> Any:
    entity = update.entities.add(id=entity_id, frame_id=frame_id)
    entity.timestamp.FromNanoseconds(time_ns)
    return entity


def _line(
    entity: Any,
    points: FloatArray,
    rgba: Sequence[float],
    thickness: float,
    kind: int = LinePrimitive.LINE_STRIP,
) -> None:
    line = entity.lines.add(type=kind, thickness=thickness, scale_invariant=False)
    line.pose.orientation.w = 1.0
    _color(line.color, rgba)
    for x, y, z in np.asarray(points, dtype=np.float64).tolist():
        line.points.add(x=x, y=y, z=z)


def arm_scene(time_ns: int, keypoints: KeypointSet) -> SceneUpdate:
    """The person's arm: a sphere per keypoint, forearm and upper arm, the frame's axes."""
    update = SceneUpdate()
    entity = _entity(update, time_ns, "person_arm")
    points = np.stack([getattr(keypoints, name).position for name in KEYPOINT_NAMES])
    for point in points:
        sphere = entity.spheres.add()
        sphere.pose.position.x, sphere.pose.position.y, sphere.pose.position.z = point.tolist()
        sphere.pose.orientation.w = 1.0
        sphere.size.x = sphere.size.y = sphere.size.z = 0.04
        _color(sphere.color, PERSON_COLOR)
    _line(entity, points, PERSON_COLOR, 0.03)
    axes = _entity(update, time_ns, "dressing_frame_axes", DRESSING_FRAME)
    for axis, rgba in enumerate(_AXIS_COLORS):
        tip = np.zeros((2, 3))
        tip[1, axis] = 0.1
        _line(axes, tip, rgba, 0.005)
    return update


def path_segment(time_ns: int, arm: int, block: int, points: FloatArray) -> SceneUpdate:
    """One block of an end-effector path (entity ``arm{arm}_path_{block}``), points (N, 3).

    Paths are written as consecutive blocks that Foxglove keeps until replaced, so each update
    carries only the newest block instead of the whole path so far.
    """
    update = SceneUpdate()
    entity = _entity(update, time_ns, f"arm{arm}_path_{block:05d}")
    _line(entity, points, ARM_COLORS[arm % 2], 0.004)
    return update


def generated_path_scene(time_ns: int, paths: Sequence[tuple[int, FloatArray]]) -> SceneUpdate:
    """The path a replay executes, one line per arm (``(arm, positions (M, 3))`` pairs)."""
    update = SceneUpdate()
    for arm, positions in paths:
        entity = _entity(update, time_ns, f"arm{arm}_generated_path")
        _line(entity, positions, GENERATED_COLOR, 0.006)
    return update


def garment_scene(time_ns: int, armscye: FloatArray) -> SceneUpdate:
    """The armscye ring as a closed line, points (M, 3)."""
    update = SceneUpdate()
    entity = _entity(update, time_ns, "armscye")
    _line(entity, armscye, (0.9, 0.2, 0.6, 1.0), 0.006, LinePrimitive.LINE_LOOP)
    return update
