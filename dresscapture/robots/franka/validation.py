"""What ``dresscapture robot validate`` judges: each check's measurements against its limits.

Five checks, run on the real pair before a session (:mod:`dresscapture.replay.validation_run`
drives the arms; this module only decides, from the states they delivered, so that every
decision is tested without hardware):

* **communication** — both arms hold for some seconds; per arm the share of control cycles
  whose state reached the readers, the longest run of missed ones, and the robot's
  ``control_command_success_rate`` (what libfranka's ``examples/communication_test.cpp``
  reports).
* **stop** — a short, slow replay stopped half-way by ``backend.stop()``: how far the arm ran
  on from where it was when the stop was asked, against the stop law of the robot file's limits.
* **reflex** — the arm holds and the operator pushes it: the robot must stop it with a reflex,
  and recover.
* **grasp** — an empty grasp must fail, a grasp on the garment must hold, and the hand opens.
* **drift** — an arm in guiding mode, let go: how far and how fast it drifts.

Every result is a :class:`~dresscapture.robots.franka.validation_records.CheckResult`: the
values measured, with units, each judged against a limit whose source is given, and a message
saying what to do when it failed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.robots.base import arm_label
from dresscapture.robots.franka.collision import CollisionBehavior
from dresscapture.robots.franka.stop_law import cartesian_stop
from dresscapture.robots.franka.validation_records import (
    CheckResult,
    Criterion,
    Quantity,
    failed_run,
)
from dresscapture.stillness import Stillness

FloatArray = NDArray[np.float64]

#: libfranka ``examples/communication_test.cpp``: an average control command success rate
#: under 0.95 earns "many packets got lost", under 0.90 "probably not sufficient for FCI".
MIN_SUCCESS_RATE = 0.95
_SUCCESS_SOURCE = "libfranka examples/communication_test.cpp (below 0.95: many packets lost)"
#: The share of control cycles whose state must reach dresscapture's readers: the same 0.95,
#: applied to this program's side of the link (a choice; ``robot check`` measures the same).
MIN_DELIVERED = 0.95
_DELIVERED_SOURCE = "communication_test's 0.95, applied to dresscapture's state readers"
#: The longest run of control cycles whose state the readers may miss: fewer than the 20 lost
#: commands in a row after which the robot stops with ``communication_constraints_violation``
#: (Franka docs ``source/requirements.rst``).
MAX_MISSED_RUN = 19
_MISSED_SOURCE = "Franka docs requirements.rst: 20 lost in a row stop the robot"
#: How much of a check's window the states must cover to count (the rest: a stream that
#: stopped, or a robot clock far slower than the wall clock).
_COVERAGE = 0.9

#: How far a stopped arm may run on beyond the stop law's distance, m: room for the real arm
#: trailing its commands, which the law does not include (the simulated arm came to rest
#: 0.6-1.4 mm from where it was when ``stop()`` was called, docs/real-arms.md). A choice, to be
#: revised from the lab's measurements.
STOP_MARGIN = 0.002
_STOP_SOURCE = (
    "franky's CartesianStopMotion under the robot file's max_acceleration and max_jerk per axis "
    f"(the longer of the product's stops), + {STOP_MARGIN * 1000:.0f} mm for the arm's following"
)
#: A stop counts only from at least this share of the planned speed: a stop from a lower speed
#: says little about the stop distance at the cap.
STOP_MIN_SPEED = 0.8
#: Speeds before a stop are taken over this interval, s, and an arm counts as at rest once it
#: stays slower than this, m/s: the keypoints' stillness test (20 ms windows, 5 mm/s).
SPEED_WINDOW = Stillness().window
AT_REST = Stillness().speed
#: How long an arm must stay at rest for its stop to count as over, s.
_REST_HOLD = 0.1

#: Drift of a released arm in guiding mode: at most as fast as a touched point may move and
#: still be taken (the keypoints' and calibration's stillness test, 5 mm/s over 20 ms) ...
MAX_DRIFT_SPEED = Stillness().speed
_DRIFT_SPEED_SOURCE = "dresscapture.stillness: a point is taken under 5 mm/s"
#: ... and at most this far over the window, m: the calibration refuses arms that disagree by
#: more than 5 mm (``calibration.MAX_RESIDUAL``), the scale at which dresscapture counts a
#: position as wrong. A choice.
MAX_DRIFT = 0.005
_DRIFT_SOURCE = "the calibration's 5 mm refusal (calibration.MAX_RESIDUAL), as a scale"


# -- speeds -----------------------------------------------------------------------------------


def window_speeds(times: ArrayLike, positions: ArrayLike, window: float) -> FloatArray:
    """Speed from each sample to the first one at least ``window`` s later, m/s.

    Parameters
    ----------
    times : array-like, shape (N,)
        Increasing sample times, s.
    positions : array-like, shape (N, 3)
        Positions, m.
    window : float
        Interval each speed is taken over, s.

    Returns
    -------
    ndarray, shape (K,)
        One speed per sample that has a later one ``window`` away (K <= N; the last ones have
        none).
    """
    t = np.asarray(times, dtype=np.float64)
    p = np.asarray(positions, dtype=np.float64)
    if t.ndim != 1 or p.shape != (t.size, 3):
        raise ValueError(f"times (N,) and positions (N, 3) expected, got {t.shape}, {p.shape}")
    ends = np.searchsorted(t, t + window - 1e-9, side="left")
    ok = ends < t.size
    start, end = np.flatnonzero(ok), ends[ok]
    return np.linalg.norm(p[end] - p[start], axis=-1) / (t[end] - t[start])


# -- communication ----------------------------------------------------------------------------


def judge_communication(
    arm: int, clocks_ms: ArrayLike, success_rates: ArrayLike | None, seconds: float
) -> CheckResult:
    """Judge one arm's state stream over a hold of ``seconds`` (both arms at once).

    Parameters
    ----------
    arm : int
        The arm (0-based).
    clocks_ms : array-like, shape (N,)
        The robot clock of every state that reached the readers, ms (a state the pairing
        repeated appears twice and counts once).
    success_rates : array-like, shape (N,), optional
        The robot's ``control_command_success_rate`` of those states; None where the backend
        reports none.
    seconds : float
        How long the stream was watched, s of robot time.
    """
    clocks = np.unique(np.round(np.asarray(clocks_ms, dtype=np.float64)).astype(np.int64))
    if clocks.size < 2:
        return failed_run(
            "communication", arm, "no states arrived", "Check the connection (`robot check`)"
        )
    span = int(clocks[-1] - clocks[0]) + 1
    delivered = clocks.size / span
    missed_run = int(np.diff(clocks).max()) - 1
    criteria = [
        Criterion("share of control cycles delivered", delivered, "", MIN_DELIVERED, "min",
                  _DELIVERED_SOURCE),
        Criterion("longest run of missed states", missed_run, "cycles", MAX_MISSED_RUN, "max",
                  _MISSED_SOURCE),
        Criterion("robot time covered", span / 1000.0, "s", _COVERAGE * seconds, "min",
                  f"{_COVERAGE:.0%} of the {seconds:g} s asked for"),
    ]  # fmt: skip
    measured = [Quantity("states delivered", clocks.size, ""), Quantity("cycles", span, "")]
    note = ""
    if success_rates is not None:
        rates = np.asarray(success_rates, dtype=np.float64)
        rates = rates[np.isfinite(rates)]
        mean = float(rates.mean()) if rates.size else None
        criteria.insert(
            0,
            Criterion("average control command success rate", mean, "", MIN_SUCCESS_RATE, "min",
                      _SUCCESS_SOURCE),
        )  # fmt: skip
        if rates.size:
            measured += [
                Quantity("lowest success rate", float(rates.min()), ""),
                Quantity("highest success rate", float(rates.max()), ""),
            ]
    else:
        note = " (this backend reports no control command success rate)"
    if all(c.passed for c in criteria):
        message = f"both arms held for {span / 1000:.1f} s; the link kept up{note}"
    elif all(c.passed for c in criteria[:-1]):
        message = _cut_short(criteria[-1])
    else:
        message = (
            f"the link or this computer missed control cycles while both arms held{note}. Run "
            "libfranka's communication_test on each arm and on both at once, check the "
            "realtime kernel, the CPU governor and the network cards (docs/real-arms.md, the "
            "workstation), and close what else loads the computer"
        )
    return CheckResult("communication", arm, tuple(criteria), message, tuple(measured))


# -- stop -------------------------------------------------------------------------------------


def judge_stop(
    arm: int,
    times: ArrayLike,
    positions: ArrayLike,
    request: int,
    *,
    planned_speed: float,
    max_acceleration: float,
    max_jerk: float,
    base_rotation: ArrayLike | None = None,
) -> CheckResult:
    """Judge a stop from the states of the stopped arm.

    Parameters
    ----------
    arm : int
        The arm (0-based).
    times : array-like, shape (N,)
        The arm's robot clock, s, increasing.
    positions : array-like, shape (N, 3)
        Its end effector, world frame, m.
    request : int
        Index of the newest state when the stop was asked for.
    planned_speed : float
        The path's planned speed where it was stopped, m/s.
    max_acceleration, max_jerk : float
        The robot file's Cartesian limits, m/s^2 and m/s^3.
    base_rotation : array-like, shape (3, 3), optional
        The arm's base orientation in world (``T_world_base[:3, :3]``); identity by default.
    """
    t = np.asarray(times, dtype=np.float64)
    p = np.asarray(positions, dtype=np.float64)
    if t.ndim != 1 or p.shape != (t.size, 3) or not (0 <= request < t.size):
        raise ValueError(f"times (N,), positions (N, 3) and 0 <= request < N expected, got "
                         f"{t.shape}, {p.shape}, {request}")  # fmt: skip
    before = int(np.searchsorted(t, t[request] - SPEED_WINDOW, side="right")) - 1
    if before < 0 or t[request] - t[before] <= 0:
        return failed_run("stop", arm, "no states before the stop", "Run the check again")
    velocity = (p[request] - p[before]) / (t[request] - t[before])
    speed = float(np.linalg.norm(velocity))
    rotation = np.eye(3) if base_rotation is None else np.asarray(base_rotation, dtype=np.float64)
    law_time, law = cartesian_stop(
        rotation.T @ velocity, max_acceleration=max_acceleration, max_jerk=max_jerk
    )
    after_t, after_p = t[request:], p[request:]
    ran_on = float(np.linalg.norm(after_p - p[request], axis=-1).max())
    rest = _rest_index(after_t, after_p)
    criteria = [
        Criterion("speed when stopped", speed, "m/s", STOP_MIN_SPEED * planned_speed, "min",
                  f"{STOP_MIN_SPEED:.0%} of the planned {planned_speed * 1000:.0f} mm/s: a "
                  "stop from a lower speed says little"),
        Criterion("stop distance", ran_on, "m", law + STOP_MARGIN, "max", _STOP_SOURCE),
        Criterion("came to rest", 0.0 if rest is None else 1.0, "", 1.0, "min",
                  f"slower than {AT_REST * 1000:.0f} mm/s for {_REST_HOLD:.1f} s"),
    ]  # fmt: skip
    measured = [
        Quantity("the stop law's distance", law, "m"),
        Quantity("the stop law's time", law_time, "s"),
        Quantity("time to rest", None if rest is None else float(after_t[rest] - t[request]), "s"),
        Quantity("at rest from where the stop was asked", float(np.linalg.norm(p[-1] - p[request])),
                 "m"),
    ]  # fmt: skip
    if all(c.passed for c in criteria):
        message = f"stopped from {speed * 1000:.0f} mm/s within {ran_on * 1000:.1f} mm"
    elif not criteria[0].passed:
        message = (
            f"the arm moved at {speed * 1000:.0f} mm/s when it was stopped, below the planned "
            f"{planned_speed * 1000:.0f} mm/s: the check is void. Run it again with a longer "
            "--stop-distance, and check that nothing held the arm back"
        )
    elif rest is None:
        message = (
            "the arm did not come to rest after the stop: press the external activation device, "
            "check the robot's Desk for errors, and do not start a session"
        )
    else:
        message = (
            f"the arm ran on {ran_on * 1000:.1f} mm after the stop, more than the "
            f"{(law + STOP_MARGIN) * 1000:.1f} mm allowed: do not replay at this speed cap. Check "
            "the end effector in Desk and the load, lower --speed of replays, and measure again"
        )
    return CheckResult("stop", arm, tuple(criteria), message, tuple(measured))


def _rest_index(times: FloatArray, positions: FloatArray) -> int | None:
    """The first sample from which the arm stays slower than :data:`AT_REST`, with at least
    :data:`_REST_HOLD` s of samples after it; None if there is none."""
    speeds = window_speeds(times, positions, SPEED_WINDOW)
    if speeds.size == 0:
        return None
    moving = np.flatnonzero(speeds >= AT_REST)
    rest = 0 if moving.size == 0 else int(moving[-1]) + 1
    if rest >= speeds.size or times[-1] - times[rest] < _REST_HOLD:
        return None
    return rest


# -- reflex -----------------------------------------------------------------------------------


def is_reflex(error: str) -> bool:
    """Whether a robot error is a collision reflex (libfranka's ``joint_reflex`` or
    ``cartesian_reflex``, "motion aborted by reflex")."""
    return "reflex" in error.lower()


@dataclass(frozen=True)
class ReflexWatch:
    """What was seen while the operator pushed one holding arm.

    Attributes
    ----------
    seconds : float
        How long the arm was watched, s of robot time.
    wrenches : ndarray, shape (N, 6)
        The robot's external force (N) and torque (N m) estimates meanwhile; empty when the
        backend reports none.
    fault : str or None
        The error that stopped the arms, if one did.
    fault_arm : int or None
        The arm that error names (0-based), None where it names none.
    reflex_after : float or None
        When the fault came, s after the watch began.
    recovery_error : str or None
        What the recovery after the fault raised, if it failed.
    """

    seconds: float
    wrenches: FloatArray = field(default_factory=lambda: np.zeros((0, 6)))
    fault: str | None = None
    fault_arm: int | None = None
    reflex_after: float | None = None
    recovery_error: str | None = None

    def __post_init__(self) -> None:
        wrenches = np.asarray(self.wrenches, dtype=np.float64).reshape(-1, 6)
        object.__setattr__(self, "wrenches", wrenches)


def judge_reflex(arm: int, watch: ReflexWatch, hold: CollisionBehavior) -> CheckResult:
    """Judge the push at hold: a reflex must stop the arm, and the recovery must clear it.

    ``hold`` is the robot file's hold thresholds, the ones in force while an arm holds.
    """
    reflex = watch.fault is not None and is_reflex(watch.fault)
    seen = reflex and watch.fault_arm == arm
    threshold_force = min(hold.force_upper[:3])
    criteria = [
        Criterion("reflexes seen", 1.0 if seen else 0.0, "", 1.0, "min",
                  "libfranka setCollisionBehavior: above an upper threshold the robot stops "
                  "with a reflex (the robot file's hold thresholds)"),
    ]  # fmt: skip
    if seen:
        criteria.append(
            Criterion("errors left after recovery", 0.0 if watch.recovery_error is None else 1.0,
                      "", 0.0, "max", "libfranka automaticErrorRecovery clears a reflex")
        )  # fmt: skip
    measured = [Quantity("watched", watch.seconds, "s")]
    force = torque = None
    if watch.wrenches.size:
        force = float(np.linalg.norm(watch.wrenches[:, :3], axis=-1).max())
        torque = float(np.linalg.norm(watch.wrenches[:, 3:], axis=-1).max())
    measured += [
        Quantity("peak external force", force, "N"),
        Quantity("peak external torque", torque, "N m"),
        Quantity("lowest hold force threshold", threshold_force, "N"),
        Quantity("time to the reflex", watch.reflex_after if seen else None, "s"),
    ]
    pushed = force is not None and force >= threshold_force
    if seen and watch.recovery_error is None:
        message = f"the robot stopped the arm with a reflex and recovered: {watch.fault}"
    elif seen:
        message = (
            f"the reflex came, but the recovery failed ({watch.recovery_error}): clear the error "
            "in Desk (or toggle the external activation device) before anything else"
        )
    elif reflex:
        other = "another arm" if watch.fault_arm is None else arm_label(watch.fault_arm)
        message = (
            f"the reflex stopped {other}, not the pushed {arm_label(arm)}: {watch.fault}. Push "
            "only the arm the check names, and run it again"
        )
    elif watch.fault is not None:
        message = (
            f"the arm stopped with another error, not a reflex: {watch.fault}. Find its cause, "
            "run `dresscapture robot recover`, and run the check again"
        )
    elif pushed:
        message = (
            f"the external force reached {force:.0f} N, above the hold threshold of "
            f"{threshold_force:.0f} N, but no reflex stopped the arm within {watch.seconds:.1f} "
            's: the thresholds may not be in force. Check the robot file\'s "collision" '
            "section and do not start a session"
        )
    else:
        estimate = "" if force is None else f" (peak external force {force:.1f} N)"
        message = (
            f"no reflex seen within {watch.seconds:.1f} s{estimate}: push the holding arm "
            "gently but steadily at the hand until it stops, and run the check again. A "
            "simulated robot (franky-sim) simulates no reflexes, so this check fails there"
        )
    return CheckResult("reflex", arm, tuple(criteria), message, tuple(measured))


# -- grasp ------------------------------------------------------------------------------------


def judge_grasp(
    arm: int,
    *,
    empty_accepted: bool,
    empty_width: float,
    held: bool,
    held_width: float,
    opened: bool,
    min_width: float,
) -> CheckResult:
    """Judge the grasps of one hand: an empty grasp (the backend must fail it), a grasp on the
    garment (it must hold, wider than ``min_width``), and opening afterwards.

    Widths are in m; ``min_width`` is the robot file's ``grasp_min_width``.
    """
    source = "the robot file's grasp_min_width (docs/real-arms.md, grasps that close on nothing)"
    criteria = (
        Criterion("empty grasps accepted", 1.0 if empty_accepted else 0.0, "", 0.0, "max",
                  "the backend fails a grasp that closes on nothing"),
        Criterion("grasps on the garment held", 1.0 if held else 0.0, "", 1.0, "min", source),
        Criterion("width on the garment", held_width, "m", min_width, "min", source),
        Criterion("hand opened afterwards", 1.0 if opened else 0.0, "", 1.0, "min",
                  "the release procedure needs the hands to open"),
    )  # fmt: skip
    measured = (Quantity("width of the empty grasp", empty_width, "m"),)
    if all(c.passed for c in criteria):
        message = f"the empty grasp failed and the garment was held at {held_width * 1000:.1f} mm"
    elif empty_accepted:
        message = (
            f"a grasp on nothing was accepted (fingers at {empty_width * 1000:.1f} mm): set "
            "grasp_min_width in the robot file below the garment's pinched thickness but above "
            "the closed fingers' width, and check the hand"
        )
    elif not held:
        message = (
            f"the grasp on the garment did not hold (fingers at {held_width * 1000:.1f} mm, "
            f"grasp_min_width {min_width * 1000:.1f} mm): put the garment's edge (or the test "
            "piece) well between the fingers and run the check again; if it was there, lower "
            "grasp_min_width below its pinched thickness"
        )
    else:
        message = (
            "the hand did not open afterwards: open it by hand as the release procedure says "
            "(docs/real-arms.md) and check it before a session"
        )
    return CheckResult("grasp", arm, criteria, message, measured)


# -- drift ------------------------------------------------------------------------------------


def judge_drift(arm: int, times: ArrayLike, positions: ArrayLike, seconds: float) -> CheckResult:
    """Judge a released arm in guiding mode from its end effector over ``seconds``.

    ``times`` (N,) is the arm's robot clock in s, ``positions`` (N, 3) its end effector, m.
    """
    t = np.asarray(times, dtype=np.float64)
    p = np.asarray(positions, dtype=np.float64)
    if t.size < 2:
        return failed_run("drift", arm, "no states arrived", "Check the connection")
    speeds = window_speeds(t, p, SPEED_WINDOW)
    peak = float(speeds.max()) if speeds.size else None
    drift = float(np.linalg.norm(p - p[0], axis=-1).max())
    criteria = (
        Criterion("drift", drift, "m", MAX_DRIFT, "max", _DRIFT_SOURCE),
        Criterion("peak drift speed", peak, "m/s", MAX_DRIFT_SPEED, "max", _DRIFT_SPEED_SOURCE),
        Criterion("robot time covered", float(t[-1] - t[0]), "s", _COVERAGE * seconds, "min",
                  f"{_COVERAGE:.0%} of the {seconds:g} s asked for"),
    )  # fmt: skip
    measured = (Quantity("at the end, from the start", float(np.linalg.norm(p[-1] - p[0])), "m"),)
    if all(c.passed for c in criteria):
        message = f"the released arm stayed within {drift * 1000:.1f} mm"
    elif criteria[0].passed and criteria[1].passed:
        message = _cut_short(criteria[2])
    else:
        message = (
            f"the released arm drifted {drift * 1000:.1f} mm: check the end effector in Desk "
            "(mass, centre of mass: the connect check's tolerances), the garment_load of the "
            "robot file, and that nothing touched the arm; hold each arm while guiding"
        )
    return CheckResult("drift", arm, criteria, message, measured)


def _cut_short(covered: Criterion) -> str:
    """The message of a check whose states covered less robot time than asked for."""
    return (
        f"the states covered only {covered.measured or 0.0:.2f} s of robot time (at least "
        f"{covered.limit:.2f} s): the stream stopped, or the robot's clock ran far slower than "
        "the wall clock (a simulated robot on a busy computer); run the check again"
    )


def all_passed(results: Sequence[CheckResult]) -> bool:
    """True when there are results and every one passed."""
    return bool(results) and all(r.passed for r in results)
