"""What a movie shows, as rigid parts: their meshes and a world pose per frame (numpy and trimesh, no OpenGL).

The avatar is built on the de Leva body model that the physical checks use (physics.body_model), so it fits
every skeleton family that model (and core.joint_roles) recognises: each of the model's 16 segments becomes a
smooth solid placed on the segment's two endpoints, with the segment's length from the skeleton and its
thickness from anthropometry (the model's volume-equivalent radius, m / (density * pi * length), tapered
along limbs; elliptic trunk sections of the same area). The head is an ellipsoid with a nose (so its facing
reads), hands are mitts reaching past the third metacarpal, feet are shoes from heel to toe tip with a flat
sole on the foot's sole points. The body height of the model is estimated from the skeleton's own limb and
trunk lengths, so a child-sized or a tall skeleton gets matching thicknesses.

The point-light figure has one dot per body point (13 classic points, every joint, or every marker of a
C3D file; a marker not seen in a frame is hidden there).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from morphlab.errors import InputError
from morphlab.stimuli.core.motion import UP_AXIS, MarkerMotion, Motion, forward_kinematics
from morphlab.stimuli.physics.body_model import BodyModel, BodyState, body_model, body_state

UP = np.eye(3)[UP_AXIS]
REFERENCE_HEIGHT = 1.75
_LENGTH_SEGMENTS = ("upper_trunk", "middle_trunk", "lower_trunk", "upper_arm_l", "upper_arm_r", "forearm_l",
                    "forearm_r", "thigh_l", "thigh_r", "shank_l", "shank_r")  # fmt: skip
# limb taper: (proximal, distal) radius as a multiple of the volume-equivalent radius
_TAPER = {"upper_arm": (1.12, 0.85), "forearm": (1.12, 0.78), "thigh": (1.18, 0.72), "shank": (1.12, 0.72)}
_TRUNK_ASPECT = 1.5  # mediolateral / anteroposterior half-width of the trunk sections
# The model's trunk volumes include shoulders and buttocks, so a slimmer section looks right; the waist is
# slimmer still, so that chest and pelvis cover its ends (equal sections would cut each other raggedly).
_TRUNK_SLIM = 0.9
BODY_POINTS = ("head", "shoulder_l", "shoulder_r", "elbow_l", "elbow_r", "wrist_l", "wrist_r", "hip_l", "hip_r",
               "knee_l", "knee_r", "ankle_l", "ankle_r")  # fmt: skip


@dataclass(frozen=True, eq=False)
class Figure:
    """Rigid parts of a figure and their world poses per frame.

    meshes[i] is drawn with the colour named colors[i] (a field of settings.Colors) at poses[:, i] (F, N, 4, 4)
    where visible[:, i]; focus (F, 3) is the figure's ground point (horizontal position, floor height), facing
    the horizontal direction it faces in the first frame (None for marker data), floor the floor height and
    height the body height, m.
    """

    meshes: tuple[trimesh.Trimesh, ...]
    colors: tuple[str, ...]
    poses: np.ndarray
    visible: np.ndarray
    focus: np.ndarray
    facing: np.ndarray | None
    floor: float
    height: float
    fps: float

    @property
    def n_frames(self) -> int:
        return self.poses.shape[0]


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 1e-12, n, 1.0)


def _frames(origin: np.ndarray, axis: np.ndarray, hint: np.ndarray, length: float) -> np.ndarray:
    """(F, 4, 4): local z along ``axis``, local y towards ``hint``; the part's middle on the segment's middle.

    A part built on z in [0, length] is centred on the segment, so small changes of the segment's length
    (a spine that bends between trunk points) spread evenly over both ends."""
    z = _unit(axis)
    near = np.abs(np.sum(_unit(hint) * z, axis=-1, keepdims=True)) > 0.97  # hint along the axis: any normal
    hint = np.where(near, np.where(np.abs(z[..., 1:2]) < 0.9, UP, np.eye(3)[0]), hint)
    y = _unit(hint - np.sum(hint * z, axis=-1, keepdims=True) * z)
    x = np.cross(y, z)
    m = np.zeros(origin.shape[:-1] + (4, 4))
    m[..., :3, 0], m[..., :3, 1], m[..., :3, 2] = x, y, z
    middle = origin + 0.5 * axis
    m[..., :3, 3] = middle - 0.5 * length * z
    m[..., 3, 3] = 1.0
    return m


def capsule(length: float, r0: float, r1: float, cap0: float | None = None, cap1: float | None = None,
            around: int = 18, rings: int = 5) -> trimesh.Trimesh:  # fmt: skip
    """A smooth solid of revolution about z from 0 to ``length``: radius r0 to r1, rounded ends.

    cap0 and cap1 are how far the ends bulge beyond 0 and ``length`` (default: the radius, half spheres)."""
    cap0, cap1 = r0 if cap0 is None else cap0, r1 if cap1 is None else cap1
    t = np.linspace(0.0, np.pi / 2, rings + 1)[1:]  # from the pole to the equator, pole excluded
    z = np.concatenate([-cap0 * np.cos(t), [0.0, length], length + cap1 * np.cos(t[::-1])])
    r = np.concatenate([r0 * np.sin(t), [r0, r1], r1 * np.sin(t[::-1])])
    phi = np.linspace(0.0, 2 * np.pi, around, endpoint=False)
    rings_xyz = np.concatenate(
        [r[:, None, None] * np.stack([np.cos(phi), np.sin(phi)], axis=-1), np.repeat(z[:, None, None], around, 1)],
        axis=-1,
    )
    verts = np.vstack([[0.0, 0.0, -cap0], rings_xyz.reshape(-1, 3), [0.0, 0.0, length + cap1]])
    n, last = len(z), len(z) * around + 1
    k = np.arange(around)
    k1 = (k + 1) % around
    a = 1 + np.arange(n - 1)[:, None] * around  # first vertex of each ring but the last
    b = a + around
    bands = np.stack([np.stack([a + k, a + k1, b + k1], -1), np.stack([a + k, b + k1, b + k], -1)], axis=2)
    top = 1 + (n - 1) * around
    faces = np.vstack([np.stack([np.zeros(around, int), 1 + k1, 1 + k], -1), bands.reshape(-1, 3),
                       np.stack([top + k, top + k1, np.full(around, last)], -1)])  # fmt: skip
    return trimesh.Trimesh(verts, faces, process=True)


def _scaled(mesh: trimesh.Trimesh, sx: float, sy: float, sz: float = 1.0) -> trimesh.Trimesh:
    out = mesh.copy()
    out.apply_transform(np.diag([sx, sy, sz, 1.0]))
    return out


def _unit_sphere() -> trimesh.Trimesh:
    """The unit sphere the ellipsoids are scaled from: built once per figure, each ellipsoid a scaled copy."""
    return trimesh.creation.uv_sphere(radius=1.0, count=[14, 18])


def _ellipsoid(sphere: trimesh.Trimesh, a: float, b: float, c: float, centre=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    m = _scaled(sphere, a, b, c)
    m.apply_translation(centre)
    return m


def _shoe(sphere: trimesh.Trimesh, length: float, width: float, height: float) -> trimesh.Trimesh:
    """Heel at z = 0, toe tip at z = length, sole on y = 0, higher at the heel than at the toe."""
    m = _ellipsoid(sphere, width / 2, height, length / 2 + 0.01, (0.0, 0.0, length / 2))
    v = m.vertices.copy()
    v[:, 1] = np.where(v[:, 1] < 0, 0.08 * v[:, 1], v[:, 1]) * (1.0 - 0.45 * np.clip(v[:, 2] / length, 0, 1))
    return trimesh.Trimesh(v + [0.0, 0.08 * height, 0.0], m.faces, process=True)


def _height(model: BodyModel, state: BodyState) -> float:
    """Body height whose de Leva segment lengths match the skeleton's (median ratio over limbs and trunk)."""
    idx = [model.segments.index(s) for s in _LENGTH_SEGMENTS]
    lengths = np.median(np.linalg.norm(state.other[:, idx] - state.origin[:, idx], axis=-1), axis=0)
    ratio = np.median(lengths / model.lengths[idx])
    return float(np.clip(model.height * ratio, 1.0, 2.3))


