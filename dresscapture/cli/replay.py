"""``dresscapture replay``: preview and execute a generated path on a backend, with safety.

The path comes from a trained policy and the person's keypoints; ``--preview`` (the default)
plans and checks it and prints the planned duration and the closest approach to every limit
without moving anything; ``--run`` executes it after the preview, on both arms (or arm 0 alone
with ``--single-arm``). Ctrl+C during the run stops both arms.

Example::

    $ dresscapture replay --policy models/tight.policy --keypoints keypoints.json \\
          --robots robots.json --preview
    $ dresscapture replay --policy models/tight.policy --keypoints keypoints.json \\
          --robots robots.json --run --speed 0.08 --store sessions
"""

from __future__ import annotations

import argparse
import contextlib
import json
import threading
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from dresscapture.cli.robot import add_robot_file_argument, open_pair
from dresscapture.errors import DresscaptureError
from dresscapture.replay import (
    DEFAULT_SPEED_CAP,
    HARD_MAX_SPEED,
    Replay,
    ReplayResult,
    SafetyLimits,
    Workspace,
    plan_replay,
)
from dresscapture.replay.recording import ReplayRecording
from dresscapture.session.records import Garment, TrialInfo
from dresscapture.session.store import SessionStore

KEYPOINTS = ("wrist", "elbow", "shoulder")


def read_keypoints(path: Path) -> tuple[NDArray[np.float64], ...]:
    """``(wrist, elbow, shoulder)`` from a JSON file ``{"wrist": [x, y, z], ...}`` (world, m)."""
    try:
        document = json.loads(Path(path).read_text())
        points = tuple(np.asarray(document[name], dtype=np.float64) for name in KEYPOINTS)
    except FileNotFoundError as error:
        raise DresscaptureError(f"no keypoints file at {path}") from error
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise DresscaptureError(
            f"keypoints file {path} must hold {{'wrist': [x, y, z], 'elbow': ..., "
            f"'shoulder': ...}} in metres: {error}"
        ) from error
    for name, point in zip(KEYPOINTS, points, strict=True):
        if point.shape != (3,) or not np.all(np.isfinite(point)):
            raise DresscaptureError(f"keypoint {name!r} in {path} must be three finite numbers")
    return points


def describe(result: ReplayResult) -> list[str]:
    """What the operator sees after a run."""
    lines = [f"replay {result.reason.value}: {result.message}"]
    if result.times.size:
        lines.append(f"executed {result.times[-1]:.2f} s, {result.times.size} control cycles")
    for arm, speed, deviation in zip(
        result.arms, result.peak_speed, result.max_deviation, strict=True
    ):
        lines.append(
            f"arm {arm}: peak measured speed {speed:.3f} m/s, largest deviation from the plan "
            f"{deviation * 100:.1f} cm"
        )
    if result.stop_latency is not None:
        lines.append(f"stop reached both arms' controllers in {result.stop_latency * 1e3:.1f} ms")
    return lines


def _replay(args: argparse.Namespace) -> int:
    from dresscapture.policy import BimanualPolicy

    wrist, elbow, shoulder = read_keypoints(args.keypoints)
    policy = BimanualPolicy.load(args.policy)
    generated = policy.generate(wrist, elbow, shoulder, n=args.points, single_arm=args.single_arm)
    for warning in generated.warnings:
        print(f"warning: {warning}")
    workspace = Workspace.around(np.stack([wrist, elbow, shoulder]), padding=args.padding)
    limits = SafetyLimits(speed_cap=args.speed, workspace=workspace)
    arms = (0,) if args.single_arm else (0, 1)
    backend, _ = open_pair(args)
    with backend:
        plan = plan_replay(
            generated.positions,
            backend.read_state(),
            backend.info.arms,
            limits,
            arms=arms,
            covariances=generated.position_covariances,
        )
        for line in plan.preview.lines():
            print(line)
        if not args.run:
            print("preview only: nothing moved (use --run to execute)")
            return 0
        if not args.yes and input("type 'yes' to move the arms: ").strip() != "yes":
            print("not confirmed: nothing moved")
            return 1
        with contextlib.ExitStack() as stack:
            on_states = None
            recording: ReplayRecording | None = None
            if args.store is not None:
                trial = TrialInfo(
                    garment=Garment(kind=args.garment, armscye_circumference=args.armscye),
                    operator=args.operator,
                )
                recording = stack.enter_context(
                    ReplayRecording(SessionStore(args.store), backend, trial)
                )
                recording.start(plan.path)
                on_states = recording.write_states
            result = _run(Replay(backend, plan, on_states=on_states))
            if recording is not None:
                recording.finish(result.reason, result.message)
                print(f"recorded {recording.path}")
    for line in describe(result):
        print(line)
    return 0 if result.ok else 3


def _run(replay: Replay) -> ReplayResult:
    """Run ``replay`` in a thread; Ctrl+C stops both arms."""
    results: list[ReplayResult] = []
    errors: list[BaseException] = []

    def run() -> None:
        try:
            results.append(replay.run())
        except BaseException as error:  # shown in the main thread
            errors.append(error)

    worker = threading.Thread(target=run, name="replay")
    worker.start()
    try:
        while worker.is_alive():
            worker.join(timeout=0.1)
    except KeyboardInterrupt:
        replay.stop()
        worker.join()
    if errors:
        raise errors[0]
    return results[0]


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``replay`` command."""
    parser = subparsers.add_parser(
        "replay", help="preview or run a generated path on the arms, under the safety limits"
    )
    parser.add_argument("--policy", type=Path, required=True, help="trained policy file")
    parser.add_argument(
        "--keypoints", type=Path, required=True, help="JSON with wrist, elbow, shoulder (world, m)"
    )
    add_robot_file_argument(parser)
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--preview", action="store_true", help="plan and check only (default)")
    mode.add_argument("--run", action="store_true", help="execute after the preview")
    parser.add_argument(
        "--speed",
        type=float,
        default=DEFAULT_SPEED_CAP,
        help=f"Cartesian speed cap, m/s (default {DEFAULT_SPEED_CAP}, at most {HARD_MAX_SPEED})",
    )
    parser.add_argument("--single-arm", action="store_true", help="arm 0 only (the baseline)")
    parser.add_argument("--points", type=int, default=200, help="samples of the generated path")
    parser.add_argument(
        "--padding", type=float, default=0.35, help="workspace box around the keypoints, m"
    )
    parser.add_argument("--yes", action="store_true", help="do not ask before moving")
    parser.add_argument("--store", type=Path, help="record the run as a session in this store")
    parser.add_argument("--garment", choices=("tight", "loose"), default="tight")
    parser.add_argument("--armscye", type=float, default=0.30, help="armscye circumference, m")
    parser.add_argument("--operator", default="", help="who ran it (session metadata)")
    parser.set_defaults(func=_replay)
