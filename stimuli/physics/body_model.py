"""Segment mass model of the human body (de Leva 1996) mapped onto the joints of a skeleton.

de Leva, P. (1996). Adjustments to Zatsiorsky-Seluyanov's segment inertia parameters. J. Biomech. 29(9),
1223-1230, Table 4 (16 segments; head vertex to mid-gonion, trunk in three parts). Per segment: mass as a
fraction of body mass, CoM position as a fraction of the segment length measured from the segment's origin
endpoint (the first one named below), radii of gyration as fractions of the segment length, and the mean
segment length of the sample (stature 1.741 m male, 1.735 m female).

A mapping places each segment on two points of the skeleton (origin, other endpoint) and describes the
feet by ankle, ball (toe joint, or None) and toe tip; the heel is derived from them (see foot_points). A
point is the (weighted) mean of terms (Ref): a joint's position, one of its end sites, or the joint
continued along its own bone by k * height metres, rotated with the joint (a missing end site, e.g. the
hand's third metacarpal or the toe tip). The named families (FAMILIES) write points as small expressions:
    "J"      the position of joint J,
    "J>"     the (first) end site of joint J,
    "J+k"    J continued along its own bone by k * height metres,
    "A|B"    the mean of such points (e.g. the mid-hip point between the hip joints).
They cover the skeletons morphlab has met, with hand-checked choices: the built-in example, CMU ASF/AMC,
the Hachaj kata BVHs and the Bandai-Namco BVHs. Any other skeleton gets the "generic" mapping from joint
names and topology (morphlab.stimuli.core.joint_roles: Mixamo, Rigify, CMU BVH, 3ds Max Biped, Unreal, OpenSim-like
names). Joint positions of mocap skeletons are not anatomical landmarks, so every mapping is an
approximation.

Scaling: segment masses are fractions of the given body mass; lengths that the skeleton cannot provide
(extrapolated points, radii of gyration, capsule radii) are the table's lengths scaled to the given
height. The default 1.75 m / 79 kg is the character of Mezger, Ilg & Giese (2005).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from morphlab.errors import InputError
from morphlab.stimuli.core.derivatives import smooth_derivatives
from morphlab.stimuli.core.joint_roles import find_roles
from morphlab.stimuli.core.motion import UP_AXIS, Motion, Pose, Skeleton, forward_kinematics


@dataclass(frozen=True)
class SegmentRow:
    """One row of de Leva (1996) Table 4."""

    length: float  # mean segment length, m
    mass: float  # fraction of body mass
    com: float  # CoM distance from the origin endpoint, fraction of length
    r_sag: float  # radii of gyration about the sagittal, transverse and longitudinal axes, fraction of length
    r_trans: float
    r_long: float


def _rows(values: dict) -> dict[str, SegmentRow]:
    return {
        k: SegmentRow(v[0] / 1000, v[1] / 100, v[2] / 100, v[3] / 100, v[4] / 100, v[5] / 100)
        for k, v in values.items()
    }


# kind: (length mm, mass %, CoM %, r_sag %, r_trans %, r_long %); endpoints origin -> other:
# head VERT->MIDG, upper trunk SUPR->XYPH, middle trunk XYPH->OMPH, lower trunk OMPH->MIDH,
# upper arm SJC->EJC, forearm EJC->WJC, hand WJC->MET3, thigh HJC->KJC, shank KJC->LMAL, foot HEEL->TTIP.
DE_LEVA = {
    "male": _rows(
        {
            "head": (203.3, 6.94, 59.76, 36.2, 37.6, 31.2),
            "upper_trunk": (170.7, 15.96, 29.99, 71.6, 45.4, 65.9),
            "middle_trunk": (215.5, 16.33, 45.02, 48.2, 38.3, 46.8),
            "lower_trunk": (145.7, 11.17, 61.15, 61.5, 55.1, 58.7),
            "upper_arm": (281.7, 2.71, 57.72, 28.5, 26.9, 15.8),
            "forearm": (268.9, 1.62, 45.74, 27.6, 26.5, 12.1),
            "hand": (86.2, 0.61, 79.00, 62.8, 51.3, 40.1),
            "thigh": (422.2, 14.16, 40.95, 32.9, 32.9, 14.9),
            "shank": (434.0, 4.33, 44.59, 25.5, 24.9, 10.3),
            "foot": (258.1, 1.37, 44.15, 25.7, 24.5, 12.4),
        }
    ),
    "female": _rows(
        {
            "head": (200.2, 6.68, 58.94, 33.0, 35.9, 31.8),
            "upper_trunk": (142.5, 15.45, 20.77, 74.6, 50.2, 71.8),
            "middle_trunk": (205.3, 14.65, 45.12, 43.3, 35.4, 41.5),
            "lower_trunk": (181.5, 12.47, 49.20, 43.3, 40.2, 44.4),
            "upper_arm": (275.1, 2.55, 57.54, 27.8, 26.0, 14.8),
            "forearm": (264.3, 1.38, 45.59, 26.1, 25.7, 9.4),
            "hand": (78.0, 0.56, 74.74, 53.1, 45.4, 33.5),
            "thigh": (368.5, 14.78, 36.12, 36.9, 36.4, 16.2),
            "shank": (432.3, 4.81, 44.16, 27.1, 26.7, 9.3),
            "foot": (228.3, 1.29, 40.14, 29.9, 27.9, 13.9),
        }
    ),
}
REFERENCE_STATURE = {"male": 1.741, "female": 1.735}  # m, de Leva's samples

SEGMENTS = (
    "head",
    "upper_trunk",
    "middle_trunk",
    "lower_trunk",
    "upper_arm_l",
    "forearm_l",
    "hand_l",
    "upper_arm_r",
    "forearm_r",
    "hand_r",
    "thigh_l",
    "shank_l",
    "foot_l",
    "thigh_r",
    "shank_r",
    "foot_r",
)
SIDES = ("l", "r")

# Foot geometry for the derived heel and ball (Winter 2009: the ankle 0.2 foot lengths in front of the heel,
# the ball 0.27 foot lengths behind the toe tip), in units of the horizontal ankle-to-toe distance.
_HEEL_BEHIND_ANKLE, _FOOT_PER_FORWARD, _BALL_FROM_TOE = 0.25, 1 / 0.8, 0.27
FLAT_FOOT_SPEED = 0.15  # m/s: a foot slower than this (ankle and toe) is taken to stand flat


@dataclass(frozen=True)
class Ref:
    """One term of a point: a joint, one of its end sites, or the joint continued along its own bone."""

    joint: str
    kind: str = "joint"  # "joint", "end" or "extend"
    k: float = 0.0  # "extend": length in units of body height
    end: int = 0  # "end": which of the joint's end sites
    weight: float = 1.0


Point = tuple[Ref, ...]  # the weighted mean of its terms


@dataclass(frozen=True)
class Mapping:
    """Segments (origin, other endpoint) and feet (ankle, ball or None, toe tip) on a skeleton's points."""

    segments: dict[str, tuple[Point, Point]]  # every segment but the feet
    feet: dict[str, tuple[Point, Point | None, Point]]  # side -> points; the ankle is a single joint


