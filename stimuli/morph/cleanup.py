"""Foot-skate cleanup: a post-process for any morph that pins planted feet (off by default).

Contacts come from morphlab.stimuli.physics.contacts as the validation sees them: a foot is planted where
two or more of its points (heel, ball, toe tip) rest on the floor (physics.artifacts.foot_sliding), and, for
the cleanup, also where two or more are in contact while moving up or down: a morph's toe-off can drag the
ball along the floor while it rises at about SLIDE_VERTICAL, so that the validation sees the foot planted in
a few frames only, after the cleanup's interval has ended (on the built-in walk -> limp ramp that was the
skating ratio 0.011-0.039 left after the cleanup). Within each planted interval the foot's horizontal drift
is the integral of its slowest resting point's horizontal velocity (the point it rolls over: heel after
strike, ball before toe-off, so rolling is kept and only sliding removed; the lowest point where none
rests); the ankle's target is its position minus that drift, centred on the interval so that the correction
is as small as possible. Where a target lies beyond the leg's reach (a long push-off), the root moves first,
as in Kovar, Schreiner & Gleicher (2002), "Footskate cleanup for motion capture editing": per frame by the
least displacement that brings both hips within ROOT_REACH of their targets, smoothed over time, so the
pelvis lowers or shifts a little and smoothly (root=False leaves it). A two-bone IK of hip, knee and ankle
(analytic: the knee stays in the leg's plane) then moves each ankle to its target (the swing leg's ankle
stays where it was in the world), and the ankle's local rotation is recomputed so that the foot keeps its
world orientation. The correction is held beyond the interval and fades out over blend_s seconds (quintic
smoothstep) on both sides, so the leg joins the untouched swing smoothly. Targets still beyond the leg's
reach are pulled in to REACH of the leg's length, or to the motion's own hip-ankle distance where that is
longer (the knee keeps some flexion). Planted intervals closer than blend_s are one; where two fades of one
foot overlap, their corrections add. The whole runs `passes` times.

The result's notes say how many intervals and frames were pinned and the largest correction.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from morphlab.stimuli.core.joint_roles import find_roles
from morphlab.stimuli.core.motion import UP_AXIS, Motion, forward_kinematics
from morphlab.stimuli.core.ops import smoothstep
from morphlab.stimuli.morph.defaults import CLEANUP_BLEND_S, CLEANUP_PASSES, CLEANUP_ROOT

REACH = 0.999  # largest hip-ankle distance as a share of thigh + shank (or the motion's own, if longer)
ROOT_REACH = 0.99  # hip-ankle distance the root adjustment leaves (share of thigh + shank): below REACH, so that
# the smoothed root path still lets the IK reach
ROOT_ITERATIONS = 6  # alternations of projection and smoothing of the root path
HORIZONTAL = [k for k in range(3) if k != UP_AXIS]


@dataclass(frozen=True)
class CleanupReport:
    """What foot_skate_cleanup changed."""

    intervals: int  # planted intervals pinned (both feet; the most of any pass)
    frames: int  # frames with a correction (either foot)
    max_correction: float  # m: largest horizontal shift of an ankle (summed over the passes)
    unreached: int  # foot-frames whose target was beyond the leg's reach (after the root adjustment)
    root_shift: float = 0.0  # m: largest root adjustment (the most of any pass)

    def note(self) -> str:
        return (
            f"foot-skate cleanup: {self.intervals} planted intervals pinned, {self.frames} frames corrected, "
            f"largest ankle shift {self.max_correction * 100:.1f} cm"
            + (f", root moved by up to {self.root_shift * 100:.1f} cm" if self.root_shift else "")
            + (f", {self.unreached} foot-frames out of reach" if self.unreached else "")
        )


def foot_skate_cleanup(
    motion: Motion, *, blend_s: float = CLEANUP_BLEND_S, passes: int = CLEANUP_PASSES, root: bool = CLEANUP_ROOT
) -> tuple[Motion, CleanupReport]:
    """Pin the planted feet of a motion (module docstring).

    Parameters
    ----------
    motion : Motion
        A skeletal motion whose legs find_roles can name (hip, knee, ankle per side).
    blend_s : float
        Seconds over which each correction fades in and out; planted intervals closer than this are one.
    passes : int
        How often the whole cleanup runs: a pinned foot can make the contact detection find planted frames
        that it did not find before (or join two intervals), so a second pass catches what the first left.
    root : bool
        Move the root (smoothly) where a pinned ankle is beyond its leg's reach, so that the IK can reach it
        (Kovar et al. 2002); False leaves the root alone and pulls such targets in (the foot slides there).

    Returns
    -------
    (Motion, CleanupReport)
        The motion with new hip, knee and ankle rotations (and, with root=True, an adjusted root path where the
        legs need it; everything else unchanged) and the report.

    Examples
    --------
    >>> from morphlab.stimuli.example import walk
    >>> clean, report = foot_skate_cleanup(walk("normal"))  # the procedural walk does not slide
    >>> report.max_correction < 0.005
    True
    """
    reports = []
    for _ in range(passes):
        motion, report = _pass(motion, blend_s, root)
        reports.append(report)
    return motion, CleanupReport(
        max(r.intervals for r in reports),
        max(r.frames for r in reports),
        sum(r.max_correction for r in reports),
        max(r.unreached for r in reports),
        max(r.root_shift for r in reports),
    )


def _pass(motion: Motion, blend_s: float, root: bool) -> tuple[Motion, CleanupReport]:
    from morphlab.stimuli.physics.artifacts import SLIDE_VERTICAL
    from morphlab.stimuli.physics.body_model import body_model, body_state
    from morphlab.stimuli.physics.contacts import detect_contacts

    sk = motion.skeleton
    legs = find_roles(sk).legs
    pose = forward_kinematics(motion)
    state = body_state(body_model(sk), motion, pose)
    contacts = detect_contacts(state.feet, motion.fps)
    vertical = np.sqrt(np.maximum(contacts.speed**2 - contacts.horizontal_speed**2, 0.0))
    resting = contacts.in_contact & (vertical < SLIDE_VERTICAL)  # as physics.artifacts.foot_sliding
    planted = (resting.sum(axis=2) >= 2) | (contacts.in_contact.sum(axis=2) >= 2)  # (F, 2)
    blend = max(1, int(round(blend_s * motion.fps)))
    intervals, unreached, corrected = 0, 0, np.zeros(motion.n_frames, bool)
    shifts, moved = np.zeros((2, motion.n_frames, 3)), np.zeros((2, motion.n_frames), bool)
    for leg in (0, 1):
        for a, b in _runs(planted[:, leg], blend):
            intervals += 1
            drift = _drift(state.feet[a:b, leg], resting[a:b, leg], contacts.horizontal_speed[a:b, leg])
            corr = -(drift - np.median(drift, axis=0))
            shifts[leg, a:b] += corr
            fade = smoothstep(np.arange(1, blend + 1) / (blend + 1))[::-1]  # 1 -> 0 away from the interval
            before = np.arange(a - blend, a)
            after = np.arange(b, b + blend)
            ok_b, ok_a = before >= 0, after < motion.n_frames
            shifts[leg, before[ok_b]] += fade[::-1][ok_b, None] * corr[0]
            shifts[leg, after[ok_a]] += fade[ok_a, None] * corr[-1]
        moved[leg] = np.linalg.norm(shifts[leg], axis=1) > 1e-9
    if not moved.any():
        return motion, CleanupReport(intervals, 0, 0.0, 0)
    chains = [(legs[side].hip, legs[side].knee, legs[side].ankle) for side in ("l", "r")]
    targets = np.stack([pose.positions[:, c[2]] for c in chains]) + shifts  # (2, F, 3) world ankle targets
    lowered = 0.0
    if root:
        delta = _root_adjustment(pose, chains, targets, np.asarray(moved.any(axis=0)), blend)
        lowered = float(np.linalg.norm(delta, axis=1).max())
        if lowered > 1e-9:
            motion = replace(motion, root_positions=motion.root_positions + delta)
            pose = forward_kinematics(motion)
            shifts = targets - np.stack([pose.positions[:, c[2]] for c in chains])
            moved |= np.linalg.norm(delta, axis=1)[None] > 1e-9
    rotations = motion.rotations.copy()
    largest = 0.0
    for leg, (hip, knee, ankle) in enumerate(chains):
        if not moved[leg].any():
            continue
        corrected |= moved[leg]
        largest = max(largest, float(np.linalg.norm(shifts[leg], axis=1).max()))
        unreached += _leg_ik(rotations, pose, sk, hip, knee, ankle, shifts[leg], moved[leg])
    report = CleanupReport(intervals, int(corrected.sum()), largest, unreached, lowered)
    return replace(motion, rotations=rotations), report


def _runs(mask: np.ndarray, gap: int) -> list[tuple[int, int]]:
    """[start, stop) of the True runs of a boolean array, runs less than `gap` apart joined."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    runs = [[a, b] for a, b in zip(edges[::2], edges[1::2], strict=True)]
    joined = runs[:1]
    for a, b in runs[1:]:
        if a - joined[-1][1] < gap:
            joined[-1][1] = b
        else:
            joined.append([a, b])
    return [(a, b) for a, b in joined]


