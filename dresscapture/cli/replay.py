"""``dresscapture replay``: preview and execute a generated path on a backend, with safety.

The path comes from a trained policy and the person's keypoints; ``--preview`` (the default)
plans and checks it and prints the planned duration and the closest approach to every limit
without moving anything; ``--run`` executes it after the preview, on both arms (or arm 1 alone
with ``--single-arm``). Ctrl+C during the run stops both arms.

Example::

    $ dresscapture replay --policy models/tight.policy --keypoints keypoints.json \\
          --robots robots.json --preview
    $ dresscapture replay --policy models/tight.policy --keypoints keypoints.json \\
          --robots robots.json --run --speed 0.08 --store sessions
    $ dresscapture replay --backend sim --store sessions --psi 133 --run   # the twin, measured

On the twin (``--backend sim``) a fresh twin is built at ``--psi``; arm 1 touches the subject's
keypoints, the arms taking part grasp the garment, the path is planned and (with ``--run``)
followed, and the dressing effectiveness is measured and written into the replay's session.
"""

from __future__ import annotations

import argparse
import json
import threading
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from dresscapture.cli.robot import add_robot_file_argument, open_pair
from dresscapture.errors import DresscaptureError
from dresscapture.geometry import KEYPOINT_NAMES, elbow_angle
from dresscapture.replay import (
    DEFAULT_SPEED_CAP,
    HARD_MAX_SPEED,
    Replay,
    ReplayPlan,
    ReplayResult,
    SafetyLimits,
    Workspace,
    plan_replay,
)
from dresscapture.replay.recording import run_recorded
from dresscapture.robots.base import arm_label
from dresscapture.session.keypoints import KeypointSet
from dresscapture.session.policies import require_latest_policy
from dresscapture.session.records import Garment, TrialInfo
from dresscapture.session.store import SessionStore, resolve_store

if TYPE_CHECKING:
    from dresscapture.policy import BimanualPolicy, GeneratedPath
    from dresscapture.sim.backend import SimBackend
    from dresscapture.sim.trial import Keypoints


def read_keypoints(path: Path) -> tuple[NDArray[np.float64], ...]:
    """``(wrist, elbow, shoulder)`` from a JSON file ``{"wrist": [x, y, z], ...}`` (world, m)."""
    try:
        document = json.loads(Path(path).read_text())
        points = tuple(np.asarray(document[name], dtype=np.float64) for name in KEYPOINT_NAMES)
    except FileNotFoundError as error:
        raise DresscaptureError(f"no keypoints file at {path}") from error
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise DresscaptureError(
            f"keypoints file {path} must hold {{'wrist': [x, y, z], 'elbow': ..., "
            f"'shoulder': ...}} in metres: {error}"
        ) from error
    for name, point in zip(KEYPOINT_NAMES, points, strict=True):
        if point.shape != (3,) or not np.all(np.isfinite(point)):
            raise DresscaptureError(f"keypoint {name!r} in {path} must be three finite numbers")
    return points


def describe(result: ReplayResult) -> list[str]:
    """What the operator sees after a run."""
    lines = [f"replay {result.reason.value}: {result.message}"]
    if result.times.size:
        lines.append(f"executed {result.times[-1]:.2f} s, {result.times.size} control cycles")
    lags = result.max_lag if result.max_lag is not None else np.zeros(len(result.arms))
    for arm, speed, deviation, lag in zip(
        result.arms, result.peak_speed, result.max_deviation, lags, strict=True
    ):
        line = (
            f"{arm_label(arm)}: peak measured speed {speed:.3f} m/s, largest deviation from the "
            f"path {deviation * 100:.1f} cm"
        )
        if lag > 0.0:  # the real arms: how far the trajectory generator trailed the schedule
            line += f", at most {lag:.2f} s behind the schedule"
        lines.append(line)
    if result.stop_latency is not None:
        lines.append(  # backend.stop() returns once every arm's stop motion brought it to rest
            f"both arms at rest {result.stop_latency * 1e3:.0f} ms after the stop was requested"
        )
    return lines


