"""One objective metric per artifact that the paper's observers reported (section 5.2), with units and thresholds.

- foot sliding: horizontal speed of a planted foot (m/s), the distance it slides (m) and the skating ratio
  (share of frames in which a foot slides faster than SLIDE_SPEED = 0.10 m/s). A foot's speed is that of its
  slowest resting point, so pivoting on the ball is not sliding (karate's gliding steps are);
- self-collision: penetration depth (m) between body segments modelled as capsules (axis between the
  segment's endpoints, radius CAPSULE_SCALE times that of a cylinder holding the segment's de Leva mass at
  tissue density over its table length),
  excluding pairs that touch by construction (NON_COLLIDING); a frame collides when a depth exceeds
  COLLISION_DEPTH = 0.02 m;
- kinematic constraints: joint angles outside the ranges of JOINT_LIMITS (degrees), bone-length change
  (% of the median length; BONE_CHANGE = 5 %) and ground penetration below the motion's floor (m;
  PENETRATION_DEPTH = 0.02 m);
- jerkiness: log dimensionless jerk (LDLJ, Balasubramanian et al. 2015) of each end effector over the whole
  motion (dimensionless, more negative = less smooth; comparable between motions of similar content and
  duration, e.g. prototypes and their morphs), and the effectors' mean speed (m/s) for slow movement;
- posture plausibility: RMS distance (m) of each frame's posture (segment endpoints relative to the mid-hip
  point, facing +Z) to the nearest posture among the prototypes' frames.

Joint angles are geometric (from the body model's segment endpoints), not the skeleton's local rotations,
so one table serves every skeleton family whatever its rest pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from morphlab.stimuli.core.derivatives import smooth_derivatives
from morphlab.stimuli.core.motion import UP_AXIS
from morphlab.stimuli.physics.body_model import SEGMENTS, BodyModel, BodyState
from morphlab.stimuli.physics.contacts import Contacts

SLIDE_SPEED = 0.10  # m/s
SLIDE_VERTICAL = 0.10  # m/s: a contact point moving up or down faster is lifting or landing, not sliding
COLLISION_DEPTH = 0.02  # m
CAPSULE_SCALE = 0.8  # capsule radius / equal-volume radius: capsules inside the outline, so touching is
# not penetrating (an equal-volume trunk cylinder is deeper than the real trunk)
BONE_CHANGE = 5.0  # % of the median bone length
PENETRATION_DEPTH = 0.02  # m below the floor
JERK_CUTOFF_HZ = 10.0  # Hz: jerk needs a cut-off above the movement's content but below the noise
EFFECTORS = ("hand_l", "hand_r", "foot_l", "foot_r", "head")  # segment CoMs used for jerk and speed


# ---------------------------------------------------------------- foot sliding


@dataclass(frozen=True, eq=False)
class FootSliding:
    speed: np.ndarray  # (F, 2) horizontal speed of each planted foot (m/s), NaN where not planted
    mean_speed: float  # m/s over planted foot-frames
    distance: float  # m slid by both feet while planted
    skating_ratio: float  # share of frames with a planted foot sliding faster than SLIDE_SPEED


def foot_sliding(contacts: Contacts, fps: float) -> FootSliding:
    """Sliding of planted feet: a foot is planted where at least two of its points touch the floor without
    moving vertically (< SLIDE_VERTICAL; excludes the roll of heel strike and toe-off); its speed is that of
    its slowest such point."""
    vertical = np.sqrt(np.maximum(contacts.speed**2 - contacts.horizontal_speed**2, 0.0))
    resting = contacts.in_contact & (vertical < SLIDE_VERTICAL)
    speed = np.where(resting, contacts.horizontal_speed, np.inf).min(axis=2)
    speed = np.where(resting.sum(axis=2) >= 2, speed, np.nan)
    sliding = np.nan_to_num(speed, nan=0.0) > SLIDE_SPEED
    return FootSliding(
        speed=speed,
        mean_speed=float(np.nanmean(speed)) if np.isfinite(speed).any() else np.nan,
        distance=float(np.nansum(speed) / fps),
        skating_ratio=float(sliding.any(axis=1).mean()),
    )


# ---------------------------------------------------------------- self-collision

# Pairs whose capsules overlap by construction: joined segments, the three trunk parts (one body), the
# upper arms and thighs with any trunk part (they attach to the trunk's sides), and the two thighs (their
# capsules meet between the hip joints). Forearms, hands, shanks and feet are checked against everything.
_TRUNK = ("upper_trunk", "middle_trunk", "lower_trunk")
_JOINED = [
    ("head", "upper_trunk"),
    ("upper_trunk", "middle_trunk"),
    ("middle_trunk", "lower_trunk"),
    ("upper_trunk", "lower_trunk"),
    ("thigh_l", "thigh_r"),
]
for _s in ("l", "r"):
    _JOINED += [(t, f"{limb}_{_s}") for t in _TRUNK for limb in ("upper_arm", "thigh")]
    _JOINED += [
        (f"upper_arm_{_s}", f"forearm_{_s}"),
        (f"forearm_{_s}", f"hand_{_s}"),
        (f"thigh_{_s}", f"shank_{_s}"),
        (f"shank_{_s}", f"foot_{_s}"),
    ]
NON_COLLIDING = frozenset(frozenset(p) for p in _JOINED)
COLLISION_PAIRS = tuple(
    (i, j)
    for i in range(len(SEGMENTS))
    for j in range(i + 1, len(SEGMENTS))
    if frozenset((SEGMENTS[i], SEGMENTS[j])) not in NON_COLLIDING
)


def segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Shortest distance between 3-D segments p0-p1 and q0-q1 (arrays (..., 3)); degenerate segments allowed.

    Closest points by clamped parameters (Ericson 2005, Real-Time Collision Detection, 5.1.9).
    """
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e = np.sum(d1 * d1, -1), np.sum(d2 * d2, -1)
    b, c, f = np.sum(d1 * d2, -1), np.sum(d1 * r, -1), np.sum(d2 * r, -1)
    eps = 1e-18
    pa, pe = a > eps, e > eps
    sa, se = np.where(pa, a, 1.0), np.where(pe, e, 1.0)
    denom = a * e - b * b
    s = np.where(
        denom > 1e-12 * np.maximum(a * e, eps), np.clip((b * f - c * e) / np.where(denom > 0, denom, 1.0), 0, 1), 0.0
    )
    t = (b * s + f) / se
    # t beyond an end of q: clamp it and take the s closest to that end; q a point: t = 0
    t_c = np.where(pe, np.clip(t, 0.0, 1.0), 0.0)
    s = np.where(pe & (t == t_c), s, np.clip((t_c * b - c) / sa, 0.0, 1.0))
    # p a point: s = 0 and t closest to it
    s = np.where(pa, s, 0.0)
    t_c = np.where(pa, t_c, np.where(pe, np.clip(f / se, 0.0, 1.0), 0.0))
    diff = (p0 + s[..., None] * d1) - (q0 + t_c[..., None] * d2)
    return np.linalg.norm(diff, axis=-1)