def _drift(points: np.ndarray, resting: np.ndarray, hspeed: np.ndarray) -> np.ndarray:
    """(L, 3) horizontal drift of a planted foot: the summed frame-to-frame motion of its slowest resting point
    (points (L, 3, 3), resting (L, 3), horizontal speeds (L, 3)), 0 at the first frame. In frames of a joined
    interval where no point rests (a foot sliding too fast to count as in contact between two planted runs,
    e.g. at toe-off) the lowest point is the one held."""
    lowest = np.argmin(points[..., UP_AXIS], axis=1)
    slowest = np.where(resting.any(axis=1), np.argmin(np.where(resting, hspeed, np.inf), axis=1), lowest)[:-1]
    rows = np.arange(len(slowest))
    step = points[rows + 1, slowest] - points[rows, slowest]
    step[:, UP_AXIS] = 0.0
    return np.concatenate([np.zeros((1, 3)), np.cumsum(step, axis=0)])


def _root_adjustment(pose, chains, targets: np.ndarray, active: np.ndarray, blend: int) -> np.ndarray:
    """(F, 3) smooth root displacement that brings every hip within reach of its ankle target (Kovar, Schreiner
    & Gleicher 2002): per frame the smallest displacement (alternating projections onto the balls of radius
    ROOT_REACH * leg length around the targets: lowering the pelvis for a long push-off, shifting it toward a
    far foot), smoothed by a Gaussian of blend / 2 frames; projection and smoothing alternate so that the
    smoothed path keeps the legs within reach. Zero away from the frames with a pinned foot (`active`)."""
    hips = np.stack([pose.positions[:, c[0]] for c in chains])  # (2, F, 3)
    length = np.stack(
        [
            np.linalg.norm(pose.positions[:, k] - pose.positions[:, h], axis=1)
            + np.linalg.norm(pose.positions[:, a] - pose.positions[:, k], axis=1)
            for h, k, a in chains
        ]
    )
    own = np.linalg.norm(np.stack([pose.positions[:, c[2]] for c in chains]) - hips, axis=2)
    radius = np.maximum(ROOT_REACH * length, np.minimum(own, REACH * length))  # (2, F)
    delta = np.zeros(hips.shape[1:])
    sigma = max(blend / 2.0, 1.0)
    for _ in range(ROOT_ITERATIONS):
        step = delta.copy()
        for _ in range(8):  # alternating projections onto the two legs' balls
            for leg in range(len(chains)):
                e = hips[leg] + step - targets[leg]
                dist = np.linalg.norm(e, axis=1)
                over = active & (dist > radius[leg])
                step[over] -= ((dist[over] - radius[leg, over]) / dist[over])[:, None] * e[over]
        if np.allclose(step, delta, atol=1e-6):
            break
        delta = gaussian_filter1d(step, sigma, axis=0, mode="nearest")
    return delta


