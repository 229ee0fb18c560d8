"""A scripted demonstration on the MuJoCo twin, recorded through the recording loop.

The lab procedure, driven by the twin's expert (:mod:`dresscapture.sim.expert`) while a
:class:`~dresscapture.capture.Recorder` records: arm 0 touches wrist, elbow and shoulder (each
touch confirmed as a keypoint, so the frame and ψ come from the measured end-effector positions),
both arms go to the garment's grasp points and grasp, the expert pulls the sleeve up the arm,
the garment settles, and the dressing effectiveness the twin measures is written as the trial's
annotation. The garment state is recorded throughout by the loop itself (``garment_state()``).

:func:`record_twin_demonstration` is the one implementation: ``dresscapture record --backend
sim`` calls it in its main thread, the app in a worker thread while its window shows the
recording.
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from dresscapture.capture.recorder import Recorder
from dresscapture.errors import BackendError
from dresscapture.metrics import as_percent
from dresscapture.robots.base import Driver, FloatArray, Gripper, RobotState, arm_label
from dresscapture.session.annotations import update_annotation
from dresscapture.session.keypoints import KEYPOINT_NAMES
from dresscapture.session.live import CaptureState
from dresscapture.session.records import EventKind
from dresscapture.sim.backend import SimBackend
from dresscapture.sim.expert import Approach, DressingExpert, ExpertStyle, TouchKeypoints
from dresscapture.sim.trial import SETTLE, Keypoints, outcome


class Phase(enum.Enum):
    """The step of the procedure the twin's expert is in (reported as it begins)."""

    TOUCH = "touching the keypoints"
    APPROACH = "approaching the garment"
    GRASP = "grasping the garment"
    DRESS = "dressing"
    SETTLE = "letting the garment settle"
    MEASURE = "measuring the dressing effectiveness"


class TouchingDriver:
    """The expert's keypoint touching as a scripted driver: reports each touch once."""

    def __init__(self, touch: TouchKeypoints) -> None:
        self.touch = touch
        self._reported: set[str] = set()
        self._now: tuple[str, int] | None = None

    def step(self, state: RobotState) -> Mapping[int, FloatArray] | None:
        targets = self.touch.step(state)
        new = [name for name in self.touch.touched if name not in self._reported]
        self._now = (new[0], self.touch.arm) if new else None
        self._reported.update(new[:1])
        return targets

    def touching(self) -> tuple[str, int] | None:
        return self._now

    def demonstrating(self) -> bool:
        return False


class DemonstratingDriver:
    """The expert's dressing motion as a scripted driver: demonstrating while it runs."""

    def __init__(self, expert: DressingExpert) -> None:
        self.expert = expert
        self._running = True

    def step(self, state: RobotState) -> Mapping[int, FloatArray] | None:
        targets = self.expert.step(state)
        self._running = targets is not None
        return targets

    def touching(self) -> tuple[str, int] | None:
        return None

    def demonstrating(self) -> bool:
        return self._running


@dataclass(frozen=True)
class TwinDemonstration:
    """What the twin measured at the end of a recorded demonstration."""

    effectiveness: float
    fell_off: bool

    def __str__(self) -> str:
        state = "the garment fell off" if self.fell_off else "dressed"
        return f"{state}: effectiveness {as_percent(self.effectiveness)} (measured)"


class _Interrupted(Exception):
    """The procedure cannot go on: the time ran out or the recording was stopped."""


def _check(recorder: Recorder) -> None:
    """Raise if the recording ended: :class:`BackendError` when it failed (a robot error, a
    full disk), :class:`_Interrupted` when it was stopped normally (the operator, the app)."""
    if not recorder.ended:
        return
    status = recorder.status()
    if status.state is CaptureState.FAILED:
        raise BackendError(status.message or "the recording failed")
    raise _Interrupted


