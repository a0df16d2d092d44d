"""Which joint of an arbitrary skeleton is which: legs, arms, neck, head and trunk from names and topology.

Used by physics.body_model for skeletons outside its named families (Mixamo 'mixamorig:LeftUpLeg', Rigify
'DEF-thigh.L', CMU BVH conversions 'LeftUpLeg', 3ds Max Biped 'Bip01 L Thigh', Unreal 'thigh_l', Kinect
'KneeLeft', OpenSim 'femur_l', ...).

Names: the part after the last ':' or '|' (namespaces), split at separators, camelCase and digits, lower
case; the side comes from an l/r/left/right token (or a glued prefix, CMU's 'lfemur'); numbers and filler
tokens ('joint', 'bone') are dropped; the rest, or its shortest matching tail (which drops rig prefixes
such as 'bip', 'def', 'character'), is looked up in ROLE_KEYS. Twist, roll and finger joints match no
keyword and are ignored.

Topology settles what the names leave open:
- each limb is anchored at its distal joint (ankle, wrist); the middle joint (knee, elbow) is the best
  named one among the anchor's ancestors, the proximal one (hip, shoulder) among the middle joint's
  ancestors; a role no name gives is the nearest ancestor at least MIN_BONE away (for a missing anchor:
  the first joint at least MIN_BONE below the middle joint). Among several names of one role the keyword
  listed first wins, then the most proximal joint (Rigify's 'thigh.L' before its twist half 'thigh.L.001';
  CMU's 'LeftUpLeg' before 'LHipJoint', as 'upleg' is listed before 'hip');
- where names carry no side, the two chains get it from the rest pose: left = up x forward, up from the
  ankles to the hips, forward from the ankles to the toes (Y up and facing +Z puts the left on +X);
- the toe tip is the point of the foot (joints and end sites below the ankle) furthest from the ankle, the
  head top that of the head if it is at least HEAD_TOP_MIN above the head joint;
- the pelvis is the hips' deepest common ancestor; the neck the most proximal neck-named ancestor of the
  head (else the head's parent); the trunk's joints lie on the path from the neck to the pelvis, and the
  xiphoid and navel are placed at de Leva's fractions of the neck to mid-hip distance (TRUNK_FRACTIONS)
  on the nearest joint, or between two joints where none is near.
Positions are those of the rest pose (offsets summed, every rotation identity), so the rest pose must not
fold limbs onto each other; any T-pose, A-pose or standing rest pose serves, in any orientation.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from morphlab.errors import InputError
from morphlab.stimuli.core.motion import Skeleton

# role -> keywords, preferred first; a name's (side-free) key must equal one of them
ROLE_KEYS = {
    "hip": ("thigh", "upleg", "upperleg", "legupper", "femur", "hip"),
    "knee": ("shin", "calf", "lowerleg", "leglower", "tibia", "knee", "shank", "leg"),
    "ankle": ("ankle", "talus", "foot"),
    "ball": ("toebase", "toe", "toes", "ball", "forefoot"),
    "shoulder": ("upperarm", "uparm", "armupper", "humerus", "arm", "shoulder"),
    "elbow": ("forearm", "lowerarm", "armlower", "elbow", "ulna", "radius"),
    "wrist": ("wrist", "hand"),
    "neck": ("neck", "lowerneck", "upperneck"),
    "head": ("head", "skull"),
}
SIDED = ("hip", "knee", "ankle", "ball", "shoulder", "elbow", "wrist")  # roles that come in pairs
_KEY_ROLE = {key: (role, rank) for role, keys in ROLE_KEYS.items() for rank, key in enumerate(keys)}
_SIDE_TOKENS = {"l": "l", "left": "l", "lft": "l", "lt": "l", "r": "r", "right": "r", "rgt": "r", "rt": "r"}
_FILLER = {"joint", "jnt", "jt", "bone", "bn"}
LEG, ARM = ("hip", "knee", "ankle"), ("shoulder", "elbow", "wrist")
SIDE_WORD = {"l": "left", "r": "right", None: "unsided"}

MIN_BONE = 0.02  # m: joints closer than this are one point (zero-length helper joints)
HEAD_TOP_MIN = 0.12  # m: a head point this far above the head joint is its top (de Leva: 0.20 m to the
# mid-gonion, which sits near the head joint); nearer ones are forehead or eye sites
# de Leva (1996) male trunk: suprasternale-xiphoid 170.7, xiphoid-omphalion 215.5, omphalion-mid-hip 145.7 mm
TRUNK_FRACTIONS = (170.7 / 531.9, 386.2 / 531.9)  # xiphoid, navel: fraction of the way from neck to mid-hip
_NEAR = 0.15  # fraction: a joint this close to a trunk landmark stands for it


def parse_name(name: str) -> tuple[str | None, str | None, int]:
    """(side 'l'/'r'/None, role or None, keyword rank) of a joint name (see the module docstring)."""
    tail = re.split(r"[:|]", name)[-1]
    tokens = [t.lower() for t in re.findall(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+", tail)]
    side = next((_SIDE_TOKENS[t] for t in tokens if t in _SIDE_TOKENS), None)
    words = [t for t in tokens if t not in _SIDE_TOKENS and t not in _FILLER and not t.isdigit()]
    for i in range(len(words)):
        hit = _KEY_ROLE.get("".join(words[i:]))
        if hit:
            return side, hit[0], hit[1]
    if side is None and len(words) == 1:  # glued side prefix: CMU 'lfemur', 'rhumerus', 'leftupleg'
        for prefix in ("left", "right", "l", "r"):
            hit = _KEY_ROLE.get(words[0][len(prefix) :]) if words[0].startswith(prefix) else None
            if hit:
                return _SIDE_TOKENS[prefix], hit[0], hit[1]
    return side, None, 0


@dataclass(frozen=True)
class Leg:
    hip: int
    knee: int
    ankle: int
    ball: int | None
    toe: tuple[int, int | None]  # joint, and which of its end sites (None: the joint itself)
    toe_extends_ball: bool  # the foot ends at the ball (zero-length end site): continue the ball


@dataclass(frozen=True)
class Arm:
    shoulder: int
    elbow: int
    wrist: int


@dataclass(frozen=True)
class Roles:
    """Joint indices of the anatomical points; trunk landmarks as weighted joint lists [(joint, weight)]."""

    legs: dict[str, Leg]  # 'l', 'r'
    arms: dict[str, Arm]
    neck: int
    head: int
    head_top: tuple[int, int | None] | None  # as Leg.toe; None: no head top in the skeleton
    xiphoid: tuple[tuple[int, float], ...]
    navel: tuple[tuple[int, float], ...]


class _Tree:
    """Rest-pose geometry and ancestry of a skeleton."""

    def __init__(self, sk: Skeleton):
        self.sk, self.parents = sk, sk.parents
        pos = np.zeros((sk.n_joints, 3))
        for j in range(1, sk.n_joints):
            pos[j] = pos[sk.parents[j]] + sk.offsets[j]
        self.pos = pos
        self.ends = pos[sk.end_parents] + sk.end_offsets
        self.size = np.ones(sk.n_joints, int)  # joints in each subtree
        for j in range(sk.n_joints - 1, 0, -1):
            self.size[sk.parents[j]] += self.size[j]

    def ancestors(self, j: int) -> list[int]:
        out = []
        while self.parents[j] >= 0:
            j = int(self.parents[j])
            out.append(j)
        return out

    def subtree(self, j: int) -> list[int]:
        return [k for k in range(j, self.sk.n_joints) if k == j or j in self.ancestors(k)]

    def point(self, p: tuple[int, int | None]) -> np.ndarray:
        j, e = p
        return self.pos[j] if e is None else self.ends[np.flatnonzero(self.sk.end_parents == j)[e]]

    def furthest(self, j: int) -> tuple[tuple[int, int | None], float]:
        """The point of j's subtree (joints and end sites) furthest from j, and its distance."""
        pts: list[tuple[int, int | None]] = [(k, None) for k in self.subtree(j)]
        pts += [(k, e) for k in self.subtree(j) for e in range(int(np.sum(self.sk.end_parents == k)))]
        dist = [float(np.linalg.norm(self.point(p) - self.pos[j])) for p in pts]
        best = int(np.argmax(dist))
        return pts[best], dist[best]

    def apart(self, a: int, b: int) -> bool:
        return float(np.linalg.norm(self.pos[a] - self.pos[b])) >= MIN_BONE

    def nearest_ancestor(self, j: int) -> int | None:
        return next((a for a in self.ancestors(j) if self.apart(a, j)), None)

    def first_below(self, j: int) -> int | None:
        """The first joint at least MIN_BONE below j, following the largest subtree."""
        k = j
        while True:
            kids = self.sk.children(k)
            if len(kids) == 0:
                return None
            k = int(kids[np.argmax(self.size[kids])])
            if self.apart(k, j):
                return k

    def lca(self, a: int, b: int) -> int:
        up = set([a] + self.ancestors(a))
        return next(k for k in [b] + self.ancestors(b) if k in up)

    def path(self, a: int, b: int) -> list[int]:
        """Joints from a to b through their common ancestor, both included."""
        c = self.lca(a, b)
        up_a = [a] + self.ancestors(a)
        up_b = [b] + self.ancestors(b)
        return up_a[: up_a.index(c) + 1] + up_b[: up_b.index(c)][::-1]


