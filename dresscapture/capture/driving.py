"""Stepping a :class:`~dresscapture.robots.base.Driver` inside the recording loop."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, cast

from dresscapture.capture.config import ScriptedDriver
from dresscapture.robots.base import Driver, RobotState


@dataclass(frozen=True)
class DriverStep:
    """What one step of a driver asked for."""

    targets: Mapping[int, Any] | None
    """Guiding targets per arm, or None when the driver finished."""
    touching: tuple[str, int] | None = None
    """``(keypoint, arm)`` a scripted driver rests on now."""
    demonstrating: bool | None = None
    """The new value when a scripted driver started or ended its demonstration, else None."""


class DrivenArms:
    """One driver and what it reported last (used by the capture thread only)."""

    def __init__(self, driver: Driver) -> None:
        self.driver = driver
        self._scripted = isinstance(driver, ScriptedDriver)  # checked once: the check is slow
        self._demonstrating = False

    def step(self, state: RobotState) -> DriverStep:
        targets = self.driver.step(state)
        if not self._scripted:
            return DriverStep(targets)
        scripted = cast(ScriptedDriver, self.driver)
        demonstrating = scripted.demonstrating()
        changed = demonstrating if demonstrating != self._demonstrating else None
        self._demonstrating = demonstrating
        return DriverStep(targets, scripted.touching(), changed)
