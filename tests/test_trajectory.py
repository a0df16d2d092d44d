from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from morphlab.stimuli.core.motion import forward_kinematics
from morphlab.stimuli.core.trajectory import from_trajectory, reference_rotations, to_trajectory
from tests.synthetic import chain_skeleton, smooth_motion


@pytest.mark.parametrize("animated", [False, True])
def test_round_trip_is_exact_in_world_positions(animated):
    m = smooth_motion(chain_skeleton(7), animated=animated)
    x, layout = to_trajectory(m)
    assert x.shape == (m.n_frames, layout.dims)
    back = from_trajectory(x, layout, m.fps)
    a, b = forward_kinematics(m), forward_kinematics(back)
    np.testing.assert_allclose(b.positions, a.positions, atol=1e-9)
    np.testing.assert_allclose(b.end_positions, a.end_positions, atol=1e-9)
    assert np.max(np.abs(np.abs(np.sum(a.orientations * b.orientations, -1)) - 1)) < 1e-9


def test_registration_puts_first_frame_at_origin_facing_zero_and_is_invariant():
    m = smooth_motion(chain_skeleton(6))
    x, layout = to_trajectory(m)
    np.testing.assert_allclose(x[0, [0, 2]], 0.0, atol=1e-12)
    assert x[0, 3] == pytest.approx(0.0, abs=1e-12)
    assert x[0, 1] == pytest.approx(m.root_positions[0, 1])  # height stays absolute
    # the same motion turned about the up axis and moved elsewhere has the same trajectory
    turn = Rotation.from_euler("y", 2.2)
    rotations = m.rotations.copy()
    rotations[:, 0] = (turn * Rotation.from_quat(m.rotations[:, 0])).as_quat()
    moved = replace(m, root_positions=turn.apply(m.root_positions) + [5.0, 0.0, -3.0], rotations=rotations)
    x2, _ = to_trajectory(moved, layout.references)
    np.testing.assert_allclose(x2, x, atol=1e-9)


def test_trajectory_is_continuous_for_smooth_motion():
    m = smooth_motion(chain_skeleton(6), frames=400)
    x, _ = to_trajectory(m)
    # per-frame steps are bounded by the motion's smoothness (no 2*pi or sign jumps)
    assert np.max(np.abs(np.diff(x, axis=0))) < 0.2


def test_shared_references_and_other_skeleton():
    a, b = smooth_motion(chain_skeleton(5), seed=1), smooth_motion(chain_skeleton(5), seed=2)
    ref = reference_rotations([a, b])
    xa, la = to_trajectory(a, ref)
    xb, lb = to_trajectory(b, ref)
    np.testing.assert_array_equal(la.references, lb.references)
    # another skeleton of the same topology keeps the joint angles
    other = replace(a.skeleton, offsets=a.skeleton.offsets * 1.3)
    back = from_trajectory(xa, la, a.fps, skeleton=other)
    np.testing.assert_allclose(back.rotations, from_trajectory(xa, la, a.fps).rotations, atol=1e-12)
    with pytest.raises(ValueError, match="joints"):
        from_trajectory(xa, la, a.fps, skeleton=chain_skeleton(4))
    with pytest.raises(ValueError, match="columns"):
        from_trajectory(xa[:, :-1], la, a.fps)
