"""The session list as a Qt table model over the store's index entries (broken files included)."""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from PySide6 import QtCore, QtGui

from dresscapture.metrics import as_percent
from dresscapture.session.index import SessionEntry


def _created(entry: SessionEntry) -> str:
    if not entry.created_at:
        return ""
    try:
        moment = dt.datetime.fromisoformat(entry.created_at)
    except ValueError:
        return entry.created_at
    return moment.astimezone().strftime("%Y-%m-%d %H:%M:%S")


def _psi(entry: SessionEntry) -> str:
    return "" if entry.psi is None else f"{np.rad2deg(entry.psi):.1f}"


def _effectiveness(entry: SessionEntry) -> str:
    return "" if entry.effectiveness is None else as_percent(entry.effectiveness)


def _duration(entry: SessionEntry) -> str:
    return "" if entry.duration is None else f"{entry.duration:.1f}"


#: What the effectiveness column means (the metric is not clipped).
EFFECTIVENESS_HELP = (
    "Dressing effectiveness: how far up the arm the armscye got — 0 % at the elbow, 100 % at "
    "the shoulder; above 100 % it was pulled past the shoulder."
)

_OUTCOME_TEXT = {"success": "success", "partial": "partial", "fell_off": "fell off"}

#: (header, text of an entry, sort key of an entry)
COLUMNS: tuple[tuple[str, Callable[[SessionEntry], str], Callable[[SessionEntry], Any]], ...] = (
    ("session", lambda e: e.session_id + (" (recovered)" if e.recovered else ""), lambda e: e.file),
    ("recorded", _created, lambda e: e.created_at),
    ("kind", lambda e: e.trial_kind, lambda e: e.trial_kind),
    ("garment", lambda e: e.garment, lambda e: e.garment),
    ("ψ (deg)", _psi, lambda e: -1.0 if e.psi is None else e.psi),
    ("duration (s)", _duration, lambda e: e.duration or 0.0),
    ("samples", lambda e: str(e.samples), lambda e: e.samples),
    ("dropped", lambda e: "" if e.dropped is None else str(e.dropped), lambda e: e.dropped or 0),
    ("kept", lambda e: "kept" if e.kept else "discarded", lambda e: e.kept),
    ("outcome", lambda e: _OUTCOME_TEXT.get(e.outcome or "", ""), lambda e: e.outcome or ""),
    (
        "effectiveness",
        _effectiveness,
        lambda e: -9.0 if e.effectiveness is None else e.effectiveness,
    ),
    ("notes", lambda e: e.notes.replace("\n", " "), lambda e: e.notes),
)


_Index = QtCore.QModelIndex | QtCore.QPersistentModelIndex
_ROOT = QtCore.QModelIndex()


class SessionTableModel(QtCore.QAbstractTableModel):
    """Rows are :class:`SessionEntry` values; broken files show their problem in red."""

    def __init__(self, parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self._entries: list[SessionEntry] = []

    def set_entries(self, entries: Sequence[SessionEntry]) -> None:
        self.beginResetModel()
        self._entries = list(entries)
        self.endResetModel()

    def entry(self, row: int) -> SessionEntry:
        return self._entries[row]

    def row_of(self, ref: str) -> int | None:
        """The row of a file name, else of the first entry with that session id."""
        for row, entry in enumerate(self._entries):
            if entry.file == ref:
                return row
        for row, entry in enumerate(self._entries):
            if entry.session_id == ref:
                return row
        return None

    def rowCount(self, parent: _Index = _ROOT) -> int:
        return 0 if parent.isValid() else len(self._entries)

    def columnCount(self, parent: _Index = _ROOT) -> int:
        return 0 if parent.isValid() else len(COLUMNS)

    def headerData(
        self,
        section: int,
        orientation: QtCore.Qt.Orientation,
        role: int = QtCore.Qt.ItemDataRole.DisplayRole,
    ) -> Any:
        if (
            role == QtCore.Qt.ItemDataRole.DisplayRole
            and orientation == QtCore.Qt.Orientation.Horizontal
        ):
            return COLUMNS[section][0]
        if role == QtCore.Qt.ItemDataRole.ToolTipRole and COLUMNS[section][0] == "effectiveness":
            return EFFECTIVENESS_HELP
        return None

    def data(
        self,
        index: QtCore.QModelIndex | QtCore.QPersistentModelIndex,
        role: int = QtCore.Qt.ItemDataRole.DisplayRole,
    ) -> Any:
        if not index.isValid():
            return None
        entry = self._entries[index.row()]
        column = index.column()
        if entry.broken == "recording":  # being written right now: not a problem
            if role == QtCore.Qt.ItemDataRole.DisplayRole:
                return {0: entry.file, 1: "● recording now"}.get(column, "")
            return None
        if entry.broken is not None:
            if role == QtCore.Qt.ItemDataRole.DisplayRole:
                if column == 0:
                    return entry.file
                if column == 1:
                    return f"BROKEN ({entry.broken})"
                return entry.problem if column == len(COLUMNS) - 1 else ""
            if role == QtCore.Qt.ItemDataRole.ForegroundRole:
                return QtGui.QBrush(QtGui.QColor("#b3261e"))
            if role == QtCore.Qt.ItemDataRole.ToolTipRole:
                return entry.problem
            return None
        if role == QtCore.Qt.ItemDataRole.DisplayRole:
            return COLUMNS[column][1](entry)
        if role == QtCore.Qt.ItemDataRole.UserRole:
            return COLUMNS[column][2](entry)
        if role == QtCore.Qt.ItemDataRole.ForegroundRole and not entry.kept:
            return QtGui.QBrush(QtGui.QColor("#8a8a8a"))
        if role == QtCore.Qt.ItemDataRole.TextAlignmentRole and column in (4, 5, 6, 7, 10):
            return int(QtCore.Qt.AlignmentFlag.AlignRight | QtCore.Qt.AlignmentFlag.AlignVCenter)
        return None
