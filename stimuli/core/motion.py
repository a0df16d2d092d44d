"""Motion data types: skeleton, skeletal motion, marker motion, and forward kinematics.

Conventions (fixed at load time by the readers, assumed everywhere else):
- lengths in metres, Y is up, the ground is the plane y = 0 as recorded (no floor fitting);
- quaternions are scipy's scalar-last (x, y, z, w);
- joints are in topological order (a parent comes before its children), root first;
- a joint's world orientation is parent_world * local, its world position is
  parent_world_position + parent_world_orientation.apply(local offset).

Physical bounds, checked where data enters (every reader, `--fps`, validate()):
- frame rates from MIN_FPS to MAX_FPS (1 Hz - 10 kHz): slower is no motion capture, faster than any
  capture system and would only multiply memory and time;
- every sample finite and no coordinate farther than MAX_DISTANCE_M (1 km) from the origin: root positions,
  joint offsets and translations, markers. A lab's capture volume is tens of metres; a sample beyond 1 km is
  a corrupt file (or a unit error of 10^3 and more), and the numeric code would turn it into plausible-looking
  metrics. World positions are then bounded by the skeleton depth times 1 km, far from overflow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from numbers import Real

import numpy as np

from morphlab.errors import ArgumentError, InputError
from morphlab.stimuli.core.quaternion import quat_mul, quat_to_matrix

UP_AXIS = 1  # index of the vertical axis (Y)
MIN_FPS, MAX_FPS = 1.0, 10_000.0  # Hz, see the module docstring
MAX_DISTANCE_M = 1000.0


class MotionFormatError(InputError):
    """Bad motion input (file, line or field, what was expected, what was found)."""


def rate_problem(fps) -> str | None:
    """Why fps (Hz) is no frame rate (not a real number, not finite, outside MIN_FPS..MAX_FPS); None if it is one."""
    if isinstance(fps, bool) or not isinstance(fps, Real):
        return f"expected a frame rate in Hz (a number), found {type(fps).__name__} {fps!r}"
    if not (math.isfinite(fps) and MIN_FPS <= float(fps) <= MAX_FPS):
        return f"expected a frame rate of {MIN_FPS:g} to {MAX_FPS:g} Hz, found {fps!r}"
    return None


def check_rate(fps, source, where: str | int | None = "fps", error: type[InputError] = MotionFormatError) -> float:
    """fps as a float if it is a frame rate (see rate_problem); ``error`` naming source and where otherwise."""
    problem = rate_problem(fps)
    if problem:
        raise error(source, where, problem)
    return float(fps)


def _first_far(x: np.ndarray) -> tuple[int, ...] | None:
    """Index of the first sample (..., 3) that is not finite or lies beyond MAX_DISTANCE_M; None if none."""
    with np.errstate(over="ignore", invalid="ignore"):
        bad = ~(np.abs(x) <= MAX_DISTANCE_M).all(axis=-1)  # NaN compares False: caught too
    if not bad.any():
        return None
    return tuple(int(i) for i in np.argwhere(bad)[0])


def check_samples(motion: Motion | MarkerMotion, source) -> None:
    """MotionFormatError naming source, frame and joint (or marker) for the first sample that is not finite or
    has a coordinate beyond MAX_DISTANCE_M (module docstring). Unseen markers (all three coordinates NaN) are
    missing samples, not bad ones."""
    limit = f"finite coordinates within {MAX_DISTANCE_M:g} m of the origin (see morphlab.stimuli.core.motion)"
    if isinstance(motion, MarkerMotion):
        pos = motion.positions
        seen = ~np.isnan(pos).all(axis=-1)
        found = _first_far(np.where(seen[..., None], pos, 0.0))
        if found is not None:
            f, m = found
            raise MotionFormatError(
                source, f"frame {f}, marker {motion.labels[m]}", f"expected {limit}, found {pos[f, m].tolist()}"
            )
        return
    sk = motion.skeleton
    for what, offsets, names in (
        ("offset", sk.offsets, sk.names),
        ("end-site offset", sk.end_offsets, [sk.names[p] for p in sk.end_parents]),
    ):
        found = _first_far(offsets)
        if found is not None:
            raise MotionFormatError(
                source,
                f"joint {names[found[0]]}",
                f"expected an {what} within {MAX_DISTANCE_M:g} m, found {offsets[found[0]].tolist()}",
            )
    found = _first_far(motion.root_positions)
    if found is not None:
        raise MotionFormatError(
            source,
            f"frame {found[0]}, joint {sk.names[0]}",
            f"expected {limit}, found the root at {motion.root_positions[found[0]].tolist()}",
        )
    if motion.joint_translations is not None:
        found = _first_far(motion.joint_translations[:, 1:])
        if found is not None:
            f, j = found[0], found[1] + 1
            raise MotionFormatError(
                source,
                f"frame {f}, joint {sk.names[j]}",
                f"expected translations within {MAX_DISTANCE_M:g} m, found {motion.joint_translations[f, j].tolist()}",
            )
    with np.errstate(invalid="ignore"):
        norms = np.linalg.norm(motion.rotations, axis=-1)
    bad = np.argwhere(~(norms > 1e-12) | ~np.isfinite(norms))
    if len(bad):
        f, j = (int(i) for i in bad[0])
        raise MotionFormatError(
            source,
            f"frame {f}, joint {sk.names[j]}",
            f"expected a finite rotation, found the quaternion {motion.rotations[f, j].tolist()}",
        )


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
            raise ArgumentError(
                "Skeleton",
                "parents, offsets",
                f"expected {n} of each for {n} names, found parents {parents.shape} and offsets {self.offsets.shape}",
            )
        if n == 0 or parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, n)):
            raise ArgumentError(
                "Skeleton",
                "parents",
                "expected joints in topological order with a single root at index 0 "
                f"(parents[0] = -1, 0 <= parents[j] < j), found {parents.tolist()[:8]}...",
            )
        if len(set(self.names)) != n:
            raise ArgumentError(
                "Skeleton",
                "names",
                "expected unique joint names, found "
                f"{sorted({x for x in self.names if self.names.count(x) > 1})} more than once",
            )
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

    def __repr__(self) -> str:
        shown = ", ".join(self.names[:4]) + (", ..." if self.n_joints > 4 else "")
        return f"Skeleton({self.n_joints} joints: {shown}; {len(self.end_parents)} end sites)"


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
            raise ArgumentError(
                "Motion",
                "root_positions, rotations",
                f"expected shapes (F, 3) and (F, {j}, 4) for {j} joints, found {self.root_positions.shape} and "
                f"{self.rotations.shape}",
            )
        if self.joint_translations is not None:
            jt = np.asarray(self.joint_translations, dtype=float)
            if jt.shape != (f, j, 3):
                raise ArgumentError("Motion", "joint_translations", f"expected shape {(f, j, 3)}, found {jt.shape}")
            object.__setattr__(self, "joint_translations", jt)
        if not (isinstance(self.fps, Real) and 0 < self.fps < math.inf):
            raise ArgumentError("Motion", "fps", f"expected a positive finite frame rate, found {self.fps!r}")

    @property
    def n_frames(self) -> int:
        return self.root_positions.shape[0]

    @property
    def duration(self) -> float:
        return self.n_frames / self.fps

    def __repr__(self) -> str:
        return (
            f"Motion({self.name or 'unnamed'!r}: {self.n_frames} frames at {self.fps:g} Hz = {self.duration:.2f} s, "
            f"{self.skeleton.n_joints} joints)"
        )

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
            raise ArgumentError(
                "MarkerMotion",
                "positions",
                f"expected shape (F, {len(self.labels)}, 3) for {len(self.labels)} labels, "
                f"found {self.positions.shape}",
            )
        if not (isinstance(self.fps, Real) and 0 < self.fps < math.inf):
            raise ArgumentError("MarkerMotion", "fps", f"expected a positive finite frame rate, found {self.fps!r}")

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    def __repr__(self) -> str:
        name = self.name or "unnamed"
        return f"MarkerMotion({name!r}: {self.n_frames} frames at {self.fps:g} Hz, {len(self.labels)} markers)"


@dataclass(frozen=True, eq=False, repr=False)
class Pose:
    """World-space result of forward kinematics."""

    positions: np.ndarray  # (F, J, 3) joint positions
    orientations: np.ndarray  # (F, J, 4) joint world quaternions
    end_positions: np.ndarray  # (F, E, 3) end-site positions

    def __repr__(self) -> str:
        f, j, _ = self.positions.shape
        return f"Pose({f} frames, {j} joints, {self.end_positions.shape[1]} end sites)"


def forward_kinematics(motion: Motion) -> Pose:
    """World positions and orientations of every joint and end site, vectorised over frames.

    The only loops run over joints (tens), each step a batched quaternion product (numpy; scipy's
    Rotation products are much slower per element) or a vector sum over all frames. Local rotations
    are normalised first, as scipy's from_quat does.

    Parameters
    ----------
    motion : Motion
        F frames of a skeleton of J joints and E end sites.

    Returns
    -------
    Pose
        ``positions`` (F, J, 3) and ``end_positions`` (F, E, 3) in metres, ``orientations`` (F, J, 4) world
        quaternions (scalar last).

    Examples
    --------
    >>> from morphlab.stimuli import builtin_prototypes, forward_kinematics
    >>> walk = builtin_prototypes()["walk"]
    >>> pose = forward_kinematics(walk)
    >>> pose.positions.shape == (walk.n_frames, walk.skeleton.n_joints, 3)
    True
    >>> bool(abs(pose.positions[:, 0] - walk.root_positions).max() == 0)  # the root is where it was put
    True
    """
    sk = motion.skeleton
    f, n = motion.n_frames, sk.n_joints
    norms = np.sqrt(np.einsum("fjc,fjc->fj", motion.rotations, motion.rotations))
    if not norms.all():
        raise ArgumentError(
            "forward_kinematics",
            "motion",
            f"motion {motion.name!r}: expected non-zero quaternions, found a zero one among the local rotations",
        )
    # joints on axis 0 while looping, so that each joint's frames are contiguous
    local = np.ascontiguousarray((motion.rotations / norms[..., None]).transpose(1, 0, 2))
    quat = np.empty((n, f, 4))
    quat[0] = local[0]
    for j in range(1, n):
        quat[j] = quat_mul(quat[sk.parents[j]], local[j])
    mats = quat_to_matrix(quat)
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
