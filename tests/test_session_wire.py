"""The hand-built protobuf encoding of the hot-path messages against protobuf's own serializer."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from dresscapture.robots.base import ArmState, RobotState
from dresscapture.session import foxglove as fg
from dresscapture.session import messages, view, wire
from dresscapture.session import schemas as sc
from dresscapture.session.writer import WriterConfig
from tests.session_files import BACKEND, make_states
from tests.session_files import keypoints as session_keypoints

doubles = st.floats(allow_nan=False, width=64) | st.sampled_from([0.0, -0.0, 1e-300, -1e300])


def _arm(rng: np.random.Generator, gripper: float) -> ArmState:
    return ArmState(
        q=rng.normal(size=7),
        dq=rng.normal(size=7),
        tau=rng.normal(size=7),
        ee_pose=rng.normal(size=(4, 4)),
        gripper_width=gripper,
    )


@settings(max_examples=300, deadline=None)
@given(
    seq=st.integers(0, 2**64 - 1) | st.sampled_from([0, 1, 127, 128, 16383, 16384, 2**35]),
    time=doubles,
    grippers=st.tuples(doubles, doubles),
    seed=st.integers(0, 2**32 - 1),
)
def test_robot_states_encode_byte_for_byte_as_protobuf_does(seq, time, grippers, seed):
    rng = np.random.default_rng(seed)
    state = RobotState(seq=seq, time=time, arms=tuple(_arm(rng, g) for g in grippers))
    assert wire.encode_robot_state(state) == messages.robot_state(state)


def test_recorded_states_encode_as_protobuf_does_and_decode_to_the_arrays():
    for state in make_states(200, seed=4):
        data = wire.encode_robot_state(state)
        assert data == messages.robot_state(state)
        decoded = sc.RobotStateMsg.FromString(data)
        for arm, message in zip(state.arms, decoded.arms, strict=True):
            np.testing.assert_array_equal(message.ee_pose, arm.ee_pose.T.ravel())  # column-major
            np.testing.assert_array_equal(message.q, arm.q)


def test_arrays_of_another_layout_dtype_or_shape_fall_back_to_protobuf():
    rng = np.random.default_rng(0)
    base = _arm(rng, 0.04)
    pose_f = np.asfortranarray(base.ee_pose)
    variants = [
        ArmState(base.q.astype(np.float32), base.dq, base.tau, base.ee_pose, 0.04),
        ArmState(np.arange(7), base.dq, base.tau, base.ee_pose, 0.04),  # int64
        ArmState(rng.normal(size=14)[::2], base.dq, base.tau, base.ee_pose, 0.04),  # strided
        ArmState(base.q, base.dq, rng.normal(size=6), base.ee_pose, 0.04),
        ArmState(base.q[:6], base.dq, rng.normal(size=8), base.ee_pose, 0.04),  # same total
        ArmState(base.q, base.dq, base.tau, pose_f, 0.04),
        ArmState(base.q, base.dq, base.tau, base.ee_pose.astype(">f8"), 0.04),
        ArmState(base.q, base.dq, base.tau, rng.normal(size=(4, 8))[:, ::2], 0.04),  # strided
        ArmState(base.q, base.dq, base.tau, base.ee_pose.ravel(), 0.04),  # 16, flat
        ArmState(base.q, base.dq, base.tau, base.ee_pose.astype(np.float32), 0.0),
        ArmState(np.zeros(7), np.zeros(7), np.zeros(7), np.zeros((4, 4)), -0.0),
    ]
    for arm in variants:
        state = RobotState(seq=5, time=0.005, arms=(base, arm))
        data = wire.encode_robot_state(state)
        assert data == messages.robot_state(state)
        decoded = sc.RobotStateMsg.FromString(data).arms[1]
        np.testing.assert_array_equal(decoded.q, np.asarray(arm.q, dtype=np.float64))
        np.testing.assert_array_equal(decoded.tau, arm.tau)


@given(values=st.lists(doubles, min_size=7, max_size=7))
def test_spherical_states_encode_as_protobuf_does(values):
    names = [field.name for field in sc.SphericalStateMsg.DESCRIPTOR.fields]
    reference = sc.SphericalStateMsg(**dict(zip(names, values, strict=True)))
    assert wire.encode_doubles(values) == reference.SerializeToString()


def test_varints_match_protobuf():
    from google.protobuf.internal.encoder import _VarintBytes

    for value in [0, 1, 127, 128, 300, 16383, 16384, 2**21, 2**35 + 7, 2**64 - 1]:
        assert wire.varint(value) == _VarintBytes(value)


vectors = st.lists(doubles, min_size=3, max_size=3)
quaternions = st.lists(doubles, min_size=4, max_size=4)
times_ns = st.integers(-(2**62), 2**62) | st.sampled_from([0, 1, 10**9, -1, 10**18, -(10**9)])


@settings(max_examples=300, deadline=None)
@given(time_ns=times_ns, positions=st.lists(vectors, min_size=1, max_size=5), data=st.data())
def test_frame_transforms_encode_as_protobuf_does(time_ns, positions, data):
    quats = [data.draw(quaternions) for _ in positions]
    frames = [(fg.WORLD, f"frame{i}") for i in range(len(positions))]
    stamp = wire.message_field(1, wire.timestamp(time_ns))
    fields = [
        view.transform_fields(parent, child, position, quat)
        for (parent, child), position, quat in zip(frames, positions, quats, strict=True)
    ]
    reference = fg.frame_transforms(time_ns, frames, positions, quats)
    assert view.encode_frame_transforms(stamp, fields) == reference.SerializeToString()


def test_the_views_tf_and_poses_are_what_protobuf_writes_zeros_and_time_zero_included():
    # Arm 1's base and end effector at the world origin, unrotated: translations of zeros and
    # quaternions (0, 0, 0, 1), whose zero fields protobuf leaves out.
    info = replace(BACKEND, arms=(replace(BACKEND.arms[0], base_pose=np.eye(4)), BACKEND.arms[1]))
    turned = np.eye(4)
    turned[:3, :3] = Rotation.random(random_state=2).as_matrix()
    turned[:3, 3] = [0.4, -0.2, 0.3]
    rng = np.random.default_rng(2)
    arms = tuple(replace(_arm(rng, 0.04), ee_pose=pose) for pose in (np.eye(4), turned))
    state = RobotState(seq=0, time=0.0, arms=arms)
    for keypoints in (None, session_keypoints(3)):
        frames = [(fg.WORLD, fg.base_frame(i)) for i in range(2)]
        transforms = [np.asarray(arm.base_pose) for arm in info.arms]
        if keypoints is not None:
            frames.append((fg.WORLD, fg.DRESSING_FRAME))
            transforms.append(fg.dressing_frame_transform(keypoints))
        frames += [(fg.WORLD, fg.ee_frame(i)) for i in range(2)]
        transforms += [arm.ee_pose for arm in arms]
        positions = [t[:3, 3].tolist() for t in transforms]
        quats = fg.quaternions_xyzw(np.array([t[:3, :3] for t in transforms]))
        for time_ns in (0, 1, 10**18 + 7):
            fox = view.FoxgloveView(info, WriterConfig())
            fox.set_keypoints(keypoints)
            got = dict(fox.messages(state, time_ns))
            tf = fg.frame_transforms(time_ns, frames, positions, quats)
            assert got["/tf"] == tf.SerializeToString()
            for i in range(2):
                pose = fg.pose_in_frame(time_ns, positions[-2 + i], quats[-2 + i])
                assert got[sc.arm_pose_topic(i)] == pose.SerializeToString()


@given(time_ns=times_ns)
def test_timestamps_encode_as_protobuf_does(time_ns):
    from google.protobuf.timestamp_pb2 import Timestamp

    reference = Timestamp()
    reference.FromNanoseconds(time_ns)
    assert wire.timestamp(time_ns) == reference.SerializeToString()
