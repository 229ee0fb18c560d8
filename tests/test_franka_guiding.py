"""Guiding on the simulated pair: a released arm is damped to rest by the robot's own loop.

The servers (:class:`tests.franka_push.PushSim`) push a joint of an arm as an operator's hand
would, then let go; the test follows the joint from the push's end until it stands.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from dresscapture.robots.base import Mode
from dresscapture.robots.franka import FrankaArmConfig, FrankaBackend, FrankaConfig
from dresscapture.robots.franka.config import GUIDING_DAMPING
from tests.franka_push import PushSim
from tests.franka_servers import HANG_GUARD, STALL_TIMEOUT, base_pose, steady_rate, wall_timeout

pytestmark = [pytest.mark.franky_sim, pytest.mark.timeout(HANG_GUARD)]

#: The push: joint 1 (the base's vertical axis, which gravity does not load) of arm 1, with a
#: torque above franky-sim's friction on it (``frictionloss`` 1.137 N m in its fr3.xml) for 300
#: of the arm's cycles, as a hand that swings the arm and lets go.
JOINT, TORQUE, CYCLES = 0, 4.0, 300
#: Below this speed the joint stands, rad/s.
AT_REST = 0.005


@pytest.fixture(scope="module")
def push_pair():
    sim = PushSim()
    sim.start()
    yield sim
    sim.kill()


def config(hosts, damping) -> FrankaConfig:
    arms = tuple(
        FrankaArmConfig(name=name, host=host, base_pose=base_pose(i))
        for i, (name, host) in enumerate(zip(("left", "right"), hosts, strict=True))
    )
    return FrankaConfig(
        arms=arms, realtime=False, stall_timeout=STALL_TIMEOUT, guiding_damping=damping
    )


def released(sim: PushSim, damping) -> dict[str, float]:
    """Push arm 1's joint in guiding and follow it after the push: its speed when let go,
    rad/s, how far it went on, rad, and how long it took to stand, s (robot time); with the
    commanded torque's largest error against ``-damping * dq`` while it coasted, N m."""
    backend = FrankaBackend(config(sim.hosts, damping))
    with backend:
        steady_rate(backend)
        backend.set_mode(Mode.GUIDING, [0])
        robot = backend._arms[0].robot
        backend.drain(timeout=0.0)
        sim.push(0, JOINT, TORQUE, CYCLES)
        deadline = time.monotonic() + wall_timeout(backend, 10.0)
        states = []
        torque_error = 0.0
        while time.monotonic() < deadline:
            time.sleep(0.02)
            states += backend.drain(timeout=0.1)
            if sim.pushing():
                continue
            franky_state = robot.state  # the commanded torque (libfranka's tau_J_d) and dq
            torque_error = max(
                torque_error,
                abs(franky_state.tau_J_d[JOINT] + damping[JOINT] * franky_state.dq[JOINT]),
            )
            if abs(states[-1].arms[0].dq[JOINT]) < AT_REST and len(states) > CYCLES + 100:
                break
        backend.set_mode(Mode.HOLD)
    del robot
    t = np.array([s.time for s in states])
    q = np.array([s.arms[0].q[JOINT] for s in states])
    dq = np.array([s.arms[0].dq[JOINT] for s in states])
    assert abs(dq[-1]) < AT_REST, f"still turning at {dq[-1]:.3f} rad/s after {t[-1] - t[0]:.1f} s"
    end = int(np.argmax(np.abs(dq)))  # the push's end: the fastest the joint turned
    rest = end + int(np.argmax(np.abs(dq[end:]) < AT_REST))
    return {
        "speed": float(abs(dq[end])),
        "travel": float(abs(q[rest] - q[end])),
        "stop_time": float(t[rest] - t[end]),
        "torque_error": float(torque_error),
    }


def test_a_released_arm_is_damped_to_rest_in_guiding(push_pair):
    damped = released(push_pair, GUIDING_DAMPING)
    floating = released(push_pair, (0.0,) * 7)
    print(f"damped {damped}\nundamped {floating}")
    # The robot's loop commanded the damping torque: -damping * dq, from the motion's own loop.
    assert damped["torque_error"] < 0.05 + 0.05 * GUIDING_DAMPING[JOINT] * damped["speed"]
    assert floating["torque_error"] < 0.05
    # After the same push, the damped joint comes to rest in a fraction of the distance the
    # undamped one (slowed by franky-sim's joint friction alone) coasts on.
    assert damped["speed"] > 0.1 and floating["speed"] > 0.1
    assert damped["travel"] < 0.5 * floating["travel"]
