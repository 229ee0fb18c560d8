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
what protobuf would write. The rows of the state journal (:mod:`dresscapture.session.journal`)
are laid out here (:func:`row_layout`): each row is the message itself, with the tags in place,
so the capture thread only copies arrays into it and :func:`encode_state_rows` writes the same
bytes for many states at once by slicing.

Also here: the pieces the Foxglove view is serialized from (:func:`encode_doubles` for
``Vector3``, ``Quaternion`` and ``SphericalState``, :func:`message_field`, :func:`timestamp`).
"""

from __future__ import annotations

import functools
import mmap
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from itertools import chain
from typing import Any

import numpy as np

from dresscapture.robots.base import ArmState, RobotState
from dresscapture.session import messages

_DOUBLE = struct.Struct("<d").pack
_DOUBLE_INTO = struct.Struct("<d").pack_into
_SEQ_TIME = struct.Struct("<qd")
_SEQ_TIME_INTO = _SEQ_TIME.pack_into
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


# -- robot states as journal rows, many at once -----------------------------------------------

#: Where a row's message body starts, in bytes. Before it: the seq (int64) and time (float64)
#: as numbers, and room for the message's head (``08 varint(seq) 11 <time>``, at most 20 bytes),
#: which :func:`encode_state_rows` puts there.
_BODY = 40
#: Byte offsets from an arm's ``q`` to its other fields in a row: its tags sit between them.
_AT_DQ, _AT_TAU, _AT_POSE, _AT_GRIPPER = 58, 116, 175, 304
_ARM_TAIL = 312
"""Bytes of an arm in a row after its head: the three arrays with their tags, the pose's tag and
128 bytes, the gripper width's tag and 8 bytes."""


@dataclass(frozen=True)
class RowLayout:
    """Where a journal row of ``n_arms`` holds what.

    A row is the state's ``/robot/state`` message as it is written when every field is present,
    laid out so that the capture thread only copies arrays into it: the body starts at byte
    ``_BODY`` with each arm's tags already in place (:attr:`template`), and the pose is stored
    as the state holds it, row-major (the message's is column-major: the encoder transposes
    it). The seq and the time are kept as numbers in the row's first 16 bytes.
    """

    n_arms: int
    width: int
    """float64 words per row."""
    q: tuple[int, ...]
    """Byte offset of each arm's ``q``; its ``dq``, ``tau``, pose and gripper width follow at
    58, 116, 175 and 304 bytes after it."""
    end: int
    """Byte offset where the message ends."""
    template: bytes
    """One row with the tags in place and every value zero."""