def _run(recorder: Recorder, driver: Driver, deadline: float) -> None:
    recorder.set_driver(driver)
    if not recorder.wait(timeout=max(0.0, deadline - time.monotonic())):
        raise _Interrupted
    _check(recorder)


def _check_touched(recorder: Recorder) -> None:
    """Raise :class:`BackendError` if all three keypoints were touched but refused (the
    recorder then stops the recording with the reason)."""
    status = recorder.status()
    if recorder.keypoints is None and len(status.keypoints) == len(KEYPOINT_NAMES):
        reason = status.message or "the touched keypoints were refused"
        raise BackendError(f"{reason}; record again")


def _settle(recorder: Recorder, deadline: float) -> None:
    """Keep recording for :data:`SETTLE` s on the backend's clock (a free-running twin has its
    own pace), or until the deadline."""
    until = recorder.status().elapsed + SETTLE
    while recorder.status().elapsed < until:
        _check(recorder)
        if time.monotonic() >= deadline:
            raise _Interrupted
        time.sleep(0.01)


def record_twin_demonstration(
    robot: SimBackend,
    recorder: Recorder,
    *,
    seed: int,
    touch: bool = True,
    timeout: float | None = None,
    on_phase: Callable[[Phase], None] | None = None,
) -> TwinDemonstration | None:
    """Run the whole procedure on a started ``recorder`` of ``robot`` (in ``GUIDING`` mode).

    With ``touch=False`` the keypoints are not touched: the recorder must already hold the
    trial's keypoints (measured before in the same posture). ``on_phase`` is called (in this
    thread) as each :class:`Phase` begins.

    Returns what the twin measured, or ``None`` when ``timeout`` (s, wall clock) ran out first
    or the recording was stopped from outside — the recording then simply ends there. Raises
    :class:`BackendError` if the recording failed by itself (a robot error, a full disk), the
    touched keypoints were refused, or a grasp missed.
    """
    deadline = time.monotonic() + (timeout if timeout is not None else 3600.0)

    def begin(phase: Phase) -> None:
        if on_phase is not None:
            on_phase(phase)

    if not touch and recorder.keypoints is None:
        raise BackendError(
            "no keypoints to reuse for this demonstration; let the expert touch them"
        )
    try:
        if touch:
            begin(Phase.TOUCH)
            driver = TouchingDriver(TouchKeypoints(robot.subject_keypoints(), seed=seed))
            try:
                _run(recorder, driver, deadline)
            finally:
                _check_touched(recorder)
        begin(Phase.APPROACH)
        points = robot.grasp_points()
        _run(recorder, Approach({0: points[0], 1: points[1]}), deadline)
        begin(Phase.GRASP)
        for arm in (0, 1):
            if not robot.gripper(arm, Gripper.GRASP):
                raise BackendError(
                    f"{arm_label(arm)} missed the garment's grasp point; record again"
                )
        recorder.mark(EventKind.NOTE, "both grippers hold the garment")
        begin(Phase.DRESS)
        expert = DressingExpert(robot.subject_keypoints(), ExpertStyle.sample(seed))
        _run(recorder, DemonstratingDriver(expert), deadline)
        begin(Phase.SETTLE)
        _settle(recorder, deadline)
    except _Interrupted:
        return None
    begin(Phase.MEASURE)
    keypoints = recorder.keypoints
    assert keypoints is not None  # touched above, or given and checked
    measured = outcome(robot, Keypoints(*(getattr(keypoints, n).position for n in KEYPOINT_NAMES)))
    recorder.mark(
        EventKind.NOTE,
        "twin measured the dressing effectiveness",
        effectiveness=measured.effectiveness,
        fell_off=measured.fell_off,
    )
    update_annotation(
        recorder.path,
        recorder.session_id,
        effectiveness=measured.effectiveness,
        effectiveness_source="measured",
    )
    if measured.fell_off:
        update_annotation(recorder.path, recorder.session_id, outcome="fell_off")
    return TwinDemonstration(measured.effectiveness, measured.fell_off)