def _check_arguments(args: argparse.Namespace) -> None:
    """Refuse bad arguments at once, before a policy is loaded or a twin built (which take
    seconds), with the same checks the replay would make later."""
    if args.points < 2:
        raise DresscaptureError(f"--points must be at least 2, got {args.points}")
    if not (np.isfinite(args.padding) and args.padding > 0):
        raise DresscaptureError(
            f"--padding must be a positive number of metres, got {args.padding}"
        )
    SafetyLimits(speed_cap=args.speed)  # the speed cap's own checks (positive, at most the max)
    try:
        Garment(kind=args.garment, armscye_circumference=args.armscye)
    except ValueError as error:
        raise DresscaptureError(f"--armscye: {error}") from error
    if args.keypoints is not None:
        read_keypoints(args.keypoints)  # a missing or malformed file, before anything moves
    if args.replan and args.backend != "sim":
        raise DresscaptureError(
            "--replan needs tracked keypoints while the arms move; the twin provides them "
            "(--backend sim), the real arms have no tracker yet"
        )
    if args.backend == "sim":
        if args.psi is not None:
            from dresscapture.sim.backend import SimConfig

            SimConfig.posture(args.psi, args.garment)  # the twin's range of elbow angles
        return
    twin_only = [
        flag
        for flag, given in (
            ("--psi", args.psi is not None),
            ("--seed", args.seed != 0),
            ("--realtime", args.realtime),
        )
        if given
    ]
    if twin_only:
        raise DresscaptureError(
            f"{', '.join(twin_only)} set up the twin; use them with --backend sim"
        )


def _replay(args: argparse.Namespace) -> int:
    from dresscapture.policy import BimanualPolicy

    _check_arguments(args)
    store = SessionStore(resolve_store(args.store))
    policy_path = args.policy or require_latest_policy(store)
    policy = BimanualPolicy.load(policy_path)
    print(f"policy {policy_path}")
    record_into = store if args.store is not None else None
    if args.backend == "sim":
        return _replay_twin(args, policy, record_into)
    if args.keypoints is None:
        raise DresscaptureError(
            "the real arms need the person's keypoints: --keypoints FILE "
            "(`dresscapture robot keypoints` writes one)"
        )
    wrist, elbow, shoulder = read_keypoints(args.keypoints)
    generated = _generate(policy, (wrist, elbow, shoulder), args)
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
        trial = TrialInfo(
            garment=Garment(kind=args.garment, armscye_circumference=args.armscye),
            operator=args.operator,
        )
        keypoints = KeypointSet.from_points(wrist, elbow, shoulder, method="typed")
        result, session_id = _run(
            Replay(backend, plan), record_into, trial, keypoints, timeout=args.timeout
        )
    if session_id is not None:
        print(f"recorded session {session_id}")
    for line in describe(result):
        print(line)
    return 0 if result.ok else 3


def _generate(
    policy: BimanualPolicy,
    keypoints: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
    args: argparse.Namespace,
) -> GeneratedPath:
    wrist, elbow, shoulder = keypoints
    generated = policy.generate(wrist, elbow, shoulder, n=args.points, single_arm=args.single_arm)
    for warning in generated.warnings:
        print(f"warning: {warning}")
    return generated


def _replay_twin(
    args: argparse.Namespace, policy: BimanualPolicy, store: SessionStore | None
) -> int:
    """On a fresh twin: touch the keypoints (or take ``--keypoints``), grasp, plan, run, measure."""
    from dresscapture.sim.backend import SimBackend, SimConfig
    from dresscapture.sim.trial import replay_on_twin, twin_trial

    # Default: the middle of the elbow angles the policy was trained on.
    psi_deg = args.psi if args.psi is not None else float(np.rad2deg(np.mean(policy.psi_range)))
    config = SimConfig.posture(psi_deg, args.garment, realtime=args.realtime, seed=args.seed)
    arms = (0,) if args.single_arm else (0, 1)
    if args.replan:
        return _replan_twin(args, policy, psi_deg, arms, store)

    def confirm(plan: ReplayPlan) -> bool:
        for line in plan.preview.lines():
            print(line)
        if not args.run:
            print("preview only: the path was not followed (use --run to execute)")
        return bool(args.run)

    with SimBackend(config) as robot:
        keypoints = _twin_keypoints(robot, args)
        generated = _generate(policy, keypoints.as_tuple(), args)
        trial = replay_on_twin(
            robot,
            keypoints,
            generated.positions,
            generated.position_covariances,
            arms=arms,
            speed_cap=args.speed,
            store=store,
            trial=twin_trial(config, operator=args.operator, notes="replay"),
            confirm=confirm,
        )
    if trial is None:
        return 0
    if trial.session_id is not None:
        print(f"recorded session {trial.session_id}")
    for line in describe(trial.replay):
        print(line)
    state = "the garment fell off" if trial.outcome.fell_off else "garment on the arm"
    print(f"dressing effectiveness {100 * trial.outcome.effectiveness:.1f} % ({state})")
    return 0 if trial.replay.ok else 3


