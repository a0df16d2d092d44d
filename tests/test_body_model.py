"""de Leva body model: table transcription, mapping onto every skeleton family (named ones and the generic
mapping from joint names and topology on synthetic Mixamo, CMU BVH, Biped, Rigify, Unreal, OpenSim and
side-less skeletons), scaling, foot points, errors."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from morphlab.errors import InputError
from morphlab.stimuli.core.joint_roles import find_roles, parse_name
from morphlab.stimuli.core.motion import Motion, Skeleton
from morphlab.stimuli.example import example_skeleton, heel_offset, walk
from morphlab.stimuli.io.load import load_motion
from morphlab.stimuli.physics.body_model import DE_LEVA, FAMILIES, SEGMENTS, body_model, body_state, detect_family
from morphlab.stimuli.physics.validate import validate

FAMILY_FILES = {
    "cmu": "cmu_asfamc/135_06.amc",
    "hachaj": "hachaj_kata_pairs/pinian_nidan.bvh",
    "bandai": "bandai_namco/dataset-1_walk_normal_001.bvh",
}


def static(skeleton: Skeleton, frames: int = 30, fps: float = 120.0) -> Motion:
    q = np.zeros((frames, skeleton.n_joints, 4))
    q[..., 3] = 1.0
    return Motion(skeleton, np.tile(skeleton.offsets[0], (frames, 1)), q, fps, name="static")


def test_de_leva_trunk_parts_sum_to_the_tables_whole_trunk():
    # de Leva (1996) Table 4 gives the whole trunk separately: 43.46 % (male) and 42.57 % (female)
    for sex, whole in (("male", 0.4346), ("female", 0.4257)):
        parts = sum(DE_LEVA[sex][k].mass for k in ("upper_trunk", "middle_trunk", "lower_trunk"))
        assert parts == pytest.approx(whole, abs=1e-9)


def test_de_leva_body_mass_fractions_sum_to_one():
    for sex, tol in (("male", 1e-9), ("female", 2e-4)):  # the female table sums to 99.99 %
        t = DE_LEVA[sex]
        total = (
            t["head"].mass
            + sum(t[k].mass for k in ("upper_trunk", "middle_trunk", "lower_trunk"))
            + 2 * sum(t[k].mass for k in ("upper_arm", "forearm", "hand", "thigh", "shank", "foot"))
        )
        assert total == pytest.approx(1.0, abs=tol)


def _check_mapping(sk: Skeleton, family: str, sex: str) -> None:
    assert detect_family(sk) == family
    model = body_model(sk, sex=sex, mass=70.0)
    assert model.segments == SEGMENTS
    assert model.mass_fractions.sum() == pytest.approx(1.0, abs=1e-12)
    assert model.masses.sum() == pytest.approx(70.0, abs=1e-9)
    assert np.all(model.masses > 0)


@pytest.mark.parametrize("sex", ["male", "female"])
def test_builtin_mapping_fractions_sum_to_one(sex):
    _check_mapping(example_skeleton(), "builtin", sex)


@pytest.mark.parametrize("sex", ["male", "female"])
def test_mocap_family_mappings_fractions_sum_to_one(mocap_dir, sex):
    assert set(FAMILY_FILES) | {"builtin"} == set(FAMILIES)
    for family, path in FAMILY_FILES.items():
        _check_mapping(load_motion(mocap_dir / path).skeleton, family, sex)


def test_scaling_to_height_and_mass():
    sk = example_skeleton()
    a, b = body_model(sk), body_model(sk, height=1.75 * 1.2, mass=79.0 * 0.5)
    np.testing.assert_allclose(b.masses, 0.5 * a.masses)
    np.testing.assert_allclose(b.lengths, 1.2 * a.lengths)
    np.testing.assert_allclose(b.r_trans, 1.2 * a.r_trans)
    # equal density: radius^2 ~ mass / length
    np.testing.assert_allclose(b.radii**2, a.radii**2 * 0.5 / 1.2)
    assert a.height == 1.75 and a.mass == 79.0


def test_standing_figure_has_its_centre_of_mass_at_about_55_percent_of_height():
    sk = example_skeleton(1.75)
    model = body_model(sk)
    state = body_state(model, static(sk))
    com = np.einsum("s,fsi->fi", model.masses, state.com) / model.mass
    # adults stand with the CoM at 0.54-0.58 of their height (T-pose arms raise it a little)
    assert 0.54 * 1.75 < com[0, 1] < 0.59 * 1.75
    assert abs(com[0, 0]) < 1e-9  # left-right symmetric skeleton


def test_derived_heel_matches_the_example_skeletons_own_heel():
    sk = example_skeleton(1.75)
    model = body_model(sk)
    state = body_state(model, static(sk))
    for side, name in enumerate(("LeftFoot", "RightFoot")):
        ankle = sk.offsets[0] + sum(sk.offsets[j] for j in _chain(sk, sk.index(name))[1:])
        expected = ankle + heel_offset(sk)
        # the example puts the heel 0.029 H behind the ankle, the model 0.25 of the ankle-toe distance
        np.testing.assert_allclose(state.feet[0, side, 0], expected, atol=0.01)
        assert state.feet[0, side, :, 1].max() < 0.01  # heel, ball and toe on the floor


def _chain(sk, j):
    out = []
    while j >= 0:
        out.append(j)
        j = sk.parents[j]
    return out[::-1]


def test_segments_rotate_with_their_carrier_joint():
    sk = example_skeleton()
    model = body_model(sk)
    m = static(sk, frames=2)
    q = m.rotations.copy()
    elbow = sk.index("LeftForeArm")
    q[1, elbow] = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]  # 90 degrees about Z
    state = body_state(model, replace(m, rotations=q))
    k = SEGMENTS.index("forearm_l")
    before = state.other[0, k] - state.origin[0, k]
    after = state.other[1, k] - state.origin[1, k]
    assert np.dot(before, after) == pytest.approx(0.0, abs=1e-12)
    assert model.carriers[k] == elbow
    hand = SEGMENTS.index("hand_l")
    # the hand's extrapolated MET3 point stays on the continued forearm line when the wrist is straight
    np.testing.assert_allclose(np.cross(after, state.other[1, hand] - state.origin[1, hand]), 0.0, atol=1e-12)


def test_skeleton_without_feet_names_the_missing_segment():
    sk = example_skeleton()
    keep = [j for j, n in enumerate(sk.names) if "Foot" not in n and "Toe" not in n]
    names = tuple(sk.names[j] for j in keep)
    parents = np.array([-1 if sk.parents[j] < 0 else keep.index(sk.parents[j]) for j in keep])
    ends = [e for e, p in enumerate(sk.end_parents) if p in keep]
    cut = Skeleton(
        names,
        parents,
        sk.offsets[keep],
        end_parents=[keep.index(sk.end_parents[e]) for e in ends],
        end_offsets=sk.end_offsets[ends],
    )
    with pytest.raises(InputError) as err:
        body_model(cut)
    msg = str(err.value)
    # the generic search says which joint has nothing below it; the nearly fitting named family what it lacks
    assert "left leg: no joint below 'LeftLeg' for the ankle" in msg and "right leg" in msg
    assert "'builtin', lacks" in msg and "foot_l needs LeftFoot" in msg


def test_unknown_skeleton_and_bad_parameters_are_input_errors():
    sk = Skeleton(("a", "b"), np.array([-1, 0]), np.array([[0, 0, 0], [0, 1.0, 0]]))
    with pytest.raises(InputError, match="fits no body-model family") as err:
        body_model(sk)
    for part in ("legs: expected a left and a right joint named like ankle", "arms:", "head:"):
        assert part in str(err.value)
    with pytest.raises(InputError, match="sex"):
        body_model(example_skeleton(), sex="x")
    with pytest.raises(InputError, match="height"):
        body_model(example_skeleton(), height=17.5)


# ---------------------------------------------------------------- generic mapping: names and topology


def _template() -> tuple[list, list]:
    """A T-pose humanoid (Y up, facing +Z, left on +X): joints [key, parent key, rest position (m)] in
    topological order, end sites [key, parent key, position]. Keys are generic; conventions rename them."""
    joints = [
        ["pelvis", None, (0, 1.0, 0)],
        ["spine", "pelvis", (0, 1.08, 0)],
        ["spine1", "spine", (0, 1.2, 0)],
        ["chest", "spine1", (0, 1.32, 0)],
        ["neck", "chest", (0, 1.49, 0)],
        ["head", "neck", (0, 1.58, 0)],
    ]
    ends = [["head_top", "head", (0, 1.78, 0)]]
    for s, x in (("l", 1.0), ("r", -1.0)):
        joints += [
            [f"clavicle_{s}", "chest", (0.03 * x, 1.45, 0)],
            [f"upperarm_{s}", f"clavicle_{s}", (0.18 * x, 1.45, 0)],
            [f"forearm_{s}", f"upperarm_{s}", (0.47 * x, 1.45, 0)],
            [f"hand_{s}", f"forearm_{s}", (0.73 * x, 1.45, 0)],
            [f"thigh_{s}", "pelvis", (0.09 * x, 0.93, 0)],
            [f"shin_{s}", f"thigh_{s}", (0.09 * x, 0.5, 0)],
            [f"foot_{s}", f"shin_{s}", (0.09 * x, 0.08, 0)],
            [f"toe_{s}", f"foot_{s}", (0.09 * x, 0.01, 0.14)],
        ]
        ends += [
            [f"hand_end_{s}", f"hand_{s}", (0.82 * x, 1.45, 0)],
            [f"toe_end_{s}", f"toe_{s}", (0.09 * x, 0.01, 0.2)],
        ]
    return joints, ends


def _insert(joints, child, key, fraction):
    """A joint `key` on the bone into `child`, at `fraction` of the way from child's parent."""
    i = next(k for k, j in enumerate(joints) if j[0] == child)
    parent = joints[i][1]
    start = next(np.array(j[2]) for j in joints if j[0] == parent)
    joints.insert(i, [key, parent, tuple(start + fraction * (np.array(joints[i][2]) - start))])
    joints[i + 1][1] = key


