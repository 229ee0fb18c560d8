"""Robot errors as messages an operator can act on, carrying the robot's own text.

franky raises libfranka's exception types (``NetworkException``, ``IncompatibleVersionException``,
``ControlException`` …); :func:`explain` turns one into a :class:`BackendError` that names the arm
and its host, quotes the robot, and says what to do next.
"""

from __future__ import annotations

from importlib import metadata

from dresscapture.errors import BackendError

RECOVER_HINT = (
    "clear the area around the arm, then run `dresscapture robot recover` (automatic error "
    "recovery) or press Recover in the app"
)


def franky_version() -> str:
    """Installed franky-control version, e.g. ``"2.0.0"``."""
    try:
        return metadata.version("franky-control")
    except metadata.PackageNotFoundError:  # pragma: no cover - it is a runtime dependency
        return "unknown"


def libfranka_version() -> str:
    """The libfranka bundled with the installed franky-control, e.g. ``"0.21.2"``: the version
    its wheel names the library by (``franky_control.libs/libfranka-<hash>.so.0.21.2``), which
    must match the robots' system version."""
    try:
        files = metadata.files("franky-control") or []
    except metadata.PackageNotFoundError:  # pragma: no cover - it is a runtime dependency
        return "unknown"
    for file in files:
        name = file.name
        if name.startswith("libfranka") and ".so." in name:
            return name.split(".so.", 1)[1]
    return "unknown"


def _kind(error: BaseException) -> str:
    return type(error).__name__


def explain_connect(error: BaseException, name: str, host: str) -> BackendError:
    """A failed connection to arm ``name`` at ``host``."""
    text = str(error).strip() or _kind(error)
    kind = _kind(error)
    if kind == "IncompatibleVersionException":
        return BackendError(
            f"arm {name!r} at {host}: the robot's server and this franky-control "
            f"{franky_version()} (libfranka) speak different protocol versions — the robot "
            f"said: {text}. Install the franky-control release whose libfranka matches the "
            "robot's system version (see Franka's FCI compatibility table), or update the robot"
        )
    if kind == "RealtimeException":
        return explain_realtime(text, name, host)
    if kind == "ConnectTimeout":
        return BackendError(
            f"arm {name!r} at {host}: {text}. It may be serving another client: close any "
            "other program connected to it (another dresscapture, a ROS node, a libfranka "
            "example), or wait until the robot has finished booting, then retry"
        )
    if kind == "NetworkException" or isinstance(error, OSError):
        return BackendError(
            f"cannot reach arm {name!r} at {host}: {text}. Check the host in the robot file, "
            "the network cable to the control box, that the robot is powered and unlocked, and "
            "that FCI is activated in Desk"
        )
    return BackendError(f"arm {name!r} at {host}: connection failed ({kind}): {text}")


#: What libfranka says when its thread may not run at realtime priority, and when the kernel is not
#: realtime (libfranka 0.21 ``src/robot_impl.cpp`` at connect, ``src/control_tools.cpp``; earlier
#: releases at a motion's start, ``src/control_loop.cpp``).
_NO_PRIORITY = (
    "unable to set realtime scheduling",
    "unable to get maximum possible thread priority",
)
_NO_RT_KERNEL = "does not have realtime capabilities"
_SIMULATED = 'For a simulated server only, set "realtime": false in the robot file'


def explain_realtime(text: str, name: str, host: str) -> BackendError:
    """libfranka refused to run without realtime scheduling: which of its two reasons, and the
    fix for each (docs/real-arms.md, "The workstation: real time and network")."""
    if any(reason in text for reason in _NO_PRIORITY):
        return BackendError(
            f"arm {name!r} at {host}: this process may not run at realtime priority ({text}). "
            "Give the user who runs dresscapture realtime permission: add it to the `realtime` "
            "group (`sudo usermod -a -G realtime $USER`), give that group `rtprio 99` and "
            "`memlock 102400` in /etc/security/limits.d/, then log in again — `ulimit -r` must "
            f"print 99 (docs/real-arms.md, the workstation, step 2). {_SIMULATED}"
        )
    if _NO_RT_KERNEL in text:
        return BackendError(
            f"arm {name!r} at {host}: the running kernel is not a realtime (PREEMPT_RT) kernel "
            f"({text}). Boot the PREEMPT_RT kernel — `uname -a` must name PREEMPT_RT and "
            "/sys/kernel/realtime must read 1 (docs/real-arms.md, the workstation, step 1; "
            f"Franka's installation guide). {_SIMULATED}"
        )
    return BackendError(
        f"arm {name!r} at {host}: libfranka needs realtime scheduling: {text}. Check both the "
        "PREEMPT_RT kernel and the realtime permission (docs/real-arms.md, the workstation, "
        f"steps 1 and 2). {_SIMULATED}"
    )


