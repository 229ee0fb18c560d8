"""Run ``robot validate``'s checks on the real pair (:mod:`~dresscapture.robots.franka.validation`
judges them).

Every check asks the operator through ``ask(backend, step, text)`` before anything moves, runs
at low speed, and moves one arm at a time while the other holds. An error inside a check (a
reflex where none was asked for, a refused plan, a lost arm) ends that check as failed; the
arms are recovered where possible and the next check runs. Nothing here prints: the CLI shows
the results.

Example::

    with backend:
        results, skipped = run_checks(backend, CHECKS, ask, ValidationSettings(seconds=10))
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from dresscapture.errors import BackendError, SafetyError
from dresscapture.replay.limits import DEFAULT_SPEED_CAP, SafetyLimits
from dresscapture.replay.planning import ReplayPlan, plan_replay
from dresscapture.robots.base import Backend, Gripper, Mode, RobotState, arm_label
from dresscapture.robots.franka.backend import FrankaBackend
from dresscapture.robots.franka.validation import (
    ReflexWatch,
    judge_communication,
    judge_drift,
    judge_grasp,
    judge_reflex,
    judge_stop,
)
from dresscapture.robots.franka.validation_records import CHECKS, CheckResult, failed_run
from dresscapture.robots.franka.validation_report import Skipped

_log = logging.getLogger(__name__)

#: ``ask(backend, step, text)``: returns once the operator did what ``text`` asks (the terminal's
#: Enter; a test's script). ``step`` names it, e.g. ``"stop-1"`` for the stop of arm 1.
Ask = Callable[[Backend, str, str], None]

#: Directions the stop check's move tries, world frame, first the one the planner accepts:
#: up, away from the table and the person's lap, then sideways.
_DIRECTIONS = (
    ("up", (0.0, 0.0, 1.0)),
    ("along -x", (-1.0, 0.0, 0.0)),
    ("along +x", (1.0, 0.0, 0.0)),
    ("along +y", (0.0, 1.0, 0.0)),
    ("along -y", (0.0, -1.0, 0.0)),
)
#: Robot time watched after a stop for the arm to come to rest, s.
_AFTER_STOP = 0.4
#: Wall-clock allowance per second of robot time a check waits for, and on top of it, s. A
#: real robot's clock runs at wall-clock pace (and a stream that stops is a fault after
#: ``stall_timeout``); a simulated robot on a busy computer runs slower, measured down to a
#: tenth of real time beside another franky-sim test run on a 2-core machine.
_WALL_PER_ROBOT_SECOND = 15.0
_WALL_EXTRA = 5.0


@dataclass(frozen=True)
class ValidationSettings:
    """How long and how fast the checks run (SI units)."""

    seconds: float = 10.0
    """The communication check's hold, s of robot time (libfranka's communication_test: 10)."""
    speed: float = 0.05
    """The stop check's replay speed cap, m/s (the plan moves at 70 % of it), at most the
    replays' default cap."""
    stop_distance: float = 0.05
    """The stop check's move, m; the stop comes half-way."""
    push_seconds: float = 10.0
    """How long the reflex check waits for the push, s of robot time."""
    drift_seconds: float = 5.0
    """How long the drift check watches the released arm, s of robot time."""

    def __post_init__(self) -> None:
        for name in ("seconds", "speed", "stop_distance", "push_seconds", "drift_seconds"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise BackendError(f"{name} must be a positive number, got {value}")
        if self.speed > DEFAULT_SPEED_CAP:
            raise BackendError(
                f"the stop check runs at low speed: --speed at most {DEFAULT_SPEED_CAP} m/s "
                f"(the replays' default cap), got {self.speed}"
            )
        if not (0.01 <= self.stop_distance <= 0.1):
            raise BackendError(
                f"the stop check's move is a few cm: --stop-distance in 0.01..0.1 m, got "
                f"{self.stop_distance}"
            )

    def as_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in self.__dataclass_fields__}