def _skeleton(name, joints, ends, tips=(), rotate=None) -> Skeleton:
    """Skeleton from rest positions; name maps keys to joint names; end sites in tips become joints."""
    joints = [list(j) for j in joints] + [[k, p, pos] for k, p, pos in ends if k in tips]
    ends = [e for e in ends if e[0] not in tips]
    pos = {k: np.array(p, float) for k, _, p in joints}
    joints = sorted(joints, key=lambda j: _depth(joints, j[0]))  # parents first
    keys = [j[0] for j in joints]
    offsets = np.array([pos[k] - (pos[p] if p else 0.0) for k, p, _ in joints])
    end_offsets = np.array([np.array(q, float) - pos[p] for _, p, q in ends]).reshape(-1, 3)
    if rotate is not None:
        offsets, end_offsets = rotate.apply(offsets), rotate.apply(end_offsets)
    return Skeleton(
        tuple(name(k) for k in keys),
        np.array([-1 if p is None else keys.index(p) for _, p, _ in joints]),
        offsets,
        end_parents=[keys.index(p) for _, p, _ in ends],
        end_offsets=end_offsets,
    )


def _depth(joints, key):
    parents = {j[0]: j[1] for j in joints}
    d, k = 0, key
    while parents[k] is not None:
        k, d = parents[k], d + 1
    return d


