"""Robot backends behind one protocol (:mod:`dresscapture.robots.base`).

Backends load lazily — importing this package imports neither MuJoCo nor Franka's bindings.
"""

from dresscapture.robots.base import (
    ARM_DOF,
    N_ARMS,
    ArmInfo,
    ArmState,
    Backend,
    BackendInfo,
    Driver,
    GarmentState,
    Gripper,
    Mode,
    RobotState,
    TimedPath,
)

__all__ = [
    "ARM_DOF",
    "N_ARMS",
    "ArmInfo",
    "ArmState",
    "Backend",
    "BackendInfo",
    "Driver",
    "GarmentState",
    "Gripper",
    "Mode",
    "RobotState",
    "TimedPath",
]
