"""The twin's scene: subject posture, arms placement, garment on the hand, rendering."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dresscapture.geometry import elbow_angle
from dresscapture.kinematics import ArmKinematics
from dresscapture.sim.garment import GarmentSpec, circumference, encircles
from dresscapture.sim.render import OrbitCamera, Renderer, RenderError, line_poses
from dresscapture.sim.scene import SceneConfig, build_scene
from dresscapture.sim.subject import SceneConfigError, SubjectArm
from dresscapture.sim.twin import Twin


@pytest.fixture(scope="module")
def scene():
    return build_scene(SceneConfig(subject=SubjectArm(psi=np.deg2rad(128.8))))


@pytest.mark.parametrize("psi_deg", [110.0, 131.87, 160.0])
def test_subject_posture_and_size_follow_the_config(psi_deg):
    arm = SubjectArm(psi=np.deg2rad(psi_deg), plane_roll=0.2, upper_arm_yaw=-0.1)
    wrist, elbow, shoulder = arm.keypoints()
    assert np.rad2deg(elbow_angle(wrist, elbow, shoulder)) == pytest.approx(psi_deg, abs=1e-9)
    assert np.linalg.norm(elbow - shoulder) == pytest.approx(arm.upper_arm_length)
    assert np.linalg.norm(wrist - elbow) == pytest.approx(arm.forearm_length)
    assert 2 * np.pi * arm.upper_radius == pytest.approx(0.30)
    normal = np.cross(wrist - elbow, shoulder - elbow)
    np.testing.assert_allclose(arm.arm_plane_normal, normal / np.linalg.norm(normal), atol=1e-12)


def test_out_of_range_postures_are_refused():
    for psi_deg in (100.0, 170.0, float("nan")):
        with pytest.raises(SceneConfigError, match="elbow angle"):
            SubjectArm(psi=np.deg2rad(psi_deg))
    with pytest.raises(SceneConfigError, match="arm_circumference"):
        SubjectArm(psi=2.2, arm_circumference=0.9)


def test_scene_places_both_fr3_arms_as_pinocchio_says(scene):
    model = scene.model
    data = mujoco.MjData(model)
    data.qpos[:] = scene.start_qpos
    mujoco.mj_forward(model, data)
    kin = ArmKinematics.fr3()
    for k, arm in enumerate(scene.arms):
        q = data.qpos[arm.qpos]
        expected = arm.base_pose @ kin.fk(q)
        np.testing.assert_allclose(data.site_xpos[arm.ee_site], expected[:3, 3], atol=1e-12)
        np.testing.assert_allclose(
            data.site_xmat[arm.ee_site].reshape(3, 3), expected[:3, :3], atol=1e-12
        )
        # Ready: hand pointing down, beside the subject's forearm, on its own side of the arm plane.
        assert expected[2, 2] == pytest.approx(-1.0, abs=1e-6)
        side = np.dot(
            expected[:3, 3] - scene.config.subject.keypoints()[1],
            scene.config.subject.arm_plane_normal,
        )
        assert side > 0.1 if k == 0 else side < -0.1


def test_garment_starts_around_the_wrist(scene):
    twin = Twin(scene)
    ring = twin.armscye()
    wrist = scene.config.subject.keypoints()[0]
    np.testing.assert_allclose(ring.mean(axis=0), wrist, atol=1e-5)  # MJCF keeps 1 µm
    assert circumference(ring) == pytest.approx(0.45, rel=0.02)
    assert encircles(ring, scene.config.subject.centreline())
    assert not twin.garment_state().fell_off
    assert twin.garment_state().held == (False, False)
    loose = build_scene(SceneConfig(subject=scene.config.subject, garment=GarmentSpec.loose()))
    assert circumference(Twin(loose).armscye()) == pytest.approx(0.55, rel=0.02)


def test_spring_lines_are_placed_as_mjv_connector_places_them():
    rng = np.random.default_rng(1)
    start, end = rng.normal(size=(300, 3)), rng.normal(size=(300, 3))
    end[0] = start[0] + [0.0, 0.0, 0.3]  # along +z, along -z, no length
    end[1] = start[1] - [0.0, 0.0, 0.2]
    end[2] = start[2]
    mats, lengths = line_poses(start, end)
    geom = mujoco.MjvGeom()
    for k in range(len(start)):
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, 2.0, start[k], end[k])
        np.testing.assert_allclose(mats[k], geom.mat, atol=1e-6)  # float32 in the geom
        assert lengths[k] == pytest.approx(geom.size[2], abs=1e-6)


def test_every_spring_is_drawn_from_its_two_points_whatever_the_scene_holds(scene):
    twin = Twin(scene)
    for _ in range(50):
        twin.step()
    with Renderer(scene.model, width=64, height=48) as renderer:
        sites = renderer._spring_sites
        assert len(sites) > 100

        def lines_after_the_scenes_own_geoms():
            renderer.render(twin.snapshot())
            geoms = renderer._renderer._scene.geoms
            count = renderer._renderer._scene.ngeom
            springs = [geoms[k] for k in range(count - len(sites), count)]
            xpos = renderer._data.site_xpos
            for geom, (a, b) in zip(springs, sites, strict=True):
                assert geom.type == mujoco.mjtGeom.mjGEOM_LINE
                far = geom.pos + geom.mat[:, 2] * geom.size[2]
                np.testing.assert_allclose(geom.pos, xpos[a], atol=1e-6)
                np.testing.assert_allclose(far, xpos[b], atol=1e-5)
            return count

        shown = lines_after_the_scenes_own_geoms()
        for _ in range(20):
            twin.step()
        assert lines_after_the_scenes_own_geoms() == shown  # moved, same slots
        renderer._option.geomgroup[:] = 0  # fewer geoms of the scene's own: the slots move
        assert lines_after_the_scenes_own_geoms() < shown


def test_render_shows_arms_subject_and_garment(scene, tmp_path):
    twin = Twin(scene)
    with Renderer(scene.model, width=320, height=240) as renderer:
        renderer.camera = OrbitCamera(
            azimuth=200.0, elevation=-15.0, distance=1.4, lookat=(0.3, 0.0, 1.05)
        )
        image = renderer.render(twin.snapshot())
        assert image.shape == (240, 320, 3) and image.dtype == np.uint8
        pixels = image.reshape(-1, 3).astype(int)
        blue = (pixels[:, 2] > 120) & (pixels[:, 2] > pixels[:, 0] + 60)  # the garment
        skin = (pixels[:, 0] > 150) & (pixels[:, 0] > pixels[:, 2] + 40)  # the subject
        white = np.all(pixels > 200, axis=1)  # the arms
        assert blue.sum() > 100 and skin.sum() > 1000 and white.sum() > 1000
        closer = renderer.camera.orbit(d_azimuth=30, zoom=2.0)
        assert closer.distance == pytest.approx(0.7)
        assert closer.azimuth == pytest.approx(230.0)
    renderer.close()  # safe twice
    with pytest.raises(RenderError, match="closed"):
        renderer.render(twin.snapshot())
    with pytest.raises(RenderError):
        OrbitCamera(distance=-1.0)
