"""The built-in example: a parametric skeleton and procedural walks (normal and limping), made by this code.

No motion-capture data is involved: the feet follow a procedural gait (planted during stance, a
smooth arc during swing), the pelvis follows from what the legs can reach, and analytic two-bone IK
turns the foot paths into hip, knee and ankle rotations. One gait cycle is computed on an integer
number of frames and repeated, so every joint angle is exactly periodic (what morphing needs).

Conventions are those of morphlab.stimuli.core.motion: Y up, metres, the ground is y = 0, walking along +Z,
the subject's left is +X. Angles below are radians unless a name says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from morphlab.errors import InputError
from morphlab.stimuli.core.motion import Motion, Skeleton
from morphlab.stimuli.core.ops import smoothstep
from morphlab.stimuli.morph.segmentation import Segmentation

# Joint positions as fractions of body height, from Winter (2009, Fig. 4.1) anthropometry: hip joint
# 0.530 (greater trochanter), knee 0.285, ankle 0.039, shoulder 0.818, chin 0.870; thigh 0.245, shank
# 0.246, upper arm 0.186, forearm 0.146, hand 0.108, foot length 0.152. Joint centres sit inside the
# body outline: shoulders at +-0.10 (outline 0.259 wide), hips at +-0.05.
_THIGH, _SHANK, _ANKLE = 0.245, 0.246, 0.039
_HEEL_BACK, _BALL_FORWARD, _TOE = 0.029, 0.082, 0.041  # foot: heel | ankle | ball | toe tip, 0.152 in all
_HIP_HALF_WIDTH, _HIP_BELOW_ROOT = 0.05, 0.02
_REFERENCE_HEIGHT = 1.75  # gait distances below are for this height and scale with it


def example_skeleton(height: float = 1.75) -> Skeleton:
    """A 21-joint BVH-style skeleton in T-pose facing +Z, standing on y = 0 (height in metres).

    Joints: Hips (root), Spine, Chest, Neck, Head, {Left,Right}{Shoulder,Arm,ForeArm,Hand},
    {Left,Right}{UpLeg,Leg,Foot,ToeBase}; end sites at the head top, fingertips and toe tips.
    The rest offsets put heel, ball (ToeBase) and toe tip on the ground.
    """
    if not (isinstance(height, (int, float)) and 1.4 <= height <= 2.1):
        raise InputError(
            "example_skeleton", "height", f"expected an adult body height in metres in [1.4, 2.1], got {height!r}"
        )
    joints: list[tuple[str, str | None, tuple[float, float, float]]] = [  # (name, parent, offset)
        ("Hips", None, (0, _ANKLE + _SHANK + _THIGH + _HIP_BELOW_ROOT, 0)),
        ("Spine", "Hips", (0, 0.050, 0)),
        ("Chest", "Spine", (0, 0.120, 0)),
        ("Neck", "Chest", (0, 0.100, 0)),
        ("Head", "Neck", (0, 0.050, 0)),
    ]
    ends: list[tuple[str, tuple[float, float, float]]] = [("Head", (0, 0.130, 0))]  # (joint, offset)
    for side, sx in (("Left", 1.0), ("Right", -1.0)):
        joints += [
            (f"{side}Shoulder", "Chest", (0.020 * sx, 0.080, 0)),
            (f"{side}Arm", f"{side}Shoulder", (0.080 * sx, 0.018, 0)),
            (f"{side}ForeArm", f"{side}Arm", (0.186 * sx, 0, 0)),
            (f"{side}Hand", f"{side}ForeArm", (0.146 * sx, 0, 0)),
        ]
        ends.append((f"{side}Hand", (0.108 * sx, 0, 0)))
    for side, sx in (("Left", 1.0), ("Right", -1.0)):
        joints += [
            (f"{side}UpLeg", "Hips", (_HIP_HALF_WIDTH * sx, -_HIP_BELOW_ROOT, 0)),
            (f"{side}Leg", f"{side}UpLeg", (0, -_THIGH, 0)),
            (f"{side}Foot", f"{side}Leg", (0, -_SHANK, 0)),
            (f"{side}ToeBase", f"{side}Foot", (0, -_ANKLE, _BALL_FORWARD)),
        ]
        ends.append((f"{side}ToeBase", (0, 0, _TOE)))
    names = tuple(j[0] for j in joints)
    return Skeleton(
        names=names,
        parents=np.array([-1 if p is None else names.index(p) for _, p, _ in joints]),
        offsets=np.array([o for _, _, o in joints], dtype=float) * height,
        end_parents=np.array([names.index(p) for p, _ in ends]),
        end_offsets=np.array([o for _, o in ends], dtype=float) * height,
    )


def heel_offset(skeleton: Skeleton) -> np.ndarray:
    """(3,) the heel's contact point in the LeftFoot/RightFoot frame of an example skeleton (metres)."""
    ball = skeleton.offsets[skeleton.index("LeftToeBase")]
    return np.array([0.0, ball[1], -ball[2] * _HEEL_BACK / _BALL_FORWARD])


