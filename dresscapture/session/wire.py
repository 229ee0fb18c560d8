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
what protobuf would write. :func:`encode_state_rows` writes the same bytes for many states at
once from the rows of the state journal (:mod:`dresscapture.session.journal`).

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
from dresscapture.session.journal import state_from_row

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


# -- robot states from journal rows, many at once ----------------------------------------------

#: Byte offsets in a row (see :mod:`dresscapture.session.journal`): the head is seq and time,
#: then per arm q, dq, tau (56 bytes each), the pose (128, row-major) and the gripper width.
_ROW_HEAD = 16
_ROW_ARM = 8 * 38


def encode_state_rows(rows: np.ndarray) -> list[bytes]:
    """``/robot/state`` messages of journal rows, byte for byte :func:`encode_robot_state`'s.

    ``rows`` is an (n, 2 + 38 arms) float64 array of the journal's layout. Rows whose messages
    share one layout (every field present, a seq of the same varint length) are put together
    with a few numpy copies for all of them at once; the others (seq 0, a zero time or gripper
    width, more than 8 arms) go through :func:`encode_robot_state` one by one.
    """
    n = rows.shape[0]
    n_arms = (rows.shape[1] - 2) // 38
    if n == 0:
        return []
    bits = rows.view(np.int64)
    seq = bits[:, 0]
    regular = (seq > 0) & (bits[:, 1] != 0)
    for k in range(n_arms):
        regular &= bits[:, 2 + 38 * k + 37] != 0
    if n_arms > len(_PREFIXES):
        regular[:] = False
    lengths = np.ones(n, dtype=np.int64)
    for shift in range(7, 63, 7):
        lengths += seq >= (1 << shift)
    kinds = np.where(regular, lengths, 0)
    first_kind = int(kinds[0])
    if first_kind and bool(np.all(kinds == first_kind)):  # the usual case: one layout
        return _encode_layout(rows, first_kind, n_arms)
    out: list[bytes] = [b""] * n
    for kind in np.unique(kinds).tolist():
        index = np.flatnonzero(kinds == kind)
        if kind:
            for i, data in zip(
                index.tolist(), _encode_layout(rows[index], kind, n_arms), strict=True
            ):
                out[i] = data
        else:
            for i in index.tolist():
                out[i] = encode_robot_state(state_from_row(rows[i]))
    return out


def _encode_layout(rows: np.ndarray, seq_length: int, n_arms: int) -> list[bytes]:
    """Rows with every field present and a seq varint of ``seq_length`` bytes."""
    n = rows.shape[0]
    rows = np.ascontiguousarray(rows)
    raw = rows.view(np.uint8).reshape(n, -1)
    head = 1 + seq_length + 9  # 08 varint(seq) 11 <time>
    arm_heads = [_ARM_HEADS[k][1] for k in range(n_arms)]
    size = head + sum(len(h) + 3 * 58 - 2 + 3 + 128 + 9 for h in arm_heads)
    out = np.zeros((n, size), dtype=np.uint8)
    out[:, 0] = 0x08
    seq = rows[:, 0].view(np.int64)
    for j in range(seq_length):
        more = 0x80 if j < seq_length - 1 else 0
        out[:, 1 + j] = ((seq >> (7 * j)) & 0x7F) | more
    out[:, 1 + seq_length] = 0x11
    out[:, 2 + seq_length : head] = raw[:, 8:16]
    at = head
    for k, arm_head in enumerate(arm_heads):
        src = _ROW_HEAD + _ROW_ARM * k
        for tag, offset in ((arm_head, 0), (_TAG_DQ, 56), (_TAG_TAU, 112)):
            out[:, at : at + len(tag)] = np.frombuffer(tag, dtype=np.uint8)
            at += len(tag)
            out[:, at : at + 56] = raw[:, src + offset : src + offset + 56]
            at += 56
        out[:, at : at + 3] = np.frombuffer(_TAG_POSE, dtype=np.uint8)
        at += 3
        word = 2 + 38 * k + 21
        pose = rows[:, word : word + 16].reshape(n, 4, 4).transpose(0, 2, 1)
        out[:, at : at + 128] = np.ascontiguousarray(pose).view(np.uint8).reshape(n, 128)
        at += 128
        out[:, at] = 0x31
        out[:, at + 1 : at + 9] = raw[:, src + 296 : src + 304]
        at += 9
    data = out.tobytes()
    return [data[i : i + size] for i in range(0, n * size, size)]
