"""The ``robot`` and ``replay`` commands against two simulated FR3 servers (real bindings)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from dresscapture.calibration import load_calibration
from dresscapture.cli import build_parser, main
from dresscapture.cli.robot import _calibrate, _keypoints, _validate, open_pair
from dresscapture.errors import BackendError, GeometryError
from dresscapture.geometry import KEYPOINT_NAMES
from dresscapture.policy import BimanualPolicy
from dresscapture.replay.runner import robot_time_limit
from dresscapture.robots.base import Mode
from dresscapture.robots.franka import FrankaBackend
from dresscapture.robots.franka.robot_file import load_robot_file
from dresscapture.robots.franka.validation_report import read_report
from dresscapture.session.reader import read_session
from dresscapture.session.records import EndReason as SessionEnd
from dresscapture.session.records import EventKind
from dresscapture.synthetic import seated_arm, synthetic_demonstrations
from tests.franka_servers import (
    HANG_GUARD,
    STALL_TIMEOUT,
    SimProcess,
    base_pose,
    move_arm,
    wall_timeout,
)

pytestmark = [pytest.mark.franky_sim, pytest.mark.timeout(HANG_GUARD)]

#: Three marks both simulated arms can reach, in the world of the synthetic person.
MARKS = np.array([[0.33, 0.075, 0.80], [0.57, 0.075, 0.80], [0.45, 0.075, 0.97]])


@pytest.fixture(scope="module")
def sim_pair():
    server = SimProcess(count=2)
    server.start()
    try:
        yield server
    finally:
        server.kill()


def move_to_mark(backend, point: int, arm: int) -> None:
    """Bring arm ``arm``'s tool tip onto mark ``point``.

    The backend is not calibrated yet, so its world frame is each arm's base frame.
    """
    inv = np.linalg.inv(base_pose(arm))
    move_arm(backend, arm, inv[:3, :3] @ MARKS[point] + inv[:3, 3])
    backend.set_mode(Mode.GUIDING)


def test_robot_file_check_calibrate_recover_and_replay(sim_pair, tmp_path, capsys):
    robots = tmp_path / "robots.json"
    assert main(["robot", "init", str(robots), "--hosts", *sim_pair.hosts]) == 0
    assert main(["robot", "init", str(robots)]) == 2  # never overwrites
    document = json.loads(robots.read_text())
    assert document["arms"][1]["host"] == sim_pair.hosts[1]
    # The simulated servers' stall allowance, as an operator would edit the file.
    document["stall_timeout"] = STALL_TIMEOUT
    robots.write_text(json.dumps(document, indent=2))
    capsys.readouterr()

    assert main(["robot", "check", "--robots", str(robots), "--no-realtime"]) == 0
    out = capsys.readouterr().out
    assert "no calibration" in out and "state stream:" in out and "arm 2 'right'" in out

    args = build_parser().parse_args(
        ["robot", "calibrate", "--robots", str(robots), "--no-realtime"]
    )
    assert _calibrate(args, wait=move_to_mark) == 0
    calibration = load_calibration(tmp_path / "calibration.json")
    assert calibration.residual < 0.003
    # The arms' placement relative to each other is recovered from the touched marks. The
    # simulated arms stop within about a millimetre of each mark; over a 24 cm triangle that
    # turns into a few millimetres across the 1.25 m between the bases.
    true = np.linalg.inv(base_pose(0)) @ base_pose(1)
    found = np.linalg.inv(calibration.base_poses[0]) @ calibration.base_poses[1]
    assert np.linalg.norm(found[:3, 3] - true[:3, 3]) < 0.01
    angle = np.arccos(np.clip((np.trace(found[:3, :3].T @ true[:3, :3]) - 1) / 2, -1, 1))
    assert np.rad2deg(angle) < 0.5

    assert main(["robot", "recover", "--robots", str(robots), "--no-realtime"]) == 0

    # Keypoints by touching, now in the calibrated world: a bent arm arm 0 can reach.
    to_calibrated = calibration.base_poses[0] @ np.linalg.inv(base_pose(0))
    person = {
        "wrist": [0.33, 0.1, 0.80],
        "elbow": [0.45, 0.1, 0.86],
        "shoulder": [0.57, 0.1, 0.80],
    }
    targets = {
        k: to_calibrated[:3, :3] @ np.array(p) + to_calibrated[:3, 3] for k, p in person.items()
    }

    def touch_keypoint(backend, keypoint: str) -> None:
        move_arm(backend, 0, targets[keypoint])
        backend.set_mode(Mode.GUIDING)

    out = tmp_path / "touched.json"
    args = build_parser().parse_args(
        ["robot", "keypoints", "--robots", str(robots), "--no-realtime", "--out", str(out)]
    )
    assert _keypoints(args, wait=touch_keypoint) == 0
    touched = json.loads(out.read_text())
    for name in KEYPOINT_NAMES:
        assert np.linalg.norm(np.array(touched[name]) - targets[name]) < 0.003
    # Touching the same place three times is refused, and nothing is written.
    again = tmp_path / "again.json"
    args.out = again
    with pytest.raises(GeometryError):
        _keypoints(args, wait=lambda backend, name: None)
    assert not again.exists()

    # Replay a generated path for a person whose keypoints are given in the calibrated world.
    policy = BimanualPolicy.train(synthetic_demonstrations(seed=0), seed=0, k_range=range(1, 5))
    policy_file = policy.save(tmp_path / "synthetic.policy")
    keypoints = {
        name: (to_calibrated[:3, :3] @ point + to_calibrated[:3, 3]).tolist()
        for name, point in zip(KEYPOINT_NAMES, seated_arm(np.deg2rad(135.0)), strict=True)
    }
    keypoints_file = tmp_path / "keypoints.json"
    keypoints_file.write_text(json.dumps(keypoints))
    common = ["--policy", str(policy_file), "--keypoints", str(keypoints_file)]
    common += ["--robots", str(robots), "--no-realtime"]
    capsys.readouterr()
    assert main(["replay", *common, "--preview"]) == 0
    out = capsys.readouterr().out
    assert "planned duration" in out and "nothing moved" in out
    # The wall-clock limit from the simulated robots' measured rate (slower than real time).
    duration = float(out.split("planned duration ")[1].split(" s")[0])
    with FrankaBackend(replace(load_robot_file(robots).config, realtime=False)) as backend:
        timeout = wall_timeout(backend, robot_time_limit(duration))
    store = tmp_path / "sessions"
    run = ["--run", "--yes", "--speed", "0.15", "--store", str(store), "--timeout", str(timeout)]
    assert main(["replay", *common, *run]) == 0
    out = capsys.readouterr().out
    assert "replay completed" in out and "peak measured speed" in out
    (recorded,) = store.glob("*.mcap")
    session = read_session(recorded)
    assert session.summary.trial.kind == "replay" and session.summary.ended.value == "completed"
    assert len(session.arms[0]) > 1000
    peaks = [float(line.split("speed ")[1].split(" m/s")[0]) for line in out.splitlines()
             if "peak measured speed" in line]  # fmt: skip
    assert len(peaks) == 2 and max(peaks) < 0.15


#: The robot file's tool: a 2 cm pointer along the hand's axis.
TOOL = np.array([0.0, 0.0, 0.02])


class OperatorScript:
    """What the operator does at each of ``record --backend real``'s prompts: the keypoints
    touched with arm 1's tool tip, then a demonstration of ``seconds`` on the robot clock."""

    def __init__(self, targets: dict[str, np.ndarray], seconds: float) -> None:
        self.targets = targets
        self.seconds = seconds
        self.steps: list[str] = []

    def ask(self, backend, step: str, text: str) -> None:
        self.steps.append(step)
        if step in self.targets:  # the tool tip (TOOL, on the hand's axis) onto the keypoint
            rotation = backend.read_state().arms[0].ee_pose[:3, :3]
            move_arm(backend, 0, self.targets[step] - rotation @ TOOL)
            backend.set_mode(Mode.GUIDING)  # the operator lets go of the arm at the keypoint

    def until_done(self, backend, text: str, done) -> None:
        self.steps.append("demonstration")
        self.modes = backend.arm_modes  # what the arms do while the operator demonstrates
        until = backend.read_state().time + self.seconds
        while backend.read_state().time < until and not done(0.05):
            pass


