"""Whole-body centre of mass and zero-moment point (ZMP) of a motion under a segment mass model.

Multi-body ZMP (Tak, Song & Ko 2000; Vukobratovic): the point P = (x_P, y_f, z_P) on the floor where the
moment of the ground reaction has no horizontal component. Newton-Euler for segments i with masses m_i,
CoMs p_i = (x_i, y_i, z_i), accelerations a_i and angular momenta H_i about their own CoMs (Y up, gravity
g = (0, -9.81, 0) m/s^2): the moments about P of gravity and ground reaction balance the change of angular
momentum, so the ZMP is where  M = sum_i [(p_i - P) x m_i (a_i - g) + H'_i]  has M_x = M_z = 0. With
f_i = m_i (a_i - g) = m_i (a_xi, a_yi + 9.81, a_zi) and r_i = p_i - P:
    (r x f)_z = (x_i - x_P) f_yi - (y_i - y_f) f_xi,   (r x f)_x = (y_i - y_f) f_zi - (z_i - z_P) f_yi,
and solving M_z = 0 for x_P and M_x = 0 for z_P:
    F   = sum m_i (a_yi + g)                               vertical ground reaction (N)
    x_P = [sum m_i (a_yi + g) x_i - sum m_i (y_i - y_f) a_xi + sum H'_zi] / F
    z_P = [sum m_i (a_yi + g) z_i - sum m_i (y_i - y_f) a_zi - sum H'_xi] / F
A body at rest has its ZMP at the CoM's ground projection; a rigid body translating with horizontal
acceleration a has it a*(y - y_f)/g behind the CoM (the cart-table model); a spin-up about +Z (H'_z > 0)
moves it to +x. Where F <= 0 (free fall) there is no ZMP, and as F -> 0 it runs off to infinity, so frames
with F below MIN_SUPPORT of body weight get NaN.

Segment inertia: de Leva's radii of gyration about the segment's principal axes, long axis u (origin ->
other endpoint), transverse (mediolateral) axis b and sagittal (anteroposterior) axis a = u x b:
I = m (r_sag^2 a a' + r_trans^2 b b' + r_long^2 u u'), in world axes every frame. b is known for the trunk
parts (the hip line for the middle and lower trunk, the shoulder line for the upper trunk, orthogonalised
to u), where r_sag and r_trans differ by up to 58 %; a limb's or the head's flexion axis is not known from
joint positions, so they use the mean of r_sag and r_trans about every transverse axis (their radii differ
by at most 9 %, the light hands' by 22 %). The rate of change of a segment's angular momentum is
H' = I w' + w x (I w) (the inertia turning with the segment), with the world angular velocity w = 2 q' q*
and acceleration w' = 2 q'' q* (vector parts; q' q'* is real) of the carrier joint's world quaternion q.
q, its derivatives and the CoM accelerations all come from one pass of the smoothing differentiator of
morphlab.stimuli.core.derivatives with cut-off cutoff_hz, so the linear and the rotational terms are filtered alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from morphlab.stimuli.core.derivatives import smooth_derivatives
from morphlab.stimuli.core.quaternion import quat_conj, quat_mul
from morphlab.stimuli.core.rotations import continuous_sign
from morphlab.stimuli.physics.body_model import BodyModel, BodyState

GRAVITY = 9.81  # m/s^2
MIN_SUPPORT = 0.2  # vertical force / body weight below which the ZMP is undefined (near free fall)


@dataclass(frozen=True, eq=False)
class Dynamics:
    """Per-frame whole-body quantities (metres, seconds, newtons)."""

    com: np.ndarray  # (F, 3) whole-body centre of mass (smoothed)
    zmp: np.ndarray  # (F, 3) on the floor (y = floor); NaN where vertical_force < MIN_SUPPORT m g
    vertical_force: np.ndarray  # (F,) sum m (a_y + g)
    floor: np.ndarray  # (F,) floor height used


# segment -> the two segments whose origins give its mediolateral axis (left -> right)
ML_AXIS = {
    "upper_trunk": ("upper_arm_l", "upper_arm_r"),
    "middle_trunk": ("thigh_l", "thigh_r"),
    "lower_trunk": ("thigh_l", "thigh_r"),
}


def angular_velocity(q: np.ndarray, fps: float, cutoff_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """World angular velocity (rad/s) and acceleration (rad/s^2), each (F, ..., 3), of world orientations
    q (F, ..., 4): w = 2 q' q^-1, w' = 2 q'' q^-1 (q smoothed, so not exactly unit length)."""
    qs, dq, ddq = smooth_derivatives(continuous_sign(q), fps, cutoff_hz, orders=(0, 1, 2))
    inverse = quat_conj(qs) / np.sum(qs * qs, axis=-1, keepdims=True)
    return 2.0 * quat_mul(dq, inverse)[..., :3], 2.0 * quat_mul(ddq, inverse)[..., :3]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def inertia_apply(model: BodyModel, state: BodyState, v: np.ndarray) -> np.ndarray:
    """(F, S, 3) I_i v_i: every segment's world inertia tensor (kg m^2) applied to vectors v (F, S, 3)."""
    u = _unit(state.other - state.origin)
    seg = {s: k for k, s in enumerate(model.segments)}
    r2_long = (model.r_long**2)[None, :, None]
    r2_trans = (0.5 * (model.r_sag**2 + model.r_trans**2))[None, :, None]
    along = np.sum(u * v, axis=-1, keepdims=True) * u
    out = r2_long * along + r2_trans * (v - along)
    for name, (left, right) in ML_AXIS.items():
        k = seg[name]
        b = state.origin[:, seg[right]] - state.origin[:, seg[left]]
        b = _unit(b - np.sum(b * u[:, k], axis=-1, keepdims=True) * u[:, k])
        a = np.cross(u[:, k], b)
        vk = v[:, k]
        transverse = (
            model.r_sag[k] ** 2 * np.sum(a * vk, -1, keepdims=True) * a
            + model.r_trans[k] ** 2 * np.sum(b * vk, -1, keepdims=True) * b
        )
        out[:, k] = model.r_long[k] ** 2 * along[:, k] + transverse
    return model.masses[None, :, None] * out


