"""A scripted demonstration on the MuJoCo twin, recorded through the recording loop.

The lab procedure, driven by the twin's expert (:mod:`dresscapture.sim.expert`) while a
:class:`~dresscapture.capture.Recorder` records: arm 0 touches wrist, elbow and shoulder (each
touch confirmed as a keypoint, so the frame and ψ come from the measured end-effector positions),
both arms go to the garment's grasp points and grasp, the expert pulls the sleeve up the arm,
the garment settles, and the dressing effectiveness the twin measures is written as the trial's
annotation. The garment state is recorded throughout by the loop itself (``garment_state()``).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass

from dresscapture.capture.recorder import Recorder
from dresscapture.errors import BackendError
from dresscapture.robots.base import Driver, FloatArray, Gripper, RobotState
from dresscapture.robots.sim import SimBackend
from dresscapture.session.annotations import update_annotation
from dresscapture.session.records import EventKind
from dresscapture.sim.expert import Approach, DressingExpert, ExpertStyle, TouchKeypoints
from dresscapture.sim.trial import SETTLE, Keypoints, outcome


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


def _run(recorder: Recorder, driver: Driver, deadline: float) -> None:
    recorder.set_driver(driver)
    if not recorder.wait(timeout=max(0.0, deadline - time.monotonic())):
        raise TimeoutError
    if recorder.ended:
        raise BackendError(recorder.status().message or "the recording ended")


def record_twin_demonstration(
    robot: SimBackend, recorder: Recorder, *, seed: int, timeout: float | None = None
) -> TwinDemonstration | None:
    """Run the whole procedure on a started ``recorder`` of ``robot`` (in ``GUIDING`` mode).

    Returns what the twin measured, or ``None`` when ``timeout`` (s, wall clock) ran out first
    — the recording then simply ends there. Raises :class:`BackendError` if the recording ended
    by itself (a robot error, a full disk) or a grasp missed.
    """
    deadline = time.monotonic() + (timeout if timeout is not None else 3600.0)
    try:
        _run(
            recorder, TouchingDriver(TouchKeypoints(robot.subject_keypoints(), seed=seed)), deadline
        )
        points = robot.grasp_points()
        _run(recorder, Approach({0: points[0], 1: points[1]}), deadline)
        for arm in (0, 1):
            if not robot.gripper(arm, Gripper.GRASP):
                raise BackendError(f"arm {arm} missed the garment's grasp point; record again")
        recorder.mark(EventKind.NOTE, "both grippers hold the garment")
        expert = DressingExpert(robot.subject_keypoints(), ExpertStyle.sample(seed))
        _run(recorder, DemonstratingDriver(expert), deadline)
        time.sleep(min(SETTLE, max(0.0, deadline - time.monotonic())))
    except TimeoutError:
        return None
    keypoints = recorder.keypoints
    if keypoints is None:  # pragma: no cover - the touching driver confirmed all three
        raise BackendError("the expert's keypoints were not recorded")
    measured = outcome(
        robot, Keypoints(*(getattr(keypoints, n).position for n in ("wrist", "elbow", "shoulder")))
    )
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
