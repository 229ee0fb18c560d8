"""The recording loop: read a backend at its control rate and write the session, live.

A :class:`Recorder` runs three threads (and the writer's fsync thread). The capture thread
drains the backend (every control cycle since the previous drain), counts cycles the backend
never delivered (``seq`` gaps), steps an optional :class:`~dresscapture.robots.base.Driver` with
the newest state and passes its targets to ``backend.guide()``, and hands every state to the
writer thread through a bounded queue (a full queue drops the state and counts it;
:mod:`~dresscapture.capture.handoff`). The writer thread owns the
:class:`~dresscapture.session.writer.SessionWriter`. The live thread feeds observers
(:mod:`dresscapture.session.live`). Nothing here knows which backend it reads.

Keypoint capture is a step of the same loop: with an arm's end effector at the wrist, elbow and
shoulder, :meth:`Recorder.capture_keypoint` takes the newest state's end-effector position (plus
an optional tool offset in the end-effector frame); once all three are there, the dressing frame
and ψ are computed at once and stored, and degenerate keypoints are refused with the
:class:`~dresscapture.errors.GeometryError` to show the operator. A scripted driver (the twin's
expert, :class:`~dresscapture.robots.synthetic_driver.SyntheticDresser`) that reports what it is
touching has its keypoints confirmed automatically.

Example::

    store = SessionStore("sessions")
    with SyntheticBackend() as robot, Recorder(robot, store, trial=trial) as recorder:
        robot.set_mode(Mode.GUIDING)
        recorder.add_observer(print_status)
        recorder.set_driver(SyntheticDresser.for_seed(0))
        recorder.wait(timeout=30.0)
    print(recorder.result.summary_line())
"""

from dresscapture.capture.config import (
    CaptureConfig,
    RecordingResult,
    ScriptedDriver,
    prepare_recording_process,
    raise_process_priority,
)
from dresscapture.capture.keypoints import KeypointStep
from dresscapture.capture.recorder import Recorder

__all__ = [
    "CaptureConfig",
    "KeypointStep",
    "Recorder",
    "RecordingResult",
    "ScriptedDriver",
    "prepare_recording_process",
    "raise_process_priority",
]