HAND_LENGTH = DE_LEVA["male"]["hand"].length / REFERENCE_STATURE["male"]  # WJC -> MET3, units of height
HEAD_LENGTH = DE_LEVA["male"]["head"].length / REFERENCE_STATURE["male"]  # vertex -> mid-gonion
TOE_BEYOND_BALL = 0.03  # units of height (5 cm at 1.75 m): toe tip where the foot ends at the ball joint


def _parse(expr: str) -> Point:
    refs = []
    for part in expr.split("|"):
        if part.endswith(">"):
            refs.append(Ref(part[:-1], "end"))
        elif "+" in part:
            name, k = part.rsplit("+", 1)
            refs.append(Ref(name, "extend", float(k)))
        else:
            refs.append(Ref(part))
    return tuple(refs)


def _mapping(head, trunk, arms: dict, legs: dict) -> Mapping:
    """arms: side -> (shoulder, elbow, wrist, hand end); legs: side -> (hip, knee, ankle, ball or None, toe)."""
    segs = {"head": head, "upper_trunk": trunk[0], "middle_trunk": trunk[1], "lower_trunk": trunk[2]}
    feet = {}
    for s in SIDES:
        shoulder, elbow, wrist, hand_end = arms[s]
        hip, knee, ankle, ball, toe = legs[s]
        segs.update(
            {
                f"upper_arm_{s}": (shoulder, elbow),
                f"forearm_{s}": (elbow, wrist),
                f"hand_{s}": (wrist, hand_end),
                f"thigh_{s}": (hip, knee),
                f"shank_{s}": (knee, ankle),
            }
        )
        feet[s] = (ankle, ball, toe)
    return Mapping(segs, feet)


