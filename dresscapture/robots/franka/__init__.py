"""The real FR3 pair through franky (``franky-control``): :class:`FrankaBackend`.

* :mod:`~dresscapture.robots.franka.config` — hosts, base poses, guiding, gripper settings.
* :mod:`~dresscapture.robots.franka.arm` — one arm: connection, state reader, motions, hand.
* :mod:`~dresscapture.robots.franka.backend` — both arms behind the backend protocol.
* :mod:`~dresscapture.robots.franka.messages` — robot errors as actionable messages.

franky itself is imported only when an arm connects.
"""

from dresscapture.robots.franka.backend import FrankaBackend
from dresscapture.robots.franka.config import FrankaArmConfig, FrankaConfig
from dresscapture.robots.franka.stopper import StopReport

__all__ = ["FrankaArmConfig", "FrankaBackend", "FrankaConfig", "StopReport"]
