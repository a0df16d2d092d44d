"""The built-in example walks: gait properties measured through forward kinematics, not read back
from the generator's own parameters."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from morphlab.errors import InputError
from morphlab.stimuli.core.motion import Motion, forward_kinematics
from morphlab.stimuli.example import _STYLES, builtin_prototypes, example_skeleton, heel_offset, walk

CYCLES = 4
ON_GROUND = 1e-5  # m: a sole point this close to y = 0 touches it (a swing leaves and lands tangentially)
SIDES = ("Left", "Right")


@pytest.fixture(scope="module")
def protos():
    return builtin_prototypes(cycles=CYCLES)


def sole(motion, pose=None):
    """{side: (F, 3, 3)} world heel, ball (ToeBase) and toe-tip points of each foot."""
    sk = motion.skeleton
    pose = forward_kinematics(motion) if pose is None else pose
    out = {}
    for s in SIDES:
        foot, ball = sk.index(f"{s}Foot"), sk.index(f"{s}ToeBase")
        heel = pose.positions[:, foot] + Rotation.from_quat(pose.orientations[:, foot]).apply(heel_offset(sk))
        toe = pose.end_positions[:, list(sk.end_parents).index(ball)]
        out[s] = np.stack([heel, pose.positions[:, ball], toe], axis=1)
    return out


def contact(points):
    """(F,) whether the foot touches the ground."""
    return points[..., 1].min(axis=1) < ON_GROUND


def strikes(points):
    """Frames where a foot comes down (contact starts), in a motion of whole cycles (wrapping)."""
    c = contact(points)
    return np.flatnonzero(c & ~np.roll(c, 1))


def knee_flexion(motion, pose, side):
    """(F,) knee flexion in degrees: angle between thigh and shank."""
    sk = motion.skeleton
    hip, knee, ankle = (pose.positions[:, sk.index(f"{side}{j}")] for j in ("UpLeg", "Leg", "Foot"))
    a, b = knee - hip, ankle - knee
    cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def angular_acceleration(motion):
    """Largest joint angular acceleration (rad/s^2), from finite differences of local rotations."""
    q = motion.rotations
    r0, r1 = Rotation.from_quat(q[:-1].reshape(-1, 4)), Rotation.from_quat(q[1:].reshape(-1, 4))
    w = (r0.inv() * r1).as_rotvec().reshape(motion.n_frames - 1, -1, 3) * motion.fps
    return np.linalg.norm(np.diff(w, axis=0), axis=-1).max() * motion.fps


def rest_pose(sk):
    """One frame of the skeleton in its rest pose."""
    rot = np.zeros((1, sk.n_joints, 4))
    rot[..., 3] = 1
    return Motion(sk, sk.offsets[:1], rot, 120.0)


def test_skeleton_is_bvh_style_t_pose_with_winter_proportions():
    sk = example_skeleton(1.75)
    limbs = [f"{s}{j}" for s in SIDES for j in ("Shoulder", "Arm", "ForeArm", "Hand")]
    legs = [f"{s}{j}" for s in SIDES for j in ("UpLeg", "Leg", "Foot", "ToeBase")]
    assert sk.names == ("Hips", "Spine", "Chest", "Neck", "Head", *limbs, *legs)
    ends = [sk.names[p] for p in sk.end_parents]
    assert ends == ["Head", "LeftHand", "RightHand", "LeftToeBase", "RightToeBase"]
    rest = forward_kinematics(rest_pose(sk))
    y = {name: rest.positions[0, sk.index(name), 1] / 1.75 for name in sk.names}
    # Winter (2009) joint heights as fractions of stature; the head top is the stature itself
    assert rest.end_positions[0, 0, 1] == pytest.approx(1.75)
    for name, frac in (("LeftUpLeg", 0.530), ("LeftLeg", 0.285), ("LeftFoot", 0.039), ("LeftArm", 0.818)):
        assert y[name] == pytest.approx(frac, abs=1e-9)
    # T-pose: arms horizontal along +-X (left is +X), feet flat on the ground pointing +Z
    hands = rest.end_positions[0, 1:3]
    assert hands[0, 0] > 0.8 and hands[1, 0] < -0.8 and np.allclose(hands[:, 1], 0.818 * 1.75)
    toes = rest.end_positions[0, 3:5]
    assert np.all(toes[:, 2] > 0.2) and np.allclose(toes[:, 1], 0)
    heel = rest.positions[0, sk.index("LeftFoot")] + heel_offset(sk)
    assert heel[1] == pytest.approx(0) and toes[0, 2] - heel[2] == pytest.approx(0.152 * 1.75)
    assert np.allclose(example_skeleton(1.6).offsets, sk.offsets * 1.6 / 1.75)


@pytest.mark.parametrize("name", ["walk", "limp"])
def test_bone_lengths_constant(protos, name):
    m = protos[name]
    pose = forward_kinematics(m)
    sk = m.skeleton
    bones = np.linalg.norm(pose.positions[:, 1:] - pose.positions[:, sk.parents[1:]], axis=-1)
    assert np.allclose(bones, np.linalg.norm(sk.offsets[1:], axis=-1), atol=1e-9)


@pytest.mark.parametrize("name", ["walk", "limp"])
def test_feet_planted_and_above_ground(protos, name):
    m = protos[name]
    pose = forward_kinematics(m)
    for side, pts in sole(m, pose).items():
        on = (pts[:-1, :, 1] < ON_GROUND) & (pts[1:, :, 1] < ON_GROUND)
        speed = np.linalg.norm(np.diff(pts[..., [0, 2]], axis=0), axis=-1) * m.fps
        assert on.sum() > 0.3 * m.n_frames, side
        assert speed[on].max() < 0.01, f"{side} foot slides {speed[on].max():.4f} m/s while on the ground"
        assert pts[..., 1].min() >= -1e-3
        # every stride touches down; each stance has heel, ball and toe on the ground at once (foot flat)
        per_cycle = pts[..., 1].reshape(CYCLES, -1, 3).max(axis=2).min(axis=1)
        assert np.all(per_cycle < ON_GROUND)
    assert pose.positions[..., 1].min() >= -1e-3 and pose.end_positions[..., 1].min() >= -1e-3


def test_stance_symmetric_in_walk_and_shorter_on_the_limping_side(protos):
    duty = {name: {s: contact(p).mean() for s, p in sole(m).items()} for name, m in protos.items()}
    assert duty["walk"]["Left"] == pytest.approx(duty["walk"]["Right"], abs=0.01)
    assert 0.55 < duty["walk"]["Left"] < 0.68  # ~60 % stance in normal walking
    assert duty["limp"]["Left"] - duty["limp"]["Right"] > 0.15
    assert duty["limp"]["Right"] < 0.5 < duty["limp"]["Left"]


def test_stiff_knee_on_the_limping_side(protos):
    rng = {}
    for name, m in protos.items():
        pose = forward_kinematics(m)
        rng[name] = {s: np.ptp(knee_flexion(m, pose, s)) for s in SIDES}
        peak = {s: knee_flexion(m, pose, s).max() for s in SIDES}
        if name == "walk":
            assert 55 < peak["Left"] < 70 and peak["Right"] == pytest.approx(peak["Left"], abs=0.5)
        else:
            assert peak["Right"] < 16
    assert rng["limp"]["Right"] < 0.3 * rng["limp"]["Left"]
    assert rng["limp"]["Right"] < 0.3 * rng["walk"]["Right"]


def test_limp_hikes_and_circumducts_the_affected_leg(protos):
    lift = {}
    for name, m in protos.items():
        pose = forward_kinematics(m)
        sk = m.skeleton
        hips = {s: pose.positions[:, sk.index(f"{s}UpLeg")] for s in SIDES}
        feet = sole(m, pose)
        swing = ~contact(feet["Right"])
        lift[name] = (hips["Right"][swing, 1] - hips["Left"][swing, 1]).max()
        outward = -(pose.positions[:, sk.index("RightFoot"), 0] - m.root_positions[:, 0])
        lift[name + " out"] = outward[swing].max() - outward[~swing].max()
    assert lift["limp"] > 0.015 > lift["walk"]  # the right hip rises during its swing
    assert lift["limp out"] > 0.05 > lift["walk out"]  # and its foot swings out


@pytest.mark.parametrize("name", ["walk", "limp"])
def test_cycles_periodic(protos, name):
    m = protos[name]
    n = m.n_frames // CYCLES
    assert m.n_frames == n * CYCLES
    q0, q1 = m.rotations[:-n], m.rotations[n:]
    assert np.allclose(np.abs(np.sum(q0 * q1, -1)), 1, atol=1e-12)
    r0, r1 = m.root_positions[:-n], m.root_positions[n:]
    assert np.allclose(r1[:, :2], r0[:, :2], atol=1e-12)
    assert np.allclose(r1[:, 2] - r0[:, 2], r1[0, 2] - r0[0, 2], atol=1e-9)
    for pts in sole(m).values():  # each foot comes down once per cycle, n frames apart
        assert np.all(np.diff(strikes(pts)) == n)


def test_speed_cadence_and_step_length_in_human_ranges(protos):
    gait = {}
    for name, m in protos.items():
        speed = (m.root_positions[-1, 2] - m.root_positions[0, 2]) / ((m.n_frames - 1) / m.fps)
        feet = sole(m)
        stride_time = np.diff(strikes(feet["Left"])).mean() / m.fps
        c = contact(feet["Left"])
        prints = feet["Left"][c & ~np.roll(c, -1), 1, 2]  # where the ball leaves the ground
        gait[name] = dict(speed=speed, cadence=120 / stride_time, stride=np.diff(prints).mean())
        assert gait[name]["stride"] == pytest.approx(speed * stride_time, rel=1e-6)
    assert 1.0 <= gait["walk"]["speed"] <= 1.2 and 100 <= gait["walk"]["cadence"] <= 120
    assert 0.55 <= gait["walk"]["stride"] / 2 <= 0.75
    assert gait["limp"]["speed"] < 0.8 * gait["walk"]["speed"]
    assert gait["limp"]["cadence"] < 0.9 * gait["walk"]["cadence"]


@pytest.mark.parametrize("style", ["normal", "limp"])
def test_joint_angles_smooth(style):
    # a velocity jump would make the acceleration estimate grow with the frame rate; smooth motion converges
    acc = {fps: angular_acceleration(walk(style, cycles=2, fps=fps)) for fps in (120.0, 480.0)}
    assert acc[480.0] < 1.3 * acc[120.0] and acc[480.0] < 800


@pytest.mark.parametrize("style", ["normal", "limp"])
def test_whole_design_range_stays_planted_and_smooth(style):
    g = _STYLES[style]
    for cadence in g.cadences:
        for step in (g.steps[0] * 1.001, g.steps[1] * 0.999):
            m = walk(style, cycles=1, cadence=cadence, speed=step * 1.75 * cadence / 60)
            pose = forward_kinematics(m)
            for pts in sole(m, pose).values():
                on = (pts[:-1, :, 1] < ON_GROUND) & (pts[1:, :, 1] < ON_GROUND)
                assert (np.linalg.norm(np.diff(pts[..., [0, 2]], axis=0), axis=-1) * m.fps)[on].max() < 0.01
                assert pts[..., 1].min() > -1e-6
            assert angular_acceleration(m) < 800 * (cadence / 110) ** 2
            if style == "limp":
                assert knee_flexion(m, pose, "Right").max() < 16


def test_deterministic_and_shared_skeleton(protos):
    again = builtin_prototypes(cycles=CYCLES)
    for name in protos:
        assert np.array_equal(protos[name].rotations, again[name].rotations)
        assert np.array_equal(protos[name].root_positions, again[name].root_positions)
        assert protos[name].fps == 120.0 and protos[name].name == name
    assert protos["walk"].skeleton is protos["limp"].skeleton


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(style="run"), "style"),
        (dict(cycles=0), "cycles"),
        (dict(fps=5.0), "fps"),
        (dict(cadence=200.0), "cadence"),
        (dict(speed=1.8), "speed"),
        (dict(height=3.0), "height"),
    ],
)
def test_bad_arguments_name_the_field(kwargs, field):
    with pytest.raises(InputError, match=field):
        walk(**kwargs)
