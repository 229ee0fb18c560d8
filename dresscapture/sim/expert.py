"""The twin's scripted expert: keypoint touching and bimanual dressing demonstrations.

Each piece is a :class:`~dresscapture.robots.base.Driver` — ``step(state)`` returns guiding
targets per arm, ``None`` when finished — so it runs through the same path as an operator
teleoperating the twin (``guide()`` in ``GUIDING`` mode) and is recorded like one:

* :class:`TouchKeypoints` — arm 0's end effector touches wrist, elbow and shoulder in turn, as the
  real procedure does; :attr:`TouchKeypoints.touched` holds the measured end-effector positions.
* :class:`Approach` — moves arms to given points (the garment's grasp points before a grasp).
* :class:`DressingExpert` — both grippers follow the forearm to the elbow, turn around its
  outside and follow the upper arm to (a little past) the shoulder. The two arms' progress is
  coupled but not identical, and speed, elbow rounding, overshoot and hand tremor vary with the
  seed, like a person's.

:func:`run_driver` is the minimal guiding loop (drain → step → guide) the trial runner uses; the
recording loop in :mod:`dresscapture.capture` is the full one.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.errors import BackendError
from dresscapture.geometry import KEYPOINT_NAMES
from dresscapture.robots.base import Backend, Mode, RobotState

FloatArray = NDArray[np.float64]

#: Duration of the expert's speed-up and slow-down along the arm, s.
_RAMP = 1.0


def _smoothstep(x: float) -> float:
    """Minimum-jerk profile 0 → 1 on x in [0, 1]."""
    x = min(max(x, 0.0), 1.0)
    return x * x * x * (10 - 15 * x + 6 * x * x)


def _settled(state: RobotState, arm: int, target: FloatArray, tol: float, speed: float) -> bool:
    a = state.arms[arm]
    return bool(np.linalg.norm(a.ee_position - target) < tol and np.linalg.norm(a.dq) < speed)


class _Moves:
    """A sequence of straight minimum-jerk moves of one arm between points."""

    def __init__(self, speed: float) -> None:
        self.speed = speed
        self._start: FloatArray | None = None
        self._t0 = 0.0

    def begin(self, state: RobotState, arm: int) -> None:
        self._start = state.arms[arm].ee_position.copy()
        self._t0 = state.time

    def target(self, state: RobotState, goal: FloatArray) -> FloatArray:
        assert self._start is not None
        duration = max(float(np.linalg.norm(goal - self._start)) / self.speed * 1.875, 0.2)
        return self._start + _smoothstep((state.time - self._t0) / duration) * (goal - self._start)


class TouchKeypoints:
    """Touch wrist, elbow and shoulder with one arm's end effector and measure them.

    Parameters
    ----------
    keypoints : sequence of array-like, shape (3,) each
        Where the joints are (wrist, elbow, shoulder), world, m — the person touching knows.
    arm : int
        The touching arm.
    clearance : array-like, shape (3,)
        Offset of the hover point before and after each touch (from the joint towards the arm).
    seed : int
        Seeds the placement error of each touch.
    speed : float
        Peak travel speed between points, m/s.
    placement_error : float
        Standard deviation of where each touch lands, per axis, m (a person's hand).
    """

    def __init__(
        self,
        keypoints: Sequence[ArrayLike],
        *,
        arm: int = 0,
        clearance: ArrayLike = (0.0, 0.0, 0.08),
        seed: int = 0,
        speed: float = 0.5,
        placement_error: float = 0.0015,
    ) -> None:
        rng = np.random.default_rng(seed)
        self._points = [
            np.asarray(p, dtype=np.float64) + rng.normal(scale=placement_error, size=3)
            for p in keypoints
        ]
        if len(self._points) != 3:
            raise ValueError("keypoints must be (wrist, elbow, shoulder)")
        self.arm = arm
        self._clear = np.asarray(clearance, dtype=np.float64)
        self._moves = _Moves(speed)
        # Plan: hover over each point, go down, dwell, come back up.
        self._plan: list[tuple[str, FloatArray]] = []
        for name, point in zip(KEYPOINT_NAMES, self._points, strict=True):
            self._plan += [
                ("hover", point + self._clear),
                (name, point),
                ("hover", point + self._clear),
            ]
        self._index = -1
        self.touched: dict[str, FloatArray] = {}
        """Measured end-effector position at each touch, world, m."""
        self.touch_times: dict[str, float] = {}
        """Backend time of each touch, s."""

    def step(self, state: RobotState) -> Mapping[int, FloatArray] | None:
        if self._index < 0:
            self._index = 0
            self._moves.begin(state, self.arm)
        name, goal = self._plan[self._index]
        target = self._moves.target(state, goal)
        touching = name != "hover"
        if np.allclose(target, goal) and _settled(
            state, self.arm, goal, tol=0.0015 if touching else 0.01, speed=0.02 if touching else 1.0
        ):
            if touching:
                self.touched[name] = state.arms[self.arm].ee_position.copy()
                self.touch_times[name] = state.time
            self._index += 1
            if self._index == len(self._plan):
                return None
            self._moves.begin(state, self.arm)
        return {self.arm: target}

    def keypoints(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The measured ``(wrist, elbow, shoulder)``; raises if a touch is missing."""
        missing = [k for k in KEYPOINT_NAMES if k not in self.touched]
        if missing:
            raise BackendError(f"keypoints not touched yet: {', '.join(missing)}")
        return self.touched["wrist"], self.touched["elbow"], self.touched["shoulder"]


class Approach:
    """Move arms in straight minimum-jerk lines to fixed goals; done when all have settled."""

    def __init__(self, goals: Mapping[int, ArrayLike], *, speed: float = 0.3, tol: float = 0.004):
        self._goals = {arm: np.asarray(g, dtype=np.float64) for arm, g in goals.items()}
        self._moves = {arm: _Moves(speed) for arm in self._goals}
        self._tol = tol
        self._started = False

    def step(self, state: RobotState) -> Mapping[int, FloatArray] | None:
        if not self._started:
            for arm, moves in self._moves.items():
                moves.begin(state, arm)
            self._started = True
        targets = {arm: self._moves[arm].target(state, goal) for arm, goal in self._goals.items()}
        if all(
            np.allclose(targets[arm], goal) and _settled(state, arm, goal, self._tol, 0.05)
            for arm, goal in self._goals.items()
        ):
            return None
        return targets


@dataclass(frozen=True)
class ExpertStyle:
    """How one demonstrator moves, drawn per demonstration from :meth:`sample`.

    Attributes
    ----------
    speed : float
        Cruising speed of the armscye along the arm, m/s.
    lag : float
        Arm 1's progress lag behind arm 0 (negative: it leads), s.
    overshoot : float
        How far past the shoulder joint, along the upper arm, the armscye is pulled, m.
    elbow_rounding : float
        Distance from the elbow at which the path starts turning, m.
    elbow_bulge : float
        How far beyond the elbow point the turn swings, m.
    spread : tuple of float
        Scale of each gripper's distance from the arm's centre line.
    tremor : float
        Amplitude of the slow hand wobble, m.
    phases : tuple of float
        Phases of the wobble (rad), four per arm.
    """

    speed: float = 0.10
    lag: float = 0.0
    overshoot: float = 0.06
    elbow_rounding: float = 0.07
    elbow_bulge: float = 0.03
    spread: tuple[float, float] = (1.0, 1.0)
    tremor: float = 0.0
    phases: tuple[float, ...] = (0.0,) * 8

    @classmethod
    def sample(cls, seed: int) -> ExpertStyle:
        """A demonstrator's style for one demonstration, seeded."""
        rng = np.random.default_rng(seed)
        return cls(
            speed=float(rng.uniform(0.085, 0.12)),
            lag=float(rng.uniform(-0.35, 0.35)),
            overshoot=float(rng.uniform(0.05, 0.08)),
            elbow_rounding=float(rng.uniform(0.05, 0.09)),
            elbow_bulge=float(rng.uniform(0.02, 0.045)),
            spread=(float(rng.uniform(0.95, 1.08)), float(rng.uniform(0.95, 1.08))),
            tremor=float(rng.uniform(0.001, 0.003)),
            phases=tuple(float(p) for p in rng.uniform(0, 2 * np.pi, size=8)),
        )


def centre_path(
    wrist: FloatArray,
    elbow: FloatArray,
    shoulder: FloatArray,
    *,
    rounding: float,
    bulge: float,
    overshoot: float,
) -> tuple[FloatArray, FloatArray]:
    """The armscye centre's path: along the forearm, around the outside of the elbow, along the
    upper arm to ``overshoot`` past the shoulder joint.

    The turn starts ``rounding`` before the elbow and ends as far after it, swinging ``bulge``
    beyond the elbow point away from the crook (a person pulls the opening over the elbow, not
    into its fold, where a tight one wedges).

    Returns
    -------
    points : ndarray, shape (K, 3)
        Samples about 2 mm apart, world, m.
    arc : ndarray, shape (K,)
        Arc length at each sample, m.
    """
    fore = (elbow - wrist) / np.linalg.norm(elbow - wrist)
    upper = (shoulder - elbow) / np.linalg.norm(shoulder - elbow)
    outward = fore - upper  # bisects the outside of the bend
    outward /= np.linalg.norm(outward)
    a, b = elbow - rounding * fore, elbow + rounding * upper
    apex = elbow + bulge * outward
    control = (4 * apex - a - b) / 2  # the quadratic Bézier passes through apex at its middle
    end = shoulder + overshoot * upper

    def line(p: FloatArray, q: FloatArray) -> FloatArray:
        n = max(int(np.linalg.norm(q - p) / 0.002), 2)
        return p + np.linspace(0, 1, n, endpoint=False)[:, None] * (q - p)

    bend = np.linalg.norm(control - a) + np.linalg.norm(b - control)  # bounds the arc length
    u = np.linspace(0, 1, max(int(bend / 0.002), 20), endpoint=False)[:, None]
    corner = (1 - u) ** 2 * a + 2 * u * (1 - u) * control + u**2 * b
    points = np.concatenate([line(wrist, a), corner, line(b, end), end[None]])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    return points, arc


class DressingExpert:
    """Both grippers pull the held armscye from the wrist over the elbow to the shoulder.

    Parameters
    ----------
    keypoints : sequence of array-like
        The subject's wrist, elbow and shoulder, world, m.
    style : ExpertStyle
        The demonstrator's variability (:meth:`ExpertStyle.sample`).
    arms : tuple of int
        The arms that hold the garment and move.
    """

    def __init__(
        self, keypoints: Sequence[ArrayLike], style: ExpertStyle, arms: tuple[int, ...] = (0, 1)
    ) -> None:
        wrist, elbow, shoulder = (np.asarray(p, dtype=np.float64) for p in keypoints)
        self.style = style
        self.arms = arms
        self._path, self._arc = centre_path(
            wrist,
            elbow,
            shoulder,
            rounding=style.elbow_rounding,
            bulge=style.elbow_bulge,
            overshoot=style.overshoot,
        )
        normal = np.cross(wrist - elbow, shoulder - elbow)
        self._normal = normal / np.linalg.norm(normal)
        self._wrist = wrist
        self._offsets: dict[int, FloatArray] = {}
        self._t0: float | None = None
        self._start: dict[int, FloatArray] = {}
        # Progress along the path: speed ramps up over RAMP s, cruises, ramps down.
        length = float(self._arc[-1])
        self._duration = length / style.speed + _RAMP
        t = np.linspace(0.0, self._duration, 2000)
        ramp = np.minimum(
            [_smoothstep(x) for x in t / _RAMP],
            [_smoothstep(x) for x in (self._duration - t) / _RAMP],
        )
        progress = np.concatenate([[0.0], np.cumsum(0.5 * (ramp[1:] + ramp[:-1]) * np.diff(t))])
        self._profile_t, self._profile_s = t, progress * (length / progress[-1])

    @property
    def duration(self) -> float:
        """Planned duration of the pull, s (the trailing arm's lag and a short settle included)."""
        return self._duration + abs(self.style.lag) + 0.5

    def _centre(self, t: float) -> FloatArray:
        s = float(np.interp(t, self._profile_t, self._profile_s))
        return np.array([np.interp(s, self._arc, self._path[:, i]) for i in range(3)])

    def step(self, state: RobotState) -> Mapping[int, FloatArray] | None:
        if self._t0 is None:
            self._t0 = state.time
            for arm in self.arms:
                here = state.arms[arm].ee_position.copy()
                self._start[arm] = here
                # Keep each gripper on its side of the arm plane at the distance it holds.
                side = float(np.dot(here - self._wrist, self._normal))
                self._offsets[arm] = self._normal * side * self.style.spread[arm % 2]
        t = state.time - self._t0
        if t > self.duration:
            return None
        targets = {}
        lag = self.style.lag
        delay = {0: max(-lag, 0.0), 1: max(lag, 0.0)}  # the trailing arm runs behind
        for arm in self.arms:
            centre = self._centre(t - delay[arm % 2])
            p = self.style.phases[4 * (arm % 2) : 4 * (arm % 2) + 4]
            wobble = self.style.tremor * np.array(
                [np.sin(1.3 * t + p[0]), np.sin(0.9 * t + p[1]), np.sin(1.7 * t + p[2])]
            )
            goal = centre + self._offsets[arm] + wobble
            blend = _smoothstep(t / 0.5)  # from where the gripper is onto the path
            targets[arm] = self._start[arm] + blend * (goal - self._start[arm])
        return targets


def run_driver(
    backend: Backend,
    driver: object,
    *,
    on_states: Callable[[list[RobotState]], None] | None = None,
    timeout: float = 120.0,
) -> None:
    """Guide ``backend`` with ``driver`` until it returns ``None`` (simulated ``timeout``, s).

    Switches to ``GUIDING``; every drained state goes to ``on_states``.
    """
    step = driver.step  # type: ignore[attr-defined]
    backend.set_mode(Mode.GUIDING)
    start: float | None = None
    while True:
        states = backend.drain(timeout=1.0)
        if not states:
            continue
        if on_states is not None:
            on_states(states)
        if start is None:
            start = states[0].time
        if states[-1].time - start > timeout:
            raise BackendError(f"the driver did not finish within {timeout:.0f} s of robot time")
        targets = step(states[-1])
        if targets is None:
            return
        backend.guide(targets)