def _best(tree: _Tree, cands: list[tuple[int, int]], among=None) -> int | None:
    """Candidate (joint, keyword rank) with the best rank, then the most proximal; optionally only among."""
    pool = [(rank, len(tree.ancestors(j)), j) for j, rank in cands if among is None or j in among]
    return min(pool)[2] if pool else None


def _chain(tree: _Tree, cands: dict, roles: tuple[str, str, str], side) -> tuple[int, int, int] | str:
    """(proximal, middle, distal) joints of one limb, or a message saying what is missing."""
    prox_role, mid_role, dist_role = roles
    c = {r: cands.get((side, r), []) for r in roles}
    distal = _best(tree, c[dist_role])
    if distal is None:
        middle = _best(tree, c[mid_role])
        if middle is None:
            return (
                f"no joint named like {'/'.join(ROLE_KEYS[dist_role])} (or "
                f"{'/'.join(ROLE_KEYS[mid_role])} with one below it)"
            )
        distal = tree.first_below(middle)
        if distal is None:
            return f"no joint below {tree.sk.names[middle]!r} for the {dist_role}"
    else:
        middle = _best(tree, c[mid_role], tree.ancestors(distal))
        middle = tree.nearest_ancestor(distal) if middle is None else middle
        if middle is None:
            return f"no joint above {tree.sk.names[distal]!r} for the {mid_role}"
    prox = _best(tree, c[prox_role], tree.ancestors(middle))
    prox = tree.nearest_ancestor(middle) if prox is None else prox
    if prox is None:
        return f"no joint above {tree.sk.names[middle]!r} for the {prox_role}"
    return prox, middle, distal