def angular_momentum_rate(model: BodyModel, state: BodyState, fps: float, cutoff_hz: float = 6.0) -> np.ndarray:
    """(F, S, 3) rate of change of each segment's angular momentum about its own CoM (N m), world axes."""
    w, dw = angular_velocity(state.orientation, fps, cutoff_hz)
    return inertia_apply(model, state, dw) + np.cross(w, inertia_apply(model, state, w))


def zero_moment_point(
    model: BodyModel, state: BodyState, fps: float, floor=0.0, cutoff_hz: float = 6.0, rotation: bool = True
) -> Dynamics:
    """Zero-moment point and centre of mass of every frame, with the angular-momentum terms.

    Parameters
    ----------
    model : BodyModel
        Segment masses and inertia (``body_model``).
    state : BodyState
        Segment CoM positions (F, S, 3) and orientations of F frames (``body_state``).
    fps : float
        Frame rate (Hz).
    floor : float or ndarray, shape (F,)
        Floor height (m).
    cutoff_hz : float
        Cut-off of the smoothing differentiator for accelerations and rotation rates (Hz).
    rotation : bool
        False drops the rate of change of the segments' angular momentum (H').

    Returns
    -------
    Dynamics
        ZMP (F, 3) on the floor and the whole-body CoM (F, 3), metres. A static pose puts the ZMP under the CoM.
    """
    f = state.com.shape[0]
    floor = np.broadcast_to(np.asarray(floor, dtype=float), (f,))
    pos, acc = smooth_derivatives(state.com, fps, cutoff_hz, orders=(0, 2))
    m = model.masses[None, :]
    x, y, z = (pos[..., k] for k in range(3))
    ax, ay, az = (acc[..., k] for k in range(3))
    vert = m * (ay + GRAVITY)
    force = vert.sum(axis=1)
    height = y - floor[:, None]
    num_x = (vert * x - m * height * ax).sum(axis=1)
    num_z = (vert * z - m * height * az).sum(axis=1)
    if rotation:
        dh = angular_momentum_rate(model, state, fps, cutoff_hz)
        num_x = num_x + dh[..., 2].sum(axis=1)
        num_z = num_z - dh[..., 0].sum(axis=1)
    ok = force > MIN_SUPPORT * model.mass * GRAVITY
    safe = np.where(ok, force, 1.0)
    zmp = np.stack([num_x / safe, floor, num_z / safe], axis=-1)
    zmp[~ok] = np.nan
    com = np.einsum("s,fsi->fi", model.masses, pos) / model.mass
    return Dynamics(com=com, zmp=zmp, vertical_force=force, floor=np.array(floor))
