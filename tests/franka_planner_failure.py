"""franky-sim servers that can make franky's trajectory planner fail at the start of a motion.

franky plans each waypoint motion with Ruckig from the commanded state the robot reports in the
motion's first control cycle: a Cartesian one (a hold) from ``O_T_EE_c``, ``O_dP_EE_c`` and
``O_ddP_EE_c`` (``CartesianWaypointMotion::initWaypointMotion``), a joint one (a replay) from
``q_d``, ``dq_d`` and ``ddq_d`` (``JointWaypointMotion::initWaypointMotion``). When Ruckig
cannot plan from that state, franky throws "Motion planner failed with error code ..." inside
libfranka's control loop, and libfranka ends the motion as ``robot.stop()`` does
(``ControlLoop::operator()`` catches it and sends ``StopMove``, ``Robot::Impl::cancelMotion``).
On a busy computer this happens on its own now and then: franky extrapolates cycles its control
thread missed into a state Ruckig cannot synchronise (error code -111).

:class:`PlannerFailureSim` runs the servers of :class:`tests.franka_servers.SimProcess` and, on
request (:meth:`PlannerFailureSim.fail_next_motions`), reports a commanded acceleration that
is not a number in the first states of the next Cartesian or joint position motions, so that
franky's planner fails on them (Ruckig's input check: error code -100) — on purpose, at a
known moment, where the busy computer's failure comes at random.

Run as a script (``python tests/franka_planner_failure.py HOST...``) it is the server process.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.franka_servers import Request, RequestSim

#: The environment variable naming the file the test writes its request to.
REQUEST_ENV = "DRESSCAPTURE_TEST_PLANNER_FAILURES"
#: How many states of a spoiled motion report the unplannable acceleration (franky plans from the
#: first; a few more cover the cycles libfranka may skip while the motion starts).
SPOILED_STATES = 5


class PlannerFailureSim(RequestSim):
    """:class:`SimProcess` whose servers spoil the start of as many position motions (Cartesian
    or joint) as asked."""

    script = Path(__file__).resolve()
    request_env = REQUEST_ENV
    initial = "0"

    def fail_next_motions(self, count: int) -> None:
        """Make franky's planner fail at the start of the next ``count`` Cartesian or joint
        position motions (of any arm this process serves)."""
        self.request.write(str(count))

    def failures_left(self) -> int:
        """How many of the requested failures have not happened yet."""
        return int(self.request.read())


def _one_taken(left: str) -> str | None:
    """The failures left once one is taken, if any is left."""
    return str(int(left) - 1) if int(left) > 0 else None


def _serve(hosts: list[str]) -> None:
    from franky_sim.franka_robot_server import ControlMode, FrankaRobotServer

    from tests import franka_servers

    request = Request(os.environ[REQUEST_ENV])
    start = FrankaRobotServer.start_motion
    state = FrankaRobotServer.robot_state

    #: The commanded acceleration each kind of motion is planned from, and its size.
    planned_from = {
        ControlMode.CARTESIAN_POSITION: ("O_ddP_EE_c", 6),
        ControlMode.POSITION: ("ddq_d", 7),
    }

    def starting(self, *args, **kwargs) -> None:  # type: ignore[no-untyped-def]
        start(self, *args, **kwargs)
        spoiled = planned_from.get(self._FrankaRobotServer__control_mode)
        if spoiled is None:
            return
        if int(request.update(_one_taken)) > 0:
            self.spoiled_states = SPOILED_STATES
            self.spoiled_field = spoiled

    def reporting(self):  # type: ignore[no-untyped-def]
        current = state.fget(self)
        if getattr(self, "spoiled_states", 0) > 0:
            self.spoiled_states -= 1
            name, size = self.spoiled_field
            return current.replace(**{name: (float("nan"),) * size})
        return current

    FrankaRobotServer.start_motion = starting  # type: ignore[method-assign]
    FrankaRobotServer.robot_state = property(reporting)  # type: ignore[method-assign,assignment]
    franka_servers._serve(hosts)


if __name__ == "__main__":
    _serve(sys.argv[1:])