def _leg_ik(rotations, pose, sk, hip: int, knee: int, ankle: int, shift: np.ndarray, frames: np.ndarray) -> int:
    """Move the ankle by shift (F, 3) in the frames given (bool, F): new local rotations of hip, knee and
    ankle in `rotations` (F, J, 4), in place; returns the number of frames whose target was out of reach."""
    f = np.flatnonzero(frames)
    P, Q = pose.positions[f], pose.orientations[f]
    h, k, a = P[:, hip], P[:, knee], P[:, ankle]
    target = a + shift[f]
    l1, l2 = np.linalg.norm(k - h, axis=1), np.linalg.norm(a - k, axis=1)
    v = target - h
    dist = np.linalg.norm(v, axis=1)
    reach = np.minimum(np.maximum(REACH * (l1 + l2), np.linalg.norm(a - h, axis=1)), (1 - 1e-9) * (l1 + l2))
    far = dist > reach
    near = dist < np.abs(l1 - l2) + 1e-6
    dist_c = np.clip(dist, np.abs(l1 - l2) + 1e-6, reach)
    u = v / dist[:, None]
    target = h + u * dist_c[:, None]
    # the knee stays in the plane of hip, knee and ankle: bend toward the current knee's side of the new axis
    pole = (k - h) - np.sum((k - h) * u, axis=1, keepdims=True) * u
    pole /= np.maximum(np.linalg.norm(pole, axis=1, keepdims=True), 1e-12)
    along = (l1**2 - l2**2 + dist_c**2) / (2 * dist_c)
    new_knee = h + along[:, None] * u + np.sqrt(np.maximum(l1**2 - along**2, 0.0))[:, None] * pole
    turn_thigh = _between(k - h, new_knee - h)
    turn_shank = _between(turn_thigh.apply(a - k), target - new_knee) * turn_thigh
    world = lambda j: Rotation.from_quat(Q[:, j])  # noqa: E731
    # joints between hip and knee (twist helpers) turn with the thigh, those between knee and ankle with the shank
    thigh_parent, knee_parent, ankle_parent = (world(sk.parents[j]) for j in (hip, knee, ankle))
    rotations[f, hip] = (thigh_parent.inv() * turn_thigh * world(hip)).as_quat()
    shank = turn_shank * world(knee)
    rotations[f, knee] = ((turn_thigh * knee_parent).inv() * shank).as_quat()
    rotations[f, ankle] = ((turn_shank * ankle_parent).inv() * world(ankle)).as_quat()  # foot keeps its world turn
    return int(np.sum(far | near))


def _between(a: np.ndarray, b: np.ndarray) -> Rotation:
    """The smallest rotations taking directions a (N, 3) to b (N, 3)."""
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=1)
    angle = np.arctan2(s, np.sum(a * b, axis=1))
    axis = np.where(s[:, None] > 1e-12, axis / np.maximum(s, 1e-12)[:, None], 0.0)
    return Rotation.from_rotvec(axis * angle[:, None])