@dataclass(frozen=True)
class _Leg:
    """Gait parameters of one leg; phases are fractions of the gait cycle, lengths metres at 1.75 m."""

    side: float  # +1 left (+X), -1 right
    strike: float  # phase of heel strike
    duty: float  # stance fraction of the cycle
    foot_flat: float = 0.12  # fraction of stance: end of the heel rocker
    heel_off: float = 0.55  # fraction of stance: start of the heel rise
    strike_pitch: float = np.radians(10)  # toe-up foot angle at heel strike
    push_pitch: float = np.radians(40)  # heel-rise foot angle at toe off
    lift: float = 0.08  # ankle lift in early swing (knee flexes, foot behind)
    mid_lift: float = 0.0  # ankle lift in mid-swing
    circumduction: float = 0.0  # outward swing of the foot
    hike: float = np.radians(-3)  # pelvic obliquity at mid-swing (+ raises this side's hip)
    loading_knee: float = np.radians(12)  # knee flexion of loading response (early stance)
    stiff_knee: float | None = None  # a stiff leg swings with about this knee flexion
    clearance: float = 0.005  # the swinging sole stays at least this far above the ground ...
    blend_in: float = 0.2  # ... after this fraction of the swing (and until 0.8 of it)


@dataclass(frozen=True)
class _Gait:
    """A walking style: timing, speed, both legs, and the upper body; lengths metres at 1.75 m."""

    cadence: float  # steps per minute
    speed: float  # m/s
    left: _Leg
    right: _Leg
    cadences: tuple[float, float]  # steps/min and step lengths (fractions of height) that the
    steps: tuple[float, float]  # design keeps smooth and natural (checked in the tests)
    step_width: float = 0.10  # lateral distance of the feet, m at 1.75 m
    trunk_lean: float = np.radians(3)  # forward lean of the spine
    arm_swing: float = 1.0  # shoulder flexion (rad) per leg length of opposite-foot advance
    plant_shift: float = 0.0  # feet land this fraction of a stride further back under the body
    pelvis_harmonics: int = 4  # the pelvis height keeps this many harmonics of the stride


def _limp_timing(duty_affected: float, duty_sound: float) -> float:
    """Heel-strike phase of the sound leg that makes both double-support periods equal."""
    return (duty_affected + 1.0 - duty_sound) / 2


_STYLES = {
    "normal": _Gait(
        cadence=110.0,
        speed=1.15,
        cadences=(85.0, 130.0),
        steps=(0.26, 0.39),
        left=_Leg(side=1.0, strike=0.5, duty=0.6),
        right=_Leg(side=-1.0, strike=0.0, duty=0.6),
    ),
    # Right leg affected: short stance, stiff knee swung by hip hike and circumduction, weak push-off.
    "limp": _Gait(
        cadence=90.0,
        speed=0.75,
        cadences=(70.0, 110.0),
        steps=(0.20, 0.30),
        step_width=0.12,
        trunk_lean=np.radians(6),
        plant_shift=-0.05,
        pelvis_harmonics=6,
        left=_Leg(
            side=1.0, strike=_limp_timing(0.44, 0.66), duty=0.66, hike=np.radians(-2), loading_knee=np.radians(10)
        ),
        right=_Leg(
            side=-1.0,
            strike=0.0,
            duty=0.44,
            foot_flat=0.3,
            strike_pitch=np.radians(4),
            push_pitch=np.radians(3),
            circumduction=0.07,
            hike=np.radians(7),
            loading_knee=0.0,
            stiff_knee=np.radians(6),
            blend_in=0.3,
            lift=0.03,
            mid_lift=0.02,
        ),
    ),
}
_MIN_KNEE = np.radians(4)  # the pelvis is kept low enough that no knee extends beyond this
_SMOOTH = 0.01  # m at 1.75 m: width of the smooth maxima and minima below
_TOE_RELAX = 0.5  # fraction of the swing in which the toes return to neutral
_PELVIS_YAW = np.radians(4)  # pelvic rotation at heel strike
_ARM_DOWN, _ELBOW = np.radians(86), np.radians(20)  # arms hang from the T-pose; elbow flexion