def test_record_on_the_real_pair_takes_the_keypoints_and_the_guided_demonstration(
    sim_pair, tmp_path
):
    from dresscapture.calibration import Calibration, save_calibration
    from dresscapture.cli import record

    robots = tmp_path / "robots.json"
    assert main(["robot", "init", str(robots), "--hosts", *sim_pair.hosts]) == 0
    document = json.loads(robots.read_text())
    document["stall_timeout"] = STALL_TIMEOUT
    document["tool_offset"] = TOOL.tolist()
    robots.write_text(json.dumps(document, indent=2))
    poses = np.stack([base_pose(0), base_pose(1)])
    save_calibration(
        tmp_path / "calibration.json",
        Calibration(names=("left", "right"), base_poses=poses, residual=0.0, world_points=MARKS),
    )
    person = {"wrist": [0.33, 0.1, 0.80], "elbow": [0.45, 0.1, 0.86], "shoulder": [0.57, 0.1, 0.80]}
    targets = {name: np.array(point) for name, point in person.items()}
    store = tmp_path / "sessions"
    argv = ["record", "--backend", "real", "--robot-file", str(robots), "--no-realtime"]
    argv += ["--store", str(store), "--subject", "S01", "--no-progress"]

    # franky-sim's hands hold nothing: the grasp on the garment fails, naming both arms, before
    # anything is recorded.
    script = OperatorScript(targets, seconds=1.0)
    with pytest.raises(BackendError, match="arm 1 and arm 2 closed on nothing"):
        record.run(build_parser().parse_args(argv), prompts=script)
    assert script.steps == ["garment"]
    assert not list(store.glob("**/*.mcap"))

    # With the garment held by clamps instead of hands ("gripper": false), the operator touches
    # the keypoints and demonstrates; the session has both arms, the keypoints and ψ.
    for arm in document["arms"]:
        arm["gripper"] = False
    robots.write_text(json.dumps(document, indent=2))
    # The operator demonstrates with arm 1 alone: arm 2 holds its pose meanwhile.
    script = OperatorScript(targets, seconds=3.0)
    assert record.run(build_parser().parse_args([*argv, "--guide", "1"]), prompts=script) == 0
    assert script.steps == ["wrist", "elbow", "shoulder", "hold", "demonstration"]
    assert script.modes == (Mode.GUIDING, Mode.HOLD)
    (path,) = store.glob("**/*.mcap")
    session = read_session(path)
    assert (
        session.summary.trial.kind == "demonstration" and session.summary.trial.subject.id == "S01"
    )
    assert session.summary.trial.garment.armscye_circumference == 0.45  # the paper's tight shirt
    keypoints = session.summary.keypoints
    assert keypoints is not None
    for name, point in targets.items():
        touched = getattr(keypoints, name)
        assert touched.arm == 0  # at the robot file's tool tip, the app's default too
        np.testing.assert_allclose(touched.tool_offset, TOOL)
        assert np.linalg.norm(touched.position - point) < 0.003
    assert abs(np.rad2deg(keypoints.psi) - 126.9) < 1.0
    assert session.summary.samples > 0 and all(
        len(arm) == session.summary.samples for arm in session.arms
    )
    assert session.summary.ended is SessionEnd.COMPLETED
    # The demonstration is marked from its prompt to the operator's Enter: the 3 s of robot time.
    start, end = session.demonstration_span()
    assert session.event_times(EventKind.DEMONSTRATION_START) == [start]
    (began,) = [e for e in session.events if e.kind == EventKind.DEMONSTRATION_START.value]
    assert began.message == "operator guides arm 1 (arm 2 holds its pose)"
    assert 3.0 <= end - start < 3.5


