"""Replay a generated bimanual path with safety, on any backend (the twin or the real pair).

* :mod:`~dresscapture.replay.limits` — :class:`SafetyLimits` (speed cap, default 0.1 m/s, hard
  maximum 0.25 m/s; joint margins; guard band) and the :class:`Workspace` box around the person.
* :mod:`~dresscapture.replay.timing` — one shared, jerk-limited time law for all arms (Ruckig).
* :mod:`~dresscapture.replay.planning` — :func:`plan_replay`: approach, IK on the FR3 model,
  joint-limit / joint-velocity / workspace checks, and the :class:`Preview` (dry run).
* :mod:`~dresscapture.replay.watch` — the per-state checks of a running replay: the measured end
  effectors against the guard band around the planned path, the workspace and the speed cap.
* :mod:`~dresscapture.replay.runner` — :class:`Replay`: executes a plan, stops both arms on any
  violation, a robot error or :meth:`Replay.stop`, returns a :class:`ReplayResult` (what ran,
  measured peak speed, why it ended).

Example::

    limits = SafetyLimits(speed_cap=0.1, workspace=Workspace.around(keypoints))
    plan = plan_replay(positions, robot.read_state(), robot.info.arms, limits,
                       covariances=covariances)
    for line in plan.preview.lines():
        print(line)
    result = Replay(robot, plan).run()
"""

from dresscapture.replay.limits import DEFAULT_SPEED_CAP, HARD_MAX_SPEED, SafetyLimits, Workspace
from dresscapture.replay.planning import ArmPreview, Preview, ReplayPlan, plan_replay
from dresscapture.replay.runner import EndReason, Replay, ReplayResult

__all__ = [
    "DEFAULT_SPEED_CAP",
    "HARD_MAX_SPEED",
    "ArmPreview",
    "EndReason",
    "Preview",
    "Replay",
    "ReplayPlan",
    "ReplayResult",
    "SafetyLimits",
    "Workspace",
    "plan_replay",
]