@functools.cache
def row_layout(n_arms: int) -> RowLayout:
    """The row layout for ``n_arms`` (1 to 8)."""
    if not 1 <= n_arms <= len(_PREFIXES):
        raise ValueError(f"journal rows hold 1 to {len(_PREFIXES)} arms, not {n_arms}")
    template = bytearray(_BODY)
    offsets = []
    for k in range(n_arms):
        template += _ARM_HEADS[k][1]  # the ArmState with a gripper width
        offsets.append(len(template))
        arm = bytearray(_ARM_TAIL)
        arm[56:58], arm[114:116], arm[172:175] = _TAG_DQ, _TAG_TAU, _TAG_POSE
        arm[303] = 0x31
        template += arm
    end = len(template)
    width = -(-end // 8)
    template += bytes(8 * width - end)
    return RowLayout(n_arms, width, tuple(offsets), end, bytes(template))


@functools.cache
def _layout_of_width(width: int) -> RowLayout:
    for n_arms in range(1, len(_PREFIXES) + 1):
        if row_layout(n_arms).width == width:
            return row_layout(n_arms)
    raise ValueError(f"no journal row layout is {width} words wide")


def row_width(n_arms: int) -> int:
    """float64 words per journal row of ``n_arms``."""
    return row_layout(n_arms).width


#: What copying a state a row cannot hold raises (arrays of another size or not C-contiguous,
#: not arrays, a seq beyond int64).
_MISFIT = (ValueError, TypeError, IndexError, BufferError, AttributeError, struct.error)


def store_states(
    buffer: Any, states: Sequence[RobotState], bases: Iterable[int], layout: RowLayout
) -> int:
    """Copy each state's values into the row at the next byte offset of ``bases`` in
    ``buffer`` (rows holding the layout's template), in order, up to the first state a row
    cannot hold (what of its row was written then is not a state); returns how many were
    copied."""
    f64 = _FLOAT64
    n_arms = layout.n_arms
    stored = 0
    try:
        for state, base in zip(states, bases):  # noqa: B905 - bases may be longer
            arms = state.arms
            if len(arms) != n_arms:
                break
            for arm, offset in zip(arms, layout.q):  # noqa: B905 - the lengths are checked
                at = base + offset
                q, dq, tau, pose = arm.q, arm.dq, arm.tau, arm.ee_pose
                if not (f64 is q.dtype is dq.dtype is tau.dtype is pose.dtype):
                    return stored
                buffer[at : at + 56] = q  # a wrong size raises: the slice's length is fixed
                buffer[at + 58 : at + 114] = dq
                buffer[at + 116 : at + 172] = tau
                buffer[at + 175 : at + 303] = pose  # C-contiguous 4 x 4 only
                _DOUBLE_INTO(buffer, at + 304, arm.gripper_width)
            _SEQ_TIME_INTO(buffer, base, state.seq, state.time)
            stored += 1
    except _MISFIT:
        pass
    return stored


def state_row(state: RobotState) -> np.ndarray:
    """``state`` as one journal row, float64 words. Raises ValueError for a state a row cannot
    hold (see :func:`store_states`)."""
    layout = row_layout(len(state.arms))
    with mmap.mmap(-1, len(layout.template)) as buffer:  # takes any buffer, as the journal's
        buffer[:] = layout.template
        if not store_states(buffer, [state], [0], layout):
            raise ValueError(f"a journal row cannot hold the state of cycle {state.seq}")
        return np.frombuffer(buffer[:], dtype=_FLOAT64).copy()


def state_from_row(row: np.ndarray) -> RobotState:
    """The :class:`RobotState` a journal row holds (its arrays are copies)."""
    layout = _layout_of_width(row.shape[0])
    data = np.ascontiguousarray(row, dtype=_FLOAT64).tobytes()

    def doubles(offset: int, count: int) -> np.ndarray:
        return np.frombuffer(data, dtype=_FLOAT64, count=count, offset=offset).copy()

    arms = tuple(
        ArmState(
            q=doubles(at, 7),
            dq=doubles(at + _AT_DQ, 7),
            tau=doubles(at + _AT_TAU, 7),
            ee_pose=doubles(at + _AT_POSE, 16).reshape(4, 4),
            gripper_width=float(doubles(at + _AT_GRIPPER, 1)[0]),
        )
        for at in layout.q
    )
    seq, time = _SEQ_TIME.unpack_from(data, 0)
    return RobotState(seq=seq, time=time, arms=arms)


def _int64_at(raw: np.ndarray, offset: int) -> np.ndarray:
    """The 8 bytes at ``offset`` of every row of ``raw`` (n, bytes) as int64."""
    return raw[:, offset : offset + 8].copy().view(np.int64)[:, 0]


def encode_state_rows(rows: np.ndarray) -> list[bytes]:
    """``/robot/state`` messages of journal rows, byte for byte :func:`encode_robot_state`'s.

    ``rows`` is an (n, width) float64 array of :func:`row_layout`'s rows. Rows whose message
    has every field (a seq above 0, a time and gripper widths other than +0.0) are the message
    already, but for its head and the pose's order: both are put in place in a copy of all the
    rows at once, and each message is a slice of it. The others go through
    :func:`encode_robot_state` one by one.
    """
    n = rows.shape[0]
    if n == 0:
        return []
    layout = _layout_of_width(rows.shape[1])
    size = 8 * layout.width
    raw = np.ascontiguousarray(rows, dtype=_FLOAT64).view(np.uint8).reshape(n, size).copy()
    seq = _int64_at(raw, 0)
    regular = (seq > 0) & (_int64_at(raw, 8) != 0)
    for at in layout.q:
        regular &= _int64_at(raw, at + _AT_GRIPPER) != 0
        pose = raw[:, at + _AT_POSE : at + _AT_POSE + 128].copy().view(_FLOAT64)
        column_major = pose.reshape(n, 4, 4).transpose(0, 2, 1).reshape(n, 16)
        raw[:, at + _AT_POSE : at + _AT_POSE + 128] = column_major.view(np.uint8)
    lengths = np.ones(n, dtype=np.int64)  # of seq's varint
    for shift in range(7, 63, 7):
        lengths += seq >= (1 << shift)
    time_bytes = raw[:, 8:16]
    if bool(regular.all()) and bool((lengths == lengths[0]).all()):  # the usual case
        _put_heads(raw, seq, time_bytes.copy(), int(lengths[0]))
    else:
        for length in range(int(lengths.min()), int(lengths.max()) + 1):  # (np.unique's
            index = np.flatnonzero(regular & (lengths == length))  # first call costs 40 ms)
            if not index.size:
                continue
            part = raw[index]
            _put_heads(part, seq[index], time_bytes[index].copy(), length)
            raw[index] = part
    data = raw.tobytes()
    starts = (np.arange(n) * size + (_BODY - 10) - lengths).tolist()
    ends = (np.arange(n) * size + layout.end).tolist()
    out = [data[a:b] for a, b in zip(starts, ends, strict=True)]
    if not regular.all():
        for i in np.flatnonzero(~regular).tolist():
            out[i] = encode_robot_state(state_from_row(rows[i]))
    return out


def _put_heads(raw: np.ndarray, seq: np.ndarray, time_bytes: np.ndarray, length: int) -> None:
    """``08 varint(seq) 11 <time>`` ending at the body, in rows whose seq varints are
    ``length`` bytes."""
    at = _BODY - 10 - length
    raw[:, at] = 0x08
    for j in range(length):
        more = 0x80 if j < length - 1 else 0
        raw[:, at + 1 + j] = ((seq >> (7 * j)) & 0x7F) | more
    raw[:, _BODY - 9] = 0x11
    raw[:, _BODY - 8 : _BODY] = time_bytes