def run_checks(
    backend: FrankaBackend, checks: Sequence[str], ask: Ask, settings: ValidationSettings
) -> tuple[list[CheckResult], list[Skipped]]:
    """Run ``checks`` (names from :data:`CHECKS`, run in that order) on the connected pair."""
    unknown = set(checks) - set(CHECKS)
    if unknown:
        raise BackendError(f"unknown checks {sorted(unknown)}; the checks are {list(CHECKS)}")
    results: list[CheckResult] = []
    skipped = [Skipped(name, None, "not asked for") for name in CHECKS if name not in checks]
    arms = range(len(backend.info.arms))
    # (check, arm) in the order they run: the communication check once, for both arms.
    steps: list[tuple[str, int]] = []
    for name in (c for c in CHECKS if c in checks):
        for arm in [0] if name == "communication" else arms:
            if name == "grasp" and arm not in backend.hands:
                skipped.append(Skipped(name, arm, 'no hand ("gripper": false)'))
            else:
                steps.append((name, arm))
    broken: str | None = None
    for name, arm in steps:
        if broken is not None:
            skipped.append(Skipped(name, arm, f"the arms could not be recovered: {broken}"))
            continue
        try:
            if name == "communication":
                results += _communication(backend, ask, settings)
            else:
                results.append(_PER_ARM[name](backend, arm, ask, settings))
        except (BackendError, SafetyError) as error:
            _log.warning("%s of %s did not finish: %s", name, arm_label(arm), error)
            arms_hit = arms if name == "communication" else [arm]
            results += [failed_run(name, a, str(error), _AFTER_ERROR) for a in arms_hit]
        broken = _back_to_hold(backend)
    return results, skipped


_AFTER_ERROR = "Find the cause (the robot's Desk, the log), then run the check again"


def _back_to_hold(backend: FrankaBackend) -> str | None:
    """Both arms holding again after a check, recovered first after a fault; the error that
    prevents it, or None."""
    try:
        if backend.fault is not None:
            backend.recover()
        backend.set_mode(Mode.HOLD)
    except BackendError as error:
        return str(error)
    return None


def _watch(
    backend: Backend, seconds: float, until: Callable[[list[RobotState]], bool] | None = None
) -> list[RobotState]:
    """Every state for ``seconds`` of robot time (or until ``until(states so far)``), within a
    wall-clock allowance for a robot slower than real time; raises the backend's fault."""
    states: list[RobotState] = []
    deadline = time.monotonic() + _WALL_PER_ROBOT_SECOND * seconds + _WALL_EXTRA
    while time.monotonic() < deadline:
        states += backend.drain(timeout=0.05)
        if states and states[-1].time - states[0].time >= seconds:
            break
        if until is not None and states and until(states):
            break
    return states


def _track(states: Sequence[RobotState], arm: int) -> tuple[np.ndarray, np.ndarray]:
    """One arm's robot clock (s) and end effector (world, m) over ``states``, each state of
    that arm once (the pairing repeats an arm's state while it waits for a newer one)."""
    times: list[float] = []
    positions: list[np.ndarray] = []
    for state in states:
        own = state.arms[arm]
        clock = own.clock if own.clock is not None else state.time
        if times and clock <= times[-1]:
            continue
        times.append(clock)
        positions.append(own.ee_position)
    return np.asarray(times), np.asarray(positions).reshape(-1, 3)


# -- the checks -------------------------------------------------------------------------------


def _communication(
    backend: FrankaBackend, ask: Ask, settings: ValidationSettings
) -> list[CheckResult]:
    ask(
        backend,
        "communication",
        f"both arms hold their pose for {settings.seconds:g} s (they do not move); keep clear",
    )
    backend.set_mode(Mode.HOLD)
    backend.drain(timeout=0.0)
    states = _watch(backend, settings.seconds)
    results = []
    for arm in range(len(backend.info.arms)):
        own = [state.arms[arm] for state in states]
        clocks = [
            1000.0 * (a.clock if a.clock is not None else state.time)
            for a, state in zip(own, states, strict=True)
        ]
        rates = [a.command_success_rate for a in own]
        known: list[float] | None = [r for r in rates if r is not None]
        if not known or len(known) < len(rates):
            known = None  # the backend does not report it (the robot always does)
        results.append(judge_communication(arm, clocks, known, settings.seconds))
    return results