def _bump(s, a: int = 3, b: int = 3):
    """s^a (1-s)^b scaled to peak 1 (at a/(a+b)); zero with two derivatives at s = 0 and 1 for a, b >= 3."""
    s = np.clip(s, 0.0, 1.0)
    m = a / (a + b)
    return s**a * (1 - s) ** b / (m**a * (1 - m) ** b)


def _plateau(s, ramp: float, ramp_out: float | None = None):
    """0 -> 1 -> 0 over s in [0, 1], with C2 smoothsteps of width ramp (and ramp_out) at the ends."""
    return smoothstep(s / ramp) * smoothstep((1 - s) / (ramp if ramp_out is None else ramp_out)) * (s > 0)


def _hermite5(s, p0, v0, a0, p1, v1, a1):
    """Quintic on s in [0, 1] with the given value, first and second derivative (per unit s) at both ends."""
    s = s[..., None] if np.ndim(p0) else s
    s2, s3, s4, s5 = s * s, s**3, s**4, s**5
    return (
        (1 - 10 * s3 + 15 * s4 - 6 * s5) * p0
        + (s - 6 * s3 + 8 * s4 - 3 * s5) * v0
        + 0.5 * (s2 - 3 * s3 + 3 * s4 - s5) * a0
        + (10 * s3 - 15 * s4 + 6 * s5) * p1
        + (-4 * s3 + 7 * s4 - 3 * s5) * v1
        + 0.5 * (s3 - 2 * s4 + s5) * a1
    )


def _pivot(theta, pivot, r):
    """Ankle (y, z) of a foot pitched toe-up by theta about a ground pivot; r = ankle - pivot when flat.

    theta is (value, d/du, d2/du2); returns position, velocity and acceleration, each (..., 2).
    """
    th, dth, ddth = (np.asarray(t, float) for t in theta)
    c, s = np.cos(th), np.sin(th)
    rot = np.stack([r[0] * c + r[1] * s, -r[0] * s + r[1] * c], axis=-1)  # R(theta) r
    drot = np.stack([-r[0] * s + r[1] * c, -r[0] * c - r[1] * s], axis=-1)  # dR/dtheta r
    return pivot + rot, drot * dth[..., None], -rot * dth[..., None] ** 2 + drot * ddth[..., None]


def _knee_distance(knee, l1, l2):
    """Hip-ankle distance of a two-bone leg with the knee flexed by `knee`."""
    return np.sqrt(l1**2 + l2**2 + 2 * l1 * l2 * np.cos(knee))


def _harmonics(x, upto: int, mean: bool = True):
    """Periodic low-pass: keep the Fourier harmonics 1..upto of one cycle (and the mean if asked)."""
    c = np.fft.rfft(x, axis=0)
    c[upto + 1 :] = 0
    if not mean:
        c[0] = 0
    return np.fft.irfft(c, n=len(x), axis=0)