def _family(head, trunk, arm, leg, sides) -> Mapping:
    """A named family from expressions; arm/leg give joint names per side via format(s=side name)."""

    def point(expr, name):
        return None if expr is None else _parse(expr.format(s=name))

    return _mapping(
        tuple(_parse(x) for x in head),
        tuple(tuple(_parse(x) for x in seg) for seg in trunk),
        {s: tuple(point(x, n) for x in arm) for s, n in zip(SIDES, sides, strict=True)},
        {s: tuple(point(x, n) for x in leg) for s, n in zip(SIDES, sides, strict=True)},
    )


_HAND = f"+{HAND_LENGTH:.4f}"
FAMILIES = {
    # stimuli.example: Head at 0.85 H below a head-top end site; Neck ~C7, Chest ~xiphoid, Spine ~navel.
    "builtin": _family(
        ("Head>", "Head"),
        (("Neck", "Chest"), ("Chest", "Spine"), ("Spine", "LeftUpLeg|RightUpLeg")),
        ("{s}Arm", "{s}ForeArm", "{s}Hand", "{s}Hand" + _HAND),
        ("{s}UpLeg", "{s}Leg", "{s}Foot", "{s}ToeBase", "{s}ToeBase>"),
        ("Left", "Right"),
    ),
    # CMU ASF: one joint per bone at the bone's start; head joint at the skull base, lowerneck ~C7,
    # thorax ~xiphoid, upperback ~navel; lhand starts 8 cm beyond the wrist (~MET3, de Leva: 8.6 cm).
    "cmu": _family(
        ("head>", "head"),
        (("lowerneck", "thorax"), ("thorax", "upperback"), ("upperback", "lfemur|rfemur")),
        ("{s}humerus", "{s}radius", "{s}wrist", "{s}hand"),
        ("{s}femur", "{s}tibia", "{s}foot", "{s}toes", "{s}toes>"),
        ("l", "r"),
    ),
    # Hachaj kata BVHs (20 joints): Head joint ~mid-gonion, its end site only ~8 cm higher (forehead), so
    # the vertex is extrapolated; no hand end sites and no toe joint (the foot's end site is the toe).
    "hachaj": _family(
        (f"Head+{HEAD_LENGTH:.4f}", "Head"),
        (("Neck", "Chest"), ("Chest", "SpineLow"), ("SpineLow", "LeftThigh|RightThigh")),
        ("{s}Arm", "{s}Forearm", "{s}Hand", "{s}Hand" + _HAND),
        ("{s}Thigh", "{s}Leg", "{s}Foot", None, "{s}Foot>"),
        ("Left", "Right"),
    ),
    # Bandai-Namco BVHs (22 joints, zero-length end sites): Neck ~C7, Head ~C4, so vertex and mid-gonion
    # are extrapolated along the head; toe tips 5 cm beyond the toe joints.
    "bandai": _family(
        ("Head+0.13", "Head+0.014"),
        (("Neck", "Chest"), ("Chest", "Spine"), ("Spine", "UpperLeg_L|UpperLeg_R")),
        ("UpperArm_{s}", "LowerArm_{s}", "Hand_{s}", "Hand_{s}" + _HAND),
        ("UpperLeg_{s}", "LowerLeg_{s}", "Foot_{s}", "Toes_{s}", f"Toes_{{s}}+{TOE_BEYOND_BALL}"),
        ("L", "R"),
    ),
}
GENERIC = "generic"