def _names(table: dict, sided):
    """name(key): table for central keys, sided(part, side) for '<part>_<l|r>' keys."""

    def name(key):
        part, _, side = key.rpartition("_")
        return table.get(key, key) if side not in ("l", "r") else sided(part, side)

    return name


MIXAMO = {
    "pelvis": "Hips",
    "spine": "Spine",
    "spine1": "Spine1",
    "chest": "Spine2",
    "neck": "Neck",
    "head": "Head",
    "head_top": "HeadTop_End",
}
MIXAMO_PARTS = {
    "clavicle": "Shoulder",
    "upperarm": "Arm",
    "forearm": "ForeArm",
    "hand": "Hand",
    "thigh": "UpLeg",
    "shin": "Leg",
    "foot": "Foot",
    "toe": "ToeBase",
    "toe_end": "Toe_End",
    "hand_end": "HandIndex1",
}
SIDE_WORD = {"l": "Left", "r": "Right"}


def _mixamo():
    j, e = _template()
    name = _names(
        {k: "mixamorig:" + v for k, v in MIXAMO.items()},
        lambda part, s: f"mixamorig:{SIDE_WORD[s]}{MIXAMO_PARTS[part]}",
    )
    return _skeleton(name, j, e, tips={"head_top", "toe_end_l", "toe_end_r", "hand_end_l", "hand_end_r"})