def _foot(leg: _Leg, u, plant, stride, half_width, scale, geo):
    """Procedural foot of one leg over the leg's own phase u in [0, 1) (u = 0 at heel strike).

    Returns ankle x, y, z (z relative to the root), foot pitch (toe up), toe (MTP) angle, stance
    mask, swing parameter s, the lowest ankle height for the sole's clearance (floor) and the weight
    with which it holds (blend); a stiff leg's y ignores that floor.
    Stance: heel rocker about the heel, foot flat, then heel rise about the ball with the toes flat.
    """
    ah, hb, bf, toe = geo
    d = leg.duty
    flat_z = stride * plant  # the flat foot's ankle passes under the hip at phase plant
    heel, ball = np.array([0.0, flat_z - hb]), np.array([0.0, flat_z + bf])
    r_heel, r_ball = np.array([ah, hb]), np.array([ah, -bf])
    t_hr, t_ho = d * leg.foot_flat, d * leg.heel_off
    d_tr = d - t_ho
    stance = u < d

    # stance pitch 2v^3 - v^4 of the time v from foot flat: C2 there, at heel strike and toe off a
    # rate of 2 (per unit v) and no acceleration, continued by the swing
    early = u < d / 2
    v = np.where(early, np.clip(1 - u / t_hr, 0, 1), np.clip((u - t_ho) / d_tr, 0, 1))
    pitch = np.where(early, leg.strike_pitch, -leg.push_pitch) * (2 * v**3 - v**4)
    zero = np.zeros_like(u)
    yz = np.where(
        early[:, None], _pivot((pitch, zero, zero), heel, r_heel)[0], _pivot((pitch, zero, zero), ball, r_ball)[0]
    )
    mtp = np.where(early, 0.0, -pitch)

    # boundary states (value, d/du, d2/du2) at toe off (u = d) and at the next heel strike (u = 1)
    p_to = np.array([-leg.push_pitch, -2 * leg.push_pitch / d_tr, 0.0])
    p_hs = np.array([leg.strike_pitch, -2 * leg.strike_pitch / t_hr, 0.0])
    a_to = _pivot(p_to, ball, r_ball)
    a_hs = _pivot(p_hs, heel + [0.0, stride], r_heel)

    # swing: quintic Hermite between those states (derivatives per unit s), plus lift and circumduction
    k = 1 - d
    ks = np.array([1, k, k * k])
    s = np.clip((u - d) / k, 0, 1)
    yz_sw = _hermite5(s, *(a_to[i] * ks[i] for i in range(3)), *(a_hs[i] * ks[i] for i in range(3)))
    pitch_sw = _hermite5(s, *(p_to * ks), *(p_hs * ks))
    # the toes relax within the first part of the swing
    relax = np.array([1, _TOE_RELAX, _TOE_RELAX**2])
    mtp0, mtp_v0, mtp_a0 = -p_to * ks * relax
    mtp_sw = _hermite5(np.clip(s / _TOE_RELAX, 0, 1), mtp0, mtp_v0, mtp_a0, 0.0, 0.0, 0.0)

    # lowest ankle height that keeps heel, ball and toe tip leg.clearance above the ground (smoothed)
    c, sn = np.cos(pitch_sw), np.sin(pitch_sw)
    toe_tip = -ah * c + (bf + toe * np.cos(mtp_sw)) * sn + toe * np.sin(mtp_sw) * c
    eps = _SMOOTH * scale
    lowest = -_smooth_max(ah * c + hb * sn, _smooth_max(ah * c - bf * sn, -toe_tip, eps), eps)
    floor = leg.clearance * scale - lowest
    # the floor holds in mid-swing; near toe off and heel strike the path joins the stance exactly
    blend = _plateau(s, leg.blend_in, 0.2)

    y_base = yz_sw[:, 0]
    y = y_base + scale * (leg.lift * _bump(s, 3, 9) + leg.mid_lift * _bump(s, 4, 4))
    if leg.stiff_knee is None:  # (a stiff leg's foot is hung from the hip in _cycle)
        y = y + blend * (_smooth_max(y, floor, eps) - y)
    return dict(
        x=leg.side * (half_width + leg.circumduction * scale * _bump(s)),
        y=np.where(stance, yz[:, 0], y),
        z=np.where(stance, yz[:, 1], yz_sw[:, 1]) - stride * u,
        pitch=np.where(stance, pitch, pitch_sw),
        mtp=np.where(stance, mtp, mtp_sw),
        stance=stance,
        s=s * ~stance,
        floor=floor,
        blend=blend,
    )


def _bone_frame(bone, forward):
    """World rotation of a bone whose rest axis is -Y, with its rest +Z turned toward `forward`."""
    y = -bone / np.linalg.norm(bone, axis=-1, keepdims=True)
    z = forward - np.sum(forward * y, axis=-1, keepdims=True) * y
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    return Rotation.from_matrix(np.stack([np.cross(y, z), y, z], axis=-1))


