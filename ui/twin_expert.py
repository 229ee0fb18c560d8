"""The twin's scripted expert as one driver of the recording loop.

:func:`dresscapture.sim.trial.record_expert_demo` runs the twin's demonstrators one after the
other outside any recording: :class:`~dresscapture.sim.expert.TouchKeypoints` (arm 0 touches
wrist, elbow, shoulder), :class:`~dresscapture.sim.expert.Approach` (both grippers to the
garment's grasp points), a grasp, then :class:`~dresscapture.sim.expert.DressingExpert`. The
app records demonstrations through :class:`dresscapture.capture.Recorder`, which steps a single
:class:`~dresscapture.capture.ScriptedDriver`; :class:`TwinExpert` chains the same four steps in
the same order behind that interface and reports each touch, so the recorder confirms the
keypoints itself. The grasp runs on a helper thread so the recording loop keeps draining.

It holds no motion of its own — every target comes from the twin's demonstrators — and belongs
with them in :mod:`dresscapture.sim.expert` once ``dresscapture record --backend sim`` needs it.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping

from dresscapture.errors import BackendError
from dresscapture.robots.base import Backend, FloatArray, Gripper, RobotState
from dresscapture.sim.expert import Approach, DressingExpert, ExpertStyle, TouchKeypoints

#: The arms that hold the garment in a demonstration.
ARMS = (0, 1)


class TwinExpert:
    """A :class:`~dresscapture.capture.ScriptedDriver` for the MuJoCo twin, seeded.

    With ``touch=False`` the keypoints are not touched (the recording reuses keypoints measured
    before, in the same posture) and the demonstration starts with the approach.
    """

    def __init__(self, backend: Backend, *, seed: int = 0, touch: bool = True) -> None:
        self._backend = backend
        self._seed = seed
        keypoints = backend.subject_keypoints()  # type: ignore[attr-defined]
        self._touch = TouchKeypoints(keypoints, arm=0, seed=seed)
        self._keypoints = keypoints
        self._phase = "touch" if touch else "approach"
        self._reported: set[str] = set()
        self._touching: tuple[str, int] | None = None
        self._approach: Approach | None = None
        self._expert: DressingExpert | None = None
        self._hold: dict[int, FloatArray] = {}
        self._grasp: threading.Thread | None = None
        self._grasp_error: str | None = None

    @property
    def phase(self) -> str:
        """``touch``, ``approach``, ``grasp``, ``dress`` or ``done``."""
        return self._phase

    def touching(self) -> tuple[str, int] | None:
        return self._touching

    def demonstrating(self) -> bool:
        return self._phase == "dress"

    def _close_grippers(self) -> None:
        for arm in ARMS:
            if not self._backend.gripper(arm, Gripper.GRASP):
                self._grasp_error = f"arm {arm} missed the garment's grasp point; record again"
                return

    def step(self, state: RobotState) -> Mapping[int, FloatArray] | None:
        self._touching = None
        if self._phase == "touch":
            targets = self._touch.step(state)
            new = [name for name in self._touch.touched if name not in self._reported]
            if new:
                self._reported.add(new[0])
                self._touching = (new[0], self._touch.arm)
            if targets is not None:
                return targets
            self._phase = "approach"
        if self._phase == "approach":
            if self._approach is None:
                points = self._backend.grasp_points()  # type: ignore[attr-defined]
                self._approach = Approach({arm: points[arm] for arm in ARMS})
            targets = self._approach.step(state)
            if targets is not None:
                return targets
            self._hold = {arm: state.arms[arm].ee_position.copy() for arm in ARMS}
            self._grasp = threading.Thread(target=self._close_grippers, name="twin-grasp")
            self._grasp.start()
            self._phase = "grasp"
        if self._phase == "grasp":
            assert self._grasp is not None
            if self._grasp.is_alive():
                return self._hold
            if self._grasp_error is not None:
                raise BackendError(self._grasp_error)
            self._expert = DressingExpert(self._keypoints, ExpertStyle.sample(self._seed))
            self._phase = "dress"
        if self._phase == "dress":
            assert self._expert is not None
            targets = self._expert.step(state)
            if targets is not None:
                return targets
            self._phase = "done"
        return None