def capsule_penetration(p0, p1, rp, q0, q1, rq) -> np.ndarray:
    """Penetration depth (m, 0 when apart) of capsules (segment p0-p1, radius rp) and (q0-q1, rq)."""
    return np.maximum(0.0, rp + rq - segment_distance(p0, p1, q0, q1))


@dataclass(frozen=True, eq=False)
class SelfCollision:
    depth: np.ndarray  # (F,) deepest penetration over the checked pairs, m
    pair: np.ndarray  # (F,) index into COLLISION_PAIRS of the deepest pair
    share: float  # share of frames with depth > COLLISION_DEPTH
    max_depth: float  # m
    worst_pair: str  # "segment-segment" of the deepest penetration ("" if none)


def self_collision(model: BodyModel, state: BodyState) -> SelfCollision:
    i, j = np.array(COLLISION_PAIRS).T
    radii = CAPSULE_SCALE * model.radii
    depth = capsule_penetration(
        state.origin[:, i], state.other[:, i], radii[i], state.origin[:, j], state.other[:, j], radii[j]
    )  # (F, pairs)
    pair = depth.argmax(axis=1)
    worst = depth.max(axis=1)
    k = int(np.argmax(worst)) if len(worst) else 0
    name = f"{SEGMENTS[i[pair[k]]]}-{SEGMENTS[j[pair[k]]]}" if len(worst) and worst[k] > 0 else ""
    return SelfCollision(
        depth=worst,
        pair=pair,
        share=float(np.mean(worst > COLLISION_DEPTH)),
        max_depth=float(worst.max()) if len(worst) else 0.0,
        worst_pair=name,
    )


# ---------------------------------------------------------------- joint limits


