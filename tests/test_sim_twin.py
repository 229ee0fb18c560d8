"""The garment's physics on the twin: what the paper's finding rests on.

The expert's dressing motion runs through the backend protocol on fresh twins; the assertions
are physical invariants (the knit stretches but stays bounded, the armscye never passes through
the arm, a jammed garment holds the arm back instead of teleporting), the outcome of each grasp
condition side by side (the far side lags behind one gripper), and diminishing rigidity.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest

from dresscapture.robots.base import Gripper, Mode
from dresscapture.sim.backend import SimBackend, SimConfig
from dresscapture.sim.expert import DressingExpert, ExpertStyle, run_driver
from dresscapture.sim.garment import GarmentSpec, circumference, encircles
from dresscapture.sim.scene import TIMESTEP, SceneConfig, build_scene
from dresscapture.sim.subject import SubjectArm
from dresscapture.sim.trial import Keypoints, grasp_garment, outcome
from dresscapture.sim.twin import Twin


@dataclass
class Pull:
    effectiveness: float
    sides: tuple[float, float]
    fell_off: bool
    max_stretch: float
    max_lag: float
    always_on_arm: bool


def _pull(garment: str, psi_deg: float, arms: tuple[int, ...]) -> Pull:
    """Grasp with ``arms`` and let the expert pull; watch the garment every 10 cycles."""
    config = SimConfig.posture(psi_deg, garment, realtime=False, seed=5)
    circ = config.garment.armscye_circumference
    line = config.subject.centreline()
    stretch, lag, on_arm = 0.0, 0.0, True
    with SimBackend(config) as robot:
        grasp_garment(robot, arms)
        expert = DressingExpert(robot.subject_keypoints(), ExpertStyle(), arms=arms)
        targets: dict[int, np.ndarray] = {}

        class Watched:
            def step(self, state):
                nonlocal stretch, lag, on_arm
                if targets:
                    lag = max(lag, np.linalg.norm(state.arms[0].ee_position - targets[0]))
                if state.seq % 10 == 0:
                    garment = robot.garment_state()
                    ring = garment.armscye
                    stretch = max(stretch, circumference(ring) / circ - 1.0)
                    assert np.all(np.isfinite(garment.strain)) and garment.strain.max() < 1.0
                    on_arm &= encircles(ring, line)
                out = expert.step(state)
                if out is not None:
                    targets.update(out)
                return out

        run_driver(robot, Watched(), timeout=60.0)
        robot.set_mode(Mode.HOLD)
        robot.run_for(0.5)
        result = outcome(robot, Keypoints(*robot.subject_keypoints()))
    return Pull(result.effectiveness, result.sides, result.fell_off, stretch, lag, on_arm)


@pytest.fixture(scope="module")
def tight_dual() -> Pull:
    return _pull("tight", 131.87, (0, 1))


@pytest.fixture(scope="module")
def tight_single() -> Pull:
    return _pull("tight", 131.87, (0,))


def test_two_grippers_dress_the_tight_garment(tight_dual):
    assert tight_dual.effectiveness >= 0.8
    assert min(tight_dual.sides) >= 0.8 and abs(np.subtract(*tight_dual.sides)) < 0.1
    assert tight_dual.effectiveness <= 1.02  # the shoulder stops the armscye
    assert not tight_dual.fell_off and tight_dual.always_on_arm
    assert tight_dual.max_stretch < 0.3  # the knit gives, within what a knit does


def test_one_gripper_leaves_the_far_side_of_the_tight_garment_behind(tight_single, tight_dual):
    # Pulled at one point the far side of the opening lags: the pulled side goes on, the
    # garment stays well short of where two grippers bring it and holds the arm back (bounded
    # force) instead of tunnelling through the arm.
    pulled, far = tight_single.sides
    assert pulled - far >= 0.2
    assert tight_single.effectiveness < tight_dual.effectiveness - 0.2
    assert tight_single.max_lag > 0.05
    assert tight_single.always_on_arm and not tight_single.fell_off


@pytest.fixture(scope="module")
def loose_single() -> Pull:
    return _pull("loose", 131.87, (0,))


def test_one_gripper_brings_the_loose_vest_further_than_the_tight_shirt(tight_single, loose_single):
    assert loose_single.sides[0] >= 0.8
    assert loose_single.effectiveness > tight_single.effectiveness
    assert loose_single.effectiveness <= 1.02 and loose_single.always_on_arm


@pytest.mark.xfail(
    strict=True,
    reason="the expert's own pull (the one this test runs) drags the vest's whole "
    "armscye along with one gripper (pulled 93 %, far side 88 % at psi 131.87; the policy's "
    "replays, ending at the shoulder, leave it 30-40 points behind, test_sim_evaluation.py)",
)
def test_one_gripper_on_the_loose_vest_leaves_its_far_side_behind(loose_single):
    pulled, far = loose_single.sides
    assert pulled - far >= 0.2


def _pull_one_point(stiffness_scale: float, distance: float = 0.25) -> tuple[float, float]:
    """Grasp point 0 of the tight shirt on the arm, pulled ``distance`` along the forearm by
    one gripper: (pulled point's, opposite point's) displacement along the pull, m."""
    spec = GarmentSpec.tight()
    fabric = dataclasses.replace(
        spec.fabric, tensile_stiffness=stiffness_scale * spec.fabric.tensile_stiffness
    )
    subject = SubjectArm(psi=np.deg2rad(135.0))
    twin = Twin(
        build_scene(SceneConfig(subject=subject, garment=dataclasses.replace(spec, fabric=fabric)))
    )
    pulled, opposite = twin.scene.grasp_points
    twin.set_target(0, twin.cloth_points()[pulled])
    for _ in range(int(1.5 / TIMESTEP)):
        twin.step()
    twin.gripper(0, Gripper.GRASP)
    assert twin.holding(0)
    for _ in range(int(0.3 / TIMESTEP)):
        twin.step()
    start = twin.cloth_points()[[pulled, opposite]]
    wrist, elbow, _ = subject.keypoints()
    along = (elbow - wrist) / np.linalg.norm(elbow - wrist)
    tcp = twin.ee_pose(0)[:3, 3].copy()
    speed = 0.05
    steps = int(distance / speed / TIMESTEP)
    for i in range(steps):
        twin.set_target(0, tcp + along * distance * (i + 1) / steps, along * speed)
        twin.step()
    for _ in range(int(0.5 / TIMESTEP)):
        twin.step()
    assert twin.healthy()
    moved = (twin.cloth_points()[[pulled, opposite]] - start) @ along
    return float(moved[0]), float(moved[1])


def test_diminishing_rigidity_the_opposite_point_follows_far_less_than_the_pulled_one():
    pulled, opposite = _pull_one_point(1.0)
    assert pulled == pytest.approx(0.25, abs=0.01)  # the gripper holds its point
    assert 0.0 < opposite < 0.6 * pulled


def test_a_garment_pulled_off_the_hand_falls_off_and_scores_zero():
    config = SimConfig.posture(140.0, "loose", realtime=False)
    with SimBackend(config) as robot:
        grasp_garment(robot, (0,))
        wrist, elbow, shoulder = robot.subject_keypoints()
        fore = (wrist - elbow) / np.linalg.norm(wrist - elbow)
        start = robot.read_state().arms[0].ee_position
        robot.set_mode(Mode.GUIDING)
        for step in np.linspace(0.0, 0.45, 46):  # out past the fingertips
            robot.guide({0: start + step * fore})
            robot.run_for(0.05)
        robot.run_for(0.5)
        assert robot.garment_state().fell_off
        result = outcome(robot, Keypoints(wrist, elbow, shoulder))
        assert result.fell_off and result.effectiveness == 0.0
