"""Artifact metrics against constructed cases: sliding speed, capsule depth, joint angles, bone lengths,
ground penetration, jerk of a minimum-jerk movement, posture distance invariances."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from morphlab.stimuli.core.motion import Motion
from morphlab.stimuli.example import example_skeleton, walk
from morphlab.stimuli.physics import artifacts as art
from morphlab.stimuli.physics.body_model import SEGMENTS, body_model, body_state
from morphlab.stimuli.physics.contacts import detect_contacts
from morphlab.stimuli.physics.validate import validate

FPS = 120.0


def standing(frames: int = 60) -> Motion:
    sk = example_skeleton()
    q = np.zeros((frames, sk.n_joints, 4))
    q[..., 3] = 1.0
    return Motion(sk, np.tile(sk.offsets[0], (frames, 1)), q, FPS, name="standing")


def with_rotation(m: Motion, joint: str, rotvec) -> Motion:
    q = m.rotations.copy()
    q[:, m.skeleton.index(joint)] = Rotation.from_rotvec(rotvec).as_quat()
    return replace(m, rotations=q)


def test_sliding_foot_is_measured_at_its_speed_and_a_planted_foot_at_zero():
    frames, speed = 240, 0.3
    t = np.arange(frames) / FPS
    pts = np.zeros((frames, 2, 3, 3))
    pts[:, :, :, 2] = [0.0, 0.18, 0.25]
    pts[:, 0, :, 0] = 0.1  # left planted
    pts[:, 1, :, 0] = -0.1 + speed * t[:, None]  # right slides sideways on the floor
    c = detect_contacts(pts, FPS)
    assert c.in_contact.all()
    slide = art.foot_sliding(c, FPS)
    np.testing.assert_allclose(slide.speed[:, 1], speed, rtol=1e-6)
    np.testing.assert_allclose(slide.speed[:, 0], 0.0, atol=1e-9)
    assert slide.skating_ratio == 1.0
    assert slide.distance == pytest.approx(speed * frames / FPS, rel=1e-6)


def test_pivoting_on_the_ball_is_not_sliding():
    frames = 120
    angle = np.linspace(0, np.pi / 2, frames)  # the heel swings 90 degrees about the ball
    pts = np.zeros((frames, 2, 3, 3))
    pts[:, 0, :, 2] = [0.0, 0.18, 0.25]
    pts[:, 1, :, 2] = [0.0, 0.18, 0.25]
    pts[:, 1, :, 0] = 0.5
    r = np.array([-0.18, 0.0, 0.07])  # heel, ball, toe relative to the ball along the foot
    pts[:, 0, :, 2] = 0.18 + np.cos(angle)[:, None] * r
    pts[:, 0, :, 0] = np.sin(angle)[:, None] * r
    slide = art.foot_sliding(detect_contacts(pts, FPS), FPS)
    assert np.nanmax(slide.speed[:, 0]) < 1e-6


def test_built_in_walk_has_near_zero_foot_sliding():
    v = validate(walk("normal"))
    assert v.metrics["sliding_speed_mean"] < 0.005  # m/s
    assert v.metrics["skating_ratio"] < 0.01
    assert v.metrics["flight_share"] == 0.0
    assert 0.2 < v.metrics["double_support_share"] < 0.45  # walking: ~2 x 10-20 % of the cycle


def test_capsules_overlapping_by_a_known_depth_report_it():
    # parallel capsules 0.15 m apart with radii 0.1 and 0.08: depth 0.03
    d = art.capsule_penetration(
        np.array([0, 0, 0.0]), np.array([0, 1, 0.0]), 0.1, np.array([0.15, 0.2, 0]), np.array([0.15, 0.7, 0]), 0.08
    )
    assert d == pytest.approx(0.03, abs=1e-12)
    # end caps: collinear, 0.05 apart end to end, radii 0.04 each: depth 0.03
    d = art.capsule_penetration(
        np.zeros(3), np.array([1.0, 0, 0]), 0.04, np.array([1.05, 0, 0]), np.array([2.0, 0, 0]), 0.04
    )
    assert d == pytest.approx(0.03, abs=1e-12)
    # crossing at right angles, 0.02 apart: depth r1 + r2 - 0.02
    d = art.capsule_penetration(
        np.array([-1.0, 0, 0]), np.array([1.0, 0, 0]), 0.05, np.array([0, -1.0, 0.02]), np.array([0, 1.0, 0.02]), 0.03
    )
    assert d == pytest.approx(0.06, abs=1e-12)
    assert art.capsule_penetration(np.zeros(3), np.ones(3), 0.1, np.full(3, 3.0), np.full(3, 4.0), 0.1) == 0


def test_segment_distance_matches_dense_sampling():
    rng = np.random.default_rng(5)
    p0, p1, q0, q1 = (rng.normal(size=(300, 3)) for _ in range(4))
    got = art.segment_distance(p0, p1, q0, q1)
    s = np.linspace(0, 1, 2001)
    for i in range(0, 300, 15):
        a = p0[i] + s[:, None] * (p1[i] - p0[i])
        # for each sample on p the nearest point on q is a clamped projection: exact per sample
        ab = q1[i] - q0[i]
        t = np.clip((a - q0[i]) @ ab / (ab @ ab), 0, 1)
        ref = np.linalg.norm(a - (q0[i] + t[:, None] * ab), axis=1).min()
        assert got[i] <= ref + 1e-12
        assert got[i] == pytest.approx(ref, abs=1e-5)


def test_self_collision_reports_a_hand_in_the_trunk_and_ignores_adjacent_segments():
    m = standing()
    model = body_model(m.skeleton)
    state = body_state(model, m)
    rest = art.self_collision(model, state)
    assert rest.max_depth == 0.0 and rest.share == 0.0
    k, trunk, fore = SEGMENTS.index("hand_r"), SEGMENTS.index("middle_trunk"), SEGMENTS.index("forearm_r")
    origin, other = state.origin.copy(), state.other.copy()
    # the right hand put along the middle trunk's axis, 0.05 m in front of it
    axis_point = 0.5 * (origin[:, trunk] + other[:, trunk])
    origin[:, k] = axis_point + [0, -0.02, 0.05]
    other[:, k] = axis_point + [0, 0.02, 0.05]
    hit = art.self_collision(model, replace(state, origin=origin, other=other))
    r = art.CAPSULE_SCALE * model.radii
    assert hit.max_depth == pytest.approx(r[k] + r[trunk] - 0.05, abs=1e-9)
    assert hit.worst_pair == "middle_trunk-hand_r" and hit.share == 1.0
    # the forearm laid into its own upper arm (adjacent) is not a collision
    up = SEGMENTS.index("upper_arm_r")
    origin, other = state.origin.copy(), state.other.copy()
    origin[:, fore], other[:, fore] = state.origin[:, up], state.other[:, up]
    assert art.self_collision(model, replace(state, origin=origin, other=other)).max_depth == 0.0


def test_joint_angles_of_the_rest_pose_and_of_bent_joints():
    m = standing(2)
    angles = art.joint_angles(body_state(body_model(m.skeleton), m))
    for name in (
        "knee_flexion_l",
        "elbow_flexion_r",
        "hip_flexion_l",
        "hip_abduction_r",
        "trunk_flexion",
        "ankle_dorsiflexion_l",
        "wrist_flexion_l",
    ):
        assert abs(angles[name][0]) < 2.0, name  # the example's T-pose stands straight
    bent = with_rotation(with_rotation(m, "LeftLeg", [np.radians(90), 0, 0]), "RightForeArm", [0, np.radians(170), 0])
    # the heel is placed from the frames where the foot stands still, which must mostly be flat
    mixed = replace(
        m,
        rotations=np.concatenate([np.repeat(m.rotations[:1], 6, 0), bent.rotations[:1]]),
        root_positions=np.repeat(m.root_positions[:1], 7, 0),
    )
    angles = {k: v[-1:] for k, v in art.joint_angles(body_state(body_model(m.skeleton), mixed)).items()}
    assert angles["knee_flexion_l"][0] == pytest.approx(90.0, abs=0.5)
    assert angles["elbow_flexion_r"][0] == pytest.approx(170.0, abs=0.5)
    v = art.joint_limit_violations(angles)
    assert v.worst_joint == "elbow_flexion_r"
    assert v.max_excess == pytest.approx(10.0, abs=0.5)
    assert v.excess["knee_flexion_l"].max() == 0.0


def test_hip_flexion_follows_the_thigh_in_the_pelvis_frame():
    m = standing(2)
    model = body_model(m.skeleton)
    for deg in (-30.0, 45.0, 100.0):
        # the example faces +Z with its left on +X: hip flexion is a rotation about -X
        a = art.joint_angles(body_state(model, with_rotation(m, "LeftUpLeg", [-np.radians(deg), 0, 0])))
        assert a["hip_flexion_l"][0] == pytest.approx(deg, abs=1.0)
        assert abs(a["hip_abduction_l"][0]) < 1.0


def test_bone_length_change_and_ground_penetration():
    f = 90
    a = np.zeros((f, 2, 3))
    b = np.tile([[0, 1.0, 0], [0, 0.5, 0]], (f, 1, 1))
    b[:30, 0] *= 1.1  # bone 0 is 10 % longer for a third of the motion
    np.testing.assert_allclose(art.bone_length_change(a, b), [10.0, 0.0], atol=1e-9)
    pts = np.zeros((f, 4, 3))
    pts[:, :, 1] = 0.2
    pts[10, 2, 1] = -0.03
    pen = art.ground_penetration(pts, floor=0.0)
    assert pen[10] == pytest.approx(0.03) and np.all(np.delete(pen, 10) == 0)


def test_ldlj_of_a_minimum_jerk_reach_matches_the_closed_form():
    # x = D (10 s^3 - 15 s^4 + 6 s^5): v_peak = 1.875 D / T, integral of jerk^2 = 720 D^2 / T^5,
    # so the dimensionless jerk is 720 / 1.875^2 = 204.8 whatever D and T
    fps, T = 1000.0, 1.0
    s = np.arange(int(T * fps) + 1) / fps / T
    track = np.zeros((len(s), 3))
    track[:, 0] = 0.4 * (10 * s**3 - 15 * s**4 + 6 * s**5)
    ldlj = art.log_dimensionless_jerk(track, fps, cutoff_hz=40.0)
    assert ldlj == pytest.approx(-np.log(204.8), abs=0.05)
    shaky = track.copy()
    shaky[:, 1] = 0.01 * np.sin(2 * np.pi * 6 * s * T)
    assert art.log_dimensionless_jerk(shaky, fps, cutoff_hz=40.0) < ldlj - 1.0
    assert np.isnan(art.log_dimensionless_jerk(np.zeros((50, 3)), fps))


def test_posture_is_invariant_to_heading_and_place_and_distances_are_rms():
    m = walk("normal", cycles=1)
    model = body_model(m.skeleton)
    state = body_state(model, m)
    turn = Rotation.from_rotvec([0, 1.3, 0])
    q = m.rotations.copy()
    q[:, 0] = (turn * Rotation.from_quat(q[:, 0])).as_quat()
    moved = replace(m, rotations=q, root_positions=turn.apply(m.root_positions) + [2.0, 0.0, -1.0])
    np.testing.assert_allclose(art.posture(body_state(model, moved)), art.posture(state), atol=1e-9)
    p = art.posture(state)
    np.testing.assert_allclose(art.posture_distance(p, p), 0.0, atol=1e-6)
    shifted = p + [0.0, 0.0, 0.03]  # every point 3 cm forward: RMS 0.03 to itself
    d = art.posture_distance(shifted[:5], p[:5])
    assert np.all(d <= 0.03 + 1e-9) and d[0] == pytest.approx(0.03, abs=0.01)
