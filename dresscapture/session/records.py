"""Value types a session holds: the trial description, events and the end status.

Each type converts to and from the flat ``str -> str`` dictionaries of MCAP metadata records
(numbers as decimal text, vectors as JSON lists), so Foxglove's metadata view shows them as they
are. Lengths in metres, angles in radians, times in seconds.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from dresscapture.errors import SessionError

# The keypoint types live in their own module; imported here too, as they were first published.
from dresscapture.session.keypoints import KEYPOINT_NAMES, Keypoint, KeypointSet

__all__ = [
    "KEYPOINT_NAMES",
    "EndReason",
    "EventKind",
    "Garment",
    "GarmentKind",
    "Keypoint",
    "KeypointSet",
    "RecordingStats",
    "Subject",
    "TrialInfo",
]

FloatArray = NDArray[np.float64]

GarmentKind = Literal["tight", "loose"]


class EventKind(enum.Enum):
    """Kinds of the ``/events`` channel (the string values are the file format)."""

    START = "start"
    STOP = "stop"
    KEYPOINT_CAPTURED = "keypoint_captured"
    KEYPOINTS_SET = "keypoints_set"
    KEYPOINTS_REJECTED = "keypoints_rejected"
    DEMONSTRATION_START = "demonstration_start"
    DEMONSTRATION_END = "demonstration_end"
    STOP_BUTTON = "stop_button"
    DISCARD = "discard"
    PATH_STARTED = "path_started"
    BACKEND_ERROR = "backend_error"
    WRITE_ERROR = "write_error"
    NOTE = "note"


class EndReason(enum.Enum):
    """How a recording ended (``dresscapture.recording`` metadata, key ``ended``)."""

    COMPLETED = "completed"
    """The requested duration elapsed or the driver finished."""
    STOPPED = "stopped"
    """Stopped by the operator (stop button, Ctrl-C, the app)."""
    BACKEND_ERROR = "backend_error"
    """The robot reported an error; the recording was closed at once."""
    DISK_FULL = "disk_full"
    """The disk filled up; the file holds everything up to the last complete chunk."""
    WRITE_ERROR = "write_error"
    """Another write error; the file holds everything up to the last complete chunk."""
    INTERRUPTED = "interrupted"
    """No end record: the writer was killed or lost power (seen in recovered files)."""

    @property
    def abnormal(self) -> bool:
        """True for endings that leave a partial demonstration."""
        return self not in (EndReason.COMPLETED, EndReason.STOPPED)


def _finite(value: float, name: str, low: float, high: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and low <= value <= high):
        raise ValueError(f"{name} must be a finite number in [{low}, {high}], got {value}")
    return value


def _optional(value: float | None, name: str, low: float, high: float) -> float | None:
    return None if value is None else _finite(value, name, low, high)


def _num(value: float | None) -> str:
    return "" if value is None else repr(float(value))


def _opt_float(data: Mapping[str, str], key: str) -> float | None:
    text = data.get(key, "")
    return float(text) if text else None


#: The paper's garments' armscye circumference, m: the tight shirt's 45 cm, the loose vest's 55 cm.
PAPER_ARMSCYE = {"tight": 0.45, "loose": 0.55}


@dataclass(frozen=True)
class Garment:
    """The garment of a trial."""

    kind: GarmentKind
    """``"tight"`` or ``"loose"`` (the paper's two garments)."""
    armscye_circumference: float
    """Circumference of the armscye (arm hole), m."""
    name: str = ""
    """Free label, e.g. the garment's size or model."""

    def __post_init__(self) -> None:
        if self.kind not in ("tight", "loose"):
            raise ValueError(f"garment kind must be 'tight' or 'loose', got {self.kind!r}")
        object.__setattr__(
            self,
            "armscye_circumference",
            _finite(self.armscye_circumference, "armscye circumference (m)", 0.05, 2.0),
        )


@dataclass(frozen=True)
class Subject:
    """The person (or mannequin) whose arm is dressed; lengths in metres, all optional."""

    id: str = ""
    """Pseudonymous subject id (never a name)."""
    forearm_length: float | None = None
    upper_arm_length: float | None = None
    upper_arm_circumference: float | None = None

    def __post_init__(self) -> None:
        for name in ("forearm_length", "upper_arm_length", "upper_arm_circumference"):
            object.__setattr__(self, name, _optional(getattr(self, name), name, 0.01, 2.0))


@dataclass(frozen=True)
class TrialInfo:
    """What is known of a trial before it is recorded (``dresscapture.trial`` metadata)."""

    garment: Garment
    subject: Subject = field(default_factory=Subject)
    operator: str = ""
    kind: Literal["demonstration", "replay"] = "demonstration"
    notes: str = ""

    def __post_init__(self) -> None:
        if self.kind not in ("demonstration", "replay"):
            raise ValueError(f"trial kind must be 'demonstration' or 'replay', got {self.kind!r}")

    def to_metadata(self) -> dict[str, str]:
        return {
            "kind": self.kind,
            "garment_kind": self.garment.kind,
            "garment_name": self.garment.name,
            "armscye_circumference_m": _num(self.garment.armscye_circumference),
            "subject_id": self.subject.id,
            "subject_forearm_length_m": _num(self.subject.forearm_length),
            "subject_upper_arm_length_m": _num(self.subject.upper_arm_length),
            "subject_upper_arm_circumference_m": _num(self.subject.upper_arm_circumference),
            "operator": self.operator,
            "notes": self.notes,
        }

    @classmethod
    def from_metadata(cls, data: Mapping[str, str]) -> TrialInfo:
        try:
            garment = Garment(
                kind=data["garment_kind"],  # type: ignore[arg-type]
                armscye_circumference=float(data["armscye_circumference_m"]),
                name=data.get("garment_name", ""),
            )
            subject = Subject(
                id=data.get("subject_id", ""),
                forearm_length=_opt_float(data, "subject_forearm_length_m"),
                upper_arm_length=_opt_float(data, "subject_upper_arm_length_m"),
                upper_arm_circumference=_opt_float(data, "subject_upper_arm_circumference_m"),
            )
            return cls(
                garment=garment,
                subject=subject,
                operator=data.get("operator", ""),
                kind=data.get("kind", "demonstration"),  # type: ignore[arg-type]
                notes=data.get("notes", ""),
            )
        except (KeyError, ValueError) as error:
            raise SessionError(f"the trial metadata record is invalid ({error})") from error


@dataclass(frozen=True)
class RecordingStats:
    """How a recording went (``dresscapture.recording`` metadata, written at the end)."""

    ended: EndReason
    message: str
    samples: int
    """Control cycles written (each holds both arms)."""
    dropped_queue: int
    """Cycles lost because the writer's queue was full."""
    missing_cycles: int
    """Cycles the backend never delivered (gaps in ``seq``)."""
    max_gap: float
    """Largest backend-time step between consecutive written samples, s."""
    duration: float
    """Backend time from the first to the last sample, s."""
    writer_cpu: float
    """CPU time writing the file took, s: the writer thread's, and the capture thread's
    appends to the state journal (:attr:`journal_cpu`)."""
    journal_cpu: float = 0.0
    """Of :attr:`writer_cpu`, the capture thread's share (the journal's appends), s."""

    @property
    def dropped(self) -> int:
        """All cycles missing from the file, for whatever reason."""
        return self.dropped_queue + self.missing_cycles

    def to_metadata(self) -> dict[str, str]:
        return {
            "ended": self.ended.value,
            "message": self.message,
            "samples": str(self.samples),
            "dropped_queue": str(self.dropped_queue),
            "missing_cycles": str(self.missing_cycles),
            "max_gap_s": repr(self.max_gap),
            "duration_s": repr(self.duration),
            "writer_cpu_s": repr(self.writer_cpu),
            "journal_cpu_s": repr(self.journal_cpu),
        }

    @classmethod
    def from_metadata(cls, data: Mapping[str, str]) -> RecordingStats:
        try:
            return cls(
                ended=EndReason(data["ended"]),
                message=data.get("message", ""),
                samples=int(data["samples"]),
                dropped_queue=int(data["dropped_queue"]),
                missing_cycles=int(data["missing_cycles"]),
                max_gap=float(data["max_gap_s"]),
                duration=float(data["duration_s"]),
                writer_cpu=float(data.get("writer_cpu_s", "0")),
                journal_cpu=float(data.get("journal_cpu_s", "0")),
            )
        except (KeyError, ValueError) as error:
            raise SessionError(f"the recording metadata record is invalid ({error})") from error