def _limbs(tree: _Tree, cands: dict, roles, limb: str, left_axis=None):
    """{'l': chain, 'r': chain} from sided names, else two unsided chains sided by left_axis(chains)."""
    sided = any(cands.get((s, r)) for s in "lr" for r in roles)
    if sided:
        chains = {s: _chain(tree, cands, roles, s) for s in "lr"}
        errors = [f"{SIDE_WORD[s]} {limb}: {c}" for s, c in chains.items() if isinstance(c, str)]
        return chains, errors
    anchors = [j for j, _ in cands.get((None, roles[2]), []) or cands.get((None, roles[1]), [])]
    if len(anchors) != 2:
        found = ", ".join(repr(tree.sk.names[j]) for j in anchors) or "none"
        return {}, [
            f"{limb}s: expected a left and a right joint named like {'/'.join(ROLE_KEYS[roles[2]])} "
            f"(or {'/'.join(ROLE_KEYS[roles[1]])}), found {found}"
        ]
    unsided = []
    for a in anchors:  # resolve each chain from its own anchor, the other's joints excluded
        own = {
            k: [(j, r) for j, r in v if j == a or j in tree.ancestors(a) or a in tree.ancestors(j)]
            for k, v in cands.items()
        }
        unsided.append(_chain(tree, own, roles, None))
    errors = [f"{limb}: {c}" for c in unsided if isinstance(c, str)]
    if errors:
        return {}, errors
    found_chains = [c for c in unsided if not isinstance(c, str)]  # every one: no message among them
    left = left_axis(found_chains)
    side_of = [float(tree.pos[c[0]] @ left) for c in found_chains]
    if abs(side_of[0] - side_of[1]) < MIN_BONE:
        return {}, [f"{limb}s: names carry no side and the rest pose does not tell left from right"]
    first = "l" if side_of[0] > side_of[1] else "r"
    return {first: found_chains[0], ("r" if first == "l" else "l"): found_chains[1]}, []


def _foot(tree: _Tree, cands: dict, hip: int, knee: int, ankle: int) -> Leg | str:
    balls = [c for (_, role), v in cands.items() if role == "ball" for c in v]
    ball = _best(tree, [(j, r) for j, r in balls if ankle in tree.ancestors(j)])
    toe, dist = tree.furthest(ankle)
    if dist < MIN_BONE:
        return f"no toe joint or end site beyond the ankle {tree.sk.names[ankle]!r}"
    extend = ball is not None and float(np.linalg.norm(tree.point(toe) - tree.pos[ball])) < MIN_BONE
    return Leg(hip, knee, ankle, ball, toe, extend)


