"""What a running replay watches in every state: the guard band, the workspace, the speed cap.

:class:`Watch` is fed the measured states one by one; :meth:`Watch.check` returns why the
replay must stop, or ``None``, and accumulates what was executed (times, positions, peak speed,
largest deviation from the planned path).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.geometry import closest_on_segments
from dresscapture.replay.planning import ReplayPlan
from dresscapture.robots.base import RobotState, arm_label

FloatArray = NDArray[np.float64]

#: How far behind (s) and ahead of its schedule the guard looks for the closest planned point.
LAG_WINDOW = 0.5
LEAD_WINDOW = 0.1
#: Window over which the measured end-effector speed is taken, seconds (robot clock): 50
#: control cycles (a 20 Hz speed), so that one sample paired a cycle early or late between two
#: arms' clocks does not read as a speed spike.
SPEED_WINDOW = 0.05


class EndReason(enum.Enum):
    """Why a replay ended."""

    COMPLETED = "completed"
    STOPPED = "stopped"
    """:meth:`Replay.stop` (the stop button)."""
    GUARD = "guard"
    """The measured end effector left the GMR uncertainty band by more than the margin."""
    WORKSPACE = "workspace"
    SPEED = "speed"
    """The measured end-effector speed exceeded the cap."""
    ERROR = "error"
    """The robot reported an error or the connection was lost."""
    TIMEOUT = "timeout"


class Watch:
    """Per-state checks: band, workspace, speed. Accumulates what was executed.

    :meth:`check_many` judges a whole drained batch with array operations: the replay loop
    must keep up with 1000 states a second while the state readers share the interpreter.
    """

    def __init__(self, plan: ReplayPlan) -> None:
        self.plan = plan
        self.arms = plan.path.arms
        self.t0: float | None = None
        """Robot time the plan's clock starts at, s (the first state's time unless set): states
        from before it (the arms still at the start) are judged at negative plan times."""
        self.times: list[float] = []
        self.seq: list[int] = []
        self.positions: list[FloatArray] = []
        n = len(self.arms)
        self.peak_speed = np.zeros(n)
        self.max_deviation = np.zeros(n)
        self.max_lag = np.zeros(n)
        """Per arm, how far its trajectory generator fell behind the schedule, s of plan time
        (0 where the backend reports no commanded position)."""
        # Per arm, the plan time the generator's commanded position had reached, and the
        # schedule time it was found at (see :meth:`_generator_times`).
        self._progress = np.zeros(n)
        self._progress_at = np.zeros(n)
        # Per arm, the recent samples that carry a new measurement: times (S,), positions (S, 3).
        self._track_t: list[FloatArray] = [np.zeros(0) for _ in range(n)]
        self._track_p: list[FloatArray] = [np.zeros((0, 3)) for _ in range(n)]

    def _speeds(self, row: int, t: FloatArray, positions: FloatArray) -> FloatArray:
        """Speed of one arm at each sample over :data:`SPEED_WINDOW`, NaN where none is known.

        ``t`` is the arm's own clock where it has one (:attr:`ArmState.clock`). A sample whose
        position repeats the previous one exactly, or whose own clock does not advance, is a
        state the backend paired again while that arm's next one was missing (a gap), not a
        measurement: it gets no speed, and the speed is taken between the arm's real samples at
        their own times (from the latest real sample at least a window earlier).
        """
        before = self._track_p[row]
        previous = np.concatenate([before[-1:], positions[:-1]]) if before.size else positions[:-1]
        new = np.ones(t.size, dtype=bool)
        if before.size:
            new = np.any(positions != previous, axis=-1)
        else:
            new[1:] = np.any(positions[1:] != previous, axis=-1)
        # Only samples later than every earlier one: the track stays ordered in time.
        so_far = np.maximum.accumulate(np.concatenate([self._track_t[row][-1:], t]))
        new &= t > (so_far[:-1] if self._track_t[row].size else np.r_[-np.inf, so_far[:-1]])
        track_t = np.concatenate([self._track_t[row], t[new]])
        track_p = np.concatenate([before, positions[new]])
        speeds = np.full(t.size, np.nan)
        if new.any():
            new_t = t[new]
            start = np.searchsorted(track_t, new_t - SPEED_WINDOW, side="right") - 1
            valid = start >= 0
            here = np.flatnonzero(new)[valid]
            j = start[valid]
            k = np.searchsorted(track_t, new_t[valid])
            speeds[here] = np.linalg.norm(track_p[k] - track_p[j], axis=-1) / (
                track_t[k] - track_t[j]
            )
        # Keep what the next batch's windows can reach back to.
        keep = (
            np.searchsorted(track_t, track_t[-1] - SPEED_WINDOW, side="right") - 1
            if (track_t.size)
            else 0
        )
        keep = max(int(keep), 0)
        self._track_t[row], self._track_p[row] = track_t[keep:], track_p[keep:]
        return speeds

    def _clock(self, states: Sequence[RobotState], arm: int, t: FloatArray) -> FloatArray:
        """Arm ``arm``'s own clock over ``states`` (s), or the plan times ``t`` without one."""
        if states[0].arms[arm].clock is None:
            return t
        return np.array([s.arms[arm].clock for s in states], dtype=np.float64)

    def _generator_times(self, states: Sequence[RobotState], t: FloatArray) -> FloatArray:
        """Plan time (A, K) around which each arm is judged at each state.

        Where the backend reports the commanded position, the plan time of the path point
        closest to it: how far along the path the arm's trajectory generator has got. For a
        path with joints and a backend reporting commanded joints (the real arms' ``q_d``,
        which franky's joint generator sets), the closest point of the planned joint path to
        them; otherwise of the planned positions to the commanded position (``O_T_EE_c``).
        franky's generator takes at least each waypoint's planned interval and never makes up
        time it lost (cycles this computer missed, a slow robot side), so an arm can trail its
        schedule more and more while staying on its path, and it must be judged where its
        generator is. Found in order: never before the previous batch's, never
        further ahead than the schedule advanced since (nor past it by more than
        :data:`LEAD_WINDOW`), so a path that comes back near itself is not skipped along.
        Elsewhere (the twin moves the arm on the schedule) the schedule time ``t``.
        """
        out = np.repeat(t[None], len(self.arms), axis=0)
        path = self.plan.path
        times = path.times
        for row, arm in enumerate(self.arms):
            first_state = states[0].arms[arm]
            if path.joints is not None and first_state.commanded_q is not None:
                commanded = np.array([s.arms[arm].commanded_q for s in states])  # (K, 7)
                polyline = path.joints[row]
            elif first_state.commanded is not None:
                commanded = np.array([s.arms[arm].commanded for s in states])  # (K, 3)
                polyline = path.positions[row]
            else:
                continue
            before, at = self._progress[row], self._progress_at[row]
            # The latest plan time each state's generator can have reached.
            reach = np.minimum(t, before + np.maximum(t - at, 0.0)) + LEAD_WINDOW  # (K,)
            first = max(int(np.searchsorted(times, before - LEAD_WINDOW)) - 1, 0)
            last = min(int(np.searchsorted(times, reach.max(), side="right")) + 1, times.size)
            last = max(last, first + 2)
            start = polyline[first : last - 1]  # (S, 3) or (S, 7)
            step = polyline[first + 1 : last] - start
            u, _, distance = closest_on_segments(commanded, start, step)  # (K, S)
            begins = times[first : last - 1]
            distance = np.where(begins[None] <= reach[:, None], distance, np.inf)
            best = np.argmin(distance, axis=-1)
            k = np.arange(t.size)
            found = begins[best] + u[k, best] * (times[first + best + 1] - begins[best])
            found = np.maximum.accumulate(np.maximum(found, before))
            found = np.minimum(found, t + LEAD_WINDOW)
            out[row] = found
            self._progress[row], self._progress_at[row] = found[-1], t[-1]
        return out

    def nominal(self, t: float, measured: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Closest planned positions (A, 3) and their band covariances (A, 3, 3) at time ``t``.

        See :meth:`nominal_many`.
        """
        pos, cov = self.nominal_many(np.array([t]), measured[:, None])
        return pos[:, 0], cov[:, 0]

    def nominal_many(self, t: FloatArray, measured: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Closest planned positions (A, K, 3) and band covariances (A, K, 3, 3).

        For each time ``t[k]`` the closest point of each arm's planned path among the samples
        planned for ``[t - LAG_WINDOW, t + LEAD_WINDOW]``: the guard asks whether the arm left
        the band around the path, not how far it trails the schedule (a slow controller lags
        without leaving the path; the timeout catches an arm that does not get there at all).
        ``t`` is (K,), the same for every arm, or (A, K), each arm's own (its generator's, see
        :meth:`_generator_times`); ``measured`` is (A, K, 3).
        """
        path = self.plan.path
        times = path.times
        t = np.broadcast_to(np.asarray(t, dtype=np.float64), measured.shape[:2])  # (A, K)
        lo = np.clip(np.searchsorted(times, t - LAG_WINDOW) - 1, 0, times.size - 2)  # (A, K)
        hi = np.searchsorted(times, t + LEAD_WINDOW, side="right") + 1
        hi = np.minimum(np.maximum(hi, lo + 2), times.size)  # (A, K) exclusive sample bound
        first, last = int(lo.min()), int(hi.max())
        start = path.positions[:, first : last - 1]  # (A, S, 3) segment starts
        step = path.positions[:, first + 1 : last] - start
        u, closest, distance = closest_on_segments(measured, start, step)  # (A, K, S)
        segment = first + np.arange(start.shape[1])  # (S,)
        inside = (segment >= lo[..., None]) & (segment < hi[..., None] - 1)  # (A, K, S)
        distance = np.where(inside, distance, np.inf)
        best = np.argmin(distance, axis=-1)  # (A, K)
        a, k = np.meshgrid(np.arange(len(self.arms)), np.arange(t.shape[1]), indexing="ij")
        pos = closest[a, k, best]
        cov = self.plan.band[a, first + best + (u[a, k, best] >= 0.5)]
        return pos, cov

    def check(self, state: RobotState) -> tuple[EndReason, str] | None:
        """Judge one state; see :meth:`check_many`."""
        return self.check_many([state])

    def check_many(self, states: Sequence[RobotState]) -> tuple[EndReason, str] | None:
        """Judge ``states`` in order; the first violation's reason and message, or ``None``.

        States after the first violating one are not taken into what was executed.
        """
        if not states:
            return None
        if self.t0 is None:
            self.t0 = states[0].time
        t = np.array([s.time for s in states]) - self.t0  # (K,)
        measured = np.array([[s.arms[a].ee_position for s in states] for a in self.arms])
        limits = self.plan.limits
        n, size = len(self.arms), t.size
        # The first failing state of each check (size = none), judged in this order per state.
        # Each arm's speed on its own clock where it has one (the real pair's arm 1 is paired
        # to arm 0's clock by an estimate, which a busy machine shifts by a few cycles).
        speeds = np.stack(
            [
                self._speeds(row, self._clock(states, arm, t), measured[row])
                for row, arm in enumerate(self.arms)
            ]
        )  # (A, K)
        over = np.nan_to_num(speeds, nan=0.0) > limits.speed_cap
        speed_at = _first(over.any(axis=0))
        judged = self._generator_times(states, t)  # (A, K)
        nominal, cov = self.nominal_many(judged, measured)
        deviation = measured - nominal  # (A, K, 3)
        distance = np.linalg.norm(deviation, axis=-1)  # (A, K)
        direction = deviation / np.maximum(distance, 1e-12)[..., None]
        spread = np.sqrt(np.maximum(np.einsum("aki,akij,akj->ak", direction, cov, direction), 0.0))
        excess = distance - limits.guard_sigmas * spread  # (A, K)
        guard_at = _first((excess > limits.guard_margin).any(axis=0))
        box_at = size
        clear = np.zeros((n, size))
        if limits.workspace is not None:
            clear = limits.workspace.clearance(measured)  # (A, K)
            box_at = _first((clear < 0).any(axis=0))
        end = min(speed_at, guard_at, box_at)
        taken = slice(0, min(end + 1, size))
        self.times.extend(t[taken].tolist())
        self.seq.extend(s.seq for s in states[taken])
        self.positions.extend(measured[:, taken].transpose(1, 0, 2))
        self.peak_speed = np.maximum(
            self.peak_speed, np.nan_to_num(speeds[:, taken], nan=0.0).max(axis=1)
        )
        self.max_deviation = np.maximum(self.max_deviation, distance[:, taken].max(axis=1))
        due = np.minimum(t[taken], self.plan.path.times[-1])  # the schedule ends with the path
        self.max_lag = np.maximum(self.max_lag, (due - judged[:, taken]).max(axis=1))
        if end == size:
            return None
        if end == speed_at:
            row = int(np.argmax(np.nan_to_num(speeds[:, end], nan=0.0)))
            return EndReason.SPEED, (
                f"{arm_label(self.arms[row])} moved at {speeds[row, end]:.3f} m/s, above the "
                f"{limits.speed_cap:.3f} m/s "
                "cap; check the arm is free to move and that no one pushed it, then replay "
                "at a lower speed"
            )
        if end == guard_at:
            worst = int(np.argmax(excess[:, end]))
            return EndReason.GUARD, (
                f"{arm_label(self.arms[worst])} is {distance[worst, end] * 100:.1f} cm from its "
                f"planned path, {excess[worst, end] * 100:.1f} cm outside the model's "
                f"uncertainty band (margin {limits.guard_margin * 100:.1f} cm); something "
                "blocks the arm or the person moved — check the scene, measure the keypoints "
                "again and re-plan"
            )
        out = int(np.argmin(clear[:, end]))
        return EndReason.WORKSPACE, (
            f"{arm_label(self.arms[out])} left the workspace box at "
            f"{measured[out, end].round(3).tolist()}; check the scene and the calibration"
        )


def _first(mask: ArrayLike) -> int:
    """Index of the first True in ``mask`` (K,), or K when there is none."""
    flags = np.asarray(mask, dtype=bool)
    hits = np.flatnonzero(flags)
    return int(hits[0]) if hits.size else flags.size
