"""The scripted expert: seeded style, the dressing path, and a recorded demonstration."""

from __future__ import annotations

import numpy as np
import pytest

from dresscapture.geometry import DressingFrame
from dresscapture.sim.backend import SimConfig
from dresscapture.sim.expert import ExpertStyle, centre_path
from dresscapture.sim.subject import SubjectArm
from dresscapture.sim.trial import record_expert_demo


def test_style_is_seeded_and_human_sized():
    assert ExpertStyle.sample(3) == ExpertStyle.sample(3)
    assert ExpertStyle.sample(3) != ExpertStyle.sample(4)
    styles = [ExpertStyle.sample(s) for s in range(40)]
    speeds = np.array([s.speed for s in styles])
    lags = np.array([s.lag for s in styles])
    assert speeds.min() > 0.08 and speeds.max() < 0.13
    assert lags.min() < -0.1 and lags.max() > 0.1  # either arm may lead
    assert all(0.0 < s.tremor < 0.005 for s in styles)


def test_centre_path_turns_around_the_outside_of_the_elbow():
    arm = SubjectArm(psi=np.deg2rad(125.0))
    wrist, elbow, shoulder = arm.keypoints()
    points, arc = centre_path(wrist, elbow, shoulder, rounding=0.07, bulge=0.03, overshoot=0.04)
    np.testing.assert_allclose(points[0], wrist)
    upper = (shoulder - elbow) / np.linalg.norm(shoulder - elbow)
    np.testing.assert_allclose(points[-1], shoulder + 0.04 * upper)
    assert np.all(np.diff(arc) > 0) and np.diff(arc).max() < 0.003
    frame = DressingFrame.from_keypoints(wrist, elbow, shoulder)
    local = frame.transform_world_to_frame(points)
    # In the dressing frame x points from O to the elbow: the path passes beyond the elbow.
    elbow_x = frame.transform_world_to_frame(elbow)[0]
    assert local[:, 0].max() > elbow_x + 0.02
    phi = frame.to_spherical(points)[:, 2]
    assert phi[0] == pytest.approx(np.pi / 2, abs=1e-6)
    assert np.all(np.diff(phi) < 1e-9)  # the azimuth only falls


@pytest.fixture(scope="module")
def demo():
    return record_expert_demo(SimConfig.posture(131.87, "tight", realtime=False, seed=11), seed=11)


def test_demonstration_touches_the_keypoints_and_dresses_the_arm(demo):
    truth = SubjectArm(psi=np.deg2rad(131.87)).keypoints()
    for measured, true in zip(demo.keypoints.as_tuple(), truth, strict=True):
        assert np.linalg.norm(measured - true) < 0.008
    assert demo.outcome.effectiveness >= 0.9 and not demo.outcome.fell_off
    assert demo.arm1.shape == demo.arm2.shape == (demo.times.size, 3)
    np.testing.assert_allclose(np.diff(demo.times), 0.002, atol=1e-9)  # every control cycle


def test_demonstration_sweeps_the_azimuth_with_coupled_arms(demo):
    frame = DressingFrame.from_keypoints(*demo.keypoints.as_tuple())
    one, two = frame.to_spherical(demo.arm1), frame.to_spherical(demo.arm2)
    for sph in (one, two):
        assert sph[0, 2] == pytest.approx(np.pi / 2, abs=0.15)
        assert sph[-1, 2] == pytest.approx(-np.pi / 2, abs=0.15)
        # Falls from wrist to shoulder: the hand's tremor reverses it only by a little.
        steps = np.diff(sph[::25, 2])
        assert steps[steps > 0].sum() < 0.05 * (sph[0, 2] - sph[-1, 2])
    # The arms stand on either side of the arm plane, and their azimuths move together without
    # being the same.
    assert np.median(one[:, 1]) < np.pi / 2 < np.median(two[:, 1])
    assert np.corrcoef(one[:, 2], two[:, 2])[0, 1] > 0.98
    assert np.abs(one[:, 2] - two[:, 2]).max() > 0.02