def _cmu_bvh():
    # cgspeed's CMU conversions: zero-length LHipJoint, LowerBack, Neck1, no chest joint name
    j, e = _template()
    for s in "lr":
        _insert(j, f"thigh_{s}", f"hipjoint_{s}", 0.0)
    parts = dict(MIXAMO_PARTS, hipjoint="HipJoint")
    table = {
        "pelvis": "Hips",
        "spine": "LowerBack",
        "spine1": "Spine",
        "chest": "Spine1",
        "neck": "Neck",
        "head": "Head",
    }
    name = _names(table, lambda part, s: (s.upper() if part == "hipjoint" else SIDE_WORD[s]) + parts[part])
    return _skeleton(name, j, e)


def _biped():
    # 3ds Max Biped: the thighs hang from Bip01 Spine, twist joints beside the chain, Nub tips
    j, e = _template()
    for s in "lr":
        next(x for x in j if x[0] == f"thigh_{s}")[1] = "spine"
        j.append([f"thightwist_{s}", f"thigh_{s}", (0.09 * (1 if s == "l" else -1), 0.7, 0)])
    j.insert(0, ["root", None, (0, 1.0, 0)])
    j[1][1] = "root"
    table = {
        "root": "Bip01",
        "pelvis": "Bip01 Pelvis",
        "spine": "Bip01 Spine",
        "spine1": "Bip01 Spine1",
        "chest": "Bip01 Spine2",
        "neck": "Bip01 Neck",
        "head": "Bip01 Head",
        "head_top": "Bip01 HeadNub",
    }
    parts = {
        "clavicle": "Clavicle",
        "upperarm": "UpperArm",
        "forearm": "Forearm",
        "hand": "Hand",
        "thigh": "Thigh",
        "shin": "Calf",
        "foot": "Foot",
        "toe": "Toe0",
        "toe_end": "Toe0Nub",
        "thightwist": "ThighTwist",
    }
    name = _names(table, lambda part, s: f"Bip01 {s.upper()} {parts[part]}")
    return _skeleton(name, j, e, tips={"head_top", "toe_end_l", "toe_end_r"})


def _rigify():
    # Blender Rigify deform bones: limb bones in two halves ('thigh.L', 'thigh.L.001'), DEF- prefix
    j, e = _template()
    for s in "lr":
        for bone, child in (("thigh", "shin"), ("shin", "foot"), ("upperarm", "forearm"), ("forearm", "hand")):
            _insert(j, f"{child}_{s}", f"{bone}001_{s}", 0.5)
    table = {
        "pelvis": "DEF-spine",
        "spine": "DEF-spine.001",
        "spine1": "DEF-spine.002",
        "chest": "DEF-spine.003",
        "neck": "DEF-neck",
        "head": "DEF-head",
    }
    parts = {
        "clavicle": "shoulder",
        "upperarm": "upper_arm",
        "forearm": "forearm",
        "hand": "hand",
        "thigh": "thigh",
        "shin": "shin",
        "foot": "foot",
        "toe": "toe",
    }

    def sided(part, s):
        base = part[:-3] if part.endswith("001") else part
        return f"DEF-{parts[base]}.{s.upper()}" + (".001" if part.endswith("001") else "")

    return _skeleton(_names(table, sided), j, e)


def _unreal():
    j, e = _template()
    for s in "lr":
        j.append([f"thightwist_{s}", f"thigh_{s}", (0.09 * (1 if s == "l" else -1), 0.75, 0)])
    table = {
        "pelvis": "pelvis",
        "spine": "spine_01",
        "spine1": "spine_02",
        "chest": "spine_03",
        "neck": "neck_01",
        "head": "head",
    }
    parts = {
        "clavicle": "clavicle",
        "upperarm": "upperarm",
        "forearm": "lowerarm",
        "hand": "hand",
        "thigh": "thigh",
        "shin": "calf",
        "foot": "foot",
        "toe": "ball",
        "thightwist": "thigh_twist_01",
    }
    return _skeleton(_names(table, lambda part, s: f"{parts[part]}_{s}"), j, e)


def _opensim():
    # OpenSim-like bodies: femur/tibia/talus/calcn/toes, humerus/ulna/radius/hand, no separate foot name
    j, e = _template()
    for s in "lr":
        _insert(j, f"toe_{s}", f"calcn_{s}", 0.3)
        _insert(j, f"hand_{s}", f"radius_{s}", 0.05)
    table = {
        "pelvis": "pelvis",
        "spine": "lumbar",
        "spine1": "thoracic",
        "chest": "torso",
        "neck": "neck",
        "head": "head",
    }
    parts = {
        "clavicle": "clavicle",
        "upperarm": "humerus",
        "forearm": "ulna",
        "radius": "radius",
        "hand": "hand",
        "thigh": "femur",
        "shin": "tibia",
        "foot": "talus",
        "calcn": "calcn",
        "toe": "toes",
    }
    return _skeleton(_names(table, lambda part, s: f"{parts[part]}_{s}"), j, e)