def _two_bone_ik(hip, ankle, pole, l1, l2):
    """Analytic two-bone IK over frames: world rotations of thigh and shank, knee bending toward pole."""
    v = ankle - hip
    dist = np.linalg.norm(v, axis=-1)
    if not np.all((dist < l1 + l2) & (dist > abs(l1 - l2))):
        raise ValueError("leg target out of reach")  # the gait design keeps targets reachable
    u = v / dist[:, None]
    perp = pole - np.sum(pole * u, axis=-1, keepdims=True) * u
    perp /= np.linalg.norm(perp, axis=-1, keepdims=True)
    a = (l1**2 - l2**2 + dist**2) / (2 * dist)
    knee = hip + a[:, None] * u + np.sqrt(l1**2 - a**2)[:, None] * perp
    return _bone_frame(knee - hip, perp), _bone_frame(ankle - knee, perp)


def _smooth_max(a, b, eps):
    """A C-infinity upper bound of max(a, b), within eps/2 of it."""
    return 0.5 * (a + b + np.sqrt((a - b) ** 2 + eps**2))


def _cycle(gait: _Gait, sk: Skeleton, n: int, stride: float, scale: float):
    """One gait cycle on n frames: root (n, 3) relative to the forward progression, rotations (n, J, 4)."""
    idx = sk.index
    l1 = np.linalg.norm(sk.offsets[idx("LeftLeg")])
    l2 = np.linalg.norm(sk.offsets[idx("LeftFoot")])
    ball = sk.offsets[idx("LeftToeBase")]
    toe = sk.end_offsets[list(sk.end_parents).index(idx("LeftToeBase"))]
    geo = (-ball[1], -heel_offset(sk)[2], ball[2], toe[2])  # ankle height, heel back, ball and toe forward
    phi = np.arange(n) / n
    legs = {"Left": gait.left, "Right": gait.right}
    u = {s: (phi - leg.strike) % 1.0 for s, leg in legs.items()}
    # each ankle passes under the hip halfway between its heel strike and the other foot's
    plant = {
        "Left": ((gait.right.strike - gait.left.strike) % 1) / 2 + gait.plant_shift,
        "Right": ((gait.left.strike - gait.right.strike) % 1) / 2 + gait.plant_shift,
    }
    half_width = gait.step_width * scale / 2
    feet = {s: _foot(leg, u[s], plant[s], stride, half_width, scale, geo) for s, leg in legs.items()}
    fl, fr = feet["Left"], feet["Right"]

    # pelvis: sways over the supporting foot, turns with the stepping leg, tilts with hip hike/drop
    support = (fl["stance"] * fl["x"] + fr["stance"] * fr["x"]) / (fl["stance"].astype(float) + fr["stance"])
    root_x = 0.5 * _harmonics(support, 2)
    yaw = -_PELVIS_YAW * _harmonics(fl["z"] - fr["z"], 1, mean=False) / (stride / 2)
    roll = sum(leg.side * leg.hike * _plateau(feet[s]["s"], 0.3) for s, leg in legs.items())
    q_pelvis = Rotation.from_euler("YZ", np.stack([yaw, roll], axis=-1))
    hip_rel = {s: q_pelvis.apply(sk.offsets[idx(f"{s}UpLeg")]) for s in legs}
    horiz2 = {s: (root_x + hip_rel[s][:, 0] - feet[s]["x"]) ** 2 + (hip_rel[s][:, 2] - feet[s]["z"]) ** 2 for s in legs}

    # pelvis height: as high as every leg reaches with some knee flexion (more in loading response),
    # and smooth: a few harmonics of the stride that stay below that bound at every frame
    bound = []
    for s, leg in legs.items():
        knee_min = _MIN_KNEE + leg.loading_knee * _bump(u[s] / (0.45 * leg.duty))
        reach2 = _knee_distance(knee_min, l1, l2) ** 2 - horiz2[s]
        ankle_y = feet[s]["y"]
        if leg.stiff_knee is not None:
            # the hanging foot (below) is within reach at any hip height; only the blend toward the
            # designed path near toe off and heel strike bounds the hip, the less the more it hangs
            b = feet[s]["blend"]
            hang2 = np.maximum(_knee_distance(leg.stiff_knee, l1, l2) ** 2 - horiz2[s], 0)
            slack = np.sqrt(reach2) - np.sqrt(hang2)
            ankle_y = ankle_y + np.divide(b * slack, 1 - b, out=np.full(n, np.inf), where=b < 1)
        bound.append(ankle_y + np.sqrt(reach2) - hip_rel[s][:, 1])
    bound = np.minimum(np.minimum(*bound), sk.offsets[0, 1])  # never above the standing height
    root_y = bound
    for _ in range(100):  # alternating projections: band-limited, and below the bound
        root_y = _harmonics(np.minimum(root_y, bound), gait.pelvis_harmonics)
    root_y -= max(np.max(root_y - bound), 0.0)

    rot = np.zeros((n, sk.n_joints, 4))
    rot[..., 3] = 1.0
    rot[:, 0] = q_pelvis.as_quat()
    pole = np.array([0.0, 0.0, 1.0])
    for s, leg in legs.items():
        f = feet[s]
        hip = np.stack([root_x, root_y, np.zeros(n)], axis=-1) + hip_rel[s]
        y = f["y"]
        if leg.stiff_knee is not None:
            # a stiff leg clears the ground by the hip hike: the foot hangs at the leg's length
            hang = hip[:, 1] - np.sqrt(np.maximum(_knee_distance(leg.stiff_knee, l1, l2) ** 2 - horiz2[s], 0))
            y = y + f["blend"] * (_smooth_max(f["floor"], hang, _SMOOTH * scale) - y)
        ankle = np.stack([f["x"], y, f["z"]], axis=-1)
        thigh, shank = _two_bone_ik(hip, ankle, pole, l1, l2)
        foot = Rotation.from_euler("X", -f["pitch"][:, None])
        rot[:, idx(f"{s}UpLeg")] = (q_pelvis.inv() * thigh).as_quat()
        rot[:, idx(f"{s}Leg")] = (thigh.inv() * shank).as_quat()
        rot[:, idx(f"{s}Foot")] = (shank.inv() * foot).as_quat()
        rot[:, idx(f"{s}ToeBase")] = Rotation.from_euler("X", -f["mtp"][:, None]).as_quat()

    # trunk counter-rotates the pelvis (head faces ahead, stays level); arms swing with the opposite leg
    lean = gait.trunk_lean
    spine = np.stack([-0.6 * yaw, -0.5 * roll, np.full(n, lean)], -1)
    rot[:, idx("Spine")] = Rotation.from_euler("YZX", spine).as_quat()
    rot[:, idx("Chest")] = Rotation.from_euler("YZ", np.stack([-0.9 * yaw, -0.5 * roll], -1)).as_quat()
    for j in ("Neck", "Head"):
        rot[:, idx(j)] = Rotation.from_euler("YX", np.stack([0.25 * yaw, np.full(n, -lean / 2)], -1)).as_quat()
    for s, other, sx in (("Left", "Right", 1.0), ("Right", "Left", -1.0)):
        flex = gait.arm_swing * _harmonics(feet[other]["z"], 1, mean=False) / (l1 + l2)
        down = Rotation.from_euler("Z", -sx * _ARM_DOWN)
        rot[:, idx(f"{s}Arm")] = (Rotation.from_euler("X", -flex[:, None]) * down).as_quat()
        rot[:, idx(f"{s}ForeArm")] = Rotation.from_euler("Y", -sx * (_ELBOW + 0.5 * flex)[:, None]).as_quat()
    return np.stack([root_x, root_y, np.zeros(n)], axis=-1), rot


