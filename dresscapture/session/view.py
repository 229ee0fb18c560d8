"""The Foxglove view of a recording: decimated channels that Foxglove's 3-D panel draws.

:class:`FoxgloveView` turns the control-rate robot states into ``/tf`` (arm bases, end
effectors, the dressing frame), ``/arm{i}/ee_pose`` and the end-effector paths of
``/scene/paths``, at the rates of :class:`~dresscapture.session.writer.WriterConfig`. The
frequent ones (``/tf``, the poses, ``/spherical``) are serialized directly
(:mod:`dresscapture.session.wire`), the frames that do not move encoded once; they are byte for
byte what protobuf writes for the messages of :mod:`dresscapture.session.foxglove`'s builders,
which build the rest.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Protocol

import numpy as np

from dresscapture.robots.base import BackendInfo, RobotState
from dresscapture.session import foxglove as fg
from dresscapture.session import schemas as sc
from dresscapture.session import wire
from dresscapture.session.keypoints import KeypointSet

# Foxglove's FrameTransforms and PoseInFrame serialized directly, byte for byte what protobuf
# writes for the messages of fg.frame_transforms and fg.pose_in_frame (the tests compare them):
# fields in number order, zero doubles left out, every sub-message present once assigned.

_WORLD_FRAME_ID = wire.message_field(2, fg.WORLD.encode())


def frame_fields(parent: str, child: str) -> bytes:
    """A ``FrameTransform``'s ``parent_frame_id`` and ``child_frame_id`` fields."""
    return wire.message_field(2, parent.encode()) + wire.message_field(3, child.encode())


def _vector_and_quaternion(number: int, vector: bytes, quaternion: bytes) -> bytes:
    """A serialized ``Vector3`` as field ``number`` and a ``Quaternion`` as field ``number + 1``."""
    return wire.message_field(number, vector) + wire.message_field(number + 1, quaternion)


def transform_fields(
    parent: str, child: str, position: list[float], quat_xyzw: list[float]
) -> bytes:
    """A ``FrameTransform`` without its timestamp: frames, translation (3,), rotation (x, y, z,
    w)."""
    vector, quaternion = wire.encode_doubles(position), wire.encode_doubles(quat_xyzw)
    return frame_fields(parent, child) + _vector_and_quaternion(4, vector, quaternion)


def encode_frame_transforms(stamp: bytes, transforms: list[bytes]) -> bytes:
    """``FrameTransforms`` of transforms (:func:`transform_fields`) sharing one timestamp field
    (``wire.message_field(1, wire.timestamp(time_ns))``)."""
    return b"".join([wire.message_field(1, stamp + fields) for fields in transforms])


class ViewRates(Protocol):
    """The rates of the view (:class:`~dresscapture.session.writer.WriterConfig` has them)."""

    @property
    def viz_rate_hz(self) -> float: ...
    @property
    def path_rate_hz(self) -> float: ...
    @property
    def path_block(self) -> float: ...
    @property
    def path_update(self) -> float: ...
    @property
    def spherical_rate_hz(self) -> float: ...


