"""Rotation utilities over scipy.spatial.transform: continuous log/exp maps, heading, slerp.

Quaternions are scalar-last (x, y, z, w) arrays of any batch shape (..., 4); time is axis 0.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from morphlab.stimuli.core.motion import UP_AXIS
from morphlab.stimuli.core.quaternion import quat_conj, quat_mul


def continuous_sign(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs so consecutive frames lie in the same hemisphere (q_t · q_{t-1} >= 0).

    The first frame is put into w >= 0. Axis 0 is time; any trailing batch shape is allowed.
    """
    q = np.array(q, dtype=float)
    if len(q) == 0:
        return q
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.concatenate([(q[:1, ..., 3] < 0), dots < 0], axis=0)
    sign = np.where(np.cumsum(flips, axis=0) % 2 == 1, -1.0, 1.0)
    return q * sign[..., None]


def log_map(q: np.ndarray) -> np.ndarray:
    """Rotation vectors of quaternions without folding the angle into [0, pi].

    With continuous_sign applied first, the result is continuous over time while the angle stays below 2*pi
    (it may exceed pi); joint rotations relative to a reference never get near 2*pi, and the one unbounded
    rotation, the root's heading, is split off and unwrapped separately (split_heading).
    """
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 3])
    # angle / sin(angle/2) -> 2 as s -> 0 (series keeps small rotations exact)
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0 / np.where(q[..., 3] < 0, -1.0, 1.0))
    return v * scale[..., None]


def exp_map(r: np.ndarray) -> np.ndarray:
    """Quaternions (w >= 0 not enforced) of rotation vectors; inverse of log_map."""
    angle = np.linalg.norm(r, axis=-1)
    half = 0.5 * angle
    # sin(angle/2)/angle -> 1/2 as angle -> 0
    k = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([r * k[..., None], np.cos(half)[..., None]], axis=-1)


def rotvec_continuous(q: np.ndarray) -> np.ndarray:
    """Log map with hemisphere continuity over time (axis 0)."""
    return log_map(continuous_sign(q))


def yaw_quat(angle: np.ndarray) -> np.ndarray:
    """Quaternions of rotations by angle (radians) about the up axis."""
    angle = np.asarray(angle, dtype=float)
    q = np.zeros(angle.shape + (4,))
    q[..., UP_AXIS] = np.sin(0.5 * angle)
    q[..., 3] = np.cos(0.5 * angle)
    return q


def split_heading(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Swing-twist split q = yaw(heading) * tilt about the up axis.

    Returns (heading in radians, unwrapped over axis 0; tilt quaternions with no up-axis twist).
    """
    heading = np.unwrap(2.0 * np.arctan2(q[..., UP_AXIS], q[..., 3]), axis=0)
    return heading, quat_mul(quat_conj(yaw_quat(heading)), q)


def slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation between batches q0 and q1 at fractions u (broadcast on the batch)."""
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where((dot < 0)[..., None], -q1, q1)
    dot = np.clip(np.abs(dot), -1.0, 1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    small = sin < 1e-9
    safe = np.where(small, 1.0, sin)
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    w1 = np.where(small, u, np.sin(u * theta) / safe)
    out = w0[..., None] * q0 + w1[..., None] * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def interval_positions(n: int, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For sample times t in frame units (0 .. n-1): index of the left sample and the fraction within."""
    t = np.clip(np.asarray(t, dtype=float), 0.0, n - 1)
    i = np.minimum(np.floor(t).astype(int), max(n - 2, 0))
    return i, t - i


def slerp_resample(q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Resample quaternion tracks q (F, ..., 4) at fractional frame positions t (N,) by slerp."""
    if len(q) == 1:
        return np.repeat(q, len(t), axis=0)
    i, u = interval_positions(len(q), t)
    u = u.reshape((-1,) + (1,) * (q.ndim - 2))
    return slerp(q[i], q[i + 1], np.broadcast_to(u, q[i].shape[:-1]))


def mean_rotation(q: np.ndarray) -> np.ndarray:
    """Chordal L2 mean (scipy) of a set of quaternions (N, 4) -> (4,)."""
    return Rotation.from_quat(q).mean().as_quat()
