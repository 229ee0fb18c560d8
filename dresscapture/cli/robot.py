"""``dresscapture robot``: the real FR3 pair — write the robot file, check, calibrate, recover.

Example::

    $ dresscapture robot init robots.json --hosts 172.16.0.2 172.16.1.2
    $ dresscapture robot check --robots robots.json
    $ dresscapture robot calibrate --robots robots.json     # touch 3 points with both arms
    $ dresscapture robot keypoints --robots robots.json --out keypoints.json
    $ dresscapture robot recover --robots robots.json       # automatic error recovery
    $ dresscapture robot validate --robots robots.json      # before a session: the arms move
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from dresscapture.calibration import save_calibration, three_point_calibration
from dresscapture.capture.touch import capture_points, touch
from dresscapture.errors import BackendError
from dresscapture.robots.base import Backend, Mode, arm_label

if TYPE_CHECKING:  # the Franka backend loads only when a command opens the arms
    from dresscapture.robots.franka import FrankaBackend
    from dresscapture.robots.franka.robot_file import RobotFile

_log = logging.getLogger(__name__)


def add_robot_file_argument(parser: argparse.ArgumentParser) -> None:
    """``--robots PATH`` and ``--no-realtime``, shared by every command that opens the arms."""
    parser.add_argument(
        "--robots",
        "--robot-file",
        dest="robots",
        type=Path,
        default=Path("robots.json"),
        help="robot file (see `robot init`)",
    )
    parser.add_argument(
        "--no-realtime",
        action="store_true",
        help="do not require a realtime kernel (simulated servers only)",
    )


def open_pair(
    args: argparse.Namespace, *, require_calibration: bool = True
) -> tuple[FrankaBackend, RobotFile]:
    """The :class:`FrankaBackend` and robot file named by ``args`` (not connected yet)."""
    from dresscapture.capture import raise_process_priority
    from dresscapture.robots.franka import FrankaBackend
    from dresscapture.robots.franka.robot_file import load_robot_file
    from dresscapture.robots.franka.validation_report import reports_folder

    # Every thread of a process driving the arms at raised priority (where permitted): one
    # holding the interpreter lock at normal priority would hold up the 1 kHz state readers.
    raise_process_priority()
    robot_file = load_robot_file(args.robots, require_calibration=require_calibration)
    for note in robot_file.notes:
        _log.warning("%s", note)
    config = robot_file.config
    if args.no_realtime:
        config = replace(config, realtime=False)
    backend = FrankaBackend(config)
    backend.reports = reports_folder(robot_file.path)  # sessions name the newest report
    return backend, robot_file


def _init(args: argparse.Namespace) -> int:
    from dresscapture.robots.franka.robot_file import write_template

    hosts = (args.hosts[0], args.hosts[1]) if args.hosts else None
    path = write_template(args.path, hosts)
    print(f"wrote {path}; edit the hosts, then run `dresscapture robot check --robots {path}`")
    return 0


def _check(args: argparse.Namespace) -> int:
    backend, robot_file = open_pair(args, require_calibration=False)
    if args.home:
        backend = type(backend)(replace(backend.config, home_hands=True))
    if not robot_file.calibrated:
        print(f"note: no calibration at {robot_file.calibration_path} (base poses = identity)")
    with backend:
        info = backend.info
        print(f"connected: {info.library}, {info.control_rate_hz:.0f} Hz")
        state = backend.read_state()
        for arm, (arm_info, arm_state) in enumerate(zip(info.arms, state.arms, strict=True)):
            host = info.extra.get(f"arm{arm}.host", "?")
            print(
                f"{arm_label(arm)} {arm_info.name!r} at {host}: q = "
                f"{np.round(arm_state.q, 3).tolist()} "
                f"rad, end effector at {np.round(arm_state.ee_position, 3).tolist()} m (world), "
                f"gripper {arm_state.gripper_width * 1000:.1f} mm"
            )
        backend.drain(timeout=0.0)
        time.sleep(args.seconds)
        states = backend.drain(timeout=0.0)
        if len(states) < 2:
            raise BackendError("no states arrived during the check; see `robot recover`")
        seq = np.array([s.seq for s in states])
        span = seq[-1] - seq[0] + 1
        print(
            f"state stream: {len(states)} of {span} control cycles in {args.seconds:.1f} s "
            f"({100 * len(states) / span:.1f} %), largest gap {int(np.diff(seq).max())} cycles"
        )
        if any(v == "no" for k, v in backend.info.extra.items() if k.endswith("reader_realtime")):
            print(
                "warning: the state readers run without realtime priority, so a busy computer "
                "makes them miss control cycles; set up the realtime group and its rtprio limit "
                "(docs/real-arms.md, real-time set-up)"
            )
    return 0


def _calibrate(
    args: argparse.Namespace, wait: Callable[[Backend, int, int], None] | None = None
) -> int:
    """Three-point calibration; ``wait(backend, point, arm)`` replaces the Enter prompt."""
    backend, robot_file = open_pair(args, require_calibration=False)
    names = [a.name for a in robot_file.config.arms]

    def ask(point: int, arm: int) -> None:
        input(f"point {point + 1}: hold the tool tip of arm {names[arm]!r} on it, press Enter ")

    with backend:
        backend.set_mode(Mode.GUIDING)
        print("Both arms are in guiding mode. Mark three points at least 5 cm apart, not on a")
        print("line, that both tool tips can reach. Touch them in the same order with each arm.")
        touched = capture_points(
            backend,
            robot_file.tool_offset,
            ask if wait is None else (lambda point, arm: wait(backend, point, arm)),
        )
        backend.set_mode(Mode.HOLD)
    calibration = three_point_calibration(touched, names)
    save_calibration(robot_file.calibration_path, calibration)
    print(
        f"wrote {robot_file.calibration_path}: the arms agree to "
        f"{calibration.residual * 1000:.2f} mm"
    )
    for name, pose in zip(names, calibration.base_poses, strict=True):
        print(f"  {name}: base at {np.round(pose[:3, 3], 4).tolist()} m (world)")
    return 0


def arm_number(text: str) -> int:
    """``--arm 1`` or ``--arm 2`` (the paper's numbering) as the 0-based index the code uses."""
    if text not in ("1", "2"):
        raise argparse.ArgumentTypeError(f"arms are 1 and 2, got {text!r}")
    return int(text) - 1


def _keypoints(args: argparse.Namespace, wait: Callable[[Backend, str], None] | None = None) -> int:
    """Touch wrist, elbow and shoulder with one arm; ``wait(backend, name)`` replaces Enter."""
    from dresscapture.geometry import KEYPOINT_NAMES, DressingFrame, elbow_angle

    backend, robot_file = open_pair(args)
    name_of = robot_file.config.arms[args.arm].name
    points: dict[str, list[float]] = {}

    def ask(_: Backend, keypoint: str) -> None:
        input(f"hold the tool tip of arm {name_of!r} on the person's {keypoint}, press Enter ")

    with backend:
        backend.set_mode(Mode.GUIDING)
        for keypoint in KEYPOINT_NAMES:
            (wait or ask)(backend, keypoint)
            world, _ = touch(backend, args.arm, robot_file.tool_offset)
            points[keypoint] = world.tolist()
            print(f"  {keypoint}: {np.round(world, 4).tolist()} m (world)")
        backend.set_mode(Mode.HOLD)
    wrist, elbow, shoulder = (np.array(points[k]) for k in KEYPOINT_NAMES)
    DressingFrame.from_keypoints(wrist, elbow, shoulder)  # refuses degenerate keypoints
    args.out.write_text(json.dumps(points, indent=2) + "\n")
    angle = np.rad2deg(elbow_angle(wrist, elbow, shoulder))
    print(f"wrote {args.out}: elbow angle {angle:.1f} deg")
    return 0


def _recover(args: argparse.Namespace) -> int:
    backend, _ = open_pair(args, require_calibration=False)
    with backend:
        backend.recover()
        print("automatic error recovery done; both arms report no errors")
    return 0


#: ``robot validate``'s checks in the order they run: ``validation_records.CHECKS``, named here
#: so that building the parser does not load the Franka backend.
VALIDATION_CHECKS = ("communication", "stop", "reflex", "grasp", "drift")
#: ``ask(backend, step, text)`` of ``robot validate``: returns once the operator did ``text``.
Ask = Callable[[Backend, str, str], None]


def _ask_at_terminal(_: Backend, step: str, text: str) -> None:
    input(f"{text}; press Enter (Ctrl+C stops the arms and ends the validation) ")


def _validate(args: argparse.Namespace, ask: Ask | None = None) -> int:
    """The checks of the pair before a session; ``ask(backend, step, text)`` replaces the
    Enter prompts. Exit status 1 when any check failed."""
    import datetime as dt

    from dresscapture.replay.validation_run import ValidationSettings, run_checks
    from dresscapture.robots.franka.messages import libfranka_version
    from dresscapture.robots.franka.validation_report import (
        PairArm,
        ValidationReport,
        reports_folder,
        write_report,
    )

    settings = ValidationSettings(
        seconds=args.seconds,
        speed=args.speed,
        stop_distance=args.stop_distance,
        push_seconds=args.push_seconds,
        drift_seconds=args.drift_seconds,
    )
    checks = args.only or [c for c in VALIDATION_CHECKS if c not in (args.skip or [])]
    backend, robot_file = open_pair(args, require_calibration=False)
    out = args.out or reports_folder(robot_file.path)
    print("The arms will move, slowly, one at a time; you are asked before each step.")
    print("Keep the external activation devices in hand and no one between the arms.")
    with backend:
        started = dt.datetime.now(dt.UTC)
        backend.set_mode(Mode.HOLD)
        results, skipped = run_checks(backend, checks, ask or _ask_at_terminal, settings)
        library = backend.info.library
    report = ValidationReport(
        created_at=started,
        robot_file=str(robot_file.path.resolve()),
        arms=tuple(PairArm(a.name, a.host) for a in robot_file.config.arms),
        library=library,
        libfranka=libfranka_version(),
        results=tuple(results),
        skipped=tuple(skipped),
        settings=settings.as_dict(),
    )
    path = write_report(report, out)
    for result in results:
        print("\n".join(result.lines()))
    for skip in skipped:
        where = "" if skip.arm is None else f", {arm_label(skip.arm)}"
        print(f"SKIP {skip.check}{where}: {skip.reason}")
    failed = report.failed
    if failed:
        print(f"{len(failed)} of {len(results)} checks failed: {'; '.join(failed)}")
    else:
        print(f"all {len(results)} checks passed")
    print(f"wrote {path}")
    return 0 if report.passed else 1


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``robot`` command and its sub-commands."""
    parser = subparsers.add_parser(
        "robot", help="the real FR3 pair: check, calibrate, recover, validate"
    )
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)

    init = actions.add_parser("init", help="write a robot file to edit")
    init.add_argument("path", type=Path, nargs="?", default=Path("robots.json"))
    init.add_argument("--hosts", nargs=2, metavar=("LEFT", "RIGHT"), help="the arms' FCI hosts")
    init.set_defaults(func=_init)

    check = actions.add_parser("check", help="connect to both arms and show their state")
    add_robot_file_argument(check)
    check.add_argument("--seconds", type=float, default=1.0, help="how long to watch the stream")
    check.add_argument(
        "--home",
        action="store_true",
        help="home both hands first (the fingers close and open fully: keep hands away), so "
        "that they measure their stroke again",
    )
    check.set_defaults(func=_check)

    calibrate = actions.add_parser(
        "calibrate", help="three-point calibration: touch the same 3 points with both arms"
    )
    add_robot_file_argument(calibrate)
    calibrate.set_defaults(func=_calibrate)

    keypoints = actions.add_parser(
        "keypoints", help="touch the person's wrist, elbow and shoulder with one arm"
    )
    add_robot_file_argument(keypoints)
    keypoints.add_argument(
        "--arm",
        type=arm_number,
        default=0,
        metavar="{1,2}",
        help="touching arm, 1 or 2 as in the paper (default 1)",
    )
    keypoints.add_argument("--out", type=Path, default=Path("keypoints.json"))
    keypoints.set_defaults(func=_keypoints)

    recover = actions.add_parser("recover", help="automatic error recovery (after a reflex)")
    add_robot_file_argument(recover)
    recover.set_defaults(func=_recover)

    validate = actions.add_parser(
        "validate",
        help="before a session, at low speed: communication, stop, reflex, grasp and drift "
        "checks, written to a dated report (the arms move; exit status 1 if a check failed)",
    )
    add_robot_file_argument(validate)
    which = validate.add_mutually_exclusive_group()
    which.add_argument(
        "--skip",
        nargs="+",
        choices=VALIDATION_CHECKS,
        metavar="CHECK",
        help=f"leave these checks out ({', '.join(VALIDATION_CHECKS)})",
    )
    which.add_argument(
        "--only",
        nargs="+",
        choices=VALIDATION_CHECKS,
        metavar="CHECK",
        help="run only these checks",
    )
    validate.add_argument(
        "--seconds",
        type=float,
        default=10.0,
        help="communication: how long both arms hold, s (default 10, as "
        "libfranka's communication_test)",
    )
    validate.add_argument(
        "--speed",
        type=float,
        default=0.05,
        help="stop: the move's speed cap, m/s (default 0.05, at most 0.1)",
    )
    validate.add_argument(
        "--stop-distance",
        type=float,
        default=0.05,
        help="stop: the move's length, m, stopped half-way (default 0.05)",
    )
    validate.add_argument(
        "--push-seconds",
        type=float,
        default=10.0,
        help="reflex: how long to wait for the push, s (default 10)",
    )
    validate.add_argument(
        "--drift-seconds",
        type=float,
        default=5.0,
        help="drift: how long the released arm is watched, s (default 5)",
    )
    validate.add_argument(
        "--out",
        type=Path,
        help="folder of the report (default: robot-reports/ next to the robot "
        "file, beside its calibration, where every recording with that robot "
        "file looks for the newest report)",
    )
    validate.set_defaults(func=_validate)