def _replan_twin(
    args: argparse.Namespace,
    policy: BimanualPolicy,
    psi_deg: float,
    arms: tuple[int, ...],
    store: SessionStore | None,
) -> int:
    """On a fresh twin: touch the keypoints, grasp, then follow the policy re-planned at the
    control rate from the subject's tracked pose (dresscapture.sim.replanning), recorded into
    ``store`` as a replay session when given."""
    import dataclasses

    from dresscapture.sim.backend import SimBackend, SimConfig
    from dresscapture.sim.replanning import replan_on_twin
    from dresscapture.sim.scene import TIMESTEP
    from dresscapture.sim.trial import twin_trial

    config = SimConfig.posture(psi_deg, args.garment, realtime=args.realtime, seed=args.seed)
    config = dataclasses.replace(config, free_lead=TIMESTEP)  # one re-plan per control cycle
    if not args.run:
        print("preview only: --replan plans as it goes; use --run to execute")
        return 0
    with SimBackend(config) as robot:
        keypoints = _twin_keypoints(robot, args)
        trial = replan_on_twin(
            robot, policy, keypoints, arms=arms, speed_cap=args.speed, store=store,
            trial=twin_trial(config, operator=args.operator, notes="replay, re-planned"),
        )  # fmt: skip
    if trial.session_id is not None:
        print(f"recorded session {trial.session_id}")
    print(
        f"re-planned {trial.frame_updates} times over {trial.duration:.1f} s; largest distance "
        f"from the re-planned path {1e3 * trial.max_tracking_error:.1f} mm"
    )
    state = "the garment fell off" if trial.outcome.fell_off else "garment on the arm"
    print(f"dressing effectiveness {100 * trial.outcome.effectiveness:.1f} % ({state})")
    return 0


def _run(
    replay: Replay,
    store: SessionStore | None,
    trial: TrialInfo,
    keypoints: KeypointSet,
    *,
    timeout: float | None = None,
) -> tuple[ReplayResult, str | None]:
    """Run ``replay`` (recorded into ``store`` if given) in a thread; Ctrl+C stops both arms."""
    results: list[tuple[ReplayResult, str | None]] = []
    errors: list[BaseException] = []

    def run() -> None:
        try:
            results.append(run_recorded(replay, store, trial, keypoints=keypoints, timeout=timeout))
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


def _twin_keypoints(robot: SimBackend, args: argparse.Namespace) -> Keypoints:
    """The keypoints from ``--keypoints``, or touched on the twin's subject by arm 1."""
    from dresscapture.sim.trial import Keypoints, measure_keypoints

    if args.keypoints is not None:
        return Keypoints(*read_keypoints(args.keypoints))
    keypoints = measure_keypoints(robot, seed=args.seed)
    psi = elbow_angle(keypoints.wrist, keypoints.elbow, keypoints.shoulder)
    print(f"arm 1 touched the twin's subject's keypoints: ψ {np.rad2deg(psi):.1f}°")
    return keypoints


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``replay`` command."""
    parser = subparsers.add_parser(
        "replay", help="preview or run a generated path on the arms, under the safety limits"
    )
    parser.add_argument(
        "--backend",
        choices=("real", "sim"),
        default="real",
        help="the real FR3 pair (--robots) or the MuJoCo twin",
    )
    parser.add_argument(
        "--policy", type=Path, help="trained policy file (default the store's newest)"
    )
    parser.add_argument(
        "--keypoints",
        type=Path,
        help="JSON with wrist, elbow, shoulder (world, m); required on the real arms, on the "
        "twin arm 1 touches them when not given",
    )
    parser.add_argument(
        "--psi",
        type=float,
        metavar="DEG",
        help="twin: the subject's elbow angle, degrees "
        "(default the middle of the policy's trained range)",
    )
    parser.add_argument("--seed", type=int, default=0, help="twin: seed of the garment placement")
    parser.add_argument(
        "--realtime", action="store_true", help="twin: pace the simulation at wall-clock time"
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
    parser.add_argument("--single-arm", action="store_true", help="arm 1 only (the baseline)")
    parser.add_argument(
        "--replan",
        action="store_true",
        help="twin: re-estimate the frame and psi from the tracked keypoints and re-query the "
        "GMRs at every control cycle while dressing (the studies' online re-planning); "
        "recorded as a replay session with --store",
    )
    parser.add_argument("--points", type=int, default=200, help="samples of the generated path")
    parser.add_argument(
        "--padding", type=float, default=0.35, help="workspace box around the keypoints, m"
    )
    parser.add_argument("--yes", action="store_true", help="do not ask before moving")
    parser.add_argument(
        "--timeout",
        type=float,
        help="wall-clock limit of the run, s (default: twice the planned duration plus 5 s); a "
        "simulated robot slower than real time needs more",
    )
    parser.add_argument(
        "--store",
        type=Path,
        help="record the run as a session in this store (also where the default policy is read: "
        "$DRESSCAPTURE_STORE or sessions/ without it)",
    )
    parser.add_argument("--garment", choices=("tight", "loose"), default="tight")
    parser.add_argument(
        "--armscye", type=float, default=0.30, help="real arms: armscye circumference, m"
    )
    parser.add_argument("--operator", default="", help="who ran it (session metadata)")
    parser.set_defaults(func=_replay)
