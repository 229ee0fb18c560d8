"""The backend protocol's value types and context-manager contract."""

from __future__ import annotations

import numpy as np
import pytest

from dresscapture.errors import BackendError, NotConnectedError
from dresscapture.robots.base import ArmInfo, Backend, BackendInfo, Gripper, Mode, TimedPath


def test_timed_path_validates_shapes_and_times():
    times = np.linspace(0.0, 2.0, 5)
    path = TimedPath(times=times, positions=np.zeros((2, 5, 3)), arms=(0, 1))
    assert path.duration == 2.0
    assert path.positions_of(1).shape == (5, 3)
    with pytest.raises(KeyError):
        TimedPath(times=times, positions=np.zeros((1, 5, 3)), arms=(0,)).positions_of(1)
    with pytest.raises(ValueError, match="shape"):
        TimedPath(times=times, positions=np.zeros((2, 4, 3)), arms=(0, 1))
    with pytest.raises(ValueError, match="start at 0"):
        TimedPath(times=times + 1, positions=np.zeros((2, 5, 3)), arms=(0, 1))
    with pytest.raises(ValueError, match="start at 0"):
        TimedPath(times=np.array([0, 1, 1, 2, 3.0]), positions=np.zeros((1, 5, 3)), arms=(0,))
    with pytest.raises(ValueError, match="finite"):
        bad = np.zeros((1, 5, 3))
        bad[0, 2, 1] = np.nan
        TimedPath(times=times, positions=bad, arms=(0,))
    with pytest.raises(ValueError, match="arms"):
        TimedPath(times=times, positions=np.zeros((2, 5, 3)), arms=(0, 0))
    with pytest.raises(ValueError, match="quaternions"):
        TimedPath(
            times=times, positions=np.zeros((1, 5, 3)), arms=(0,), orientations=np.ones((1, 5, 4))
        )
    joints = np.zeros((1, 5, 7))
    path = TimedPath(times=times, positions=np.zeros((1, 5, 3)), arms=(0,), joints=joints.tolist())
    assert path.joints is not None and path.joints.dtype == np.float64
    with pytest.raises(ValueError, match=r"joints must have shape \(1, 5, 7\)"):
        TimedPath(times=times, positions=np.zeros((1, 5, 3)), arms=(0,), joints=joints[..., :6])
    joints[0, 3, 2] = np.inf
    with pytest.raises(ValueError, match="joints must be finite"):
        TimedPath(times=times, positions=np.zeros((1, 5, 3)), arms=(0,), joints=joints)


def test_arm_info_rejects_a_bad_base_pose():
    with pytest.raises(ValueError, match="base_pose"):
        ArmInfo(name="left", base_pose=np.eye(3))


class _Recorder(Backend):
    """A minimal backend used to check the base class's own behaviour (not a robot)."""

    def __init__(self, fail_stop: bool = False):
        self._connected = False
        self.fail_stop = fail_stop
        self.calls: list[str] = []

    info = BackendInfo(kind="synthetic", control_rate_hz=1000.0, arms=(), library="none")
    connected = property(lambda self: self._connected)
    arm_modes = property(lambda self: (Mode.IDLE, Mode.IDLE))

    def connect(self):
        self._connected = True
        self.calls.append("connect")

    def close(self):
        self._connected = False
        self.calls.append("close")

    def stop(self):
        self.calls.append("stop")
        if self.fail_stop:
            raise BackendError("stop failed")

    def read_state(self):
        self.require_connected()

    def drain(self, timeout=0.1):
        return []

    def set_mode(self, mode, arms=None):
        pass

    def follow(self, path):
        pass

    def motion_finished(self):
        return True

    def gripper(self, arm, command: Gripper):
        return True


def test_context_manager_stops_and_closes():
    backend = _Recorder()
    with backend as b:
        assert b is backend and backend.connected
    assert backend.calls == ["connect", "stop", "close"]
    with pytest.raises(NotConnectedError, match="not connected"):
        backend.read_state()


def test_exit_never_hides_the_error_that_caused_it():
    backend = _Recorder(fail_stop=True)
    with pytest.raises(RuntimeError, match="original"), backend:
        raise RuntimeError("original")
    assert backend.calls == ["connect", "stop", "close"]
    with pytest.raises(BackendError, match="stop failed"), _Recorder(fail_stop=True):
        pass


def test_guiding_by_targets_is_refused_by_default():
    with pytest.raises(BackendError, match="guided by hand"):
        _Recorder().guide({0: np.zeros(3)})