class FoxgloveView:
    """Foxglove messages for a stream of robot states (one writer thread uses it)."""

    def __init__(self, backend: BackendInfo, rates: ViewRates) -> None:
        n_arms = len(backend.arms)
        self._backend = backend
        self._rates = rates
        self._next_viz = -math.inf
        self._next_path = -math.inf
        self._next_spherical = math.inf  # once the keypoints are set
        self.next_due = -math.inf
        """Backend time of the next state that has messages due (the writer skips the others)."""
        self._points: list[list[list[float]]] = [[] for _ in range(n_arms)]
        self._block = 0
        self._block_start: float | None = None
        self._last_update = 0.0
        self._pose_topics = [sc.arm_pose_topic(i) for i in range(n_arms)]
        self._ee_frames = [frame_fields(fg.WORLD, fg.ee_frame(i)) for i in range(n_arms)]
        self.set_keypoints(None)

    def set_keypoints(self, keypoints: KeypointSet | None) -> None:
        """Frames that do not move: arm bases and, once known, the dressing frame."""
        frames = [(fg.WORLD, fg.base_frame(i)) for i in range(len(self._backend.arms))]
        poses = [np.asarray(info.base_pose) for info in self._backend.arms]
        if keypoints is not None:
            frames.append((fg.WORLD, fg.DRESSING_FRAME))
            poses.append(fg.dressing_frame_transform(keypoints))
        quats = fg.quaternions_xyzw(np.array([pose[:3, :3] for pose in poses]))
        self._static_transforms = [
            transform_fields(parent, child, pose[:3, 3].tolist(), quat)
            for (parent, child), pose, quat in zip(frames, poses, quats, strict=True)
        ]
        if keypoints is not None:
            frame = keypoints.frame
            self._frame_origin = frame.origin.tolist()
            self._frame_axes = frame.rotation.T.tolist()  # rows: the frame's x, y, z in world
            self._next_spherical = -math.inf
            self.next_due = -math.inf

    def _spherical(self, state: RobotState) -> bytes:
        """``/spherical``: every end effector's (r, θ, φ) in the dressing frame.

        The same maths as :meth:`DressingFrame.to_spherical`, in plain floats: a handful of
        points per call, where numpy's per-call overhead would dominate.
        """
        ox, oy, oz = self._frame_origin
        (xx, xy, xz), (yx, yy, yz), (zx, zy, zz) = self._frame_axes
        values = [state.time]
        for arm in state.arms:
            px, py, pz = arm.ee_pose[:3, 3].tolist()
            dx, dy, dz = px - ox, py - oy, pz - oz
            x = dx * xx + dy * xy + dz * xz
            y = dx * yx + dy * yy + dz * yz
            z = dx * zx + dy * zy + dz * zz
            rho = math.hypot(x, y)
            phi = math.atan2(y, x)
            if phi >= math.pi:  # atan2 returns (-pi, pi]; the paper uses [-pi, pi)
                phi -= 2.0 * math.pi
            values += (math.hypot(rho, z), math.atan2(rho, z), phi)
        return wire.encode_doubles(values)

    def messages(self, state: RobotState, log_time: int) -> Iterator[tuple[str, bytes]]:
        """The ``(topic, serialized message)`` pairs due at this state (mostly none)."""
        t = state.time
        if t >= self._next_viz:
            self._next_viz = t + 1.0 / self._rates.viz_rate_hz
            yield from self._poses(state, log_time)
        if t >= self._next_path:
            self._next_path = t + 1.0 / self._rates.path_rate_hz
            yield from self._paths(state, log_time)
        if t >= self._next_spherical:
            self._next_spherical = t + 1.0 / self._rates.spherical_rate_hz
            yield sc.SPHERICAL, self._spherical(state)
        self.next_due = min(self._next_viz, self._next_path, self._next_spherical)

    def _poses(self, state: RobotState, log_time: int) -> Iterator[tuple[str, bytes]]:
        rotations = [arm.ee_pose[:3, :3] for arm in state.arms]
        positions = [arm.ee_pose[:3, 3].tolist() for arm in state.arms]
        quats = fg.quaternions_xyzw(np.array(rotations))
        stamp = wire.message_field(1, wire.timestamp(log_time))
        encoded = [
            (wire.encode_doubles(position), wire.encode_doubles(quat))
            for position, quat in zip(positions, quats, strict=True)
        ]
        moving = [
            frames + _vector_and_quaternion(4, *pose)
            for frames, pose in zip(self._ee_frames, encoded, strict=True)
        ]
        yield "/tf", encode_frame_transforms(stamp, self._static_transforms + moving)
        for topic, pose in zip(self._pose_topics, encoded, strict=True):
            yield (
                topic,
                stamp + _WORLD_FRAME_ID + wire.message_field(3, _vector_and_quaternion(1, *pose)),
            )

    def _paths(self, state: RobotState, log_time: int) -> Iterator[tuple[str, bytes]]:
        if self._block_start is None:
            self._block_start = self._last_update = state.time
        for i, arm in enumerate(state.arms):
            self._points[i].append(arm.ee_position.tolist())
        new_block = state.time - self._block_start >= self._rates.path_block
        if new_block or state.time - self._last_update >= self._rates.path_update:
            self._last_update = state.time
            for i, points in enumerate(self._points):
                if len(points) >= 2:
                    segment = fg.path_segment(log_time, i, self._block, np.array(points))
                    yield "/scene/paths", segment.SerializeToString()
        if new_block:
            self._block += 1
            self._block_start = state.time
            self._points = [points[-1:] for points in self._points]
