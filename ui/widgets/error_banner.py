"""Errors shown in the window: a banner above the pages, never a silent failure.

Every error the app catches ends here (and in the log). The banner keeps the newest message in
view until the operator dismisses it; earlier ones stay in its tooltip.
"""

from __future__ import annotations

import logging
import time

from PySide6 import QtCore, QtWidgets

_log = logging.getLogger(__name__)


class ErrorBanner(QtWidgets.QFrame):
    """A dismissible red banner with the newest error message."""

    shown = QtCore.Signal(str)

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("errorBanner")
        self.text = QtWidgets.QLabel()
        self.text.setObjectName("errorText")
        self.text.setWordWrap(True)
        self.text.setTextInteractionFlags(QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
        close = QtWidgets.QPushButton("Dismiss")
        close.clicked.connect(self.dismiss)
        layout = QtWidgets.QHBoxLayout(self)
        layout.setContentsMargins(10, 6, 10, 6)
        layout.addWidget(self.text, 1)
        layout.addWidget(close)
        self.history: list[str] = []
        self.hide()

    @QtCore.Slot(str)
    def show_error(self, message: str) -> None:
        """Show ``message`` (already written for the operator) and log it."""
        _log.error("%s", message)
        stamp = time.strftime("%H:%M:%S")
        self.history.append(f"{stamp}  {message}")
        self.text.setText(f"<b>{stamp}</b>  {message}")
        self.setToolTip("\n".join(self.history[-10:]))
        self.show()
        self.shown.emit(message)

    @QtCore.Slot()
    def dismiss(self) -> None:
        self.hide()

    @property
    def message(self) -> str:
        """The newest message shown, or ``""``."""
        return self.history[-1].split("  ", 1)[1] if self.history else ""
