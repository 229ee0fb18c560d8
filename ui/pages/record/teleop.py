"""Keyboard and mouse teleoperation of the twin's end effectors, as a backend :class:`Driver`.

The GUI thread turns held keys (and Shift-drags in the 3-D view) into a velocity command for the
selected arm(s); the recording loop calls :meth:`Teleop.step` with each new state, and the
returned targets go to ``backend.guide()`` like the scripted expert's. The target moves with the
command and never runs more than :data:`MAX_LEAD` ahead of the measured end effector, so
releasing a key stops the arm where it is instead of where the target wandered to.

Keys (shown in the window): arrows move in x / y (world), Page Up / Page Down in z, Shift for
fine steps, 1 / 2 / 3 select arm 1, arm 2 or both (G, handled by the record page, works the
selected arms' grippers).
"""

from __future__ import annotations

import threading
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray
from PySide6 import QtCore

from dresscapture.robots.base import Backend, Gripper, RobotState
from ui.style import ARM_NAMES
from ui.workers.tasks import Report, Task

FloatArray = NDArray[np.float64]

#: Speed of the target while a key is held, m/s (Shift: :data:`FINE_SPEED`).
SPEED = 0.08
FINE_SPEED = 0.015
#: Farthest the target may lead the measured end effector, m.
MAX_LEAD = 0.03

_KEY_DIRECTIONS: dict[int, tuple[float, float, float]] = {
    QtCore.Qt.Key.Key_Up.value: (1.0, 0.0, 0.0),
    QtCore.Qt.Key.Key_Down.value: (-1.0, 0.0, 0.0),
    QtCore.Qt.Key.Key_Left.value: (0.0, 1.0, 0.0),
    QtCore.Qt.Key.Key_Right.value: (0.0, -1.0, 0.0),
    QtCore.Qt.Key.Key_PageUp.value: (0.0, 0.0, 1.0),
    QtCore.Qt.Key.Key_PageDown.value: (0.0, 0.0, -1.0),
}
_ARM_KEYS: dict[int, tuple[int, ...]] = {
    QtCore.Qt.Key.Key_1.value: (0,),
    QtCore.Qt.Key.Key_2.value: (1,),
    QtCore.Qt.Key.Key_3.value: (0, 1),
}

HELP = (
    "Teleoperation: ↑ ↓ ← → move in x / y, PgUp / PgDn in z, hold Shift for fine steps, "
    "1 / 2 / 3 select arm 1 / arm 2 / both, G grasps / releases the garment; Shift-drag in the "
    "3-D view moves in the view plane."
)


class Teleop:
    """A :class:`~dresscapture.robots.base.Driver` commanded from the keyboard and mouse."""

    def __init__(self, arms: tuple[int, ...] = (0, 1)) -> None:
        self._lock = threading.Lock()
        self._held: set[int] = set()
        self._fine = False
        self._arms = arms
        self._nudge = np.zeros(3)  # pending displacement from mouse drags, m
        self._targets: dict[int, FloatArray] = {}
        self._last_time: float | None = None

    @property
    def arms(self) -> tuple[int, ...]:
        with self._lock:
            return self._arms

    def handles(self, key: int) -> bool:
        """Whether ``key`` is one of the teleoperation keys."""
        return key in _KEY_DIRECTIONS or key in _ARM_KEYS

    def key_pressed(self, key: int, shift: bool) -> bool:
        """Note a key press (GUI thread); True if the key belongs to teleoperation."""
        with self._lock:
            self._fine = shift
            if key in _ARM_KEYS:
                self._arms = _ARM_KEYS[key]
                return True
            if key in _KEY_DIRECTIONS:
                self._held.add(key)
                return True
        return False

    def key_released(self, key: int, shift: bool) -> bool:
        with self._lock:
            self._fine = shift
            if key in _KEY_DIRECTIONS:
                self._held.discard(key)
                return True
        return key in _ARM_KEYS

    def release_all(self) -> None:
        """Forget held keys (the window lost focus)."""
        with self._lock:
            self._held.clear()

    def nudge(self, displacement: FloatArray) -> None:
        """Move the selected arms' targets by ``displacement`` (world, m) at the next step."""
        with self._lock:
            self._nudge = self._nudge + np.asarray(displacement, dtype=np.float64)

    def velocity(self) -> FloatArray:
        """The commanded velocity now, world frame, m/s."""
        with self._lock:
            direction = np.zeros(3)
            for key in self._held:
                direction += np.asarray(_KEY_DIRECTIONS[key])
            speed = FINE_SPEED if self._fine else SPEED
        norm = float(np.linalg.norm(direction))
        return direction / norm * speed if norm > 0 else np.zeros(3)

    def step(self, state: RobotState) -> Mapping[int, FloatArray] | None:
        """Guiding targets of both arms (the driver protocol; never finishes on its own)."""
        dt = 0.0 if self._last_time is None else max(0.0, state.time - self._last_time)
        self._last_time = state.time
        velocity = self.velocity()
        with self._lock:
            nudge, self._nudge = self._nudge, np.zeros(3)
            moving = self._arms
        targets = {}
        for arm, arm_state in enumerate(state.arms):
            measured = arm_state.ee_pose[:3, 3]
            target = self._targets.get(arm, measured.copy())
            if arm in moving:
                target = target + velocity * dt + nudge
                lead = target - measured
                distance = float(np.linalg.norm(lead))
                if distance > MAX_LEAD:
                    target = measured + lead * (MAX_LEAD / distance)
            self._targets[arm] = target
            targets[arm] = target
        return targets


class Grippers(QtCore.QObject):
    """The teleoperated arms' grippers on key G: grasp, or release when all selected arms hold.

    A gripper takes a moment to close, so the backend is called off the GUI thread;
    :attr:`changed` then says for each arm whether it holds the garment.
    """

    changed = QtCore.Signal(str)
    failed = QtCore.Signal(str)

    def __init__(self, parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self.holding: dict[int, bool] = {}
        """Arm -> its gripper holds the garment (as far as this app commanded it)."""
        self._task: Task | None = None

    def reset(self, holding: dict[int, bool]) -> None:
        """What the grippers hold at the start of a recording."""
        self.holding = dict(holding)

    @property
    def busy(self) -> bool:
        return self._task is not None

    def toggle(self, backend: Backend, arms: tuple[int, ...]) -> None:
        if self._task is not None:
            return
        grasp = not all(self.holding.get(arm, False) for arm in arms)
        command = Gripper.GRASP if grasp else Gripper.OPEN

        def work(report: Report, cancel: threading.Event) -> list[bool]:
            return [backend.gripper(arm, command) for arm in arms]

        def done(results: list[bool]) -> None:
            self._task = None
            lines = []
            for arm, ok in zip(arms, results, strict=True):
                self.holding[arm] = grasp and ok
                name = ARM_NAMES[arm]
                if not grasp:
                    lines.append(f"{name} released")
                elif ok:
                    lines.append(f"{name} holds the garment")
                else:
                    lines.append(f"{name} closed on nothing: bring it to the garment's edge")
            self.changed.emit("; ".join(lines))

        def failed(message: str) -> None:
            self._task = None
            self.failed.emit(f"The gripper did not move: {message}")

        task = Task("gripper", work, self)
        task.done.connect(done)
        task.failed.connect(failed)
        self._task = task
        self.changed.emit("grasping…" if grasp else "releasing…")
        task.start()
