"""Dressing on the twin with online re-planning (:mod:`dresscapture.replanning`).

The lab procedure of :func:`dresscapture.sim.trial.replay_on_twin` (keypoints touched, garment
grasped), then :class:`~dresscapture.replanning.PlanFollower` guides the arms along the policy's
paths, re-estimating the dressing frame from a :class:`~dresscapture.replanning.PoseSource`
(default: the twin's true subject pose) every ``update_period`` seconds. The twin re-plans at
most once per state it hands out: build it with ``SimConfig(free_lead=TIMESTEP)`` to re-plan at
the 500 Hz control rate.

Unlike a replay, the follower guides the arms target by target: the replay's path checks (band,
workspace, speed cap on a planned path) do not apply; the twin only. Given a store, the trial is
recorded as a replay session (:class:`~dresscapture.replay.recording.ReplayRecording`: the
sweep as planned from the touched keypoints, every state while the arms follow, how it ended)
whose annotation receives the measured effectiveness, as a replay's does; a ``stop`` event
(set from any thread, with ``robot.stop()`` to halt the arms at once) ends the sweep early.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dresscapture.errors import BackendError, SafetyError
from dresscapture.metrics import dressing_effectiveness
from dresscapture.policy import BimanualPolicy
from dresscapture.replanning import PlanFollower, PoseSource, TruePoseSource, sweep_duration
from dresscapture.replay import DEFAULT_SPEED_CAP
from dresscapture.replay.recording import ReplayRecording
from dresscapture.replay.watch import EndReason
from dresscapture.robots.base import RobotState, TimedPath
from dresscapture.session.keypoints import KeypointSet
from dresscapture.session.records import TrialInfo
from dresscapture.session.store import SessionStore
from dresscapture.sim.backend import SimBackend
from dresscapture.sim.expert import Approach, run_driver
from dresscapture.sim.trial import (
    SETTLE,
    Keypoints,
    Outcome,
    annotate_measured,
    grasp_garment,
    twin_trial,
)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ReplannedTrial:
    """How a re-planned dressing ended.

    Attributes
    ----------
    outcome : Outcome
        Effectiveness against the subject's true pose at the end.
    max_tracking_error : float
        Largest distance of a gripper from where the policy would put it in the subject's true
        frame, m.
    frame_updates : int
        How often the frame was re-estimated.
    duration : float
        The sweep's duration, s.
    positions : ndarray, shape (A, K, 3)
        Measured end-effector positions of the following arms over the sweep, world, m.
    stopped : bool
        The ``stop`` event ended the sweep before its end.
    session_id : str or None
        The replay session it was recorded into (``None`` without a store).
    """

    outcome: Outcome
    max_tracking_error: float
    frame_updates: int
    duration: float
    positions: FloatArray
    stopped: bool = False
    session_id: str | None = None


class _Stoppable:
    """A driver that ends when ``stop`` is set."""

    def __init__(self, driver: object, stop: threading.Event | None) -> None:
        self._step = driver.step  # type: ignore[attr-defined]
        self._stop = stop

    def step(self, state: RobotState) -> Mapping[int, FloatArray] | None:
        if self._stop is not None and self._stop.is_set():
            return None
        return self._step(state)


def _drive(
    robot: SimBackend, driver: object, stop: threading.Event | None, **kwargs: object
) -> bool:
    """Run ``driver`` until it ends; True when ``stop`` ended it (``robot.stop()`` called
    beside the event leaves the arms out of guiding: the refused target then means stopped)."""
    try:
        run_driver(robot, _Stoppable(driver, stop), **kwargs)  # type: ignore[arg-type]
    except BackendError:
        if stop is None or not stop.is_set():
            raise
    return stop is not None and stop.is_set()


def replan_on_twin(
    robot: SimBackend,
    policy: BimanualPolicy,
    keypoints: Keypoints,
    *,
    arms: tuple[int, ...] = (0, 1),
    sweep: tuple[float, float] = (np.pi / 2, -np.pi / 2),
    update_period: float | None = 0.0,
    source: PoseSource | None = None,
    speed_cap: float = DEFAULT_SPEED_CAP,
    on_start: Callable[[float, float], None] | None = None,
    store: SessionStore | None = None,
    trial: TrialInfo | None = None,
    stop: threading.Event | None = None,
) -> ReplannedTrial:
    """Grasp with ``arms``, then dress along the policy re-planned every ``update_period`` s
    (None: the static plan from ``keypoints``); ``on_start(time, duration)`` is called as the
    sweep begins (the studies start the subject's motion there). With a ``store``, recorded as
    a replay session (``trial``: its metadata, default the twin's); ``stop`` ends it early
    (raises :class:`SafetyError` if set before the sweep began: nothing was dressed)."""
    refused = SafetyError("stopped by the operator before the dressing started")
    try:
        grasp_garment(robot, arms)
    except BackendError as error:  # robot.stop() refuses the approach's next target
        if stop is not None and stop.is_set():
            raise refused from error
        raise
    static = policy.generate(
        *keypoints.as_tuple(), n=200, single_arm=len(arms) == 1, phi_start=sweep[0],
        phi_end=sweep[1],
    )  # fmt: skip
    duration = sweep_duration(np.asarray(static.positions), speed_cap)

    def truth(_time: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return robot.subject_keypoints()  # the twin's subject now (it is asked at that time)

    follower = PlanFollower(
        policy, source or TruePoseSource(truth), sweep=sweep, duration=duration,
        update_period=update_period, arms=arms, initial=keypoints.as_tuple(), truth=truth,
    )  # fmt: skip
    start = Approach(follower.start_targets(keypoints.as_tuple()))
    if _drive(robot, start, stop, timeout=30.0):
        raise refused
    if on_start is not None:
        on_start(robot.read_state().time, duration)
    executed: list[FloatArray] = []
    with contextlib.ExitStack() as stack:
        recording: ReplayRecording | None = None
        if store is not None:
            recording = stack.enter_context(
                ReplayRecording(store, robot, trial or twin_trial(robot.config))
            )
            times, planned = follower.planned_path(keypoints.as_tuple())
            recording.start(
                TimedPath(times, planned, arms),
                KeypointSet.from_points(*keypoints.as_tuple(), method="end_effector"),
                source="replan",
            )

        def on_states(states: list[RobotState]) -> None:
            executed.extend(np.array([s.arms[a].ee_position for a in arms]) for s in states)
            if recording is not None:
                recording.write_states(states)

        try:
            stopped = _drive(robot, follower, stop, on_states=on_states, timeout=duration + 30.0)
        except Exception as error:
            if recording is not None:
                recording.finish(EndReason.ERROR, str(error))
            raise
        if stopped:
            robot.stop()  # hold where they are (the event may have come without it)
        if recording is not None:
            if stopped:
                recording.finish(EndReason.STOPPED, "stopped by the operator")
            else:
                recording.finish(
                    EndReason.COMPLETED,
                    f"re-planned {follower.frame_updates} times over {duration:.1f} s",
                )
    robot.run_for(SETTLE)
    _, elbow, shoulder = robot.subject_keypoints()
    state = robot.garment_state()
    value = 0.0 if state.fell_off else dressing_effectiveness(state.armscye, elbow, shoulder)
    outcome = Outcome(effectiveness=float(value), fell_off=state.fell_off, armscye=state.armscye)
    session_id = None
    if recording is not None:
        session_id = recording.session_id
        who = "both arms" if len(arms) == 2 else "arm 1 alone"
        annotate_measured(
            recording.store,
            session_id,
            outcome,
            f"re-planned on the twin, {who}, {'stopped' if stopped else 'completed'}",
        )
    positions = np.stack(executed, axis=1) if executed else np.zeros((len(arms), 0, 3))
    return ReplannedTrial(
        outcome, follower.max_tracking_error, follower.frame_updates, duration, positions,
        stopped, session_id,
    )  # fmt: skip