def generic_mapping(sk: Skeleton) -> Mapping:
    """The mapping from joint names and topology (core.joint_roles); InputError says what is missing."""
    roles = find_roles(sk)
    name = sk.names

    def joint(j):
        return (Ref(name[j]),)

    def site(p):  # (joint, end site or None) -> point
        j, e = p
        return joint(j) if e is None else (Ref(name[j], "end", end=e),)

    def mean(weighted):
        return tuple(Ref(name[j], weight=w) for j, w in weighted)

    top = site(roles.head_top) if roles.head_top else (Ref(name[roles.head], "extend", HEAD_LENGTH),)
    neck, xiphoid, navel = joint(roles.neck), mean(roles.xiphoid), mean(roles.navel)
    mid_hip = (Ref(name[roles.legs["l"].hip]), Ref(name[roles.legs["r"].hip]))
    arms = {
        s: (joint(a.shoulder), joint(a.elbow), joint(a.wrist), (Ref(name[a.wrist], "extend", HAND_LENGTH),))
        for s, a in roles.arms.items()
    }
    legs = {}
    for s, g in roles.legs.items():
        ball = None if g.ball is None else joint(g.ball)
        if g.toe_extends_ball and g.ball is not None:  # (a toe that extends the ball has one)
            toe = (Ref(name[g.ball], "extend", TOE_BEYOND_BALL),)
        else:
            toe = site(g.toe)
        legs[s] = (joint(g.hip), joint(g.knee), joint(g.ankle), ball, toe)
    return _mapping((top, joint(roles.head)), ((neck, xiphoid), (xiphoid, navel), (navel, mid_hip)), arms, legs)


@dataclass(frozen=True)
class _Term:
    kind: str  # "joint", "end" or "extend"
    index: int  # joint index, or end-site index for "end"
    length: float = 0.0  # metres, for "extend"
    weight: float = 1.0


@dataclass(frozen=True, eq=False)
class BodyModel:
    """de Leva segments placed on a skeleton, scaled to a body height (m) and mass (kg).

    Radii of gyration are de Leva's, about the segment's principal axes through its CoM: r_sag about the
    sagittal (anteroposterior) axis, r_trans about the transverse (mediolateral) axis, r_long about the
    segment's long axis (morphlab.stimuli.physics.zmp says how they are oriented in the world).
    """

    family: str
    sex: str
    height: float
    mass: float
    segments: tuple[str, ...]
    points: tuple[tuple[tuple[_Term, ...], tuple[_Term, ...]] | tuple[()], ...]  # per segment (origin, other); foot: ()
    carriers: np.ndarray  # (S,) joint whose world orientation the segment rotates with
    masses: np.ndarray  # (S,) kg, summing to mass
    com_fraction: np.ndarray  # (S,) CoM from the origin endpoint, fraction of the endpoint distance
    lengths: np.ndarray  # (S,) table length scaled to height, m
    r_sag: np.ndarray  # (S,) radii of gyration, m
    r_trans: np.ndarray  # (S,)
    r_long: np.ndarray  # (S,)
    radii: np.ndarray  # (S,) capsule radius for collision checks, m
    feet: dict[str, tuple[tuple[_Term, ...] | None, ...]]  # side -> (ankle, ball or None, toe) compiled points
    ankles: np.ndarray  # (2,) ankle joint index per side

    @property
    def mass_fractions(self) -> np.ndarray:
        return self.masses / self.mass


TISSUE_DENSITY = 1050.0  # kg/m^3, whole-body average (Dempster 1955 segment densities 1.0-1.1 g/cm^3)