def explain_motion(error: BaseException, name: str, host: str) -> BackendError:
    """An error the robot reported during a motion (a reflex, a rejected command)."""
    text = str(error).strip() or _kind(error)
    if _kind(error) == "NetworkException":
        return explain_lost(name, host, text)
    if _kind(error) == "RealtimeException":
        return explain_realtime(text, name, host)
    return BackendError(f"arm {name!r} at {host} stopped: the robot said: {text}. {RECOVER_HINT}")


def explain_lost(name: str, host: str, detail: str) -> BackendError:
    """The connection to an arm was lost."""
    return BackendError(
        f"lost the connection to arm {name!r} at {host} ({detail}); both arms were stopped. "
        "Check the network cable and that the control box is on and not in an emergency stop, "
        "then run `dresscapture robot recover` to reconnect"
    )


def explain_stalled(name: str, host: str, detail: str) -> BackendError:
    """This program stopped reading arm ``name``'s state (its reader died or did not run) while
    the robot was still answering: a stall of the computer, not of the robot."""
    return BackendError(
        f"this computer stopped reading the state of arm {name!r} at {host} ({detail}) while "
        "the robot was still there: the program stalled, not the robot; both arms were "
        "stopped. Close what else loads the computer (see the real-time set-up in "
        "docs/real-arms.md), then run `dresscapture robot recover` to reconnect"
    )


def explain_frozen(report: str) -> BackendError:
    """The watchdog froze this program: nothing in it watched a running replay (see
    :mod:`~dresscapture.robots.franka.deadman`)."""
    return BackendError(
        f"{report}: the program stalled, not the robots; both arms were stopped. Close what "
        "else loads the computer (see the real-time set-up in docs/real-arms.md), then run "
        "`dresscapture robot recover` (the app: Recover arms) to reconnect"
    )


def explain_unwatched(seconds: float) -> BackendError:
    """The replay's watch stopped draining states while the arms moved
    (:meth:`~dresscapture.robots.franka.backend.FrankaBackend.watch_drains`)."""
    return BackendError(
        f"nothing in this program judged the running replay's states for {seconds * 1000:.0f} "
        "ms (the replay's watch hung or was starved of time) while the arms moved: the program "
        "stalled, not the robots; both arms were stopped. Close what else loads the computer "
        "(see the real-time set-up in docs/real-arms.md), then run `dresscapture robot recover` "
        "(the app: Recover arms) to reconnect"
    )


def is_preemption(error: BaseException) -> bool:
    """True for the exception libfranka raises when a motion was stopped by ``stop()``.

    Not for "preempted due to activated safety functions" (an emergency or user stop).
    """
    return "Move command preempted!" in str(error)


def planner_failed(error: BaseException) -> bool:
    """True for franky's trajectory planner failing inside a motion ("Motion planner failed
    with error code ..."); libfranka then ends the motion as ``robot.stop()`` does."""
    return "Motion planner failed" in str(error)


def ended_by_stop(error: BaseException) -> bool:
    """True for what a motion ends with once it was asked to stop: libfranka's preemption by
    ``stop()`` (:func:`is_preemption`), or franky's motion planner failing to plan a stop
    motion's ramp to rest ("Motion planner failed with error code ..."). In the second case
    libfranka ends the control loop and cancels the motion, so the arm stops as asked —
    without the ramp. Seen on franky-sim on a busy machine, where the simulated arm catches up
    on missed commands faster than the limits the stop is planned within.
    """
    return is_preemption(error) or planner_failed(error)
