"""A scripted demonstrator for target-guided backends: touch the keypoints, then dress.

:class:`SyntheticDresser` is a :class:`~dresscapture.robots.base.Driver` (and a
:class:`~dresscapture.capture.ScriptedDriver`): arm 0 touches wrist, elbow and shoulder in turn
and rests on each, then both end effectors move to the wrist side and sweep the paper's dressing
motion around the arm — ``φ1`` from ``+π/2`` (wrist) to ``−π/2`` (shoulder) in the dressing
frame, the two arms on either side of the arm's plane, arm 1 lagging slightly behind arm 0.

It drives :class:`~dresscapture.robots.synthetic.SyntheticBackend` for
``dresscapture record --backend synthetic``, giving sessions whose keypoints and paths have the
structure of real demonstrations (synthetic data, not recordings of a person). Postures come
from :func:`synthetic_posture` with a seed.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike

from dresscapture.geometry import DressingFrame
from dresscapture.robots.base import FloatArray, RobotState

#: Elbow angles of the synthetic postures, rad (the paper's demonstrations: 120.9°–147.8°).
PSI_RANGE = (np.deg2rad(121.0), np.deg2rad(148.0))
#: Distance at which a target counts as reached, m.
REACHED = 1e-3
#: Seconds the touching arm rests on each keypoint.
DWELL = 0.3


def _unit(v: FloatArray) -> FloatArray:
    return v / np.linalg.norm(v)


def synthetic_posture(seed: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A seated person's static arm between the two robots: ``(wrist, elbow, shoulder)``, m.

    The arm lies in the vertical x-z plane in front of the robots (the robots stand at ±y), the
    upper arm pointing forward and slightly down, the forearm raised; ψ is drawn uniformly from
    :data:`PSI_RANGE`, segment lengths from adult ranges.
    """
    rng = np.random.default_rng(seed)
    psi = rng.uniform(*PSI_RANGE)
    fore, upper = rng.uniform(0.24, 0.28), rng.uniform(0.28, 0.32)
    shoulder = np.array([0.2, 0.0, 0.45]) + rng.normal(scale=0.01, size=3)
    upper_dir = _unit(np.array([1.0, 0.0, -0.15]))
    elbow = shoulder + upper * upper_dir
    to_shoulder = -upper_dir
    up = _unit(np.array([0.0, 0.0, 1.0]) - to_shoulder[2] * to_shoulder)
    forearm_dir = np.cos(psi) * to_shoulder + np.sin(psi) * up
    wrist = elbow + fore * forearm_dir
    return wrist, elbow, shoulder


class SyntheticDresser:
    """Touch the keypoints with one arm, then perform a bimanual dressing sweep.

    Parameters
    ----------
    wrist, elbow, shoulder : array-like, shape (3,)
        The arm's keypoints in world, m.
    base_positions : array-like, shape (2, 3)
        Where the robots stand (decides which side of the arm each one dresses).
    touch_arm : int
        The arm that touches the keypoints.
    demo_duration : float
        Seconds of the dressing sweep.
    clearance, height : float
        How far outside the arm the grippers pass (in the arm's plane, and off it), m.
    """

    def __init__(
        self,
        wrist: ArrayLike,
        elbow: ArrayLike,
        shoulder: ArrayLike,
        *,
        base_positions: ArrayLike = ((0.0, -0.55, 0.0), (0.0, 0.55, 0.0)),
        touch_arm: int = 0,
        demo_duration: float = 8.0,
        clearance: float = 0.08,
        height: float = 0.07,
    ) -> None:
        if not demo_duration > 0:
            raise ValueError(f"demo_duration must be positive, got {demo_duration}")
        self.frame = DressingFrame.from_keypoints(wrist, elbow, shoulder)
        self.touch_arm = touch_arm
        self.demo_duration = demo_duration
        self._clearance, self._height = clearance, height
        bases = np.asarray(base_positions, dtype=np.float64)
        side = np.sign(self.frame.rotation[:, 2] @ (bases[0] - self.frame.origin)) or 1.0
        self._sides = (side, -side)
        self._keypoints = (
            ("wrist", self.frame.wrist),
            ("elbow", self.frame.elbow),
            ("shoulder", self.frame.shoulder),
        )
        self._radii = {
            name: float(np.linalg.norm(p - self.frame.origin)) for name, p in self._keypoints
        }
        self._phase = 0  # 0..2 touch keypoints, 3 approach, 4 demonstrate, 5 done
        self._since: float | None = None  # time the current phase's condition began to hold
        self._demo_start = 0.0
        self._resting: tuple[str, int] | None = None
        self._home: FloatArray | None = None

    @classmethod
    def for_seed(cls, seed: int, **kwargs: object) -> SyntheticDresser:
        """A dresser for the posture :func:`synthetic_posture` draws from ``seed``."""
        return cls(*synthetic_posture(seed), **kwargs)  # type: ignore[arg-type]

    def path(self, s: ArrayLike) -> FloatArray:
        """Both arms' dressing path at progress ``s`` in [0, 1]: world points, shape (N, 2, 3)."""
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        smooth = s * s * (3.0 - 2.0 * s)
        phi1 = np.pi / 2 - np.pi * smooth
        phi2 = phi1 - 0.15 * np.sin(np.pi * smooth)
        out = np.empty((s.size, 2, 3))
        for arm, phi in enumerate((phi1, phi2)):
            far = np.where(phi >= 0, self._radii["wrist"], self._radii["shoulder"])
            rho = self._radii["elbow"] * np.cos(phi) ** 2 + far * np.sin(phi) ** 2
            rho = rho + self._clearance + 0.01 * arm * np.cos(phi)
            local = np.column_stack(
                [
                    rho * np.cos(phi),
                    rho * np.sin(phi),
                    np.full(s.size, self._sides[arm] * self._height),
                ]
            )
            out[:, arm] = self.frame.transform_frame_to_world(local)
        return out

    # -- Driver / ScriptedDriver -------------------------------------------------------------

    def touching(self) -> tuple[str, int] | None:
        return self._resting

    def demonstrating(self) -> bool:
        return self._phase == 4

    def step(self, state: RobotState) -> Mapping[int, FloatArray] | None:
        positions = np.stack([arm.ee_pose[:3, 3] for arm in state.arms])
        if self._home is None:
            self._home = positions.copy()
        t = state.time
        self._resting = None
        if self._phase < 3:
            name, point = self._keypoints[self._phase]
            other = 1 - self.touch_arm
            targets = {self.touch_arm: point, other: self._home[other]}
            if np.linalg.norm(positions[self.touch_arm] - point) < REACHED:
                self._since = t if self._since is None else self._since
                self._resting = (name, self.touch_arm)
                if t - self._since >= DWELL:
                    self._phase, self._since = self._phase + 1, None
            return targets
        if self._phase == 3:
            start = self.path(0.0)[0]
            if np.all(np.linalg.norm(positions - start, axis=1) < REACHED):
                self._phase, self._demo_start = 4, t
            return {0: start[0], 1: start[1]}
        if self._phase == 4:
            s = min(1.0, (t - self._demo_start) / self.demo_duration)
            points = self.path(s)[0]
            if s >= 1.0:
                self._phase = 5
            return {0: points[0], 1: points[1]}
        return None
