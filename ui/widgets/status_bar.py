"""The backend status bar: the backend chooser, connection, control rate, dropped samples, disk
space, session store."""

from __future__ import annotations

import shutil
from pathlib import Path

from PySide6 import QtCore, QtWidgets

from dresscapture.robots.base import BackendInfo

#: Below this much free space in the session store the disk label turns red.
LOW_DISK_BYTES = 2 * 1024**3


def _format_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


#: The backends an operator can choose: (kind, name shown, what it is).
BACKENDS = (
    ("sim", "MuJoCo twin", "the simulated pair of FR3 arms, the person and the garment"),
    ("real", "FR3 pair", "the two real arms of the robot file (--robots, default robots.json)"),
    ("synthetic", "synthetic", "a scripted test backend without physics or 3-D view"),
)


class BackendStatusBar(QtWidgets.QStatusBar):
    """Permanent labels at the bottom of the window; each setter updates one of them. The
    backend chooser emits :attr:`backend_requested` when the operator picks another one."""

    backend_requested = QtCore.Signal(str)  # "sim", "real" or "synthetic"
    live_toggled = QtCore.Signal(bool)  # the operator switched the Foxglove live view
    recover_requested = QtCore.Signal()  # the operator asked for the arms' error recovery
    release_requested = QtCore.Signal()  # the operator asked every hand to open

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.setSizeGripEnabled(False)
        self.choice = QtWidgets.QComboBox()
        for kind, name, about in BACKENDS:
            self.choice.addItem(name, kind)
            self.choice.setItemData(
                self.choice.count() - 1, about, QtCore.Qt.ItemDataRole.ToolTipRole
            )
        self.choice.setToolTip("the backend to record from and replay on")
        self.choice.activated.connect(
            lambda i: self.backend_requested.emit(self.choice.itemData(i))
        )
        self.addPermanentWidget(QtWidgets.QLabel("backend"))
        self.addPermanentWidget(self.choice)
        self.connection = QtWidgets.QLabel("no backend")
        self.rate = QtWidgets.QLabel("control rate —")
        self.dropped = QtWidgets.QLabel("dropped —")
        self.disk = QtWidgets.QLabel("disk —")
        self.store = QtWidgets.QLabel("store —")
        for label in (self.connection, self.rate, self.dropped, self.disk, self.store):
            self.addPermanentWidget(label)
        self.live = QtWidgets.QPushButton()
        self.live.setObjectName("liveToggle")
        self.live.setCheckable(True)
        self.live.setToolTip(
            "serve recordings live to Foxglove (its WebSocket protocol, on this machine only): "
            "in Foxglove, Open connection → Foxglove WebSocket → the address shown. Applies "
            "from the next recording; never slows the recording."
        )
        self.live.clicked.connect(lambda checked: self.live_toggled.emit(bool(checked)))
        self.addPermanentWidget(self.live)
        self.show_live(None)
        self.release = QtWidgets.QPushButton("Open hands")
        self.release.setObjectName("openHands")
        self.release.setToolTip(
            "open every hand now, to free the garment from them (the first step of releasing "
            "the person): the hands open while the arms are faulted"
        )
        self.release.clicked.connect(self.release_requested)
        self.addPermanentWidget(self.release)
        self.recover = QtWidgets.QPushButton("Recover arms")
        self.recover.setObjectName("recoverArms")
        self.recover.setStyleSheet("QPushButton { color: #b00020; font-weight: bold; }")
        self.recover.clicked.connect(self.recover_requested)
        self.addPermanentWidget(self.recover)
        self.show_fault(None)
        self._store_path: Path | None = None
        self._nominal_hz: float | None = None
        self._info: BackendInfo | None = None
        self._connected = False
        self._disk_timer = QtCore.QTimer(self)
        self._disk_timer.setInterval(2000)
        self._disk_timer.timeout.connect(self.refresh_disk)
        self._disk_timer.start()

    def show_live(self, url: str | None) -> None:
        """The live view's state: serving at ``url``, or off."""
        self.live.setChecked(url is not None)
        self.live.setText(f"Foxglove live: {url}" if url else "Foxglove live: off")

    def show_fault(self, message: str | None, *, recovering: bool = False) -> None:
        """A robot error stopped the arms (``message``; None: none): offer their recovery,
        greyed out while it runs (``recovering``)."""
        self.release.setVisible(message is not None)
        self.recover.setVisible(message is not None)
        self.recover.setEnabled(message is not None and not recovering)
        self.recover.setText("Recovering…" if recovering else "Recover arms")
        self.recover.setToolTip(
            ""
            if message is None
            else f"{message}\n\nClear the area around the arms, then press this: the robots' "
            "automatic error recovery, as `dresscapture robot recover` (an arm whose "
            "connection was lost is reconnected). The arms refuse motion until then; the "
            "hands still open."
        )

    def set_backend(self, info: BackendInfo | None, connected: bool) -> None:
        """Show which backend is in use and whether it is connected."""
        if info is None:
            self._info = None
            self._set(self.connection, "no backend", bad=True)
            self._nominal_hz = None
            self.rate.setText("control rate —")
            return
        self._info, self._connected = info, connected
        self._show_connection()
        self._nominal_hz = info.control_rate_hz
        self.rate.setText(f"control rate {info.control_rate_hz:.0f} Hz (nominal)")

    def show_choice(self, kind: str) -> None:
        """Select ``kind`` in the chooser (without asking for it)."""
        self.choice.setCurrentIndex(max(0, self.choice.findData(kind)))

    def set_connected(self, connected: bool) -> None:
        """Update only the connection state (the rate shown is kept)."""
        if self._info is not None and connected != self._connected:
            self._connected = connected
            self._show_connection()

    def set_capture(self, samples: int, dropped: int, max_gap_s: float, elapsed_s: float) -> None:
        """Show the measured control rate and dropped samples of the running recording."""
        if elapsed_s > 0 and samples > 0:
            measured = samples / elapsed_s
            nominal = f" / {self._nominal_hz:.0f}" if self._nominal_hz else ""
            self.rate.setText(f"control rate {measured:.0f}{nominal} Hz")
        self._set(
            self.dropped,
            f"dropped {dropped} · max gap {max_gap_s * 1000:.1f} ms",
            bad=dropped > 0,
        )

    def _show_connection(self) -> None:
        assert self._info is not None
        names = {"sim": "MuJoCo twin", "real": "FR3 pair", "synthetic": "synthetic"}
        state = "connected" if self._connected else "disconnected"
        self._set(self.connection, f"● {names[self._info.kind]} {state}", bad=not self._connected)
        self.connection.setToolTip(self._info.library)

    def set_store(self, path: Path | None) -> None:
        """Show the session store in use and its free disk space."""
        self._store_path = path
        if path is None:
            self.store.setText("store —")
        else:
            self.store.setText(f"store {path}")
            self.store.setToolTip(str(Path(path).resolve()))
        self.refresh_disk()

    @QtCore.Slot()
    def refresh_disk(self) -> None:
        """Re-read the free space of the store's file system (also every 2 s)."""
        if self._store_path is None:
            self.disk.setText("disk —")
            return
        try:
            free = shutil.disk_usage(self._store_path).free
        except OSError as error:
            self._set(self.disk, f"disk unreadable: {error.strerror}", bad=True)
            return
        self._set(self.disk, f"disk {_format_bytes(free)} free", bad=free < LOW_DISK_BYTES)

    @staticmethod
    def _set(label: QtWidgets.QLabel, text: str, bad: bool) -> None:
        label.setText(text)
        name = "statusBad" if bad else ""
        if label.objectName() != name:
            label.setObjectName(name)
            label.style().unpolish(label)
            label.style().polish(label)