def walk(
    style: str = "normal",
    cycles: int = 4,
    fps: float = 120.0,
    speed: float | None = None,
    cadence: float | None = None,
    height: float = 1.75,
) -> Motion:
    """A procedural walk on example_skeleton(height), along +Z from z = 0.

    style: "normal" or "limp" (right leg affected: short stance, stiff knee, hip hike and
    circumduction, weak push-off, slower). speed (m/s) and cadence (steps/min) default to the
    style's values for a 1.75 m walker (normal 1.15 m/s at 110, limp 0.75 m/s at 90), scaled by
    sqrt(height / 1.75) (equal Froude number); the step length speed * 60 / cadence must stay
    within the style's range (normal 0.26-0.39, limp 0.20-0.30 of the height), the cadence within
    85-130 (limp 70-110) steps/min. One stride is rounded to a whole number of frames, so the
    cadence used may differ slightly; motion.notes states what was used.
    """
    if style not in _STYLES:
        raise InputError("walk", "style", f"expected one of {', '.join(map(repr, _STYLES))}, got {style!r}")
    if not (isinstance(cycles, (int, np.integer)) and cycles >= 1):
        raise InputError("walk", "cycles", f"expected a whole number of gait cycles >= 1, got {cycles!r}")
    sk = example_skeleton(height)
    gait = _STYLES[style]
    scale = height / _REFERENCE_HEIGHT
    speed = gait.speed * np.sqrt(scale) if speed is None else speed
    cadence = gait.cadence / np.sqrt(scale) if cadence is None else cadence
    for field_, value, (lo, hi) in (
        ("fps", fps, (10.0, 1000.0)),
        ("cadence", cadence, gait.cadences),
        ("speed", speed, (0.1, 2.5)),
    ):
        if not (isinstance(value, (int, float)) and lo <= value <= hi):
            raise InputError("walk", field_, f"expected a number in [{lo:g}, {hi:g}] for a {style} walk, got {value!r}")
    step = speed * 60.0 / cadence
    lo, hi = (f * height for f in gait.steps)
    if not lo <= step <= hi:
        raise InputError(
            "walk",
            "speed",
            f"speed {speed:g} m/s at {cadence:g} steps/min makes steps of "
            f"{step:.2f} m; a {style} walk of a {height:g} m walker needs {lo:.2f}-{hi:.2f} m",
        )
    n = int(round(120.0 / cadence * fps))  # frames per stride (two steps)
    if n < 24:
        raise InputError("walk", "fps", f"{fps:g} frames/s gives {n} frames per stride; at least 24 are needed")
    stride = speed * n / fps
    root, rot = _cycle(gait, sk, n, stride, scale)
    frames = n * cycles
    root = np.tile(root, (cycles, 1))
    root[:, 2] = speed * np.arange(frames) / fps
    used = 120.0 * fps / n
    return Motion(
        sk,
        root,
        np.tile(rot, (cycles, 1, 1)),
        fps,
        name="walk" if style == "normal" else style,
        notes=(
            f"procedural {style} walk, {height:g} m skeleton: {speed:.3f} m/s, {used:.2f} steps/min "
            f"({n} frames per stride of {stride:.3f} m), {cycles} cycles",
        ),
    )


