"""Trials on the twin: expert demonstrations, and replays of generated paths, measured.

Both follow the lab procedure through the backend protocol only: arm 0 touches wrist, elbow and
shoulder (:class:`~dresscapture.sim.expert.TouchKeypoints`), the arms that take part go to the
garment's grasp points and grasp, then either the scripted expert guides both arms
(:func:`record_expert_demo`) or a generated path is executed with ``follow()``
(:func:`run_path_trial`). The dressing effectiveness is measured from the simulated armscye with
the measured keypoints; a garment that fell off scores 0.

Nothing here tells the garment which condition runs: a single-arm trial simply never grasps with
arm 1, and arm 1 stays where it stood.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dresscapture.errors import BackendError
from dresscapture.metrics import dressing_effectiveness
from dresscapture.replay import (
    DEFAULT_SPEED_CAP,
    Replay,
    ReplayPlan,
    ReplayResult,
    SafetyLimits,
    Workspace,
    plan_replay,
)
from dresscapture.replay.recording import run_recorded
from dresscapture.robots.base import Gripper, Mode, RobotState, arm_label
from dresscapture.session.keypoints import KeypointSet
from dresscapture.session.records import Garment, GarmentKind, Subject, TrialInfo
from dresscapture.session.store import SessionStore
from dresscapture.sim.backend import SimBackend, SimConfig
from dresscapture.sim.expert import (
    Approach,
    DressingExpert,
    ExpertStyle,
    TouchKeypoints,
    run_driver,
)

FloatArray = NDArray[np.float64]

_log = logging.getLogger(__name__)

#: Simulated time the garment is left to settle after the motion, s.
SETTLE = 0.5


@dataclass(frozen=True)
class Keypoints:
    """Measured arm keypoints, world, m."""

    wrist: FloatArray
    elbow: FloatArray
    shoulder: FloatArray

    def as_tuple(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        return self.wrist, self.elbow, self.shoulder


@dataclass(frozen=True)
class Outcome:
    """How a trial ended.

    Attributes
    ----------
    effectiveness : float
        Dressing effectiveness (fraction), 0 when the garment fell off.
    fell_off : bool
    armscye : ndarray, shape (M, 3)
        Final armscye points, world, m.
    sides : tuple of float
        Progress of the armscye on arm 0's side and on arm 1's side: the effectiveness of the
        quarter of the ring around each grasp point (:meth:`GarmentSpec.side`), computed like
        the effectiveness (0 for both when the garment fell off).
    """

    effectiveness: float
    fell_off: bool
    armscye: FloatArray
    sides: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class ExpertDemo:
    """One recorded expert demonstration (the dressing phase).

    Attributes
    ----------
    name : str
    keypoints : Keypoints
        As touched by arm 0.
    times : ndarray, shape (T,)
        Backend time of each sample from the start of the pull, s.
    arm1, arm2 : ndarray, shape (T, 3)
        End-effector positions of arm 0 (the paper's robot arm 1) and arm 1, world, m.
    outcome : Outcome
    """

    name: str
    keypoints: Keypoints
    times: FloatArray
    arm1: FloatArray
    arm2: FloatArray
    outcome: Outcome


def twin_trial(
    config: SimConfig, *, operator: str = "", subject_id: str = "twin", notes: str = ""
) -> TrialInfo:
    """The session metadata of a trial on the twin: its garment and its subject's arm."""
    subject, garment = config.subject, config.garment
    # Variants of the two garments (other friction, sleeve) keep the class of their opening.
    kind: GarmentKind = "tight" if garment.armscye_circumference < 0.5 else "loose"
    return TrialInfo(
        garment=Garment(
            kind=kind, armscye_circumference=garment.armscye_circumference, name=garment.name
        ),
        subject=Subject(
            id=subject_id,
            forearm_length=subject.forearm_length,
            upper_arm_length=subject.upper_arm_length,
            upper_arm_circumference=subject.arm_circumference,
        ),
        operator=operator,
        notes=notes,
    )


def measure_keypoints(robot: SimBackend, *, seed: int) -> Keypoints:
    """Touch wrist, elbow and shoulder with arm 0 and return what it measured."""
    touch = TouchKeypoints(robot.subject_keypoints(), arm=0, seed=seed)
    run_driver(robot, touch, timeout=60.0)
    wrist, elbow, shoulder = touch.keypoints()
    return Keypoints(wrist, elbow, shoulder)


def grasp_garment(robot: SimBackend, arms: tuple[int, ...]) -> None:
    """Bring ``arms`` to their grasp points on the armscye and close their grippers."""
    points = robot.grasp_points()
    run_driver(robot, Approach({arm: points[arm] for arm in arms}), timeout=30.0)
    for arm in arms:
        if not robot.gripper(arm, Gripper.GRASP):
            raise BackendError(
                f"{arm_label(arm)} missed the garment's grasp point; retry the trial"
            )


def outcome(robot: SimBackend, keypoints: Keypoints) -> Outcome:
    """Effectiveness of the garment's current state against ``keypoints``."""
    state = robot.garment_state()
    if state.fell_off:
        return Outcome(0.0, True, state.armscye, (0.0, 0.0))
    garment = robot.config.garment
    elbow, shoulder = keypoints.elbow, keypoints.shoulder
    value = dressing_effectiveness(state.armscye, elbow, shoulder)
    sides = tuple(
        dressing_effectiveness(state.armscye[garment.side(k)], elbow, shoulder) for k in (0, 1)
    )
    return Outcome(value, False, state.armscye, (sides[0], sides[1]))


def record_expert_demo(config: SimConfig, *, seed: int, name: str = "") -> ExpertDemo:
    """Record one expert demonstration on a fresh twin (``config``), seeded."""
    with SimBackend(config) as robot:
        keypoints = measure_keypoints(robot, seed=seed)
        grasp_garment(robot, (0, 1))
        expert = DressingExpert(robot.subject_keypoints(), ExpertStyle.sample(seed))
        samples: list[RobotState] = []
        run_driver(robot, expert, on_states=samples.extend, timeout=expert.duration + 30.0)
        robot.run_for(SETTLE)
        result = outcome(robot, keypoints)
    times = np.array([s.time for s in samples])
    return ExpertDemo(
        name=name or f"expert-psi{np.rad2deg(config.subject.psi):.2f}-seed{seed}",
        keypoints=keypoints,
        times=times - times[0],
        arm1=np.array([s.arms[0].ee_position for s in samples]),
        arm2=np.array([s.arms[1].ee_position for s in samples]),
        outcome=result,
    )


@dataclass(frozen=True)
class PathTrial:
    """One replay of generated paths on the twin.

    Attributes
    ----------
    keypoints : Keypoints
        As touched by arm 0 and given to the generator.
    outcome : Outcome
    replay : ReplayResult
        What the replay did (``reason`` tells whether a safety check stopped it).
    session_id : str or None
        The replay's session, when it was recorded into a store.
    """

    keypoints: Keypoints
    outcome: Outcome
    replay: ReplayResult
    session_id: str | None = None


#: ``generate(keypoints) -> (positions (A, n, 3), covariances (A, n, 3, 3) or None)``.
Generator = Callable[[Keypoints], tuple[FloatArray, FloatArray | None]]
#: Shown the checked plan before anything follows it; returns False to stop there.
Confirm = Callable[[ReplayPlan], bool]


def replay_on_twin(
    robot: SimBackend,
    keypoints: Keypoints,
    positions: FloatArray,
    covariances: FloatArray | None,
    *,
    arms: tuple[int, ...],
    speed_cap: float = DEFAULT_SPEED_CAP,
    store: SessionStore | None = None,
    trial: TrialInfo | None = None,
    confirm: Confirm | None = None,
    on_replay: Callable[[Replay], None] | None = None,
) -> PathTrial | None:
    """Execute generated paths on a connected twin whose keypoints were measured, and measure.

    ``arms`` grasp the garment; :func:`dresscapture.replay.plan_replay` checks and times the
    paths (one per arm, world m) under ``speed_cap`` (m/s); ``confirm`` (if given) sees the plan
    and may stop there (returns ``None``: nothing followed the path); :class:`Replay` executes it
    with its guards (``on_replay`` receives it before it starts, e.g. to ``stop()`` it from
    another thread) — recorded as a replay session in ``store`` when given, whose annotation then
    receives the effectiveness measured after a short settle.
    """
    if np.shape(positions)[0] != len(arms):
        raise BackendError(f"generated {np.shape(positions)[0]} paths for arms {arms}")
    grasp_garment(robot, arms)
    robot.set_mode(Mode.HOLD)
    limits = SafetyLimits(
        speed_cap=speed_cap, workspace=Workspace.around(np.array(keypoints.as_tuple()))
    )
    plan = plan_replay(
        positions, robot.read_state(), robot.info.arms, limits, arms=arms,
        covariances=covariances,
    )  # fmt: skip
    if confirm is not None and not confirm(plan):
        return None
    # The twin may run slower than real time on a busy machine: time out on robot time only.
    replay = Replay(robot, plan)
    if on_replay is not None:
        on_replay(replay)
    result, session_id = run_recorded(
        replay,
        store,
        trial or twin_trial(robot.config),
        keypoints=KeypointSet.from_points(*keypoints.as_tuple(), method="end_effector"),
        timeout=60.0 + 30.0 * plan.path.duration,
    )
    if not result.ok:
        _log.info("replay ended early (%s): %s", result.reason.value, result.message)
    robot.run_for(SETTLE)
    measured = outcome(robot, keypoints)
    if store is not None and session_id is not None:
        annotate_measured(
            store,
            session_id,
            measured,
            f"replay on the twin, {'both arms' if len(arms) == 2 else 'arm 1 alone'}, "
            f"{result.reason.value}",
        )
    return PathTrial(keypoints, measured, result, session_id)


def annotate_measured(store: SessionStore, session_id: str, measured: Outcome, notes: str) -> None:
    """Write the twin's measured effectiveness (and a fall-off) into a session's annotation."""
    store.annotate(
        session_id,
        effectiveness=measured.effectiveness,
        effectiveness_source="measured",
        notes=notes,
    )
    if measured.fell_off:
        store.annotate(session_id, outcome="fell_off")


def run_path_trial(
    config: SimConfig,
    generate: Generator,
    *,
    arms: tuple[int, ...],
    seed: int,
    speed_cap: float = DEFAULT_SPEED_CAP,
) -> PathTrial:
    """One replay on a fresh twin, as in the lab.

    Arm 0 touches the keypoints; ``generate`` turns them into one world path per arm of ``arms``;
    :func:`replay_on_twin` grasps, plans, executes and measures.
    """
    with SimBackend(config) as robot:
        keypoints = measure_keypoints(robot, seed=seed)
        positions, covariances = generate(keypoints)
        trial = replay_on_twin(
            robot, keypoints, positions, covariances, arms=arms, speed_cap=speed_cap
        )
        assert trial is not None  # no confirm step
        return trial