def _stop(backend: FrankaBackend, arm: int, ask: Ask, settings: ValidationSettings) -> CheckResult:
    label = f"{arm_label(arm)} {backend.config.arms[arm].name!r}"
    backend.set_mode(Mode.HOLD)
    direction, plan = _stop_plan(backend, arm, settings, None)
    ask(
        backend,
        f"stop-{arm + 1}",
        f"{label} moves {settings.stop_distance * 100:.0f} cm {direction} at up to "
        f"{settings.speed:g} m/s and is stopped half-way, as the STOP button stops it; the other "
        "arm holds. Keep clear of both",
    )
    _, plan = _stop_plan(backend, arm, settings, direction)  # from where the arm is now
    path = plan.path.positions_of(arm)
    axis = (path[-1] - path[0]) / np.linalg.norm(path[-1] - path[0])
    backend.drain(timeout=0.0)
    backend.follow(plan.path)

    def halfway(states: list[RobotState]) -> bool:
        travelled = (states[-1].arms[arm].ee_position - path[0]) @ axis
        return bool(travelled >= 0.5 * settings.stop_distance)

    states = _watch(backend, plan.path.duration + 1.0, halfway)
    if not (states and halfway(states)):
        backend.stop()
        return failed_run(
            "stop", arm, "the arm did not get half-way along its move",
            "Check that nothing holds the arm and that the robot's Desk shows no error",
        )  # fmt: skip
    states.append(backend.read_state())
    backend.stop()
    request = len(_track(states, arm)[0]) - 1
    states += _watch(backend, _AFTER_STOP)
    times, positions = _track(states, arm)
    result = judge_stop(
        arm, times, positions, request,
        planned_speed=plan.preview.speed_limit,
        max_acceleration=backend.config.max_acceleration,
        max_jerk=backend.config.max_jerk,
        base_rotation=backend.config.arms[arm].base_pose[:3, :3],
    )  # fmt: skip
    if backend.last_stop is not None:
        _log.info("stop of %s: at rest %.3f s after the request (wall clock)", label,
                  backend.last_stop.latency)  # fmt: skip
    return result


def _stop_plan(
    backend: FrankaBackend, arm: int, settings: ValidationSettings, direction: str | None
) -> tuple[str, ReplayPlan]:
    """The stop check's straight move of ``arm`` from where it stands, in ``direction`` or the
    first of :data:`_DIRECTIONS` the replay planner accepts (joint limits, joint speeds)."""
    state = backend.read_state()
    start = state.arms[arm].ee_position
    limits = SafetyLimits(speed_cap=settings.speed)
    refusals = []
    for name, vector in _DIRECTIONS:
        if direction is not None and name != direction:
            continue
        line = start + np.linspace(0.0, settings.stop_distance, 50)[:, None] * np.array(vector)
        try:
            return name, plan_replay(line[None], state, backend.info.arms, limits, arms=(arm,))
        except SafetyError as error:
            refusals.append(f"{name}: {error}")
    raise SafetyError(
        f"no {settings.stop_distance * 100:.0f} cm move of {arm_label(arm)} can be planned from "
        f"where it stands ({'; '.join(refusals)}); guide it towards the middle of its reach"
    )