def builtin_prototypes(cycles: int = 4, fps: float = 120.0) -> dict[str, Motion]:
    """The embedded prototypes {"walk": normal walk, "limp": limping walk}: one skeleton, same cycle count.

    Made procedurally by morphlab (no data files): planted feet, a right-side limp.

    Parameters
    ----------
    cycles : int
        Gait cycles (strides) of each walk.
    fps : float
        Frame rate (Hz).

    Returns
    -------
    dict of str to Motion

    Examples
    --------
    >>> from morphlab.stimuli import builtin_prototypes
    >>> protos = builtin_prototypes()
    >>> {k: (m.n_frames, m.fps) for k, m in protos.items()}
    {'walk': (524, 120.0), 'limp': (640, 120.0)}
    """
    normal = walk("normal", cycles, fps)
    return {"walk": normal, "limp": replace(walk("limp", cycles, fps), skeleton=normal.skeleton)}


def gait_cycles(motion: Motion, cycles: int = 4) -> Segmentation:
    """Movement primitives of a built-in walk of `cycles` cycles: one per stride, each from a right heel strike
    (phase 0 of both styles) to the next; the last ends on the final frame.

    Examples
    --------
    >>> from morphlab.stimuli import builtin_prototypes, gait_cycles
    >>> gait_cycles(builtin_prototypes()["walk"]).boundaries.tolist()
    [0, 131, 262, 393, 523]
    """
    stride = motion.n_frames // cycles
    if cycles < 1 or stride * cycles != motion.n_frames:
        raise InputError(
            motion.name or "motion",
            "cycles",
            f"expected a built-in walk of {cycles} whole strides, found {motion.n_frames} frames",
        )
    boundaries = np.arange(cycles + 1) * stride
    boundaries[-1] = motion.n_frames - 1
    return Segmentation(boundaries, tuple(f"stride {i + 1}" for i in range(cycles)))