def _compile_point(point: Point, sk: Skeleton, height: float) -> tuple[tuple[_Term, ...], list[str]]:
    terms, missing = [], []
    for ref in point:
        if ref.joint not in sk.names:
            missing.append(ref.joint)
            continue
        j = sk.names.index(ref.joint)
        if ref.kind == "end":
            ends = np.flatnonzero(sk.end_parents == j)
            if len(ends) <= ref.end:
                missing.append(f"end site of {ref.joint}")
                continue
            terms.append(_Term("end", int(ends[ref.end]), weight=ref.weight))
        elif ref.kind == "extend":
            if np.linalg.norm(sk.offsets[j]) < 1e-9:
                missing.append(f"a bone direction at {ref.joint} (zero offset)")
                continue
            terms.append(_Term("extend", j, ref.k * height, ref.weight))
        else:
            terms.append(_Term("joint", j, weight=ref.weight))
    return tuple(terms), missing


def _term_joints(terms, sk: Skeleton) -> list[int]:
    return [int(sk.end_parents[t.index]) if t.kind == "end" else t.index for t in terms]


def _common_ancestor(joints: list[int], parents: np.ndarray) -> int:
    def chain(j):
        out = []
        while j >= 0:
            out.append(j)
            j = parents[j]
        return out

    common = set(chain(joints[0]))
    for j in joints[1:]:
        common &= set(chain(j))
    return max(common)  # topological order: the deepest common ancestor has the largest index


def _compile(mapping: Mapping, sk: Skeleton, height: float):
    """Compiled segment and foot points, and per segment (or foot) what the skeleton lacks."""
    compiled, missing = {}, {}
    for seg, (a, b) in mapping.segments.items():
        (ta, ma), (tb, mb) = _compile_point(a, sk, height), _compile_point(b, sk, height)
        compiled[seg] = (ta, tb)
        if ma or mb:
            missing[seg] = ma + mb
    cfeet = {}
    for s, spec in mapping.feet.items():
        out = []
        for point in spec:
            t, m = (None, []) if point is None else _compile_point(point, sk, height)
            out.append(t)
            if m:
                missing.setdefault(f"foot_{s}", []).extend(m)
        cfeet[s] = tuple(out)
    return compiled, cfeet, missing


def _detect(skeleton: Skeleton) -> tuple[str, Mapping]:
    best: tuple[str, dict[str, list[str]]] | None = None  # the family that lacks the fewest segments, what they lack
    for family, mapping in FAMILIES.items():
        missing = _compile(mapping, skeleton, 1.75)[2]
        if not missing:
            return family, mapping
        if best is None or len(missing) < len(best[1]):
            best = (family, missing)
    try:
        return GENERIC, generic_mapping(skeleton)
    except InputError as exc:
        near = ""
        if best is not None and len(best[1]) <= 4:  # a named family nearly fits (say, both feet): say what it lacks
            family, missing = best
            detail = "; ".join(f"{seg} needs {', '.join(dict.fromkeys(m))}" for seg, m in missing.items())
            near = f"; the nearest named family, {family!r}, lacks: {detail}"
        raise InputError(
            "skeleton",
            "joints",
            f"fits no body-model family (named: {', '.join(FAMILIES)}; "
            f"generic, by joint names and topology: {exc.detail}){near}",
        ) from None


def detect_family(skeleton: Skeleton) -> str:
    """Name of the body-model family for the skeleton: a named family whose joints it has, else "generic"
    when joint names and topology give every segment; InputError says what is missing otherwise."""
    return _detect(skeleton)[0]


