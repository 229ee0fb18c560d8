"""Annotations of a session, kept in a JSON sidecar next to its MCAP file.

``<session>.mcap`` gets ``<session>.annotations.json``; the recording is never rewritten. Edits
are atomic (write a temporary file, fsync, rename, fsync the folder) and serialised across
processes by a lock on the store folder, and every change is appended to the sidecar's history,
so a discard is undone by a restore and the record shows both.

Effectiveness is a fraction (1.0 = armscye at the shoulder, see :mod:`dresscapture.metrics`);
people see and type it as a percentage.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import fcntl
import json
import math
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from dresscapture.errors import SessionError

Outcome = Literal["success", "partial", "fell_off"]
EffectivenessSource = Literal["measured", "typed"]
OUTCOMES = ("success", "partial", "fell_off")
SIDECAR_SUFFIX = ".annotations.json"
SIDECAR_FORMAT_VERSION = 1

_UNSET: Any = object()


@dataclass(frozen=True)
class Change:
    """One edit of an annotation."""

    at: str
    """UTC time of the edit, ISO 8601."""
    field: str
    old: Any
    new: Any
    by: str = ""


@dataclass(frozen=True)
class Annotation:
    """What the operator said about a trial after recording it."""

    kept: bool | None = None
    """Kept for training (True), discarded (False), or not decided (None: kept unless the
    recording ended abnormally)."""
    outcome: Outcome | None = None
    effectiveness: float | None = None
    """Dressing effectiveness as a fraction."""
    effectiveness_source: EffectivenessSource | None = None
    """``measured`` by the twin or ``typed`` in by a person (real trials)."""
    notes: str = ""
    history: tuple[Change, ...] = field(default=())

    def __post_init__(self) -> None:
        if self.outcome is not None and self.outcome not in OUTCOMES:
            raise SessionError(
                f"outcome must be one of {', '.join(OUTCOMES)}, got {self.outcome!r}"
            )
        if self.effectiveness is not None:
            value = float(self.effectiveness)
            if not (math.isfinite(value) and -1.0 <= value <= 2.0):
                raise SessionError(
                    f"effectiveness {value * 100:.1f} % is outside -100 %..200 %; type it as "
                    "a percentage of the upper arm covered (e.g. 93)"
                )
            object.__setattr__(self, "effectiveness", value)
        if self.effectiveness_source not in (None, "measured", "typed"):
            raise SessionError(
                f"effectiveness source must be 'measured' or 'typed', got "
                f"{self.effectiveness_source!r}"
            )

    def to_json(self, session_id: str) -> dict[str, Any]:
        data = asdict(self)
        data["history"] = [asdict(c) for c in self.history]
        return {"format_version": SIDECAR_FORMAT_VERSION, "session_id": session_id, **data}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Annotation:
        version = data.get("format_version")
        if version != SIDECAR_FORMAT_VERSION:
            raise SessionError(f"annotation format version {version!r} is not supported")
        history = tuple(Change(**c) for c in data.get("history", []))
        return cls(
            kept=data.get("kept"),
            outcome=data.get("outcome"),
            effectiveness=data.get("effectiveness"),
            effectiveness_source=data.get("effectiveness_source"),
            notes=data.get("notes", ""),
            history=history,
        )


def sidecar_path(session_path: str | os.PathLike[str]) -> Path:
    """The annotation file of a session file."""
    path = Path(session_path)
    return path.with_name(path.stem + SIDECAR_SUFFIX)


def load_annotation(session_path: str | os.PathLike[str]) -> Annotation:
    """The annotation of a session (an empty one when it was never annotated)."""
    sidecar = sidecar_path(session_path)
    try:
        text = sidecar.read_text(encoding="utf-8")
    except FileNotFoundError:
        return Annotation()
    except OSError as error:
        raise SessionError(f"cannot read {sidecar}: {error}") from error
    try:
        return Annotation.from_json(json.loads(text))
    except (ValueError, TypeError, SessionError) as error:
        raise SessionError(
            f"the annotation file {sidecar} is unreadable ({error}); fix it by hand or delete "
            "it (the recording is not affected)"
        ) from error


def write_json_atomic(path: Path, data: Any) -> None:
    """Replace ``path`` with ``data`` as JSON atomically (temp file, fsync, rename, fsync dir)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            json.dump(data, handle, indent=1, sort_keys=True)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


@contextmanager
def _store_lock(directory: Path) -> Iterator[None]:
    fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def update_annotation(
    session_path: str | os.PathLike[str],
    session_id: str,
    *,
    kept: bool | None = _UNSET,
    outcome: Outcome | None = _UNSET,
    effectiveness: float | None = _UNSET,
    effectiveness_source: EffectivenessSource | None = _UNSET,
    notes: str = _UNSET,
    by: str = "",
) -> Annotation:
    """Change some fields of a session's annotation (others stay) and save it atomically.

    Raises
    ------
    SessionError
        On an invalid value or when the sidecar cannot be written (e.g. a full disk); the
        previous annotation then stays as it was.
    """
    path = Path(session_path)
    requested = {
        "kept": kept,
        "outcome": outcome,
        "effectiveness": effectiveness,
        "effectiveness_source": effectiveness_source,
        "notes": notes,
    }
    changes: dict[str, Any] = {k: v for k, v in requested.items() if v is not _UNSET}
    with _store_lock(path.parent):
        current = load_annotation(path)
        now = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
        history = list(current.history)
        for name, value in changes.items():
            old = getattr(current, name)
            if old != value:
                history.append(Change(at=now, field=name, old=old, new=value, by=by))
        updated = replace(current, **changes, history=tuple(history))
        try:
            write_json_atomic(sidecar_path(path), updated.to_json(session_id))
        except OSError as error:
            raise SessionError(
                f"cannot save the annotation of {path.name} ({error}); nothing was changed"
            ) from error
    return updated