CONVENTIONS = {
    "mixamo": _mixamo,
    "cmu_bvh": _cmu_bvh,
    "biped": _biped,
    "rigify": _rigify,
    "unreal": _unreal,
    "opensim": _opensim,
}
EXPECTED = {  # (hip, knee, ankle) and (shoulder, elbow, wrist) of the left side
    "mixamo": (
        ("mixamorig:LeftUpLeg", "mixamorig:LeftLeg", "mixamorig:LeftFoot"),
        ("mixamorig:LeftArm", "mixamorig:LeftForeArm", "mixamorig:LeftHand"),
    ),
    "cmu_bvh": (("LeftUpLeg", "LeftLeg", "LeftFoot"), ("LeftArm", "LeftForeArm", "LeftHand")),
    "biped": (
        ("Bip01 L Thigh", "Bip01 L Calf", "Bip01 L Foot"),
        ("Bip01 L UpperArm", "Bip01 L Forearm", "Bip01 L Hand"),
    ),
    "rigify": (("DEF-thigh.L", "DEF-shin.L", "DEF-foot.L"), ("DEF-upper_arm.L", "DEF-forearm.L", "DEF-hand.L")),
    "unreal": (("thigh_l", "calf_l", "foot_l"), ("upperarm_l", "lowerarm_l", "hand_l")),
    "opensim": (("femur_l", "tibia_l", "talus_l"), ("humerus_l", "ulna_l", "hand_l")),
}


def test_joint_names_are_parsed_into_side_and_role():
    cases = {
        "mixamorig:LeftUpLeg": ("l", "hip"),
        "Bip01 R Calf": ("r", "knee"),
        "femur_l": ("l", "hip"),
        "lfemur": ("l", "hip"),
        "DEF-forearm.R.001": ("r", "elbow"),
        "KneeLeft": ("l", "knee"),
        "Character1_RightToeBase": ("r", "ball"),
        "LHipJoint": ("l", "hip"),
        "upper_arm.L": ("l", "shoulder"),
        "Neck1": (None, "neck"),
        "lowerneck": (None, "neck"),
        "Hips": (None, None),
        "thigh_twist_01_l": ("l", None),
        "LeftHandIndex1": ("l", None),
        "LeftArmRoll": ("l", None),
    }
    for name, expected in cases.items():
        assert parse_name(name)[:2] == expected, name


@pytest.mark.parametrize("convention", sorted(CONVENTIONS))
def test_generic_mapping_finds_limbs_and_feet_of_common_skeleton_conventions(convention):
    sk = CONVENTIONS[convention]()
    assert detect_family(sk) == "generic"
    model = body_model(sk, mass=70.0)
    assert model.family == "generic"
    assert model.mass_fractions.sum() == pytest.approx(1.0, abs=1e-12)
    assert model.masses.sum() == pytest.approx(70.0, abs=1e-9)
    roles = find_roles(sk)
    leg, arm = roles.legs["l"], roles.arms["l"]
    assert tuple(sk.names[j] for j in (leg.hip, leg.knee, leg.ankle)) == EXPECTED[convention][0]
    assert tuple(sk.names[j] for j in (arm.shoulder, arm.elbow, arm.wrist)) == EXPECTED[convention][1]
    assert list(model.ankles) == [roles.legs["l"].ankle, roles.legs["r"].ankle]
    state = body_state(model, static(sk))
    feet = state.feet[0]  # (side, heel/ball/toe, xyz)
    assert np.all(feet[0, :, 0] > 0.05) and np.all(feet[1, :, 0] < -0.05)  # left foot on +X
    np.testing.assert_allclose(feet[:, :, 1], 0.01, atol=0.015)  # heel, ball, toe on the sole
    assert np.all(feet[:, 2, 2] > feet[:, 0, 2] + 0.15)  # toe well in front of the heel
    com = np.einsum("s,fsi->fi", model.masses, state.com)[0] / model.mass
    assert 0.52 < com[1] / 1.78 < 0.6 and abs(com[0]) < 1e-9  # stature: head top at 1.78 m


