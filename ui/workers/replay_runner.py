"""What the replay page runs: the core's generation, planning, execution and measurement.

Every step is a core call, the ones ``dresscapture replay`` makes: :meth:`BimanualPolicy.
generate`, :func:`dresscapture.replay.plan_replay` for the preview; on the twin
:func:`dresscapture.sim.trial.replay_on_twin` (grasp, plan, run recorded into the store,
settle, measure the effectiveness into the session's annotation) — or, re-planning online
(``replay --backend sim --replan``), :func:`dresscapture.sim.replanning.replan_on_twin` —, on
the real arms the plan and :func:`dresscapture.replay.recording.run_recorded`. Stop reaches the
running :class:`~dresscapture.replay.Replay` (or halts the re-planning follower) from any
thread.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from dresscapture.errors import BackendError, SafetyError
from dresscapture.policy import BimanualPolicy, Demonstration, GeneratedPath
from dresscapture.replay import (
    Replay,
    ReplayPlan,
    ReplayResult,
    SafetyLimits,
    Workspace,
    plan_replay,
)
from dresscapture.replay.recording import run_recorded
from dresscapture.robots.base import Backend, Mode
from dresscapture.session.keypoints import KeypointSet
from dresscapture.session.records import TrialInfo
from dresscapture.session.store import SessionStore

if TYPE_CHECKING:
    from dresscapture.sim.replanning import ReplannedTrial

FloatArray = NDArray[np.float64]
Keypoints = tuple[FloatArray, FloatArray, FloatArray]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReplayPreview:
    """A generated path and its dry-run plan, for the operator to check before anything moves."""

    path: GeneratedPath
    keypoints: Keypoints
    arms: tuple[int, ...]
    speed_cap: float
    plan_lines: tuple[str, ...]
    demonstrations: list[Demonstration]
    source: str = "current keypoints"
    """Where the posture came from, for people."""


@dataclass(frozen=True)
class ReplayTrial:
    """The result of one replay."""

    replay: ReplayResult | None
    """How the replay ran; ``None`` when the arms followed the re-planning follower."""
    effectiveness: float | None
    """Measured by the twin (fraction; 0 when the garment fell off), ``None`` on real arms."""
    fell_off: bool
    measured_spherical: FloatArray | None
    """The executed path of each moving arm in the posture's frame, (A, K, 3) r, θ, φ."""
    session_id: str | None = None
    replanned: ReplannedTrial | None = None
    """How the re-planned dressing ran (``None`` for a replay)."""

    @property
    def state_text(self) -> str:
        """How it ended, in a line."""
        if self.replay is not None:
            return f"{self.replay.reason.value}: {self.replay.message}"
        assert self.replanned is not None
        if self.replanned.stopped:
            return "stopped: by the operator"
        return (
            f"completed: re-planned {self.replanned.frame_updates} times over "
            f"{self.replanned.duration:.1f} s"
        )


def _in_frame(path: GeneratedPath, positions: FloatArray) -> FloatArray | None:
    """Executed positions (A, K, 3) world in the path's dressing frame, (A, K, 3) r, θ, φ;
    ``None`` when nothing was executed."""
    if not positions.shape[1]:
        return None
    return np.stack([path.frame.to_spherical(p) for p in positions])