def _rest_forward(motion: Motion, model: BodyModel) -> np.ndarray:
    """The facing direction of the rest pose (every rotation identity), in world = rest coordinates."""
    rest = replace(
        motion,
        root_positions=np.zeros((1, 3)),
        rotations=np.tile([0.0, 0.0, 0.0, 1.0], (1, motion.skeleton.n_joints, 1)),
        joint_translations=None,
    )
    s = body_state(model, rest)
    seg = model.segments.index
    left = s.origin[0, seg("upper_arm_l")] - s.origin[0, seg("upper_arm_r")]
    up = s.origin[0, seg("upper_trunk")] - s.other[0, seg("lower_trunk")]
    return _unit(np.cross(left, up))


def _sole_level(state: BodyState) -> np.ndarray:
    return state.feet[..., UP_AXIS].min(axis=(1, 2))


def avatar(motion: Motion) -> Figure:
    """The shaded body of a skeletal motion (see the module docstring).

    Raises InputError when the skeleton fits no body-model family (the message says what it lacks).
    """
    model = body_model(motion.skeleton)
    pose = forward_kinematics(motion)
    state = body_state(model, motion, pose)
    height = _height(model, state)
    if abs(height - model.height) > 0.01:
        model = body_model(motion.skeleton, height=height, mass=79.0 * (height / REFERENCE_HEIGHT) ** 3)
        state = body_state(model, motion, pose)
    s = height / REFERENCE_HEIGHT
    seg = {name: i for i, name in enumerate(model.segments)}
    o, e = state.origin, state.other
    left_sh = o[:, seg["upper_arm_l"]] - o[:, seg["upper_arm_r"]]
    left_hip = o[:, seg["thigh_l"]] - o[:, seg["thigh_r"]]
    up_trunk = o[:, seg["upper_trunk"]] - e[:, seg["lower_trunk"]]
    fwd = {
        "upper_trunk": np.cross(left_sh, up_trunk),
        "lower_trunk": np.cross(left_hip, up_trunk),
        "middle_trunk": np.cross(_unit(left_sh) + _unit(left_hip), up_trunk),
    }
    mats = Rotation.from_quat(state.orientation[:, seg["head"]]).as_matrix()
    head_fwd = mats @ _rest_forward(motion, model)
    head_fwd = np.where(np.sum(head_fwd * fwd["upper_trunk"], -1, keepdims=True) < -0.5, fwd["upper_trunk"], head_fwd)

    meshes, colors, poses = [], [], []
    sphere = _unit_sphere()

    def part(mesh, color, origin, axis, hint, length):
        meshes.append(mesh)
        colors.append(color)
        poses.append(_frames(origin, axis, hint, length))

    def length_of(i):
        return float(np.median(np.linalg.norm(e[:, i] - o[:, i], axis=-1)))

    overlap = 0.03 * s
    for name, color, slim in (
        ("upper_trunk", "shirt", 1.0),
        ("middle_trunk", "shirt", 0.9),
        ("lower_trunk", "trousers", 1.0),
    ):
        i = seg[name]
        length = length_of(i)
        area = model.masses[i] / (1050.0 * model.lengths[i]) * (_TRUNK_SLIM * slim) ** 2
        b = np.sqrt(area / (np.pi * _TRUNK_ASPECT))
        body = _scaled(capsule(length + 2 * overlap, 1.0, 1.0, 0.04 * s, 0.04 * s), _TRUNK_ASPECT * b, b)
        body.apply_translation([0.0, 0.0, -overlap])
        part(body, color, o[:, i], e[:, i] - o[:, i], fwd[name], length)
    trunk_fwd = fwd["upper_trunk"]
    for side in ("l", "r"):
        for limb, color in (("upper_arm", "shirt"), ("forearm", "shirt"), ("thigh", "trousers"), ("shank", "trousers")):
            i = seg[f"{limb}_{side}"]
            r0, r1 = np.array(_TAPER[limb]) * model.radii[i]
            length = length_of(i)
            part(capsule(length, r0, r1), color, o[:, i], e[:, i] - o[:, i], trunk_fwd, length)
        i = seg[f"hand_{side}"]
        length = 2.0 * length_of(i)  # wrist -> third metacarpal is about half the hand
        mitt = _ellipsoid(sphere, 0.042 * s, 0.03 * s, length / 2, (0.0, 0.0, length / 2 - 0.01 * s))
        part(mitt, "skin", o[:, i], e[:, i] - o[:, i], trunk_fwd, length_of(i))
        k = 0 if side == "l" else 1
        heel, toe = state.feet[:, k, 0], state.feet[:, k, 2]
        ankle = e[:, seg[f"shank_{side}"]]
        length = float(np.median(np.linalg.norm(toe - heel, axis=-1)))
        shoe = _shoe(sphere, length + 0.02 * s, 0.1 * s, 0.085 * s)
        shoe.apply_translation([0.0, 0.0, -0.01 * s])
        part(shoe, "shoes", heel, toe - heel, ankle - heel, length)
    i = seg["head"]
    top, chin = o[:, i], e[:, i]
    length = length_of(i)
    head = trimesh.util.concatenate(
        [
            _ellipsoid(sphere, 0.078 * s, 0.095 * s, 0.6 * length, (0.0, 0.0, 0.45 * length)),
            _ellipsoid(sphere, 0.018 * s, 0.03 * s, 0.03 * s, (0.0, 0.09 * s, 0.42 * length)),  # nose
        ]
    )
    part(head, "skin", chin, top - chin, head_fwd, length)
    neck_base, neck_top = o[:, seg["upper_trunk"]], chin + 0.25 * (top - chin)
    length = float(np.median(np.linalg.norm(neck_top - neck_base, axis=-1)))
    part(capsule(length, 0.052 * s, 0.048 * s), "skin", neck_base, neck_top - neck_base, trunk_fwd, length)

    pelvis = e[:, seg["lower_trunk"]]
    facing = trunk_fwd[0] - np.dot(trunk_fwd[0], UP) * UP
    return _figure(meshes, colors, np.stack(poses, axis=1), None, pelvis, _unit(facing), _sole_level(state),
                   height, motion.fps)  # fmt: skip