def _reflex(
    backend: FrankaBackend, arm: int, ask: Ask, settings: ValidationSettings
) -> CheckResult:
    backend.set_mode(Mode.HOLD)
    ask(
        backend,
        f"reflex-{arm + 1}",
        f"{arm_label(arm)} {backend.config.arms[arm].name!r} holds its pose. After Enter, "
        "push it gently but steadily at the hand, sideways, until it stops "
        f"({settings.push_seconds:g} s to do so); the other arm stops with it",
    )
    backend.drain(timeout=0.0)
    start = backend.read_state().time
    wrenches: list[np.ndarray] = []
    fault = None
    after = None
    newest = start
    deadline = time.monotonic() + _WALL_PER_ROBOT_SECOND * settings.push_seconds + _WALL_EXTRA
    while newest - start < settings.push_seconds and time.monotonic() < deadline:
        try:
            states = backend.drain(timeout=0.05)
        except BackendError as error:
            fault, after = str(error), newest - start
            break
        for state in states:
            wrench = state.arms[arm].external_wrench
            if wrench is not None:
                wrenches.append(wrench)
        if states:
            newest = states[-1].time
    recovery_error = None
    if fault is not None:
        try:
            backend.recover()
        except BackendError as error:
            recovery_error = str(error)
        else:
            if backend.fault is not None:
                recovery_error = backend.fault
    # The arm the error names (the backend's messages name it: "arm 'left' at ..."): a reflex
    # of the other arm, which someone touched, is not this arm's.
    names = [f"arm {a.name!r}" for a in backend.config.arms]
    named = [i for i, text in enumerate(names) if fault is not None and text in fault]
    watch = ReflexWatch(
        seconds=newest - start,
        wrenches=np.asarray(wrenches).reshape(-1, 6),
        fault=fault,
        fault_arm=named[0] if len(named) == 1 else None,
        reflex_after=after,
        recovery_error=recovery_error,
    )
    return judge_reflex(arm, watch, backend.config.collision.hold)


def _grasp(backend: FrankaBackend, arm: int, ask: Ask, settings: ValidationSettings) -> CheckResult:
    label = f"{arm_label(arm)} {backend.config.arms[arm].name!r}"
    try:
        ask(backend, f"grasp-empty-{arm + 1}", f"keep the fingers of {label} clear: its hand "
            "closes on nothing, which must fail, and opens again")  # fmt: skip
        empty_accepted = backend.gripper(arm, Gripper.GRASP)
        empty_width = _width(backend, arm)
        backend.gripper(arm, Gripper.OPEN)
        ask(backend, f"grasp-{arm + 1}", "put the garment's edge (or a test piece of it) "
            f"between the fingers of {label}: its hand closes on it")  # fmt: skip
        held = backend.gripper(arm, Gripper.GRASP)
        held_width = _width(backend, arm)
        ask(backend, f"release-{arm + 1}", f"hold the garment: the hand of {label} opens")
        opened = backend.gripper(arm, Gripper.OPEN)
    except BaseException:
        # Whatever ended the check (an error, Ctrl+C), the hand lets go of what it holds.
        try:
            backend.gripper(arm, Gripper.OPEN)
        except BackendError as error:
            _log.warning("the hand of %s did not open: %s", label, error)
        raise
    return judge_grasp(
        arm,
        empty_accepted=empty_accepted,
        empty_width=empty_width,
        held=held,
        held_width=held_width,
        opened=opened,
        min_width=backend.config.grasp_min_width,
    )


def _width(backend: Backend, arm: int) -> float:
    """The fingers' width in the newest state after a grasp returned, m."""
    states = backend.drain(timeout=0.05)
    return (states[-1] if states else backend.read_state()).arms[arm].gripper_width


def _drift(backend: FrankaBackend, arm: int, ask: Ask, settings: ValidationSettings) -> CheckResult:
    label = f"{arm_label(arm)} {backend.config.arms[arm].name!r}"
    backend.set_mode(Mode.HOLD)
    backend.set_mode(Mode.GUIDING, arms=[arm])
    ask(
        backend,
        f"drift-{arm + 1}",
        f"{label} is in guiding mode, the other arm holds: move it by hand to where it holds the "
        f"garment, let go of it, and press Enter; it is then watched for "
        f"{settings.drift_seconds:g} s",
    )
    backend.drain(timeout=0.0)
    states = _watch(backend, settings.drift_seconds)
    backend.set_mode(Mode.HOLD, arms=[arm])
    times, positions = _track(states, arm)
    return judge_drift(arm, times, positions, settings.drift_seconds)


_PER_ARM: dict[str, Callable[[FrankaBackend, int, Ask, ValidationSettings], CheckResult]] = {
    "stop": _stop,
    "reflex": _reflex,
    "grasp": _grasp,
    "drift": _drift,
}