class ReplayRunner:
    """Runs replays of the active policy on the app's backend, one at a time.

    Parameters
    ----------
    backend : Backend
        Connected.
    policy : BimanualPolicy or None
    demonstrations : sequence of Demonstration
        What the policy was trained on (drawn behind the preview).
    keypoints : callable
        Returns the current keypoints (wrist, elbow, shoulder) or ``None``.
    """

    def __init__(
        self,
        backend: Backend | None,
        policy: BimanualPolicy | None,
        demonstrations: Sequence[Demonstration],
        keypoints: Callable[[], Keypoints | None],
        store: SessionStore | None = None,
        trial: Callable[[], TrialInfo] | None = None,
    ) -> None:
        self.backend = backend
        self.store = store
        self._trial = trial
        self.policy = policy
        self.demonstrations = list(demonstrations)
        self._keypoints = keypoints
        self._replay: Replay | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()

    @property
    def is_twin(self) -> bool:
        return self.backend is not None and self.backend.info.kind == "sim"

    @property
    def can_set_posture(self) -> bool:
        return self.is_twin

    @property
    def has_keypoints(self) -> bool:
        return self._keypoints() is not None

    @property
    def ready(self) -> bool:
        return not self.not_ready_reason()

    def not_ready_reason(self) -> str:
        if self.backend is None:
            return "No backend is connected."
        if self.policy is None:
            return "No policy yet: retrain on the Training page first."
        if self._keypoints() is None and not self.is_twin:
            return "No keypoints yet: capture them on the Record page first."
        return ""

    def posture_text(self) -> str:
        keypoints = self._keypoints()
        if keypoints is None:
            if self.is_twin:
                return "no keypoints captured: the twin's subject is used"
            return "no keypoints captured"
        from dresscapture.geometry import elbow_angle

        return f"current keypoints: ψ = {np.rad2deg(elbow_angle(*keypoints)):.1f}°"

    def _posture(self, use_twin_subject: bool) -> Keypoints:
        if use_twin_subject or self._keypoints() is None:
            if not self.is_twin:
                raise BackendError("only the twin has a subject whose posture it knows")
            return self.backend.subject_keypoints()  # type: ignore[union-attr]
        keypoints = self._keypoints()
        assert keypoints is not None
        return keypoints

    def preview(
        self, *, single_arm: bool, speed_cap: float, use_twin_subject: bool = False
    ) -> ReplayPreview:
        """Generate the path for the posture and plan it from where the arms are now."""
        if not self.ready:
            raise BackendError(self.not_ready_reason())
        assert self.policy is not None and self.backend is not None
        keypoints = self._posture(use_twin_subject)
        source = (
            "current keypoints"
            if not use_twin_subject and self._keypoints() is not None
            else "the twin's subject"
        )
        path = self.policy.generate(*keypoints, single_arm=single_arm)
        arms = (0,) if single_arm else (0, 1)
        try:
            plan = self._plan(path, keypoints, arms, speed_cap)
            lines = tuple(plan.preview.lines())
        except SafetyError as error:  # from the current pose; the run plans again after grasping
            lines = (f"plan from the current pose refused: {error}",)
        return ReplayPreview(path, keypoints, arms, speed_cap, lines, self.demonstrations, source)

    def _plan(
        self, path: GeneratedPath, keypoints: Keypoints, arms: tuple[int, ...], cap: float
    ) -> ReplayPlan:
        assert self.backend is not None
        limits = SafetyLimits(speed_cap=cap, workspace=Workspace.around(np.array(keypoints)))
        return plan_replay(
            path.positions,
            self.backend.read_state(),
            self.backend.info.arms,
            limits,
            arms=arms,
            covariances=path.position_covariances,
        )

    def run(
        self,
        preview: ReplayPreview,
        report: Callable[[float, str], None],
        *,
        replan: bool = False,
    ) -> ReplayTrial:
        """Execute the previewed path with the guards and measure it. Blocks.

        On the twin this is ``dresscapture replay --backend sim``'s function
        (:func:`dresscapture.sim.trial.replay_on_twin`: grasp, plan, run recorded, settle,
        measure into the session's annotation), with ``replan`` that of ``--replan``
        (:func:`dresscapture.sim.replanning.replan_on_twin`: the frame and ψ re-estimated from
        the tracked subject as the arms dress, recorded and measured alike); on the real arms
        the CLI's plan and :func:`dresscapture.replay.recording.run_recorded`."""
        backend = self.backend
        if backend is None:
            raise BackendError("no backend is connected")
        if replan and not self.is_twin:
            raise BackendError(
                "re-planning needs the person's keypoints tracked while the arms move: the "
                "twin tracks its subject, the real arms have no tracker yet"
            )
        self._stop.clear()
        trial = self._trial() if self._trial is not None else None
        store = self.store if trial is not None else None
        path = preview.path
        if replan:
            return self._run_replanned(preview, report, store, trial)

        def confirm(plan: ReplayPlan) -> bool:
            report(0.4, f"replaying ({plan.path.duration:.1f} s planned)")
            return not self._stop.is_set()  # Stop pressed while grasping or planning

        try:
            if self.is_twin:
                from dresscapture.sim.trial import Keypoints as TwinKeypoints
                from dresscapture.sim.trial import replay_on_twin

                report(0.1, "grasping the garment, planning")
                done = replay_on_twin(
                    backend,  # type: ignore[arg-type]
                    TwinKeypoints(*preview.keypoints),
                    path.positions,
                    path.position_covariances,
                    arms=preview.arms,
                    speed_cap=preview.speed_cap,
                    store=store,
                    trial=trial,
                    confirm=confirm,
                    on_replay=self._running,
                )
                if done is None:
                    raise SafetyError("stopped by the operator before the replay started")
                result, session_id = done.replay, done.session_id
                effectiveness, fell_off = done.outcome.effectiveness, done.outcome.fell_off
            else:
                backend.set_mode(Mode.HOLD)
                report(0.3, "planning")
                plan = self._plan(path, preview.keypoints, preview.arms, preview.speed_cap)
                if not confirm(plan):
                    raise SafetyError("stopped by the operator before the replay started")
                replay = Replay(backend, plan)
                self._running(replay)
                timeout = 60.0 + 30.0 * plan.path.duration
                if trial is None:
                    result, session_id = replay.run(timeout=timeout), None
                else:
                    keypoints = KeypointSet.from_points(*preview.keypoints, method="end_effector")
                    result, session_id = run_recorded(
                        replay, store, trial, keypoints=keypoints, timeout=timeout
                    )
                effectiveness, fell_off = None, False
        finally:
            with self._lock:
                self._replay = None
        measured = _in_frame(path, result.positions)
        return ReplayTrial(result, effectiveness, fell_off, measured, session_id)

    def _run_replanned(
        self,
        preview: ReplayPreview,
        report: Callable[[float, str], None],
        store: SessionStore | None,
        trial: TrialInfo | None,
    ) -> ReplayTrial:
        from dresscapture.sim.replanning import replan_on_twin
        from dresscapture.sim.trial import Keypoints as TwinKeypoints

        assert self.policy is not None
        report(0.1, "grasping the garment")

        def on_start(_time: float, duration: float) -> None:
            report(0.4, f"dressing, re-planned online ({duration:.1f} s)")

        done = replan_on_twin(
            self.backend,  # type: ignore[arg-type]
            self.policy,
            TwinKeypoints(*preview.keypoints),
            arms=preview.arms,
            speed_cap=preview.speed_cap,
            on_start=on_start,
            store=store,
            trial=trial,
            stop=self._stop,
        )
        measured = _in_frame(preview.path, done.positions)
        outcome = done.outcome
        return ReplayTrial(
            None, outcome.effectiveness, outcome.fell_off, measured, done.session_id, done
        )

    def _running(self, replay: Replay) -> None:
        """The replay about to run: Stop reaches it from now on (any thread)."""
        with self._lock:
            self._replay = replay
        if self._stop.is_set():  # Stop pressed just before
            replay.stop()

    def stop(self) -> None:
        """Halt both arms now (any thread)."""
        self._stop.set()
        with self._lock:
            replay = self._replay
        if replay is not None:
            replay.stop()
        elif self.backend is not None and self.backend.connected:
            self.backend.stop()
