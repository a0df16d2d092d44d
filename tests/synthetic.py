"""Small synthetic motions for unit tests that must not depend on any file."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from morphlab.stimuli.core.motion import Motion, Skeleton


def chain_skeleton(n: int = 5, seed: int = 0) -> Skeleton:
    """A branching chain of n joints with random offsets (metres)."""
    rng = np.random.default_rng(seed)
    parents = np.array([-1] + [int(rng.integers(0, j)) for j in range(1, n)])
    offsets = rng.normal(0, 0.2, (n, 3))
    offsets[0] = 0.0
    return Skeleton(
        tuple(f"j{j}" for j in range(n)), parents, offsets, end_parents=[n - 1], end_offsets=[[0.0, 0.1, 0.0]]
    )


def smooth_motion(
    skeleton: Skeleton,
    frames: int = 200,
    fps: float = 100.0,
    seed: int = 0,
    amplitude: float = 1.5,
    animated: bool = False,
) -> Motion:
    """Smooth random rotations (large enough to cross angle pi), a turning, walking root."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    n = skeleton.n_joints
    freq = rng.uniform(0.2, 1.0, (n, 3))
    phase = rng.uniform(0, 2 * np.pi, (n, 3))
    rv = amplitude * np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None])
    rv[:, 0, 1] += 2.5 * t  # root keeps turning: heading passes several multiples of pi
    q = Rotation.from_rotvec(rv.reshape(-1, 3)).as_quat().reshape(frames, n, 4)
    q *= np.where(rng.random((frames, n, 1)) < 0.5, -1.0, 1.0)  # arbitrary signs, as files give them
    root = np.stack([np.cos(t), 0.9 + 0.05 * np.sin(5 * t), 1.3 * t], axis=1) + rng.normal(0, 1, 3)
    jt = None
    if animated:
        jt = skeleton.offsets[None] * (1.0 + 0.1 * np.sin(3 * t))[:, None, None]
    return Motion(skeleton, root, q, fps, joint_translations=jt, name="synthetic")
