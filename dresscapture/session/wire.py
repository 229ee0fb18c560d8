"""Protobuf wire encoding of the messages written every control cycle, without message objects.

``/robot/state`` is written a thousand times a second. Building it through protobuf's message
classes (``RobotStateMsg(...)``, ``.tolist()`` of every array, ``SerializeToString``) costs
several times what writing it does; here the bytes are put together directly from the arrays'
buffers, since the schema's repeated doubles are *packed* fields whose payload is exactly the
array's little-endian float64 data. The output is byte for byte what protobuf's own serializer
writes (proto3: zero scalars left out, fields in number order), which the tests check against
:mod:`dresscapture.session.messages`, the reference encoders.

Wire layout of ``RobotState`` (field numbers of :mod:`dresscapture.session.schemas`)::

    08 varint(seq)            seq, left out when 0
    11 <8 bytes>              time, left out when +0.0
    1a varint(len) ArmState   per arm, in arm order:
        08 varint(i)          arm index, left out for arm 0
        12 38 <56 bytes>      q, packed float64 (7)
        1a 38 <56 bytes>      dq
        22 38 <56 bytes>      tau
        2a 80 01 <128 bytes>  ee_pose, column-major (16)
        31 <8 bytes>          gripper_width, left out when +0.0

Arrays of another shape or dtype fall back to the reference encoder, so the result is always
what protobuf would write.

Also here: the pieces the Foxglove view is serialized from (:func:`encode_doubles` for
``Vector3``, ``Quaternion`` and ``SphericalState``, :func:`message_field`, :func:`timestamp`).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from itertools import chain
from typing import Any

import numpy as np

from dresscapture.robots.base import RobotState
from dresscapture.session import messages

_DOUBLE = struct.Struct("<d").pack
_FLOAT64 = np.dtype("<f8")
_ZERO = bytes(8)
_TAG_DQ = b"\x1a\x38"
_TAG_TAU = b"\x22\x38"
_TAG_POSE = b"\x2a\x80\x01"
#: ArmState body length without the arm index and the gripper width: 3 x (2 + 56) + 3 + 128.
_ARM_CORE = 3 * (2 + 56) + 3 + 128


def varint(value: int) -> bytes:
    """Protobuf's base-128 varint of a non-negative integer."""
    if value < 0x80:
        return bytes((value,))
    if value < 0x4000:
        return bytes((value & 0x7F | 0x80, value >> 7))
    if value < 0x200000:
        return bytes((value & 0x7F | 0x80, value >> 7 & 0x7F | 0x80, value >> 14))
    if value < 0x10000000:
        return bytes(
            (value & 0x7F | 0x80, value >> 7 & 0x7F | 0x80, value >> 14 & 0x7F | 0x80, value >> 21)
        )
    out = bytearray()
    while value > 0x7F:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _arm_prefix(index: int) -> bytes:
    """The arm index field (none for arm 0) and the tag and length of ``q``."""
    return (b"\x08" + varint(index) if index else b"") + b"\x12\x38"


_PREFIXES = tuple(_arm_prefix(i) for i in range(8))
#: Per arm index: the ArmState field's tag, length and arm index, and the tag and length of
#: ``q``, for a body of standard arrays without the gripper width and with it.
_ARM_HEADS = tuple(
    (b"\x1a" + varint(body) + prefix, b"\x1a" + varint(body + 9) + prefix)
    for prefix in _PREFIXES
    for body in [len(prefix) - 2 + _ARM_CORE]
)


def encode_robot_state(state: RobotState) -> bytes:
    """``/robot/state``: the serialized ``RobotState`` of one control cycle."""
    seq = state.seq
    time = _DOUBLE(state.time)
    arms = state.arms
    if seq < 0 or len(arms) > len(_PREFIXES):
        return messages.robot_state(state)
    parts: list[Any] = [  # bytes and arrays (their buffers)
        (b"\x08" + varint(seq) if seq > 0 else b"") + (b"\x11" + time if time != _ZERO else b"")
    ]
    for i, arm in enumerate(arms):
        gripper = _DOUBLE(arm.gripper_width)
        try:
            q, dq, tau, pose = arm.q, arm.dq, arm.tau, arm.ee_pose
            if not (
                _FLOAT64 is q.dtype is dq.dtype is tau.dtype is pose.dtype
                and 7 == q.size == dq.size == tau.size
                and pose.size == 16
            ):
                return messages.robot_state(state)  # arrays of another dtype or shape
            column_major = pose.tobytes("F")
        except (AttributeError, TypeError):  # not an array
            return messages.robot_state(state)
        if gripper != _ZERO:
            head = _ARM_HEADS[i][1]
            parts += (
                head,
                q,
                _TAG_DQ,
                dq,
                _TAG_TAU,
                tau,
                _TAG_POSE,
                column_major,
                b"\x31",
                gripper,
            )
        else:
            parts += (_ARM_HEADS[i][0], q, _TAG_DQ, dq, _TAG_TAU, tau, _TAG_POSE, column_major)
    try:
        return b"".join(parts)
    except (BufferError, TypeError):  # an array that is not contiguous
        return messages.robot_state(state)


#: Fields 1..n of doubles, every one written (tag byte, value), by field count.
_DOUBLE_FIELDS = [struct.Struct("<" + "Bd" * n).pack for n in range(16)]
_DOUBLE_TAGS = [number << 3 | 1 for number in range(1, 16)]


def encode_doubles(values: Sequence[float]) -> bytes:
    """A message of scalar double fields numbered 1, 2, ... in order (zeros left out)."""
    if len(values) < len(_DOUBLE_FIELDS) and 0.0 not in values:  # no field left out
        return _DOUBLE_FIELDS[len(values)](
            *chain.from_iterable(zip(_DOUBLE_TAGS, values, strict=False))
        )
    out = []
    for number, value in enumerate(values, start=1):
        data = _DOUBLE(value)
        if data != _ZERO:
            out.append(bytes((number << 3 | 1,)) + data)
    return b"".join(out)


def message_field(number: int, body: bytes) -> bytes:
    """A length-delimited field ``number`` holding ``body``: a set sub-message (written even
    when empty, as protobuf writes a sub-message that was assigned) or a string's UTF-8 bytes."""
    return bytes((number << 3 | 2,)) + varint(len(body)) + body


def timestamp(time_ns: int) -> bytes:
    """A ``google.protobuf.Timestamp`` (``FromNanoseconds``: seconds and non-negative nanos)."""
    seconds, nanos = divmod(time_ns, 1_000_000_000)
    return (b"\x08" + varint(seconds & 0xFFFF_FFFF_FFFF_FFFF) if seconds else b"") + (
        b"\x10" + varint(nanos) if nanos else b""
    )