def test_robot_validate_runs_its_checks_on_the_simulated_pair_and_sessions_name_the_report(
    sim_pair, tmp_path, capsys
):
    from dresscapture.calibration import Calibration, save_calibration

    robots = tmp_path / "robots.json"
    assert main(["robot", "init", str(robots), "--hosts", *sim_pair.hosts]) == 0
    document = json.loads(robots.read_text())
    document["stall_timeout"] = STALL_TIMEOUT
    document["gripper_speed"] = 0.1  # the hand's fastest, to keep the test short
    document["arms"][1]["gripper"] = False  # arm 2 has no hand: its grasp check is skipped
    robots.write_text(json.dumps(document, indent=2))
    poses = np.stack([base_pose(0), base_pose(1)])  # world z up: the stop check moves up
    save_calibration(
        tmp_path / "calibration.json",
        Calibration(names=("left", "right"), base_poses=poses, residual=0.0, world_points=MARKS),
    )
    steps: list[str] = []
    argv = ["robot", "validate", "--robots", str(robots), "--no-realtime", "--seconds", "2"]
    argv += ["--push-seconds", "0.5", "--drift-seconds", "1"]
    capsys.readouterr()
    # The operator confirms every step; nobody pushes, and nothing is put between the fingers.
    status = _validate(build_parser().parse_args(argv), ask=lambda _, step, __: steps.append(step))
    out = capsys.readouterr().out
    print(out)  # the measured values, shown with -s
    assert status == 1  # franky-sim: no reflex, and nothing to grasp
    assert steps == [
        "communication", "stop-1", "stop-2", "reflex-1", "reflex-2",
        "grasp-empty-1", "grasp-1", "release-1", "drift-1", "drift-2",
    ]  # fmt: skip
    (path,) = (tmp_path / "robot-reports").glob("validation-*.json")
    assert f"wrote {path}" in out
    report = read_report(path)
    assert [a.host for a in report.arms] == list(sim_pair.hosts)
    assert [a.name for a in report.arms] == ["left", "right"]
    assert report.library.startswith("franky-control ") and report.libfranka != "unknown"
    results = {(r.check, r.arm): r for r in report.results}
    assert len(results) == 9
    assert [(s.check, s.arm, s.reason) for s in report.skipped] == [
        ("grasp", 1, 'no hand ("gripper": false)')
    ]

    def criterion(check: str, arm: int, quantity: str):
        return next(c for c in results[check, arm].criteria if c.quantity == quantity)

    for arm in (0, 1):
        # franky-sim reports a control command success rate of 1.0 for every state.
        assert (
            criterion("communication", arm, "average control command success rate").measured == 1.0
        )
        assert criterion("communication", arm, "share of control cycles delivered").measured > 0.5
        # The move was stopped half-way at its speed and ran on less than the stop law allows.
        stop = results["stop", arm]
        assert stop.passed, stop.lines()
        assert criterion("stop", arm, "stop distance").measured > 0
        # No reflex on a simulated robot.
        reflex = results["reflex", arm]
        assert not reflex.passed and "no reflex seen" in reflex.message
        # The released simulated arm stays put (exact gravity compensation).
        assert criterion("drift", arm, "drift").passed
        assert criterion("drift", arm, "peak drift speed").passed
    # Arm 1's hand: the empty grasp is refused; the "garment" grasp closes on nothing too.
    assert criterion("grasp", 0, "empty grasps accepted").passed
    assert not criterion("grasp", 0, "grasps on the garment held").passed
    assert criterion("grasp", 0, "width on the garment").measured < 0.001
    assert criterion("grasp", 0, "hand opened afterwards").passed
    assert "stop distance" in out and "FAIL reflex, arm 1" in out and "checks failed" in out

    # A session recorded with this robot file names the report, and warns that it failed.
    backend, _ = open_pair(build_parser().parse_args(argv))
    extra = backend.info.extra
    assert extra["validation.report"] == str(path) and extra["validation.passed"] == "false"
    assert "reflex, arm 1; reflex, arm 2" in extra["validation.warning"]
