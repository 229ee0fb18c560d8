"""The moving subject on the twin, and ``dresscapture study motion`` at a reduced size: the
+10° elbow drift cell with the three strategies."""

from __future__ import annotations

import numpy as np
import pytest

from dresscapture.cli import main
from dresscapture.policy import BimanualPolicy
from dresscapture.replanning import TruePoseSource
from dresscapture.session.reader import read_session
from dresscapture.session.store import SessionStore
from dresscapture.sim.scene import SceneConfig, build_scene
from dresscapture.sim.subject import SubjectArm
from dresscapture.sim.twin import Twin
from dresscapture.studies.motion import CELLS, STRATEGIES
from dresscapture.studies.movement import ArmMotion
from dresscapture.synthetic import synthetic_demonstrations
from tests.study_support import N_DEMOS, cache_with_gmr, read_study, run_full_size

KEYS = {"motion", "amplitude", "strategy", "effectiveness", "fell_off", "max_tracking_error_mm"}


def _in_segment(twin: Twin, geom: str, arm: SubjectArm) -> np.ndarray:
    """Where a geom sits in its segment's own frame (origin the shoulder for the upper arm, the
    elbow for the forearm; axes along the segment and the arm plane's normal)."""
    _, elbow, shoulder = arm.keypoints()
    fore = geom in ("forearm", "hand")
    origin = elbow if fore else shoulder
    direction = arm.forearm_direction if fore else arm.upper_arm_direction
    normal = arm.arm_plane_normal
    axes = np.column_stack([direction, normal, np.cross(direction, normal)])
    return axes.T @ (twin.data.geom_xpos[twin.model.geom(geom).id] - origin)


@pytest.mark.parametrize(
    ("kind", "amplitude", "frequency"), [("drift", 10.0, 0.0), ("shift", 0.05, 0.0),
                                         ("tremor", 0.005, 5.0)]
)  # fmt: skip
def test_the_twin_moves_the_subjects_arm_segments_with_the_motion(kind, amplitude, frequency):
    base = SubjectArm(psi=float(np.deg2rad(130.0)))
    motion = ArmMotion(base, kind, amplitude, frequency, duration=0.02)
    twin = Twin(build_scene(SceneConfig(subject=base, movable_subject=True)), subject_motion=motion)
    twin.step()
    geoms = ("upper_arm", "shoulder", "forearm", "hand")
    at_rest = {g: _in_segment(twin, g, base) for g in geoms}
    motion.onset = twin.time
    for _ in range(15):  # 0.03 s: past the drift's and the shift's 0.02 s
        twin.step()
    now = motion(twin.time - 0.002)  # the posture set at the start of the last step
    assert twin.subject == now and now != base
    for g in geoms:  # every segment moved rigidly with its part of the arm
        np.testing.assert_allclose(_in_segment(twin, g, now), at_rest[g], atol=1e-9)
    forearm = twin.data.geom_xpos[twin.model.geom("forearm").id]
    _, elbow, _ = base.keypoints()
    assert np.linalg.norm(forearm - elbow) > 0.05  # the frame test is not about a fixed point
    if kind == "drift":
        assert np.rad2deg(now.psi - base.psi) == pytest.approx(amplitude)
    assert twin.healthy()


def test_a_tracked_pose_lags_and_jitters_as_asked():
    base = SubjectArm(psi=float(np.deg2rad(130.0)))
    motion = ArmMotion(base, "shift", 0.05, duration=1.0, onset=0.0)
    late = TruePoseSource(motion.keypoints, latency=0.5)
    np.testing.assert_allclose(late.keypoints(1.0)[2], motion.keypoints(0.5)[2])
    noisy = [TruePoseSource(motion.keypoints, noise=0.003, seed=4) for _ in range(2)]
    a, b = (np.array(s.keypoints(0.7)) for s in noisy)
    np.testing.assert_array_equal(a, b)  # seeded: the same draw (bit-exact by construction)
    offsets = np.array([noisy[0].keypoints(0.7) for _ in range(400)]) - np.array(
        motion.keypoints(0.7)
    )
    assert np.std(offsets) == pytest.approx(0.003, rel=0.1)


