import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from morphlab.stimuli.core.motion import forward_kinematics
from morphlab.stimuli.core.ops import resample_fps, resample_steps, trim
from morphlab.stimuli.core.quaternion import quat_mul, quat_rotate
from morphlab.stimuli.core.rotations import (
    continuous_sign,
    exp_map,
    log_map,
    rotvec_continuous,
    slerp_resample,
    split_heading,
    yaw_quat,
)
from tests.synthetic import chain_skeleton, smooth_motion

rng = np.random.default_rng(1)


def same_rotation(a, b, tol=1e-9):
    return np.max(np.abs(np.abs(np.sum(a * b, axis=-1)) - 1.0)) < tol


def test_quat_mul_matches_scipy():
    a, b = Rotation.random(50, rng=rng), Rotation.random(50, rng=rng)
    assert same_rotation(quat_mul(a.as_quat(), b.as_quat()), (a * b).as_quat())


def test_quat_rotate_matches_scipy():
    r = Rotation.random(50, rng=rng)
    v = rng.normal(size=(50, 3))
    np.testing.assert_allclose(quat_rotate(r.as_quat(), v), r.apply(v), atol=1e-12)


def test_log_map_matches_scipy_below_pi_and_inverts_exactly():
    q = Rotation.random(200, rng=rng).as_quat()
    q[q[:, 3] < 0] *= -1
    np.testing.assert_allclose(log_map(q), Rotation.from_quat(q).as_rotvec(), atol=1e-12)
    assert same_rotation(exp_map(log_map(q)), q)
    tiny = Rotation.from_rotvec([[1e-14, 0, 0], [0, 0, 0]]).as_quat()
    np.testing.assert_allclose(log_map(tiny), [[1e-14, 0, 0], [0, 0, 0]], atol=1e-20)


def test_rotvec_is_continuous_through_angle_pi_with_random_signs():
    angle = np.linspace(0, 1.9 * np.pi, 400)  # passes pi about a fixed axis
    axis = np.array([0.6, 0.0, 0.8])
    q = Rotation.from_rotvec(angle[:, None] * axis).as_quat()
    q *= np.where(rng.random((400, 1)) < 0.5, -1.0, 1.0)
    r = rotvec_continuous(q)
    assert np.max(np.linalg.norm(np.diff(r, axis=0), axis=1)) < 2 * (angle[1] - angle[0])
    assert same_rotation(exp_map(r), q)
    # scipy folds into [0, pi] and jumps; ours does not
    assert np.max(np.linalg.norm(np.diff(Rotation.from_quat(q).as_rotvec(), axis=0), axis=1)) > 1.0


def test_continuous_sign_keeps_rotation_and_hemisphere():
    q = Rotation.random(100, rng=rng).as_quat()
    c = continuous_sign(q)
    assert same_rotation(c, q) and c[0, 3] >= 0


def test_split_heading_recomposes_and_removes_twist():
    q = Rotation.random(100, rng=rng).as_quat()
    heading, tilt = split_heading(q)
    assert same_rotation(quat_mul(yaw_quat(heading), tilt), q)
    np.testing.assert_allclose(tilt[:, 1], 0.0, atol=1e-12)
    h = np.array([0.3, -2.0, 3.0])
    np.testing.assert_allclose(split_heading(yaw_quat(h))[0], np.unwrap(h), atol=1e-12)


def test_slerp_resample_matches_scipy_slerp():
    q = Rotation.random(10, rng=rng)
    t = np.sort(rng.uniform(0, 9, 57))
    expected = Slerp(np.arange(10), q)(t).as_quat()
    ours = slerp_resample(np.stack([q.as_quat(), q.as_quat()], axis=1), t)
    assert same_rotation(ours[:, 0], expected, 1e-9) and same_rotation(ours[:, 1], expected, 1e-9)


def test_resample_fps_halving_keeps_every_other_frame():
    m = smooth_motion(chain_skeleton(), frames=121, fps=120.0)
    half = resample_fps(m, 60.0)
    assert half.n_frames == 61 and half.fps == 60.0
    np.testing.assert_allclose(forward_kinematics(half).positions, forward_kinematics(m).positions[::2], atol=1e-9)


def test_resample_steps_keeps_span_and_endpoints():
    m = smooth_motion(chain_skeleton(), frames=150, fps=100.0)
    r = resample_steps(m, 200)
    assert r.n_frames == 200
    assert (r.n_frames - 1) / r.fps == pytest.approx((m.n_frames - 1) / m.fps)
    p, q = forward_kinematics(r).positions, forward_kinematics(m).positions
    np.testing.assert_allclose(p[[0, -1]], q[[0, -1]], atol=1e-9)
    # linear root positions resample exactly
    lin = trim(m, 0, 2)
    np.testing.assert_allclose(
        resample_steps(lin, 5).root_positions, np.linspace(lin.root_positions[0], lin.root_positions[1], 5), atol=1e-12
    )


def test_trim_and_errors():
    m = smooth_motion(chain_skeleton(), frames=50)
    t = trim(m, 10, -10)
    assert t.n_frames == 30 and np.array_equal(t.root_positions, m.root_positions[10:40])
    with pytest.raises(ValueError, match="leaves none"):
        trim(m, 40, 20)
    with pytest.raises(ValueError, match="positive"):
        resample_fps(m, 0)


def test_smoothstep_rises_from_0_to_1_with_flat_ends():
    from morphlab.stimuli.core.ops import smoothstep

    x = np.linspace(-0.5, 1.5, 2001)
    y = smoothstep(x)
    assert np.all(y[x <= 0] == 0) and np.all(y[x >= 1] == 1) and np.all(np.diff(y) >= 0)
    assert np.allclose(y + smoothstep(1 - x), 1)  # point-symmetric about (0.5, 0.5)
    h = 1e-4  # first and second derivatives vanish at both ends: a fade adds no jerk
    for end in (0.0, 1.0):
        d1 = (smoothstep(end + h) - smoothstep(end - h)) / (2 * h)
        d2 = (smoothstep(end + h) - 2 * smoothstep(end) + smoothstep(end - h)) / h**2
        assert abs(d1) < 1e-6 and abs(d2) < 1e-2  # a cubic smoothstep gives about 3