def body_model(
    skeleton: Skeleton, height: float = 1.75, mass: float = 79.0, sex: str = "male", family: str | None = None
) -> BodyModel:
    """The de Leva (1996) segment model on this skeleton (family detected from the joint names unless given).

    Parameters
    ----------
    skeleton : Skeleton
        Any skeleton whose pelvis, spine, head, arms and legs can be found (named families, else names and
        topology, see ``core.joint_roles``).
    height, mass : float
        Body height (m, 0.5 - 2.5) and mass (kg, 10 - 300) that scale the table (the paper: 1.75 m, 79 kg).
    sex : {"male", "female"}
        Which de Leva table.
    family : str, optional
        Force a skeleton family (or "generic").

    Returns
    -------
    BodyModel
        Segment masses (kg), CoM locations and radii of gyration on the skeleton's joints.

    Examples
    --------
    >>> from morphlab.stimuli import body_model, builtin_prototypes
    >>> model = body_model(builtin_prototypes()["walk"].skeleton)
    >>> round(float(model.masses.sum()), 6)
    79.0
    """
    if sex not in DE_LEVA:
        raise InputError("body model", "sex", f"expected 'male' or 'female', got {sex!r}")
    for what, v, lo, hi in (("height", height, 0.5, 2.5), ("mass", mass, 10.0, 300.0)):
        if not (np.isfinite(v) and lo <= v <= hi):
            raise InputError("body model", what, f"expected a value in [{lo}, {hi}], got {v!r}")
    if family is None:
        family, mapping = _detect(skeleton)
    elif family == GENERIC:
        mapping = generic_mapping(skeleton)
    elif family in FAMILIES:
        mapping = FAMILIES[family]
    else:
        raise InputError("body model", "family", f"expected one of {', '.join(FAMILIES)}, {GENERIC}, got {family!r}")
    compiled, feet, missing = _compile(mapping, skeleton, height)
    if missing:
        seg, m = next(iter(missing.items()))
        raise InputError("skeleton", "joints", f"family {family!r}: segment {seg} needs {', '.join(m)}")
    table, scale = DE_LEVA[sex], height / REFERENCE_STATURE[sex]
    rows = [table[s.rsplit("_", 1)[0] if s.endswith(("_l", "_r")) else s] for s in SEGMENTS]
    fractions = np.array([r.mass for r in rows])
    fractions /= fractions.sum()  # the female table sums to 99.99 %
    lengths = np.array([r.length for r in rows]) * scale
    masses = fractions * mass
    carriers: list[int] = []
    points: list[tuple[tuple[_Term, ...], tuple[_Term, ...]] | tuple[()]] = []
    for seg in SEGMENTS:
        if seg.startswith("foot"):
            carriers.append(_term_joints(feet[seg[-1]][0], skeleton)[0])
            points.append(())
            continue
        ta, tb = compiled[seg]
        carriers.append(_common_ancestor(_term_joints(ta, skeleton) + _term_joints(tb, skeleton), skeleton.parents))
        points.append((ta, tb))
    ankles = np.array([_term_joints(feet[s][0], skeleton)[0] for s in SIDES])
    # capsule of the segment's volume over its table length: pi r^2 L = m / density
    radii = np.sqrt(masses / (TISSUE_DENSITY * np.pi * lengths))
    return BodyModel(
        family=family,
        sex=sex,
        height=float(height),
        mass=float(mass),
        segments=SEGMENTS,
        points=tuple(points),
        carriers=np.array(carriers),
        masses=masses,
        com_fraction=np.array([r.com for r in rows]),
        lengths=lengths,
        r_sag=np.array([r.r_sag for r in rows]) * lengths,
        r_trans=np.array([r.r_trans for r in rows]) * lengths,
        r_long=np.array([r.r_long for r in rows]) * lengths,
        radii=radii,
        feet=feet,
        ankles=ankles,
    )


@dataclass(frozen=True, eq=False)
class BodyState:
    """World-space segment geometry of a motion under a body model (metres, Y up)."""

    origin: np.ndarray  # (F, S, 3) origin endpoint of each segment
    other: np.ndarray  # (F, S, 3) other endpoint
    com: np.ndarray  # (F, S, 3) segment centres of mass
    orientation: np.ndarray  # (F, S, 4) world orientation of each segment's carrier joint
    feet: np.ndarray  # (F, 2, 3, 3) heel, ball, toe tip of the left and right foot


def _evaluate(terms, pose: Pose, sk: Skeleton, mats: np.ndarray) -> np.ndarray:
    """(F, 3) weighted mean of the terms' world positions."""
    acc = np.zeros((pose.positions.shape[0], 3))
    for t in terms:
        if t.kind == "joint":
            p = pose.positions[:, t.index]
        elif t.kind == "end":
            p = pose.end_positions[:, t.index]
        else:
            d = sk.offsets[t.index] / np.linalg.norm(sk.offsets[t.index])
            p = pose.positions[:, t.index] + t.length * (mats[:, t.index] @ d)
        acc = acc + t.weight * p
    return acc / sum(t.weight for t in terms)