def _trunk_point(
    tree: _Tree, neck: int, spine: list[int], hips: tuple[int, int], target: float, above: float
) -> tuple[tuple[tuple[int, float], ...], float]:
    """Weighted joints of the trunk landmark at fraction `target` of the way from the neck to the mid-hip
    point, below fraction `above`; and the fraction it stands at."""
    mid_hip = ((hips[0], 0.5), (hips[1], 0.5))
    axis = 0.5 * (tree.pos[hips[0]] + tree.pos[hips[1]]) - tree.pos[neck]
    frac = {j: float((tree.pos[j] - tree.pos[neck]) @ axis / (axis @ axis)) for j in spine}
    near = [j for j in spine if above < frac[j] < 1.0 and abs(frac[j] - target) < _NEAR]
    if near:
        j = min(near, key=lambda j: abs(frac[j] - target))
        return ((j, 1.0),), frac[j]
    # no joint near: between the nearest stops on either side (neck, spine joints, mid-hip)
    stops = [(((neck, 1.0),), 0.0), (mid_hip, 1.0)] + [(((j, 1.0),), f) for j, f in frac.items() if 0.0 < f < 1.0]
    lo = max((s for s in stops if s[1] <= target), key=lambda s: s[1])
    hi = min((s for s in stops if s[1] > target), key=lambda s: s[1])
    t = (target - lo[1]) / (hi[1] - lo[1])
    return tuple((j, w * (1.0 - t)) for j, w in lo[0]) + tuple((j, w * t) for j, w in hi[0]), target


def find_roles(sk: Skeleton) -> Roles:
    """The anatomical joints of a skeleton; InputError lists everything that could not be found."""
    tree = _Tree(sk)
    cands: dict = {}
    for j, name in enumerate(sk.names):
        side, role, rank = parse_name(name)
        if role == "hip" and side is None:  # 'Hips', 'Hip': the pelvis, not a hip joint
            continue
        if role:
            cands.setdefault((side if role in SIDED else None, role), []).append((j, rank))
    errors = []

    def leg_left(chains):  # up x forward of the rest pose
        up = sum(tree.pos[c[0]] - tree.pos[c[2]] for c in chains)
        fwd = sum(tree.point(tree.furthest(c[2])[0]) - tree.pos[c[2]] for c in chains)
        if up @ up < 1e-12:
            return np.zeros(3)
        return np.cross(up, fwd - (fwd @ up) / (up @ up) * up)

    leg_chains, err = _limbs(tree, cands, LEG, "leg", leg_left)
    errors += err
    legs = {}
    for s, c in leg_chains.items():
        if isinstance(c, tuple):
            foot = _foot(tree, cands, *c)
            if isinstance(foot, str):
                errors.append(f"{SIDE_WORD[s]} foot: {foot}")
            else:
                legs[s] = foot

    def arm_left(chains):
        if len(legs) == 2:
            return leg_left([(legs[s].hip, legs[s].knee, legs[s].ankle) for s in "lr"])
        return np.zeros(3)

    arm_chains, err = _limbs(tree, cands, ARM, "arm", arm_left)
    errors += err
    arms = {s: Arm(*c) for s, c in arm_chains.items() if isinstance(c, tuple)}

    head = _best(tree, cands.get((None, "head"), []))
    neck_named = cands.get((None, "neck"), [])
    named_neck = _best(tree, neck_named)  # None when no joint is named like it
    if head is None and named_neck is not None:
        head = tree.first_below(named_neck)
    if head is None:
        errors.append("head: no joint named like head (or neck with one above it)")
    if errors or head is None:
        raise InputError("skeleton", "joints", "; ".join(errors))
    neck = _best(tree, neck_named, tree.ancestors(head))
    neck = tree.nearest_ancestor(head) if neck is None else neck
    if neck is None:
        raise InputError("skeleton", "joints", f"neck: no joint below the head {sk.names[head]!r}")
    hips = (legs["l"].hip, legs["r"].hip)
    spine = tree.path(neck, tree.lca(*hips))[1:]
    xiphoid, above = _trunk_point(tree, neck, spine, hips, TRUNK_FRACTIONS[0], 0.0)
    navel, _ = _trunk_point(tree, neck, spine, hips, TRUNK_FRACTIONS[1], above)
    top, dist = tree.furthest(head)
    return Roles(
        legs=legs,
        arms=arms,
        neck=neck,
        head=head,
        head_top=top if dist >= HEAD_TOP_MIN else None,
        xiphoid=xiphoid,
        navel=navel,
    )
