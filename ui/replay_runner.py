"""What the replay page runs: the core's generation, planning, execution and measurement.

Every step is a core call — :meth:`BimanualPolicy.generate`, :func:`dresscapture.replay.
plan_replay`, :class:`dresscapture.replay.Replay`, and on the twin the trial helpers of
:mod:`dresscapture.sim.trial` (grasp the garment, settle, measure the effectiveness) — in the
order ``dresscapture.sim.trial.run_path_trial`` uses, but on the app's connected backend —
and, as ``dresscapture replay --store`` does, recorded into the session store as a replay trial
(:class:`dresscapture.replay.recording.ReplayRecording`), whose annotation then receives the
effectiveness the twin measured.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass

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
from dresscapture.replay.recording import ReplayRecording
from dresscapture.robots.base import Backend, Mode
from dresscapture.session.records import TrialInfo
from dresscapture.session.store import SessionStore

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

    replay: ReplayResult
    effectiveness: float | None
    """Measured by the twin (fraction; 0 when the garment fell off), ``None`` on real arms."""
    fell_off: bool
    measured_spherical: FloatArray | None
    """The executed path of each moving arm in the posture's frame, (A, K, 3) r, θ, φ."""
    session_id: str | None = None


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

    def run(self, preview: ReplayPreview, report: Callable[[float, str], None]) -> ReplayTrial:
        """Grasp (twin), plan, execute with the guards, settle and measure. Blocks."""
        backend = self.backend
        if backend is None:
            raise BackendError("no backend is connected")
        self._stop.clear()
        if self.is_twin:
            from dresscapture.sim.trial import grasp_garment

            report(0.1, "grasping the garment")
            grasp_garment(backend, preview.arms)  # type: ignore[arg-type]
        if self._stop.is_set():
            raise SafetyError("stopped by the operator before the replay started")
        backend.set_mode(Mode.HOLD)
        report(0.3, "planning")
        plan = self._plan(preview.path, preview.keypoints, preview.arms, preview.speed_cap)
        replay = Replay(backend, plan)
        with self._lock:
            self._replay = replay
            stopped = self._stop.is_set()  # Stop pressed while grasping or planning
        report(0.4, f"replaying ({plan.path.duration:.1f} s planned)")
        session_id = None
        try:
            if stopped:
                raise SafetyError("stopped by the operator before the replay started")
            with contextlib.ExitStack() as stack:
                if self.store is not None and self._trial is not None:
                    recording = stack.enter_context(
                        ReplayRecording(self.store, backend, self._trial())
                    )
                    recording.start(plan.path)
                    replay.on_states = recording.write_states
                    session_id = recording.session_id
                result = replay.run(timeout=60.0 + 30.0 * plan.path.duration)
                if session_id is not None:
                    recording.finish(result.reason, result.message)
        finally:
            with self._lock:
                self._replay = None
        effectiveness, fell_off = self._measure(preview.keypoints, report)
        if session_id is not None and self.store is not None and effectiveness is not None:
            self.store.annotate(
                session_id,
                effectiveness=effectiveness,
                effectiveness_source="measured",
                outcome="fell_off" if fell_off else None,
                notes=f"replay, {'single arm' if len(preview.arms) == 1 else 'both arms'}, "
                f"ψ = {np.rad2deg(preview.path.psi):.1f}°",
            )
        frame = preview.path.frame
        measured = (
            np.stack([frame.to_spherical(p) for p in result.positions])
            if result.positions.shape[1]
            else None
        )
        return ReplayTrial(result, effectiveness, fell_off, measured, session_id)

    def _measure(
        self, keypoints: Keypoints, report: Callable[[float, str], None]
    ) -> tuple[float | None, bool]:
        backend = self.backend
        if not self.is_twin or backend is None:
            return None, False
        from dresscapture.sim.trial import SETTLE, outcome
        from dresscapture.sim.trial import Keypoints as TrialKeypoints

        report(0.9, "letting the garment settle")
        backend.run_for(SETTLE)  # type: ignore[attr-defined]
        result = outcome(backend, TrialKeypoints(*keypoints))  # type: ignore[arg-type]
        return result.effectiveness, result.fell_off

    def stop(self) -> None:
        """Halt both arms now (any thread)."""
        self._stop.set()
        with self._lock:
            replay = self._replay
        if replay is not None:
            replay.stop()
        elif self.backend is not None and self.backend.connected:
            self.backend.stop()
