"""The flat trajectory view x(t) in R^d that morphing combines linearly, and its exact inverse.

Columns of x (in this order, see TrajectoryLayout):
- root position (3) in a heading-registered frame: the first frame's horizontal root position is the origin and
  the first frame's heading is zero; height stays absolute;
- root heading (1): unwrapped yaw about the up axis, radians, relative to the first frame;
- rotation vectors (3 per joint) of each joint's local rotation relative to a per-joint reference rotation
  (log map, hemisphere continuous over time); the root's entry is its rotation with the heading removed;
- local translations (3 per non-root joint) only when the motion animates them (BVH position channels).

Linear combinations of such vectors are meaningful only between motions that share the references, so
prototypes that are morphed together take theirs from reference_rotations over all of them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from morphlab.errors import ArgumentError
from morphlab.stimuli.core.motion import UP_AXIS, Motion, Skeleton
from morphlab.stimuli.core.quaternion import quat_conj, quat_mul, quat_rotate
from morphlab.stimuli.core.rotations import continuous_sign, exp_map, log_map, mean_rotation, split_heading, yaw_quat


@dataclass(frozen=True, eq=False)
class TrajectoryLayout:
    """What the columns of a trajectory mean, and the registration to undo."""

    skeleton: Skeleton
    references: np.ndarray  # (J, 4) reference rotation per joint (root: heading-free)
    origin: np.ndarray  # (3,) world position subtracted before rotating (up component 0)
    heading0: float  # world heading of the first frame, radians
    animated_translations: bool = False

    @property
    def n_joints(self) -> int:
        return self.skeleton.n_joints

    root_position = slice(0, 3)
    heading = slice(3, 4)

    @property
    def rotations(self) -> slice:
        return slice(4, 4 + 3 * self.n_joints)

    @property
    def translations(self) -> slice:
        start = self.rotations.stop
        return slice(start, start + (3 * (self.n_joints - 1) if self.animated_translations else 0))

    @property
    def dims(self) -> int:
        return self.translations.stop

    def joint(self, j: int) -> slice:
        """Columns of joint j's rotation vector."""
        return slice(4 + 3 * j, 7 + 3 * j)


def heading_free_rotations(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """(heading (F,), local rotations (F, J, 4) with the root's heading removed)."""
    heading, tilt = split_heading(continuous_sign(motion.rotations[:, 0]))
    q = motion.rotations.copy()
    q[:, 0] = tilt
    return heading, q


def reference_rotations(motions: Sequence[Motion]) -> np.ndarray:
    """Per-joint mean (chordal) of the heading-free local rotations over all frames of all motions: (J, 4)."""
    n = {m.skeleton.n_joints for m in motions}
    if len(n) != 1:
        raise ArgumentError(
            "reference_rotations", "motions", f"expected motions of one topology, found joint counts {sorted(n)}"
        )
    q = np.concatenate([heading_free_rotations(m)[1] for m in motions], axis=0)
    return np.stack([mean_rotation(q[:, j]) for j in range(q.shape[1])])


def to_trajectory(motion: Motion, references: np.ndarray | None = None) -> tuple[np.ndarray, TrajectoryLayout]:
    """Flatten a motion into the trajectory x(t) that morphing combines linearly (see module docstring).

    Parameters
    ----------
    motion : Motion
        F frames, J joints.
    references : ndarray, shape (J, 4), optional
        Per-joint reference rotations of the log map; shared by all prototypes of a morph
        (``reference_rotations(prototypes)``). Default: this motion's own.

    Returns
    -------
    x : ndarray, shape (F, d)
        Root position in the first frame's heading-registered ground frame (3), root heading (1), and a
        rotation vector per joint (3 J), so d = 4 + 3 J plus any animated joint translations.
    layout : TrajectoryLayout
        What ``from_trajectory`` needs to invert it exactly.

    Examples
    --------
    >>> import numpy as np
    >>> from morphlab.stimuli import builtin_prototypes, forward_kinematics, from_trajectory, to_trajectory
    >>> walk = builtin_prototypes()["walk"]
    >>> x, layout = to_trajectory(walk)
    >>> x.shape == (walk.n_frames, 4 + 3 * walk.skeleton.n_joints)
    True
    >>> back = from_trajectory(x, layout, walk.fps)
    >>> bool(np.abs(forward_kinematics(back).positions - forward_kinematics(walk).positions).max() < 1e-9)
    True
    """
    if references is None:
        references = reference_rotations([motion])
    references = np.asarray(references, dtype=float)
    if references.shape != (motion.skeleton.n_joints, 4):
        raise ArgumentError(
            "to_trajectory", "references", f"expected shape ({motion.skeleton.n_joints}, 4), found {references.shape}"
        )
    heading, q = heading_free_rotations(motion)
    rel = continuous_sign(quat_mul(quat_conj(references)[None], q))
    origin = motion.root_positions[0].copy()
    origin[UP_AXIS] = 0.0
    heading0 = float(heading[0])
    unturn = yaw_quat(np.full(motion.n_frames, -heading0))
    root = quat_rotate(unturn, motion.root_positions - origin)
    parts = [root, (heading - heading0)[:, None], log_map(rel).reshape(motion.n_frames, -1)]
    translations = motion.joint_translations
    animated = translations is not None
    if translations is not None:
        parts.append(translations[:, 1:].reshape(motion.n_frames, -1))
    layout = TrajectoryLayout(motion.skeleton, references, origin, heading0, animated)
    return np.concatenate(parts, axis=1), layout


def from_trajectory(
    x: np.ndarray, layout: TrajectoryLayout, fps: float, skeleton: Skeleton | None = None, name: str = ""
) -> Motion:
    """Exact inverse of to_trajectory; a different skeleton of the same topology gets the same joint angles.

    Parameters
    ----------
    x : ndarray, shape (F, d)
        A trajectory in the columns of ``layout``.
    layout : TrajectoryLayout
        From ``to_trajectory`` (or a blend of layouts).
    fps : float
        Frame rate of the result (Hz).
    skeleton : Skeleton, optional
        Bone lengths to use (default: the layout's).
    name : str
        Name of the result.

    Returns
    -------
    Motion
        F frames. See ``to_trajectory`` for an example.
    """
    skeleton = layout.skeleton if skeleton is None else skeleton
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != layout.dims:
        raise ArgumentError(
            "from_trajectory", "x", f"expected shape (F, {layout.dims}): the layout's columns, found {x.shape}"
        )
    if skeleton.n_joints != layout.n_joints:
        raise ArgumentError(
            "from_trajectory",
            "skeleton",
            f"expected {layout.n_joints} joints as the trajectory, found {skeleton.n_joints}",
        )
    f, n = len(x), layout.n_joints
    heading = x[:, 3] + layout.heading0
    root = quat_rotate(yaw_quat(np.full(f, layout.heading0)), x[:, layout.root_position]) + layout.origin
    q = quat_mul(layout.references[None], exp_map(x[:, layout.rotations].reshape(f, n, 3)))
    q[:, 0] = quat_mul(yaw_quat(heading), q[:, 0])
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    jt = None
    if layout.animated_translations:
        jt = np.concatenate([np.zeros((f, 1, 3)), x[:, layout.translations].reshape(f, n - 1, 3)], axis=1)
        jt[:, 0] = root
    return Motion(skeleton, root, q, fps, joint_translations=jt, name=name)