@pytest.mark.timeout(1800)
def test_replanning_follows_a_drifting_elbow_at_least_as_well_as_the_static_plan(tmp_path):
    out = tmp_path / "motion"
    cache_with_gmr(out / "cache")  # the demonstrations and the policy, shared with `arm-sizes`
    args = ["study", "motion", "--trials", "1", "--demos", str(N_DEMOS), "--out", str(out)]
    assert main([*args, "--workers", "2"]) == 0
    document = read_study(out)
    assert document["run"]["computed"] == len(STRATEGIES)  # the policy came from the cache
    rows = document["rows"]
    assert len(rows) == len(STRATEGIES) and all(set(r) >= KEYS for r in rows)
    assert {r["motion"] for r in rows} == {"drift"} and {r["amplitude"] for r in rows} == {10.0}
    by = {s: [r for r in rows if r["strategy"] == s] for s in STRATEGIES}
    for r in rows:
        assert 125.0 <= r["psi_deg"] <= 145.0 and np.isfinite(r["effectiveness"])
        if r["fell_off"]:
            assert r["effectiveness"] == 0.0
    assert len({r["psi_deg"] for r in rows}) == 1  # paired: one posture for every strategy
    # The static plan stays in the frame of the arm before it moved; re-planning follows the
    # arm, at the control rate and at 10 Hz. Which strategy dresses better is the study's
    # finding, reported in report.md, not asserted here.
    static = by["static"][0]["max_tracking_error_mm"]
    for strategy in ("replan", "replan-10hz"):
        assert by[strategy][0]["max_tracking_error_mm"] < 0.5 * static
    report = (out / "report.md").read_text()
    assert "elbow drift" in report and "![motion](motion.png)" in report
    assert "at or above 90 %" in report  # the claim's verdict, whichever way it goes


def test_replay_replan_is_refused_where_it_cannot_run(capsys):
    assert main(["replay", "--backend", "real", "--replan"]) == 2
    assert "--replan needs tracked keypoints" in capsys.readouterr().err


@pytest.mark.timeout(600)
def test_replay_replan_on_the_twin_is_recorded_as_a_replay_session(capsys, tmp_path):
    policy = BimanualPolicy.train(synthetic_demonstrations((125.0, 135.0, 145.0), seed=2), seed=0)
    policy_file = policy.save(tmp_path / "synthetic.policy")
    store = tmp_path / "store"
    args = ["replay", "--backend", "sim", "--replan", "--run", "--psi", "135"]
    assert main([*args, "--policy", str(policy_file), "--store", str(store)]) == 0
    out = capsys.readouterr().out
    session_id = out.split("recorded session ")[1].split()[0]
    printed = float(out.split("dressing effectiveness ")[1].split(" %")[0])
    updates = int(out.split("re-planned ")[1].split(" times")[0])
    duration = float(out.split(" times over ")[1].split(" s")[0])
    assert updates > 100  # re-planned while it dressed (once per control cycle here)
    entry = SessionStore(store).entry(session_id)
    assert entry.trial_kind == "replay" and entry.ended == "completed"
    assert entry.effectiveness == pytest.approx(printed / 100, abs=5e-4)  # measured, written
    assert "re-planned on the twin, both arms" in entry.notes
    session = read_session(SessionStore(store).path_of(session_id))
    # Every control cycle of the sweep, in order, for both arms.
    times = session.arms[0].time
    assert np.all(np.diff(session.arms[0].seq) == 1) and len(session.arms) == 2
    assert times[-1] - times[0] == pytest.approx(duration, abs=0.05)
    kinds = [e.kind for e in session.events]
    assert "keypoints_set" in kinds and "path_started" in kinds and kinds[-1] == "stop"


@pytest.mark.full
@pytest.mark.timeout(7200)
def test_motion_at_full_size(tmp_path):
    out, rows = run_full_size(tmp_path, "motion")
    expected = sum(len(STRATEGIES) - (latency > 0) for *_, latency in CELLS)
    assert len(rows) == expected and all(set(r) >= KEYS for r in rows)

    def cells(strategy, motion, amplitudes, latency=0.0):
        return [r for r in rows if r["strategy"] == strategy and r["motion"] == motion
                and r["amplitude"] in amplitudes and r["latency_s"] == latency]  # fmt: skip

    # The claim: re-planning at the control rate keeps the tight dual effectiveness at
    # or above 90 % under a ±10° elbow drift, and follows the moving arm more closely.
    drift = cells("replan", "drift", (10.0, -10.0))
    static = cells("static", "drift", (10.0, -10.0))
    assert len(drift) == 2 and len(static) == 2
    assert np.mean([r["effectiveness"] for r in drift]) >= 0.90
    assert max(r["max_tracking_error_mm"] for r in drift) < min(
        r["max_tracking_error_mm"] for r in static
    )
    report = (out / "report.md").read_text()
    assert "![motion](motion.png)" in report and "What it found" in report
