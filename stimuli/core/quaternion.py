"""Quaternion primitives on plain arrays (scalar-last x, y, z, w; any batch shape, broadcasting).

Written out in numpy because scipy's Rotation products cost milliseconds per thousand frames here;
tests check each against scipy.
"""

from __future__ import annotations

import numpy as np

AXES = "XYZ"


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a*b of scalar-last quaternion arrays (broadcasting)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by quaternions q (..., 4)."""
    qv = np.concatenate([v, np.zeros(v.shape[:-1] + (1,))], axis=-1)
    return quat_mul(quat_mul(q, qv), quat_conj(q))[..., :3]


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    ).reshape(q.shape[:-1] + (3, 3))  # fmt: skip


def euler_to_quat(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """Quaternions of intrinsic Euler rotations (order e.g. 'ZXY', angles (..., len(order)) in degrees).

    Equals scipy's Rotation.from_euler(order, angles, degrees=True); several times faster, because each
    step multiplies by a one-axis quaternion written out by hand.
    """
    half = np.asarray(angles_deg, dtype=float) * (np.pi / 360.0)
    cos, sin = np.cos(half), np.sin(half)
    zero = np.zeros(half.shape[:-1])
    q = [zero, zero, zero, np.ones(half.shape[:-1])]
    for k, axis in enumerate(order):
        a = AXES.index(axis)
        b, c = (a + 1) % 3, (a + 2) % 3
        s, co = sin[..., k], cos[..., k]
        if k == 0:
            q[a], q[3] = s, co
            continue
        # q * (s * e_a, co): the Hamilton product with a quaternion about axis a
        q[a], q[b], q[c], q[3] = q[3] * s + q[a] * co, q[b] * co + q[c] * s, q[c] * co - q[b] * s, q[3] * co - q[a] * s
    return np.stack(q, axis=-1)
