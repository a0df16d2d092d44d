"""Motion data types: skeleton, skeletal motion, marker motion, and forward kinematics.

Conventions (fixed at load time by the readers, assumed everywhere else):
- lengths in metres, Y is up, the ground is the plane y = 0 as recorded (no floor fitting);
- quaternions are scipy's scalar-last (x, y, z, w);
- joints are in topological order (a parent comes before its children), root first;
- a joint's world orientation is parent_world * local, its world position is
  parent_world_position + parent_world_orientation.apply(local offset).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from morphlab.errors import InputError
from morphlab.stimuli.core.quaternion import quat_mul

UP_AXIS = 1  # index of the vertical axis (Y)


class MotionFormatError(InputError):
    """Bad motion input (file, line or field, what was expected, what was found)."""


@dataclass(frozen=True, eq=False)
class Skeleton:
    """Joint hierarchy with rest offsets (metres) and end sites.

    channels keeps each joint's source channel layout (e.g. ('Xposition', ..., 'Zrotation')) so a
    BVH writer can reproduce the file's channel order; readers of other formats fill in a default.
    """

    names: tuple[str, ...]
    parents: np.ndarray  # (J,) int, -1 for the root
    offsets: np.ndarray  # (J, 3) rest offset from the parent joint
    end_parents: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # (E,) joint index
    end_offsets: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (E, 3)
    channels: tuple[tuple[str, ...], ...] = ()

    def __post_init__(self):
        parents = np.asarray(self.parents, dtype=int)
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets", np.asarray(self.offsets, dtype=float).reshape(-1, 3))
        object.__setattr__(self, "end_parents", np.asarray(self.end_parents, dtype=int).reshape(-1))
        object.__setattr__(self, "end_offsets", np.asarray(self.end_offsets, dtype=float).reshape(-1, 3))
        n = len(self.names)
        if parents.shape != (n,) or self.offsets.shape != (n, 3):
            raise ValueError(f"skeleton: {n} names but parents {parents.shape}, offsets {self.offsets.shape}")
        if n == 0 or parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, n)):
            raise ValueError("skeleton: joints must be in topological order with a single root at index 0")
        if len(set(self.names)) != n:
            raise ValueError("skeleton: joint names must be unique")
        if not self.channels:
            default = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
            object.__setattr__(self, "channels", (default,) + (default[3:],) * (n - 1))

    @property
    def n_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"skeleton has no joint {name!r}; joints: {', '.join(self.names)}") from None

    def children(self, j: int) -> np.ndarray:
        return np.flatnonzero(self.parents == j)

    def scaled(self, factor: float) -> Skeleton:
        return replace(self, offsets=self.offsets * factor, end_offsets=self.end_offsets * factor)


@dataclass(frozen=True, eq=False)
class Motion:
    """A skeletal motion: root trajectory plus local joint rotations, sampled at fps.

    joint_translations holds per-frame local translations of every joint when the source animates
    them (BVH position channels on non-root joints, as in the Bandai files); None means the
    skeleton's rest offsets. The root's row is ignored there: root_positions is authoritative.
    notes records what the loader converted (units, axes, rates) so a user can see it.
    """

    skeleton: Skeleton
    root_positions: np.ndarray  # (F, 3) metres
    rotations: np.ndarray  # (F, J, 4) local quaternions, scalar-last
    fps: float
    joint_translations: np.ndarray | None = None  # (F, J, 3) or None
    name: str = ""
    notes: tuple[str, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "root_positions", np.asarray(self.root_positions, dtype=float))
        object.__setattr__(self, "rotations", np.asarray(self.rotations, dtype=float))
        f, j = self.root_positions.shape[0], self.skeleton.n_joints
        if self.root_positions.shape != (f, 3) or self.rotations.shape != (f, j, 4):
            raise ValueError(
                f"motion {self.name!r}: root_positions {self.root_positions.shape} and rotations "
                f"{self.rotations.shape} do not match {j} joints"
            )
        if self.joint_translations is not None:
            jt = np.asarray(self.joint_translations, dtype=float)
            if jt.shape != (f, j, 3):
                raise ValueError(f"motion {self.name!r}: joint_translations {jt.shape}, expected {(f, j, 3)}")
            object.__setattr__(self, "joint_translations", jt)
        if not self.fps > 0:
            raise ValueError(f"motion {self.name!r}: fps must be positive, got {self.fps}")

    @property
    def n_frames(self) -> int:
        return self.root_positions.shape[0]

    @property
    def duration(self) -> float:
        return self.n_frames / self.fps

    def local_translations(self) -> np.ndarray:
        """(F, J, 3) local translation of every joint (root row = root position)."""
        if self.joint_translations is None:
            t = np.broadcast_to(self.skeleton.offsets, (self.n_frames, self.skeleton.n_joints, 3)).copy()
        else:
            t = self.joint_translations.copy()
        t[:, 0] = self.root_positions
        return t


@dataclass(frozen=True, eq=False)
class MarkerMotion:
    """Point-only motion (C3D markers): positions in metres, NaN where a marker was not seen."""

    positions: np.ndarray  # (F, M, 3)
    labels: tuple[str, ...]
    fps: float
    name: str = ""
    notes: tuple[str, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "positions", np.asarray(self.positions, dtype=float))
        if self.positions.ndim != 3 or self.positions.shape[1:] != (len(self.labels), 3):
            raise ValueError(
                f"marker motion {self.name!r}: positions {self.positions.shape} do not match {len(self.labels)} labels"
            )
        if not self.fps > 0:
            raise ValueError(f"marker motion {self.name!r}: fps must be positive, got {self.fps}")

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]


@dataclass(frozen=True, eq=False)
class Pose:
    """World-space result of forward kinematics."""

    positions: np.ndarray  # (F, J, 3) joint positions
    orientations: np.ndarray  # (F, J, 4) joint world quaternions
    end_positions: np.ndarray  # (F, E, 3) end-site positions


def forward_kinematics(motion: Motion) -> Pose:
    """World positions and orientations of every joint and end site, vectorised over frames.

    The only loops run over joints (tens), each step a batched quaternion product (numpy; scipy's
    Rotation products are much slower per element) or a vector sum over all frames. Local rotations
    are normalised first, as scipy's from_quat does.
    """
    sk = motion.skeleton
    f, n = motion.n_frames, sk.n_joints
    norms = np.sqrt(np.einsum("fjc,fjc->fj", motion.rotations, motion.rotations))
    if not norms.all():
        raise ValueError(f"motion {motion.name!r}: zero quaternion among the local rotations")
    # joints on axis 0 while looping, so that each joint's frames are contiguous
    local = np.ascontiguousarray((motion.rotations / norms[..., None]).transpose(1, 0, 2))
    quat = np.empty((n, f, 4))
    quat[0] = local[0]
    for j in range(1, n):
        quat[j] = quat_mul(quat[sk.parents[j]], local[j])
    mats = Rotation.from_quat(quat.reshape(-1, 4)).as_matrix().reshape(n, f, 3, 3)
    pos = np.empty((n, f, 3))
    pos[0] = motion.root_positions
    for j in range(1, n):
        p = sk.parents[j]
        if motion.joint_translations is None:
            pos[j] = pos[p] + mats[p] @ sk.offsets[j]
        else:
            pos[j] = pos[p] + np.einsum("fik,fk->fi", mats[p], motion.joint_translations[:, j])
    ep = sk.end_parents
    end = pos[ep].transpose(1, 0, 2) + np.einsum("efik,ek->fei", mats[ep], sk.end_offsets)
    return Pose(pos.transpose(1, 0, 2), quat.transpose(1, 0, 2), end)