def foot_points(
    model: BodyModel, pose: Pose, skeleton: Skeleton, fps: float, mats: np.ndarray | None = None
) -> np.ndarray:
    """(F, 2, 3, 3) heel, ball and toe tip of each foot (left, right), metres.

    The heel is not a joint of mocap skeletons, so it is placed where a flat foot has it: on the sole level of
    the toe tip, behind the ankle by a quarter of the ankle-toe horizontal distance (Winter 2009: the ankle sits
    0.2 foot lengths in front of the heel). This is done on the frames where the foot stands still (ankle and
    toe slower than FLAT_FOOT_SPEED; all frames if there are fewer than 5), expressed in the ankle joint's frame,
    and the median offset there is carried with the ankle in every frame, so the heel stays rigid with the
    foot (this needs the foot to stand flat in most of its still frames, as any recording that stands does).
    Without a toe joint the ball is placed the same way, 0.27 foot lengths behind the toe tip.
    """
    if mats is None:
        q = pose.orientations
        mats = Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(q.shape[:2] + (3, 3))
    out = np.empty((pose.positions.shape[0], 2, 3, 3))
    up = np.eye(3)[UP_AXIS]
    for i, s in enumerate(SIDES):
        ankle_t, ball_t, toe_t = model.feet[s]
        ankle, toe = _evaluate(ankle_t, pose, skeleton, mats), _evaluate(toe_t, pose, skeleton, mats)
        speed = [np.linalg.norm(smooth_derivatives(p, fps, orders=(1,))[0], axis=-1) for p in (ankle, toe)]
        still = (speed[0] < FLAT_FOOT_SPEED) & (speed[1] < FLAT_FOOT_SPEED)
        if still.sum() < 5:
            still[:] = True
        forward = toe - ankle
        forward -= np.sum(forward * up, axis=-1, keepdims=True) * up  # horizontal ankle -> toe
        sole = ankle + np.sum((toe - ankle) * up, axis=-1, keepdims=True) * up  # ankle dropped to the toe's level
        rot = mats[:, model.ankles[i]]

        def carried(p):
            local = np.median(np.einsum("fji,fj->fi", rot[still], (p - ankle)[still]), axis=0)
            return ankle + rot @ local

        out[:, i, 0] = carried(sole - _HEEL_BEHIND_ANKLE * forward)
        out[:, i, 1] = (
            carried(toe - _BALL_FROM_TOE * _FOOT_PER_FORWARD * forward)
            if ball_t is None
            else _evaluate(ball_t, pose, skeleton, mats)
        )
        out[:, i, 2] = toe
    return out


def body_state(model: BodyModel, motion: Motion, pose: Pose | None = None) -> BodyState:
    """Segment endpoints, CoMs, orientations and foot points of every frame of a motion."""
    sk = motion.skeleton
    pose = forward_kinematics(motion) if pose is None else pose
    f = motion.n_frames
    mats = Rotation.from_quat(pose.orientations.reshape(-1, 4)).as_matrix().reshape(f, sk.n_joints, 3, 3)
    feet = foot_points(model, pose, sk, motion.fps, mats)
    origin = np.empty((f, len(model.segments), 3))
    other = np.empty_like(origin)
    for i, (seg, ends) in enumerate(zip(model.segments, model.points, strict=True)):
        if ends:
            origin[:, i] = _evaluate(ends[0], pose, sk, mats)
            other[:, i] = _evaluate(ends[1], pose, sk, mats)
        else:  # a foot
            side = SIDES.index(seg[-1])
            origin[:, i], other[:, i] = feet[:, side, 0], feet[:, side, 2]  # de Leva: heel -> toe tip
    com = origin + model.com_fraction[None, :, None] * (other - origin)
    return BodyState(origin, other, com, pose.orientations[:, model.carriers], feet)
