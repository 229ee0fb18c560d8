"""The report ``dresscapture robot validate`` writes, and the newest one a recording names.

A report is a dated JSON file, ``validation-<UTC time>.json``, in the folder
:data:`REPORTS_FOLDER` next to the robot file (beside its ``calibration.json``, where the pair's
other facts are kept; any store a session is recorded into finds it from the robot file)::

    {"format": "dresscapture.validation", "version": 1, "created_at": "2025-05-01T08:12:03Z",
     "robot_file": "/lab/robots.json", "arms": [{"name": "left", "host": "172.16.0.2"}, ...],
     "library": "franky-control 2.0.0", "libfranka": "0.21.2", "passed": false,
     "settings": {...}, "results": [{"check": "stop", "arm": 0, "passed": true, ...}, ...],
     "skipped": [{"check": "grasp", "arm": 1, "reason": "no hand"}]}

Every recording on the real pair names the newest report of its pair in its metadata
(:func:`reference_facts`, through the backend's ``info.extra``), with a warning when there is
none, when it failed, or when it is older than :data:`MAX_AGE`: a warning, never a refusal.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dresscapture.errors import BackendError
from dresscapture.robots.franka.validation_records import CheckResult

_log = logging.getLogger(__name__)

FORMAT = "dresscapture.validation"
FORMAT_VERSION = 1
#: Where the reports of a robot file's pair are kept, next to the robot file.
REPORTS_FOLDER = "robot-reports"
#: How old the newest report may be before a recording is warned: one day. The checklist
#: before a person sits down asks for the workstation's checks *of today* (docs/real-arms.md),
#: and what the checks measure changes from day to day — Desk's settings, the network and the
#: computer's load, the garment; Desk's own safety self-test falls due every 24 h of operation
#: too (franky ``doc/guide/desk.md``).
MAX_AGE = dt.timedelta(hours=24)
_STAMP = "%Y%m%dT%H%M%SZ"


@dataclass(frozen=True)
class PairArm:
    """One arm of the validated pair as the robot file names it."""

    name: str
    host: str


@dataclass(frozen=True)
class Skipped:
    """A check that did not run on an arm (``arm`` None: on every arm), and why."""

    check: str
    arm: int | None
    reason: str


@dataclass(frozen=True)
class ValidationReport:
    """One run of ``robot validate``.

    Attributes
    ----------
    created_at : datetime
        When it ran, UTC (timezone-aware).
    robot_file : str
        The robot file it ran with.
    arms : tuple of PairArm
        The pair, in arm order.
    library, libfranka : str
        ``backend.info.library`` (franky-control's version) and the bundled libfranka's.
    results : tuple of CheckResult
        Every check that ran, in the order it ran.
    skipped : tuple of Skipped
        Every check that did not.
    settings : mapping of str to float
        The durations, speeds and distances the checks ran with (SI units).
    """

    created_at: dt.datetime
    robot_file: str
    arms: tuple[PairArm, ...]
    library: str
    libfranka: str
    results: tuple[CheckResult, ...]
    skipped: tuple[Skipped, ...] = ()
    settings: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.created_at.tzinfo is None:
            raise ValueError("created_at must be timezone-aware (UTC)")
        object.__setattr__(self, "created_at", self.created_at.astimezone(dt.UTC))
        object.__setattr__(self, "arms", tuple(self.arms))
        object.__setattr__(self, "results", tuple(self.results))
        object.__setattr__(self, "skipped", tuple(self.skipped))

    @property
    def passed(self) -> bool:
        """True when checks ran and every one passed (a skipped check is not a failure)."""
        return bool(self.results) and all(r.passed for r in self.results)

    @property
    def failed(self) -> tuple[str, ...]:
        """The failed checks, e.g. ``("reflex, arm 1",)``."""
        return tuple(r.title for r in self.results if not r.passed)

    @property
    def file_name(self) -> str:
        return f"validation-{self.created_at.strftime(_STAMP)}.json"

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "created_at": self.created_at.strftime("%Y-%m-%dT%H:%M:%SZ"),
            "robot_file": self.robot_file,
            "arms": [{"name": a.name, "host": a.host} for a in self.arms],
            "library": self.library,
            "libfranka": self.libfranka,
            "passed": self.passed,
            "settings": dict(self.settings),
            "results": [r.to_dict() for r in self.results],
            "skipped": [{"check": s.check, "arm": s.arm, "reason": s.reason} for s in self.skipped],
        }

    @classmethod
    def from_dict(cls, data: Any, source: str = "the report") -> ValidationReport:
        """Read :meth:`to_dict`'s output; a :class:`BackendError` names what is wrong."""
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise BackendError(f"{source} is not a dresscapture validation report")
        if data.get("version") != FORMAT_VERSION:
            raise BackendError(
                f"{source} has version {data.get('version')}; this dresscapture reads version "
                f"{FORMAT_VERSION}"
            )
        try:
            created = dt.datetime.strptime(data["created_at"], "%Y-%m-%dT%H:%M:%SZ")
            report = cls(
                created_at=created.replace(tzinfo=dt.UTC),
                robot_file=str(data["robot_file"]),
                arms=tuple(PairArm(str(a["name"]), str(a["host"])) for a in data["arms"]),
                library=str(data["library"]),
                libfranka=str(data["libfranka"]),
                results=tuple(CheckResult.from_dict(r) for r in data["results"]),
                skipped=tuple(
                    Skipped(
                        str(s["check"]),
                        None if s["arm"] is None else int(s["arm"]),
                        str(s["reason"]),
                    )
                    for s in data["skipped"]
                ),
                settings={str(k): float(v) for k, v in data["settings"].items()},
            )
        except (KeyError, TypeError, ValueError) as error:
            raise BackendError(f"{source} is malformed: {error!r}") from error
        if bool(data.get("passed")) != report.passed:
            raise BackendError(
                f"{source} says passed={data.get('passed')}, but its checks say {report.passed}"
            )
        return report


def reports_folder(robot_file: str | os.PathLike[str]) -> Path:
    """Where the reports of the pair of ``robot_file`` are kept: :data:`REPORTS_FOLDER` next
    to it."""
    return Path(robot_file).parent / REPORTS_FOLDER


def write_report(report: ValidationReport, folder: str | os.PathLike[str]) -> Path:
    """Write ``report`` as ``folder/validation-<UTC time>.json`` (never over another report:
    a second one within the same second gets ``-2``, ``-3`` … after the time)."""
    target = Path(folder)
    target.mkdir(parents=True, exist_ok=True)
    text = json.dumps(report.to_dict(), indent=2) + "\n"
    stem = report.file_name.removesuffix(".json")
    for n in range(1, 100):
        path = target / (f"{stem}.json" if n == 1 else f"{stem}-{n}.json")
        try:
            with path.open("x", encoding="utf-8") as file:
                file.write(text)
        except FileExistsError:
            continue
        return path
    raise BackendError(f"{target} already holds 99 reports of {report.created_at}; clean it up")


def read_report(path: str | os.PathLike[str]) -> ValidationReport:
    """Read a report file; a :class:`BackendError` says why one cannot be read."""
    source = Path(path)
    try:
        data = json.loads(source.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise BackendError(f"validation report {source} is unreadable: {error}") from error
    return ValidationReport.from_dict(data, str(source))


@dataclass(frozen=True)
class ReportReference:
    """The newest report of a pair, as a recording names it."""

    path: Path
    created_at: dt.datetime
    passed: bool
    failed: tuple[str, ...]


def newest_report(
    folder: str | os.PathLike[str], arms: Sequence[PairArm]
) -> ReportReference | None:
    """The newest readable report in ``folder`` of the pair ``arms`` (same names and hosts, in
    order), or None. Files are read newest first, by the time in their names, until one is of
    that pair; unreadable ones are passed over with a warning in the log."""
    wanted = tuple(arms)
    dated = []
    for path in Path(folder).glob("validation-*.json"):
        stamp, _, n = path.stem.removeprefix("validation-").partition("-")
        try:
            dated.append((dt.datetime.strptime(stamp, _STAMP), int(n or 1), path))
        except ValueError:
            continue  # not a name write_report gives
    for _, _, path in sorted(dated, reverse=True):
        try:
            report = read_report(path)
        except BackendError as error:
            _log.warning("%s", error)
            continue
        if report.arms == wanted:
            return ReportReference(path, report.created_at, report.passed, report.failed)
    return None


def reference_facts(
    folder: str | os.PathLike[str], arms: Sequence[PairArm], now: dt.datetime
) -> dict[str, str]:
    """What a session's metadata records of the pair's newest report at ``now`` (UTC, aware):
    ``validation.report`` (its path, "" for none), ``validation.created_at``,
    ``validation.passed``, ``validation.age_h``, and ``validation.warning`` when there is none,
    it failed, or it is older than :data:`MAX_AGE`."""
    reference = newest_report(folder, arms)
    command = "run `dresscapture robot validate` before the session"
    if reference is None:
        return {
            "validation.report": "",
            "validation.warning": f"no validation report of this pair in {folder}: {command}",
        }
    age = now - reference.created_at
    facts = {
        "validation.report": str(reference.path),
        "validation.created_at": reference.created_at.strftime("%Y-%m-%dT%H:%M:%SZ"),
        "validation.passed": "true" if reference.passed else "false",
        "validation.age_h": f"{age.total_seconds() / 3600:.1f}",
    }
    problems = []
    if not reference.passed:
        problems.append(f"it failed ({'; '.join(reference.failed)})")
    if age > MAX_AGE:
        problems.append(
            f"it is {age.total_seconds() / 3600:.0f} h old (more than "
            f"{MAX_AGE.total_seconds() / 3600:.0f} h)"
        )
    if problems:
        facts["validation.warning"] = (
            f"the newest validation report of this pair, {reference.path}: "
            + " and ".join(problems)
            + f"; {command}"
        )
    return facts
