"""Record controls: trial settings, start / stop / discard / re-record with their keys, counters.

The panel only collects the operator's choices and shows the recording's status; the record page
(:mod:`ui.pages.record.record_page`) acts on its signals.
"""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets

from dresscapture.session.live import CaptureState, CaptureStatus
from dresscapture.session.records import PAPER_ARMSCYE

#: Keys of the record controls (shown on the buttons).
KEYS = {
    "start": QtCore.Qt.Key.Key_R,
    "stop": QtCore.Qt.Key.Key_Space,
    "discard": QtCore.Qt.Key.Key_Delete,
    "rerecord": QtCore.Qt.Key.Key_N,
    "keypoint": QtCore.Qt.Key.Key_K,
    "gripper": QtCore.Qt.Key.Key_G,
}
KEY_NAMES = {"start": "R", "stop": "Space", "discard": "Del", "rerecord": "N", "keypoint": "K",
             "gripper": "G"}  # fmt: skip

#: Armscye circumference of each garment, m (the paper's 45 cm tight and 55 cm loose).
GARMENTS = PAPER_ARMSCYE


class RecordPanel(QtWidgets.QGroupBox):
    """Buttons and counters of one recording."""

    start_requested = QtCore.Signal()
    stop_requested = QtCore.Signal()
    discard_requested = QtCore.Signal()
    rerecord_requested = QtCore.Signal()
    hold_toggled = QtCore.Signal(int, bool)  # arm index, held (True) or guided again (False)

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Recording", parent)
        self.garment = QtWidgets.QComboBox()
        for name, circumference in GARMENTS.items():
            self.garment.addItem(f"{name} (armscye {circumference * 100:.0f} cm)", name)
        self.operator = QtWidgets.QLineEdit()
        self.operator.setPlaceholderText("operator")
        self.expert = QtWidgets.QRadioButton("scripted expert")
        self.teleop = QtWidgets.QRadioButton("teleoperate (keyboard / mouse)")
        self.by_hand = QtWidgets.QRadioButton("by hand (real arms in guiding mode)")
        self.expert.setChecked(True)
        self._available = {self.expert: True, self.teleop: True, self.by_hand: True}
        self.reuse_keypoints = QtWidgets.QCheckBox("reuse the previous trial's keypoints")
        self.reuse_keypoints.setEnabled(False)
        self.hold_buttons = tuple(QtWidgets.QPushButton(f"hold arm {i + 1}") for i in range(2))
        for index, button in enumerate(self.hold_buttons):
            button.setCheckable(True)
            button.setObjectName(f"holdArm{index + 1}")
            button.setToolTip(
                f"while demonstrating by hand: arm {index + 1} holds its pose and the other "
                "stays in guiding mode, so one operator can demonstrate one arm at a time; "
                "press again to guide it"
            )
            button.clicked.connect(
                lambda checked, i=index: self.hold_toggled.emit(i, bool(checked))
            )
            button.toggled.connect(
                lambda on, b=button, n=index + 1: b.setText(
                    f"■ arm {n} holding (guide it)" if on else f"hold arm {n}"
                )
            )

        self.start_button = self._button("● Start", "start", self.start_requested)
        self.start_button.setObjectName("primaryButton")
        self.stop_button = self._button("■ Stop", "stop", self.stop_requested)
        self.discard_button = self._button("✕ Discard", "discard", self.discard_requested)
        self.rerecord_button = self._button("↻ Re-record", "rerecord", self.rerecord_requested)

        self.state = QtWidgets.QLabel("idle")
        self.state.setObjectName("bigValue")
        self.elapsed = QtWidgets.QLabel("—")
        self.samples = QtWidgets.QLabel("—")
        self.dropped = QtWidgets.QLabel("—")
        self.session = QtWidgets.QLabel("—")
        self.phase = QtWidgets.QLabel("—")
        self.phase.setWordWrap(True)
        self.session.setTextInteractionFlags(QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)

        form = QtWidgets.QFormLayout()
        form.addRow("garment", self.garment)
        form.addRow("operator", self.operator)
        drivers = QtWidgets.QWidget()
        drivers_layout = QtWidgets.QVBoxLayout(drivers)
        drivers_layout.setContentsMargins(0, 2, 0, 2)
        drivers_layout.setSpacing(4)
        drivers.setSizePolicy(
            QtWidgets.QSizePolicy.Policy.Preferred, QtWidgets.QSizePolicy.Policy.Fixed
        )
        for radio in (self.expert, self.teleop, self.by_hand):
            drivers_layout.addWidget(radio)
        form.addRow("demonstrator", drivers)
        form.addRow("", self.reuse_keypoints)
        holds = QtWidgets.QHBoxLayout()
        for button in self.hold_buttons:
            holds.addWidget(button)
        form.addRow("by hand", holds)
        buttons = QtWidgets.QGridLayout()
        buttons.addWidget(self.start_button, 0, 0)
        buttons.addWidget(self.stop_button, 0, 1)
        buttons.addWidget(self.discard_button, 1, 0)
        buttons.addWidget(self.rerecord_button, 1, 1)
        counters = QtWidgets.QFormLayout()
        counters.addRow("state", self.state)
        counters.addRow("time since start", self.elapsed)
        counters.addRow("samples written", self.samples)
        counters.addRow("dropped · max gap", self.dropped)
        counters.addRow("session", self.session)
        counters.addRow("expert", self.phase)
        layout = QtWidgets.QVBoxLayout(self)
        layout.addLayout(form)
        layout.addLayout(buttons)
        layout.addLayout(counters)
        self.set_recording(False)

    def _button(self, text: str, key: str, signal: QtCore.SignalInstance) -> QtWidgets.QPushButton:
        button = QtWidgets.QPushButton(f"{text}  [{KEY_NAMES[key]}]")
        button.setToolTip(f"key: {KEY_NAMES[key]}")
        button.clicked.connect(signal)
        return button

    @property
    def garment_kind(self) -> str:
        return str(self.garment.currentData())

    @property
    def driver_kind(self) -> str:
        """``"expert"``, ``"teleop"`` or ``"hand"``."""
        if self.expert.isChecked():
            return "expert"
        return "teleop" if self.teleop.isChecked() else "hand"

    def set_available(self, expert: bool, teleop_ok: bool, by_hand: bool) -> None:
        """Enable the demonstrators the backend supports (the twin: expert and teleoperation)."""
        self._available = {self.expert: expert, self.teleop: teleop_ok, self.by_hand: by_hand}
        for radio, ok in self._available.items():
            radio.setEnabled(ok)
        current = {"expert": self.expert, "teleop": self.teleop, "hand": self.by_hand}
        if not current[self.driver_kind].isEnabled():
            for radio in (self.expert, self.teleop, self.by_hand):
                if radio.isEnabled():
                    radio.setChecked(True)
                    break

    def set_recording(self, recording: bool, can_start: bool = True) -> None:
        self.start_button.setEnabled(not recording and can_start)
        self.stop_button.setEnabled(recording)
        self.discard_button.setEnabled(recording)
        self.rerecord_button.setEnabled(recording)
        for widget in (self.garment, self.operator):
            widget.setEnabled(not recording)
        for radio, ok in self._available.items():
            radio.setEnabled(ok and not recording)
        for button in self.hold_buttons:
            button.setEnabled(recording and self.driver_kind == "hand")
            if not recording:
                button.setChecked(False)
        if not recording:
            self.state.setText("idle")

    def show_status(self, status: CaptureStatus) -> None:
        self.state.setText(
            {
                CaptureState.RECORDING: "● recording",
                CaptureState.ENDED: "ended",
                CaptureState.FAILED: "failed",
            }[status.state]
        )
        self.elapsed.setText(f"{status.elapsed:.1f} s")
        self.samples.setText(f"{status.written} / {status.samples}")
        self.dropped.setText(f"{status.dropped} · {status.max_gap * 1000:.1f} ms")

    def show_phase(self, phase: str) -> None:
        """The scripted expert's current step, or how its demonstration ended."""
        self.phase.setText(phase or "—")

    def handle_key(self, event: QtGui.QKeyEvent) -> bool:
        """Trigger the button of a record key; True if it was one (and the button enabled)."""
        buttons = {
            KEYS["start"]: self.start_button,
            KEYS["stop"]: self.stop_button,
            KEYS["discard"]: self.discard_button,
            KEYS["rerecord"]: self.rerecord_button,
        }
        button = buttons.get(QtCore.Qt.Key(event.key()))
        if button is None or not button.isEnabled():
            return False
        button.click()
        return True
