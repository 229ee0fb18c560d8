"""The garment's physics on the twin: what the paper's finding rests on.

The expert's dressing motion runs through the backend protocol on fresh twins; the assertions
are physical invariants (the armscye keeps its length, it never passes through the arm, a jammed
garment holds the arm back instead of teleporting) and the outcome of each grasp condition.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from dresscapture.robots.base import Mode
from dresscapture.robots.sim import SimBackend, SimConfig
from dresscapture.sim.expert import DressingExpert, ExpertStyle, run_driver
from dresscapture.sim.garment import circumference, encircles
from dresscapture.sim.trial import Keypoints, grasp_garment, outcome


@dataclass
class Pull:
    effectiveness: float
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
                    ring = robot.garment_state().armscye
                    stretch = max(stretch, circumference(ring) / circ - 1.0)
                    on_arm &= encircles(ring, line)
                out = expert.step(state)
                if out is not None:
                    targets.update(out)
                return out

        run_driver(robot, Watched(), timeout=60.0)
        robot.set_mode(Mode.HOLD)
        robot.run_for(0.5)
        result = outcome(robot, Keypoints(*robot.subject_keypoints()))
    return Pull(result.effectiveness, result.fell_off, stretch, lag, on_arm)


@pytest.fixture(scope="module")
def tight_dual() -> Pull:
    return _pull("tight", 131.87, (0, 1))


@pytest.fixture(scope="module")
def tight_single() -> Pull:
    return _pull("tight", 131.87, (0,))


def test_two_grippers_dress_the_tight_garment(tight_dual):
    assert tight_dual.effectiveness >= 0.9
    assert not tight_dual.fell_off and tight_dual.always_on_arm
    assert tight_dual.max_stretch < 0.05
    assert tight_dual.max_lag < 0.05  # the arms kept up with their targets


def test_one_gripper_jams_the_tight_garment_without_tearing_it_through_the_arm(
    tight_single, tight_dual
):
    # Pulled at one point the far side of the opening catches: the garment stays well short of
    # the shoulder and holds the arm back (bounded force), instead of stretching or tunnelling.
    assert tight_single.effectiveness < tight_dual.effectiveness - 0.3
    assert tight_single.max_lag > 0.05
    assert tight_single.max_stretch < 0.05
    assert tight_single.always_on_arm and not tight_single.fell_off


def test_the_loose_garment_slides_further_on_one_gripper_than_the_tight(tight_single, tight_dual):
    loose_single = _pull("loose", 131.87, (0,))
    assert loose_single.effectiveness > tight_single.effectiveness + 0.15
    # ... yet its far side lags: it ends short of where two grippers bring a garment.
    assert loose_single.effectiveness < tight_dual.effectiveness - 0.1
    assert loose_single.max_stretch < 0.05 and loose_single.always_on_arm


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
