"""The session browser: filter the store, open a session's curves, annotate, discard/restore.

Listing, reading and annotating are the store's own functions (the ones ``dresscapture
sessions list|show|annotate|discard|restore`` call); listing and reading run off the GUI thread.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np
from PySide6 import QtCore, QtWidgets

from dresscapture.session.annotations import Annotation, load_annotation
from dresscapture.session.index import SessionEntry
from dresscapture.session.reader import Session, read_session
from dresscapture.session.recover import RecoveryReport
from dresscapture.session.store import Listing, SessionFilter, SessionStore
from ui.pages.sessions.annotation_form import RECOVERABLE, AnnotationForm
from ui.pages.sessions.session_curves import SessionCurves
from ui.pages.sessions.session_table import SessionTableModel
from ui.workers.tasks import Report, Task, Work, describe_error


class SessionBrowser(QtWidgets.QWidget):
    """Filters, the session table, the open session's curves and its annotation."""

    failed = QtCore.Signal(str)
    listed = QtCore.Signal(int)  # sessions shown
    opened = QtCore.Signal(str)  # session id whose curves are shown

    def __init__(
        self,
        store: SessionStore | None = None,
        operator: str = "",
        parent: QtWidgets.QWidget | None = None,
    ) -> None:
        super().__init__(parent)
        self._store = store
        self._operator = operator
        self._tasks: set[Task] = set()
        self._listing_generation = 0
        self.session: Session | None = None
        self._opened = ""  # file whose curves are shown (or being read)
        self._select_after_listing = ""

        self.garment = QtWidgets.QComboBox()
        for label, value in (("any garment", None), ("tight", "tight"), ("loose", "loose")):
            self.garment.addItem(label, value)
        self.kept = QtWidgets.QComboBox()
        kept_choices: tuple[tuple[str, bool | None], ...] = (
            ("kept and discarded", None),
            ("kept", True),
            ("discarded", False),
        )
        for label, choice in kept_choices:
            self.kept.addItem(label, choice)
        self.psi_min = self._psi_box(100.0)
        self.psi_max = self._psi_box(170.0)
        self.refresh_button = QtWidgets.QPushButton("Refresh")
        self.refresh_button.clicked.connect(self.refresh)
        for combo in (self.garment, self.kept):
            combo.currentIndexChanged.connect(self.refresh)
        for box in (self.psi_min, self.psi_max):
            box.editingFinished.connect(self.refresh)
        self.count = QtWidgets.QLabel("")
        self.count.setObjectName("hint")
        self.notice = QtWidgets.QLabel("")  # the outcome of the last recovery
        self.notice.setWordWrap(True)

        self.model = SessionTableModel(self)
        proxy = QtCore.QSortFilterProxyModel(self)
        proxy.setSourceModel(self.model)
        proxy.setSortRole(QtCore.Qt.ItemDataRole.UserRole)
        self.proxy = proxy
        self.table = QtWidgets.QTableView()
        self.table.setModel(proxy)
        self.table.setSortingEnabled(True)
        self.table.sortByColumn(1, QtCore.Qt.SortOrder.DescendingOrder)
        self.table.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setSelectionMode(QtWidgets.QAbstractItemView.SelectionMode.SingleSelection)
        self.table.verticalHeader().setVisible(False)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.selectionModel().currentRowChanged.connect(self._row_changed)

        self.curves = SessionCurves()
        self.curves.setVisible(False)
        self.curves_title = QtWidgets.QLabel("Select a session to see its φ, r and θ.")
        self.annotation = AnnotationForm()
        self.annotation.save_requested.connect(self.save_annotation)
        self.annotation.discard_requested.connect(lambda: self._set_kept(False))
        self.annotation.restore_requested.connect(lambda: self._set_kept(True))
        self.annotation.recover_requested.connect(self.recover)

        filters = QtWidgets.QHBoxLayout()
        filters.addWidget(self.garment)
        filters.addWidget(self.kept)
        filters.addWidget(QtWidgets.QLabel("ψ from"))
        filters.addWidget(self.psi_min)
        filters.addWidget(QtWidgets.QLabel("to"))
        filters.addWidget(self.psi_max)
        filters.addWidget(self.refresh_button)
        filters.addWidget(self.count)
        filters.addWidget(self.notice, 1)
        detail = QtWidgets.QWidget()
        detail_layout = QtWidgets.QHBoxLayout(detail)
        detail_layout.setContentsMargins(0, 0, 0, 0)
        curves_box = QtWidgets.QVBoxLayout()
        self.curves_title.setSizePolicy(
            QtWidgets.QSizePolicy.Policy.Preferred, QtWidgets.QSizePolicy.Policy.Fixed
        )
        curves_box.addWidget(self.curves_title)
        curves_box.addWidget(self.curves, 100)
        curves_box.addStretch(1)  # keeps the title on top while no curves are shown
        detail_layout.addLayout(curves_box, 3)
        detail_layout.addWidget(self.annotation, 1)
        splitter = QtWidgets.QSplitter(QtCore.Qt.Orientation.Vertical)
        splitter.addWidget(self.table)
        splitter.addWidget(detail)
        splitter.setStretchFactor(0, 2)
        splitter.setStretchFactor(1, 3)
        layout = QtWidgets.QVBoxLayout(self)
        layout.addLayout(filters)
        layout.addWidget(splitter, 1)

    @staticmethod
    def _psi_box(value: float) -> QtWidgets.QDoubleSpinBox:
        box = QtWidgets.QDoubleSpinBox()
        box.setRange(0.0, 180.0)
        box.setDecimals(1)
        box.setSuffix(" °")
        box.setValue(value)
        return box

    @property
    def busy(self) -> bool:
        return bool(self._tasks)

    def set_store(self, store: SessionStore | None) -> None:
        self._store = store
        self.model.set_entries([])
        self.refresh()

    def session_filter(self) -> SessionFilter:
        return SessionFilter(
            garment=self.garment.currentData(),
            kept=self.kept.currentData(),
            psi_min=float(np.deg2rad(self.psi_min.value())),
            psi_max=float(np.deg2rad(self.psi_max.value())),
        )

    def _run(self, name: str, work: Work, on_done: Callable[[Any], None]) -> None:
        task = Task(name, work, self)
        task.done.connect(on_done)
        task.failed.connect(self.failed)
        task.ended.connect(lambda: self._tasks.discard(task))
        self._tasks.add(task)
        task.start()

    @QtCore.Slot()
    def refresh(self) -> None:
        """List the store again with the current filters (off the GUI thread)."""
        store = self._store
        if store is None:
            return
        where = self.session_filter()
        self._listing_generation += 1
        generation = self._listing_generation

        def work(report: Report, cancel: threading.Event) -> tuple[int, Listing]:
            return generation, store.list(where)

        self._run("list sessions", work, self._show_listing)

    def _show_listing(self, result: tuple[int, Listing]) -> None:
        generation, listing = result
        if generation != self._listing_generation:
            return  # a newer listing was asked for meanwhile
        selected = self.selected_entry()
        self.model.set_entries([*listing.sessions, *listing.broken])
        self.table.resizeColumnsToContents()
        n_broken = sum(1 for e in listing.broken if e.broken != "recording")
        broken = f", {n_broken} broken (red)" if n_broken else ""
        self.count.setText(f"{len(listing.sessions)} sessions{broken}")
        if selected is not None:
            self.select(selected.file)
        if self._select_after_listing:
            self.select(self._select_after_listing)
            self._select_after_listing = ""
        self.listed.emit(len(listing.sessions))

    def selected_entry(self) -> SessionEntry | None:
        index = self.table.selectionModel().currentIndex()
        if not index.isValid():
            return None
        return self.model.entry(self.proxy.mapToSource(index).row())

    def select(self, ref: str) -> bool:
        """Select (and open) a session by file name or id; False if it is not listed."""
        row = self.model.row_of(ref)
        if row is None:
            return False
        index = self.proxy.mapFromSource(self.model.index(row, 0))
        self.table.selectionModel().setCurrentIndex(
            index,
            QtCore.QItemSelectionModel.SelectionFlag.ClearAndSelect
            | QtCore.QItemSelectionModel.SelectionFlag.Rows,
        )
        return True

    def _row_changed(self, current: QtCore.QModelIndex, previous: QtCore.QModelIndex) -> None:
        entry = self.selected_entry()
        self.annotation.show_entry(entry)
        if entry is None or entry.broken is not None:
            return
        if self._opened == entry.file:
            return
        self.open(entry)

    def open(self, entry: SessionEntry) -> None:
        """Read a session and show its curves (off the GUI thread)."""
        store = self._store
        if store is None:
            return
        self.curves_title.setText(f"Reading {entry.session_id}…")

        def work(report: Report, cancel: threading.Event) -> tuple[Session, Annotation]:
            path = store.path_of(entry.file)
            return read_session(path), load_annotation(path)

        self._opened = entry.file
        self._run("read session", work, self._show_session)

    def _show_session(self, opened: tuple[Session, Annotation]) -> None:
        session, annotation = opened
        self.session = session
        summary = session.summary
        if (selected := self.selected_entry()) and selected.session_id == summary.session_id:
            self.annotation.show_source(summary.session_id, annotation.effectiveness_source)
        try:
            title = self.curves.show_session(session)
        except ValueError as error:
            self.curves.clear()
            self.curves.setVisible(False)
            self.curves_title.setText(str(error))
            return
        self.curves_title.setText(title)
        self.curves.setVisible(True)
        self.opened.emit(summary.session_id)

    @QtCore.Slot()
    def save_annotation(self) -> None:
        entry = self.selected_entry()
        if entry is None or self._store is None:
            return
        values = self.annotation.values()
        try:
            annotation = self._store.annotate(entry.file, by=self._operator, **values)  # type: ignore[arg-type]
        except Exception as error:
            self.failed.emit(f"Could not annotate {entry.session_id}: {describe_error(error)}")
            return
        self.annotation.show_source(entry.session_id, annotation.effectiveness_source)
        self.refresh()

    def _set_kept(self, kept: bool) -> None:
        entry = self.selected_entry()
        if entry is None or self._store is None:
            return
        try:
            if kept:
                self._store.restore(entry.file, by=self._operator)
            else:
                self._store.discard(entry.file, by=self._operator)
        except Exception as error:
            self.failed.emit(f"Could not change {entry.session_id}: {describe_error(error)}")
            return
        self.refresh()

    @QtCore.Slot()
    def recover(self) -> None:
        """Rebuild the selected broken file into ``<name>-recovered.mcap`` (the core's
        ``SessionStore.recover``, off the GUI thread), discard the broken one, show the new one."""
        entry, store = self.selected_entry(), self._store
        if entry is None or store is None or entry.broken not in RECOVERABLE:
            return

        def work(report: Report, cancel: threading.Event) -> RecoveryReport:
            return store.recover(entry.file, by=self._operator)  # as `sessions recover ID`

        def done(recovered: RecoveryReport) -> None:
            self.notice.setText(f"Recovered: {recovered.summary_line()}")
            self._select_after_listing = recovered.output.name
            self.refresh()

        self.notice.setText(f"Recovering {entry.file}…")
        self._run("recover session", work, done)

    def wait(self, timeout_s: float = 10.0) -> bool:
        """Wait for listing/reading tasks (closing the window, tests)."""
        return all(task.wait(timeout_s) for task in list(self._tasks))