def test_generic_mapping_tells_sides_from_the_rest_pose_when_names_have_none():
    # names without l/r ('Thigh1' on the right, 'Thigh2' on the left) and a Z-up rest pose (as the Hachaj
    # BVHs have): left = up x forward of the rest pose, whatever its orientation
    j, e = _template()
    number = {"r": "1", "l": "2"}
    parts = {
        "clavicle": "Clavicle",
        "upperarm": "UpperArm",
        "forearm": "Forearm",
        "hand": "Hand",
        "thigh": "Thigh",
        "shin": "Shin",
        "foot": "Foot",
        "toe": "Toe",
    }
    name = _names(
        {"pelvis": "Pelvis", "spine": "Spine", "spine1": "Spine1", "chest": "Chest", "neck": "Neck", "head": "Head"},
        lambda part, s: parts[part] + number[s],
    )
    z_up = Rotation.from_euler("x", 90, degrees=True)
    for rotate in (None, z_up):
        sk = _skeleton(name, j, e, rotate=rotate)
        roles = find_roles(sk)
        assert sk.names[roles.legs["l"].hip] == "Thigh2" and sk.names[roles.legs["r"].ankle] == "Foot1"
        assert sk.names[roles.arms["l"].wrist] == "Hand2" and sk.names[roles.arms["r"].shoulder] == "UpperArm1"
        assert body_model(sk).family == "generic"


def test_generic_trunk_landmarks_sit_at_de_levas_fractions_of_the_spine():
    # a spine with no joint near the xiphoid: the landmark is put between its neighbours
    j, e = _template()
    j = [x for x in j if x[0] not in ("spine1", "chest")]
    for x in j:
        if x[1] in ("spine1", "chest"):
            x[1] = "spine"
    sk = _skeleton(lambda k: k, j, e)
    roles = find_roles(sk)
    assert [sk.names[k] for k, _ in roles.xiphoid] == ["neck", "spine"]
    pos = {n: np.array(p, float) for n, _, p in j}
    x = sum(w * pos[sk.names[k]] for k, w in roles.xiphoid)
    mid_hip = 0.5 * (pos["thigh_l"] + pos["thigh_r"])
    frac = (x - pos["neck"]) @ (mid_hip - pos["neck"]) / np.sum((mid_hip - pos["neck"]) ** 2)
    assert frac == pytest.approx(170.7 / 531.9, abs=1e-9)
    assert [sk.names[k] for k, _ in roles.navel] == ["spine"]  # 0.73 of the way: the spine joint is near


def test_generic_mapping_names_what_is_missing():
    j, e = _template()
    cut = [x for x in j if not x[0].startswith(("foot_", "toe_"))]
    sk = _skeleton(
        _names(
            {k: "mixamorig:" + v for k, v in MIXAMO.items()},
            lambda part, s: f"mixamorig:{SIDE_WORD[s]}{MIXAMO_PARTS[part]}",
        ),
        cut,
        [x for x in e if not x[0].startswith("toe_end")],
    )
    with pytest.raises(InputError, match=r"left leg: no joint below 'mixamorig:LeftLeg' for the ankle"):
        body_model(sk)
    j, e = _template()
    sk = _skeleton(lambda k: {"neck": "C7", "head": "cranium"}.get(k, k), j, e)
    with pytest.raises(InputError, match=r"head: no joint named like head \(or neck with one above it\)"):
        body_model(sk)
    # with a neck the head is the joint above it
    sk = _skeleton(lambda k: {"head": "cranium"}.get(k, k), j, e)
    assert sk.names[find_roles(sk).head] == "cranium"


def test_validation_of_a_renamed_walk_matches_the_named_family():
    # the built-in walk with Mixamo-style names takes the generic mapping and measures alike
    m = walk("normal", cycles=2)
    renamed = Skeleton(
        tuple("mixamorig:" + n.replace("Chest", "Spine1") for n in m.skeleton.names),
        m.skeleton.parents,
        m.skeleton.offsets,
        m.skeleton.end_parents,
        m.skeleton.end_offsets,
    )
    a = validate(m).metrics
    b = validate(Motion(renamed, m.root_positions, m.rotations, m.fps, name="renamed")).metrics
    assert body_model(renamed).family == "generic"
    for key in ("skating_ratio", "double_support_share", "flight_share"):
        assert b[key] == pytest.approx(a[key], abs=0.02), key
    assert b["zmp_distance_mean"] == pytest.approx(a["zmp_distance_mean"], abs=0.01)