@dataclass(frozen=True)
class JointLimit:
    name: str
    low: float  # degrees
    high: float
    definition: str


# Normal adult ranges of motion (AAOS; Norkin & White, Measurement of Joint Motion) widened by 10-30 degrees
# for trained martial artists (high kicks, deep stances); a value outside is anatomically implausible.
JOINT_LIMITS = tuple(
    JointLimit(f"{n}_{s}", lo, hi, d)
    for s in ("l", "r")
    for n, lo, hi, d in (
        (
            "knee_flexion",
            0.0,
            160.0,
            "angle between thigh and shank (hyperextension is not measurable from joint "
            "positions: the knee's sagittal plane is not known for every skeleton)",
        ),
        (
            "elbow_flexion",
            0.0,
            160.0,
            "angle between upper arm and forearm (hyperextension is not measurable from joint positions)",
        ),
        (
            "hip_flexion",
            -45.0,
            150.0,
            "thigh angle forward of straight down in the pelvis' sagittal plane "
            "(not judged while the thigh is abducted beyond 60 degrees)",
        ),
        ("hip_abduction", -45.0, 90.0, "thigh angle out of the pelvis' sagittal plane, positive outward"),
        ("ankle_dorsiflexion", -60.0, 45.0, "90 degrees minus the angle between shank (up) and foot (heel to toe)"),
        ("wrist_flexion", 0.0, 90.0, "angle between forearm and hand"),
    )
) + (
    JointLimit("neck_flexion", 0.0, 80.0, "angle between the upper trunk's axis and the head's axis"),
    JointLimit("trunk_flexion", 0.0, 90.0, "angle between the lower and the upper trunk's axes"),
)


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _angle(u, v):
    return np.degrees(np.arccos(np.clip(np.sum(_unit(u) * _unit(v), axis=-1), -1.0, 1.0)))


SAGITTAL_MIN_SIN = np.sin(np.radians(60.0))


def joint_angles(state: BodyState) -> dict[str, np.ndarray]:
    """Every angle of JOINT_LIMITS per frame (degrees; NaN where an angle is not defined)."""
    seg = {s: k for k, s in enumerate(SEGMENTS)}
    o, e, feet = state.origin, state.other, state.feet

    def axis(name):  # origin -> other, de Leva's direction
        return e[:, seg[name]] - o[:, seg[name]]

    lower = o[:, seg["lower_trunk"]] - e[:, seg["lower_trunk"]]  # mid-hip -> navel (up)
    right = o[:, seg["thigh_r"]] - o[:, seg["thigh_l"]]
    right = _unit(right - np.sum(right * _unit(lower), -1, keepdims=True) * _unit(lower))
    up = _unit(lower)
    forward = np.cross(up, right)
    out = {}
    for k, s in enumerate(("l", "r")):
        thigh, shank = axis(f"thigh_{s}"), axis(f"shank_{s}")
        foot = feet[:, k, 2] - feet[:, k, 0]
        out[f"knee_flexion_{s}"] = _angle(thigh, shank)
        out[f"elbow_flexion_{s}"] = _angle(axis(f"upper_arm_{s}"), axis(f"forearm_{s}"))
        d = _unit(thigh)
        outward = np.sum(d * (right if s == "r" else -right), -1)
        flexion = np.degrees(np.arctan2(np.sum(d * forward, -1), -np.sum(d * up, -1)))
        out[f"hip_flexion_{s}"] = np.where(np.abs(outward) < SAGITTAL_MIN_SIN, flexion, np.nan)
        out[f"hip_abduction_{s}"] = np.degrees(np.arcsin(np.clip(outward, -1, 1)))
        out[f"ankle_dorsiflexion_{s}"] = 90.0 - _angle(-shank, foot)
        out[f"wrist_flexion_{s}"] = _angle(axis(f"forearm_{s}"), axis(f"hand_{s}"))
    out["neck_flexion"] = _angle(-axis("upper_trunk"), -axis("head"))
    out["trunk_flexion"] = _angle(lower, -axis("upper_trunk"))
    return {lim.name: out[lim.name] for lim in JOINT_LIMITS}


@dataclass(frozen=True, eq=False)
class JointLimitViolations:
    excess: dict[str, np.ndarray]  # per joint (F,) degrees outside the range (0 inside)
    share: float  # share of frames with any joint outside its range
    max_excess: float  # degrees
    worst_joint: str  # "" if none


