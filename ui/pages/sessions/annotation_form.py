"""The annotation of one session: outcome, dressing effectiveness (and where it came from),
notes, kept or discarded. The form only collects values; the session browser saves them with
the store's own functions (``dresscapture sessions annotate|discard|restore``).
"""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

from dresscapture.session.annotations import OUTCOMES
from dresscapture.session.index import SessionEntry

#: Broken files whose complete chunks can be rebuilt into a new session (a killed writer, a
#: cut or damaged file).
RECOVERABLE = ("truncated", "corrupt")
_SOURCE_TEXT = {"measured": "measured by the twin", "typed": "typed by an operator"}
_OUTCOME_LABELS = {"success": "success", "partial": "partial", "fell_off": "fell off"}


class AnnotationForm(QtWidgets.QGroupBox):
    """Outcome, effectiveness, notes and kept/discarded of one session."""

    save_requested = QtCore.Signal()
    discard_requested = QtCore.Signal()
    restore_requested = QtCore.Signal()
    recover_requested = QtCore.Signal()

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Annotation", parent)
        self.outcome = QtWidgets.QComboBox()
        self.outcome.addItem("not set", None)
        for value in OUTCOMES:
            self.outcome.addItem(_OUTCOME_LABELS[value], value)
        self.effectiveness = QtWidgets.QDoubleSpinBox()
        self.effectiveness.setRange(-1.0, 200.0)  # -1 is the "not set" value
        self.effectiveness.setSpecialValueText("not set")
        self.effectiveness.setDecimals(1)
        self.effectiveness.setSuffix(" %")
        self.effectiveness.setValue(-1.0)
        self.source = QtWidgets.QLabel("")
        self.source.setObjectName("hint")
        self.notes = QtWidgets.QPlainTextEdit()
        self.notes.setPlaceholderText("notes about this trial")
        self.notes.setMaximumHeight(70)
        self.state = QtWidgets.QLabel("")
        self.save_button = QtWidgets.QPushButton("Save annotation")
        self.save_button.setObjectName("primaryButton")
        self.save_button.clicked.connect(self.save_requested)
        self.discard_button = QtWidgets.QPushButton("Discard")
        self.discard_button.clicked.connect(self.discard_requested)
        self.restore_button = QtWidgets.QPushButton("Restore")
        self.restore_button.clicked.connect(self.restore_requested)
        self.recover_button = QtWidgets.QPushButton("Recover")
        self.recover_button.setToolTip(
            "rebuild the file's complete chunks into a new session (dresscapture sessions "
            "recover); the broken file is discarded, not deleted"
        )
        self.recover_button.clicked.connect(self.recover_requested)
        form = QtWidgets.QFormLayout()
        form.addRow("outcome", self.outcome)
        effect_row = QtWidgets.QHBoxLayout()
        effect_row.addWidget(self.effectiveness)
        effect_row.addWidget(self.source, 1)
        form.addRow("dressing effectiveness", effect_row)
        form.addRow("notes", self.notes)
        form.addRow("status", self.state)
        buttons = QtWidgets.QHBoxLayout()
        buttons.addWidget(self.save_button)
        buttons.addWidget(self.discard_button)
        buttons.addWidget(self.restore_button)
        buttons.addWidget(self.recover_button)
        layout = QtWidgets.QVBoxLayout(self)
        layout.addLayout(form)
        layout.addLayout(buttons)
        layout.addStretch(1)
        self._shown_percent = self.effectiveness.value()
        self._source_of = ""
        self.show_entry(None)

    def show_entry(self, entry: SessionEntry | None) -> None:
        usable = entry is not None and entry.broken is None
        for widget in (self.outcome, self.effectiveness, self.notes, self.save_button):
            widget.setEnabled(usable)
        self.recover_button.setVisible(entry is not None and entry.broken in RECOVERABLE)
        if entry is None or not usable:
            self.discard_button.setEnabled(False)
            self.restore_button.setEnabled(False)
            self.state.setText("" if entry is None else f"broken: {entry.problem}")
            self.state.setWordWrap(True)
            return
        self.outcome.setCurrentIndex(max(0, self.outcome.findData(entry.outcome)))
        value = entry.effectiveness
        self.effectiveness.setValue(-1.0 if value is None else 100.0 * value)
        self._shown_percent = self.effectiveness.value()
        if entry.session_id != self._source_of:
            self.show_source("", None)
        self.notes.setPlainText(entry.notes)
        self.state.setText("kept for training" if entry.kept else "discarded (not trained on)")
        self.discard_button.setEnabled(entry.kept)
        self.restore_button.setEnabled(not entry.kept)

    def show_source(self, session_id: str, source: str | None) -> None:
        """Where session ``session_id``'s effectiveness came from (its annotation's
        ``effectiveness_source``)."""
        self._source_of = session_id
        self.source.setText(_SOURCE_TEXT.get(source or "", ""))

    def values(self) -> dict[str, object]:
        """The form as keyword arguments of :meth:`SessionStore.annotate`. An effectiveness
        left as shown is not sent: a measured value stays measured, to its last digit."""
        values: dict[str, object] = {
            "outcome": self.outcome.currentData(),
            "notes": self.notes.toPlainText(),
        }
        percent = self.effectiveness.value()
        if percent != self._shown_percent:
            minimum = self.effectiveness.minimum()
            values["effectiveness"] = None if percent <= minimum else percent / 100.0
        return values
