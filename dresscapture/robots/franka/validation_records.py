"""The records ``dresscapture robot validate`` writes: each check's values judged against limits.

A :class:`CheckResult` is one check on one arm: :class:`Criterion` values, each measured with
its unit and judged against a limit whose source it names, :class:`Quantity` values reported
beside them, and a message saying what was seen and, on failure, what to do. Plain data,
written to and read from JSON (:mod:`~dresscapture.robots.franka.validation_report`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from dresscapture.robots.base import arm_label

#: The checks, in the order they run.
CHECKS = ("communication", "stop", "reflex", "grasp", "drift")


@dataclass(frozen=True)
class Criterion:
    """One measured value judged against a limit.

    Attributes
    ----------
    quantity : str
        What was measured, e.g. ``"longest run of missed states"``.
    measured : float or None
        The value, in ``unit``; None when it could not be measured (which fails).
    unit : str
        ``"m"``, ``"m/s"``, ``"cycles"``, ``""`` for shares and counts.
    limit : float
        The limit, in ``unit``.
    bound : {"max", "min"}
        Whether ``limit`` is the largest or the smallest value that passes.
    source : str
        Where the limit comes from.
    """

    quantity: str
    measured: float | None
    unit: str
    limit: float
    bound: Literal["max", "min"]
    source: str

    def __post_init__(self) -> None:
        if self.bound not in ("max", "min"):
            raise ValueError(f"bound must be 'max' or 'min', got {self.bound!r}")
        if self.measured is not None:
            if not math.isfinite(self.measured):
                raise ValueError(f"{self.quantity}: measured {self.measured} is not finite")
            object.__setattr__(self, "measured", float(self.measured))
        if not math.isfinite(self.limit):
            raise ValueError(f"{self.quantity}: limit {self.limit} is not finite")
        object.__setattr__(self, "limit", float(self.limit))

    @property
    def passed(self) -> bool:
        if self.measured is None:
            return False
        return self.measured <= self.limit if self.bound == "max" else self.measured >= self.limit

    def describe(self) -> str:
        """E.g. ``"stop distance 1.2 mm (at most 2.9 mm)"``."""
        word = "at most" if self.bound == "max" else "at least"
        limit = _show(self.limit, self.unit)
        return f"{self.quantity} {_show(self.measured, self.unit)} ({word} {limit})"

    def to_dict(self) -> dict[str, Any]:
        return {
            "quantity": self.quantity,
            "measured": self.measured,
            "unit": self.unit,
            "limit": self.limit,
            "bound": self.bound,
            "source": self.source,
            "passed": self.passed,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Criterion:
        return cls(
            quantity=str(data["quantity"]),
            measured=None if data["measured"] is None else float(data["measured"]),
            unit=str(data["unit"]),
            limit=float(data["limit"]),
            bound=data["bound"],
            source=str(data["source"]),
        )


@dataclass(frozen=True)
class Quantity:
    """A value measured and reported, not judged: ``value`` in ``unit`` (None: not measured)."""

    name: str
    value: float | None
    unit: str

    def __post_init__(self) -> None:
        if self.value is not None:
            if not math.isfinite(self.value):
                raise ValueError(f"{self.name}: {self.value} is not finite")
            object.__setattr__(self, "value", float(self.value))

    def describe(self) -> str:
        return f"{self.name} {_show(self.value, self.unit)}"

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "value": self.value, "unit": self.unit}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Quantity:
        value = data["value"]
        return cls(str(data["name"]), None if value is None else float(value), str(data["unit"]))


@dataclass(frozen=True)
class CheckResult:
    """The outcome of one check on one arm.

    ``passed`` is True when the check ran to its end (``error`` is None) and every criterion
    passed; ``message`` says what was seen, and on failure what to do.
    """

    check: str
    arm: int
    criteria: tuple[Criterion, ...]
    message: str
    measured: tuple[Quantity, ...] = ()
    error: str | None = None
    """The robot's or the program's error that ended the check early, if any."""

    def __post_init__(self) -> None:
        if self.check not in CHECKS:
            raise ValueError(f"check must be one of {CHECKS}, got {self.check!r}")
        object.__setattr__(self, "criteria", tuple(self.criteria))
        object.__setattr__(self, "measured", tuple(self.measured))

    @property
    def passed(self) -> bool:
        return self.error is None and bool(self.criteria) and all(c.passed for c in self.criteria)

    @property
    def title(self) -> str:
        return f"{self.check}, {arm_label(self.arm)}"

    def lines(self) -> list[str]:
        """The result as a person reads it: a verdict line, then one line per value."""
        out = [f"{'PASS' if self.passed else 'FAIL'} {self.title}: {self.message}"]
        out += [f"    {'ok  ' if c.passed else 'FAIL'} {c.describe()}" for c in self.criteria]
        out += [f"         {q.describe()}" for q in self.measured]
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "check": self.check,
            "arm": self.arm,
            "passed": self.passed,
            "message": self.message,
            "error": self.error,
            "criteria": [c.to_dict() for c in self.criteria],
            "measured": [q.to_dict() for q in self.measured],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CheckResult:
        result = cls(
            check=str(data["check"]),
            arm=int(data["arm"]),
            criteria=tuple(Criterion.from_dict(c) for c in data["criteria"]),
            message=str(data["message"]),
            measured=tuple(Quantity.from_dict(q) for q in data["measured"]),
            error=None if data.get("error") is None else str(data["error"]),
        )
        if "passed" in data and bool(data["passed"]) != result.passed:
            raise ValueError(
                f"{result.title}: the file says passed={data['passed']}, but its values say "
                f"{result.passed}"
            )
        return result


def failed_run(check: str, arm: int, error: str, what_to_do: str) -> CheckResult:
    """A check that an error ended before it could be judged."""
    return CheckResult(check, arm, (), f"did not finish: {error}. {what_to_do}", error=error)


_SCALE = {"m": (1000.0, "mm"), "m/s": (1000.0, "mm/s")}


def _show(value: float | None, unit: str) -> str:
    if value is None:
        return "not measured"
    scale, shown = _SCALE.get(unit, (1.0, unit))
    text = f"{value * scale:.3g}" if unit not in ("", "cycles") else f"{value:.4g}"
    return f"{text} {shown}".rstrip()