def joint_limit_violations(angles: dict[str, np.ndarray]) -> JointLimitViolations:
    excess = {
        lim.name: np.nan_to_num(np.maximum(0.0, np.maximum(lim.low - angles[lim.name], angles[lim.name] - lim.high)))
        for lim in JOINT_LIMITS
    }
    stack = np.stack(list(excess.values()), axis=1)
    worst = stack.max(axis=0)
    return JointLimitViolations(
        excess=excess,
        share=float(np.mean(stack.max(axis=1) > 0)),
        max_excess=float(worst.max()),
        worst_joint=list(excess)[int(worst.argmax())] if worst.max() > 0 else "",
    )


# ---------------------------------------------------------------- bone lengths, ground penetration


def bone_length_change(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(B,) largest deviation (% of the median length) of each bone between point tracks a and b (F, B, 3).

    NaN samples (unseen markers) are ignored; a bone never seen gives NaN.
    """
    length = np.linalg.norm(b - a, axis=-1)
    out = np.full(length.shape[1], np.nan)
    seen = np.isfinite(length).any(axis=0)
    med = np.nanmedian(length[:, seen], axis=0)
    out[seen] = 100.0 * np.nanmax(np.abs(length[:, seen] - med), axis=0) / np.where(med > 0, med, np.nan)
    return out


def ground_penetration(points: np.ndarray, floor: float) -> np.ndarray:
    """(F,) depth (m) of the lowest of points (F, P, 3) below the floor height (0 above it; NaN points ignored)."""
    lowest = np.nanmin(np.where(np.isnan(points[..., UP_AXIS]), np.inf, points[..., UP_AXIS]), axis=1)
    return np.where(np.isfinite(lowest), np.maximum(0.0, floor - lowest), np.nan)


# ---------------------------------------------------------------- jerk and speed


def log_dimensionless_jerk(track: np.ndarray, fps: float, cutoff_hz: float = JERK_CUTOFF_HZ) -> float:
    """LDLJ of a point track (F, 3): -ln(T^3 / v_peak^2 * integral |jerk|^2 dt); NaN for a still track."""
    cutoff = min(cutoff_hz, 0.45 * fps)
    vel, jerk = smooth_derivatives(track, fps, cutoff, orders=(1, 3))
    peak = np.nanmax(np.linalg.norm(vel, axis=-1))
    if not peak > 1e-9:
        return np.nan
    duration = (len(track) - 1) / fps
    cost = duration**3 / peak**2 * np.nansum(np.sum(jerk**2, axis=-1)) / fps
    return float(-np.log(cost)) if cost > 0 else np.nan


# ---------------------------------------------------------------- posture


def posture(state: BodyState) -> np.ndarray:
    """(F, 2S, 3) segment endpoints relative to the mid-hip point, turned about Y so that the pelvis faces +Z."""
    seg = {s: k for k, s in enumerate(SEGMENTS)}
    hips_l, hips_r = state.origin[:, seg["thigh_l"]], state.origin[:, seg["thigh_r"]]
    centre = 0.5 * (hips_l + hips_r)
    right = hips_r - hips_l
    heading = np.arctan2(-right[:, 2], -right[:, 0])  # angle turning the subject's right onto -X
    c, s = np.cos(heading), np.sin(heading)
    pts = np.concatenate([state.origin, state.other], axis=1) - centre[:, None]
    x, z = pts[..., 0], pts[..., 2]
    out = pts.copy()
    out[..., 0] = c[:, None] * x + s[:, None] * z
    out[..., 2] = -s[:, None] * x + c[:, None] * z
    return out


def posture_distance(postures: np.ndarray, references: np.ndarray, chunk: int = 1024) -> np.ndarray:
    """(F,) RMS distance (m, over points) of each posture (F, P, 3) to the nearest reference posture (N, P, 3)."""
    a = postures.reshape(len(postures), -1)
    b = references.reshape(len(references), -1)
    bb = np.sum(b * b, axis=1)
    out = np.empty(len(a))
    for start in range(0, len(a), chunk):  # chunks of frames bound the (chunk x N) distance matrix
        blk = a[start : start + chunk]
        d2 = np.sum(blk * blk, axis=1)[:, None] + bb[None] - 2.0 * blk @ b.T
        out[start : start + chunk] = np.sqrt(np.maximum(d2.min(axis=1), 0.0) / postures.shape[1])
    return out
