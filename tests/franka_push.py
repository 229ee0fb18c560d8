"""franky-sim servers whose arms can be pushed: an external joint torque for a while, on request.

franky-sim applies the torques libfranka commands (gravity compensated) to MuJoCo's joints and
has no way to apply a force from outside, as an operator's hand does. :class:`PushSim` runs the
servers of :class:`tests.franka_servers.SimProcess` and, on request (:meth:`PushSim.push`), adds
a torque to one joint of one arm for a number of its commanded cycles — while the arm runs a
torque motion (guiding), whose commands arrive every cycle.

Run as a script (``python tests/franka_push.py HOST...``) it is the server process.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.franka_servers import Request, RequestSim

#: The environment variable naming the file the test writes its request to.
REQUEST_ENV = "DRESSCAPTURE_TEST_PUSH"


class PushSim(RequestSim):
    """:class:`SimProcess` whose servers push a joint of an arm when asked."""

    script = Path(__file__).resolve()
    request_env = REQUEST_ENV

    def push(self, arm: int, joint: int, torque: float, cycles: int) -> None:
        """Add ``torque`` N m to joint ``joint`` (0-based) of arm ``arm`` (its index among the
        hosts) for its next ``cycles`` torque commands."""
        self.request.write(f"{arm} {joint} {torque} {cycles}")

    def pushing(self) -> bool:
        """Whether a requested push has not ended yet."""
        return bool(self.request.read().strip())


def _serve(hosts: list[str]) -> None:
    from franky_sim.mujoco_simulator import FrankaMujocoRobot as MujocoRobot

    from tests import franka_servers

    request = Request(os.environ[REQUEST_ENV])
    attach = MujocoRobot._attach_to_scene
    control = MujocoRobot._torque_control

    def attaching(self, model, data, prefix):  # type: ignore[no-untyped-def]
        attach(self, model, data, prefix)
        self.push_index = int(prefix.removeprefix("robot").rstrip("_"))
        self.push_left = 0

    def controlling(self, torques):  # type: ignore[no-untyped-def]
        control(self, torques)
        if self.push_left == 0:
            text = request.read().split()
            if not text or int(text[0]) != self.push_index:
                return
            _, joint, torque, cycles = text
            self.push_joint, self.push_torque = int(joint), float(torque)
            self.push_left = int(cycles)
        self._data.qfrc_applied[self._dof_addrs[self.push_joint]] += self.push_torque
        self.push_left -= 1
        if self.push_left == 0:
            request.write("")

    MujocoRobot._attach_to_scene = attaching  # type: ignore[method-assign]
    MujocoRobot._torque_control = controlling  # type: ignore[method-assign]
    franka_servers._serve(hosts)


if __name__ == "__main__":
    _serve(sys.argv[1:])