def _figure(meshes, colors, poses, visible, centre, facing, levels, height, fps) -> Figure:
    floor = float(np.percentile(levels[np.isfinite(levels)], 5)) if np.isfinite(levels).any() else 0.0
    focus = centre.copy()
    focus[:, UP_AXIS] = floor
    if visible is None:
        visible = np.ones(poses.shape[:2], bool)
    return Figure(tuple(meshes), tuple(colors), poses, visible, focus, facing, floor, height, fps)


def _translations(points: np.ndarray) -> np.ndarray:
    m = np.broadcast_to(np.eye(4), points.shape[:-1] + (4, 4)).copy()
    m[..., :3, 3] = np.nan_to_num(points)
    return m


def point_lights(motion: Motion | MarkerMotion, points: str = "body", dot_size: float = 0.035) -> Figure:
    """The point-light figure: one dot (``dot_size`` m across) per body point, joint or marker."""
    dot = trimesh.creation.icosphere(subdivisions=2, radius=dot_size / 2)
    if isinstance(motion, MarkerMotion):
        p = motion.positions
        seen = np.isfinite(p).all(axis=-1)
        if not seen.any():
            raise InputError(motion.name or "markers", None, "expected marker positions, found none seen")
        counts = seen.sum(axis=1)[:, None]
        centre = np.where(seen[..., None], p, 0.0).sum(axis=1) / np.maximum(counts, 1)
        centre = np.where(counts > 0, centre, centre[counts[:, 0] > 0].mean(axis=0))
        lowest = np.where(seen, p[..., UP_AXIS], np.inf).min(axis=1)
        return _figure([dot] * p.shape[1], ["dots"] * p.shape[1], _translations(p), seen, centre, None, lowest,
                       REFERENCE_HEIGHT, motion.fps)  # fmt: skip
    model = body_model(motion.skeleton)
    pose = forward_kinematics(motion)
    state = body_state(model, motion, pose)
    seg = model.segments.index
    if points == "joints":
        p = pose.positions
    else:
        o, e = state.origin, state.other
        named = {"head": 0.5 * (o[:, seg("head")] + e[:, seg("head")])}
        for side in ("l", "r"):
            named |= {
                f"shoulder_{side}": o[:, seg(f"upper_arm_{side}")],
                f"elbow_{side}": o[:, seg(f"forearm_{side}")],
                f"wrist_{side}": o[:, seg(f"hand_{side}")],
                f"hip_{side}": o[:, seg(f"thigh_{side}")],
                f"knee_{side}": o[:, seg(f"shank_{side}")],
                f"ankle_{side}": e[:, seg(f"shank_{side}")],
            }
        p = np.stack([named[k] for k in BODY_POINTS], axis=1)
    left = state.origin[0, seg("upper_arm_l")] - state.origin[0, seg("upper_arm_r")]
    up = state.origin[0, seg("upper_trunk")] - state.other[0, seg("lower_trunk")]
    facing = np.cross(left, up)
    facing = _unit(facing - np.dot(facing, UP) * UP)
    return _figure([dot] * p.shape[1], ["dots"] * p.shape[1], _translations(p), None,
                   state.other[:, seg("lower_trunk")], facing, _sole_level(state), REFERENCE_HEIGHT,
                   motion.fps)  # fmt: skip
