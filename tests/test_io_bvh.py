"""BVH reader and writer: real files against SOURCES.md and pybvh, round trips, channel layouts, bad input."""

from __future__ import annotations

import io

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from morphlab.errors import ArgumentError
from morphlab.stimuli.core.motion import Motion, MotionFormatError, forward_kinematics
from morphlab.stimuli.core.quaternion import euler_to_quat, quat_conj, quat_mul, quat_to_matrix
from morphlab.stimuli.io import format_bvh, load_motion, parse_bvh, read_bvh, write_bvh
from morphlab.stimuli.io.units import figure_span
from tests.motion_errors import assert_reported
from tests.synthetic import chain_skeleton, smooth_motion

# SOURCES.md: file -> (frames, rate in Hz, joints)
BVH_FILES = {
    "hachaj_kata_pairs/pinian_nidan.bvh": (3269, 100.0, 20),
    "hachaj_kata_pairs/2-pinian_nidan.bvh": (2838, 100.0, 20),
    "hachaj_kata_pairs/pinian_shodan.bvh": (3824, 100.0, 20),
    "hachaj_kata_pairs/1-pinian_shodan.bvh": (3107, 100.0, 20),
    "bandai_namco/dataset-1_walk_normal_001.bvh": (195, 30.0, 22),
    "bandai_namco/dataset-1_walk_old_001.bvh": (285, 30.0, 22),
    "bandai_namco/dataset-1_walk_tired_001.bvh": (247, 30.0, 22),
}


@pytest.fixture(scope="module")
def motions(mocap_dir):
    return {name: read_bvh(mocap_dir / name) for name in BVH_FILES}


def same_rotations(a, b, tol=1e-9):
    """Quaternions equal up to sign."""
    return np.max(np.abs(np.abs(np.sum(a * b, axis=-1)) - 1.0)) < tol


def rotation_angle(a, b):
    """Angle (radians) of the rotation between quaternions a and b."""
    d = quat_mul(quat_conj(a), b)
    return 2 * np.arctan2(np.linalg.norm(d[..., :3], axis=-1), np.abs(d[..., 3]))


def vertical_points(pose):
    return np.concatenate([pose.positions, pose.end_positions], axis=1)[..., 1]


# ---------------------------------------------------------------- real data


def test_every_bvh_loads_with_the_frames_and_rates_of_sources_md(mocap_dir, motions):
    assert sorted(p.relative_to(mocap_dir).as_posix() for p in mocap_dir.rglob("*.bvh")) == sorted(BVH_FILES)
    for name, (frames, rate, joints) in BVH_FILES.items():
        m = motions[name]
        assert (m.n_frames, m.fps, m.skeleton.n_joints) == (frames, rate, joints), name
        assert m.notes[0].startswith("lengths: cm -> m"), m.notes


def test_hachaj_forward_kinematics_matches_pybvh(mocap_dir, motions):
    from pybvh import read_bvh_file

    for name in [n for n in BVH_FILES if n.startswith("hachaj")]:
        ref = read_bvh_file(mocap_dir / name, world_up="+y")
        nodes = [node.name for node in ref.nodes]
        m = motions[name]
        pose = forward_kinematics(m)
        expected = ref.node_positions() * 0.01  # pybvh keeps the file's centimetres
        np.testing.assert_allclose(pose.positions, expected[:, [nodes.index(j) for j in m.skeleton.names]], atol=1e-9)
        # Z-pointing rest offsets are kept as they are (not reoriented)
        assert np.abs(m.skeleton.offsets[1:, 2]).sum() > 10 * np.abs(m.skeleton.offsets[1:, 1]).sum()


def test_bone_lengths_stay_constant_over_all_frames(motions):
    for name, m in motions.items():
        pose = forward_kinematics(m)
        sk = m.skeleton
        lengths = np.linalg.norm(pose.positions[:, 1:] - pose.positions[:, sk.parents[1:]], axis=-1)
        varies = np.ptp(lengths, axis=0) > 1e-9
        if m.joint_translations is None:
            assert not varies.any(), name
        else:
            # Bandai: only Hips' position channels change (the pelvis moves against joint_Root on the floor);
            # every other bone keeps its length
            assert [sk.names[j + 1] for j in np.flatnonzero(varies)] == ["Hips"], name
            moving = np.ptp(m.joint_translations, axis=0).max(-1) > 1e-9
            assert [sk.names[j] for j in np.flatnonzero(moving)] == ["Hips"], name


def test_figures_are_human_sized_and_stand_on_the_floor(motions):
    for name, m in motions.items():
        y = vertical_points(forward_kinematics(m))
        height = np.percentile(y.max(1) - y.min(1), 95)
        # Bandai's skeleton stops at the head joint (its end site has zero offset): 1.37-1.40 m there,
        # with the hips at 0.90-0.94 m, so a figure of about 1.6 m
        assert (1.3 if name.startswith("bandai") else 1.4) < height < 2.1, (name, height)
        assert abs(np.median(y.min(1))) < 0.1, name


def test_bandai_feet_return_to_one_floor_level(motions):
    """SOURCES.md: the lowest foot point keeps one floor level about 4.2 cm above zero.

    Read frame by frame, the lowest point (joint_Root, a floor marker at y = 0, left out) lies within 1 mm
    of 4.25 cm in 43-78 % of the frames (stance) and never below 4.0 cm; position channels read any
    other way (e.g. added to the offsets) would lift or sink the feet by centimetres.
    """
    for name in [n for n in BVH_FILES if n.startswith("bandai")]:
        pose = forward_kinematics(motions[name])
        lowest = np.concatenate([pose.positions[:, 1:], pose.end_positions], axis=1)[..., 1].min(1)
        assert np.mean(np.abs(lowest - 0.0425) < 0.001) > 0.4 and lowest.min() > 0.040, name


def test_round_trip_of_every_bvh_file(motions, tmp_path):
    for m in motions.values():
        path = tmp_path / "out.bvh"
        write_bvh(m, path)
        back = read_bvh(path)
        assert back.skeleton.names == m.skeleton.names and back.skeleton.channels == m.skeleton.channels
        np.testing.assert_array_equal(back.skeleton.parents, m.skeleton.parents)
        np.testing.assert_allclose(back.skeleton.offsets, m.skeleton.offsets, atol=1e-12)
        np.testing.assert_allclose(back.skeleton.end_offsets, m.skeleton.end_offsets, atol=1e-12)
        np.testing.assert_allclose(back.root_positions, m.root_positions, atol=1e-12)
        if m.joint_translations is not None:
            np.testing.assert_allclose(back.joint_translations, m.joint_translations, atol=1e-12)
        assert same_rotations(back.rotations, m.rotations)
        assert back.fps == m.fps and back.n_frames == m.n_frames


def test_written_channels_equal_the_source_channels(mocap_dir, motions):
    """Raw channel values of every file: positions equal, each joint's Euler angles give the same rotation
    (the angles themselves may differ by 360 degrees or be the other Euler solution)."""
    for name, m in motions.items():
        original = _data_rows(mocap_dir.joinpath(name).read_text())
        written = _data_rows(format_bvh(m))
        assert original.shape == written.shape, name
        column = 0
        for chans in m.skeleton.channels:
            cols = column + np.arange(len(chans))
            pos = [c for c, ch in zip(cols, chans, strict=True) if ch.endswith("position")]
            rot = [c for c, ch in zip(cols, chans, strict=True) if ch.endswith("rotation")]
            np.testing.assert_allclose(written[:, pos], original[:, pos], atol=1e-9, err_msg=name)
            order = "".join(ch[0] for ch in chans if ch.endswith("rotation"))
            if order:  # euler_to_quat equals scipy's from_euler (tested below) and is much faster
                a, b = (euler_to_quat(v[:, rot], order) for v in (written, original))
                assert rotation_angle(a, b).max() < 1e-9, name
            column += len(chans)


def _data_rows(text: str) -> np.ndarray:
    return np.loadtxt(io.StringIO(text.split("Frame Time:")[1].split("\n", 1)[1]), ndmin=2)


# ---------------------------------------------------------------- channel layouts and conventions

ODD_BVH = """HIERARCHY
ROOT Pelvis
{
  OFFSET 1 2 3
  CHANNELS 6 Yrotation Xposition Zrotation Zposition Xrotation Yposition
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 2 Xrotation Zrotation
    JOINT Head
    {
      OFFSET 0 20 0
      CHANNELS 0
      End Site
      {
        OFFSET 0 5 0
      }
    }
  }
  JOINT Leg
  {
    OFFSET 10 -50 0
    CHANNELS 4 Yposition Yrotation Xrotation Zrotation
    End Site
    {
      OFFSET 0 -40 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0416667
10 1 20 2 30 3 40 50 15 25 35 -45
-10 4 -20 5 -30 6 -40 -50 -15 -25 -35 45
"""


def test_any_channel_order_position_channels_and_crlf():
    m = parse_bvh(ODD_BVH.replace("\n", "\r\n"), units="cm")
    assert m.skeleton.channels == (
        ("Yrotation", "Xposition", "Zrotation", "Zposition", "Xrotation", "Yposition"),
        ("Xrotation", "Zrotation"),
        (),
        ("Yposition", "Yrotation", "Xrotation", "Zrotation"),
    )
    np.testing.assert_allclose(m.root_positions, [[0.01, 0.03, 0.02], [0.04, 0.06, 0.05]])
    raw = np.array(
        [[10, 1, 20, 2, 30, 3, 40, 50, 15, 25, 35, -45], [-10, 4, -20, 5, -30, 6, -40, -50, -15, -25, -35, 45]], float
    )
    expect = {0: ("YZX", [0, 2, 4]), 1: ("XZ", [6, 7]), 3: ("YXZ", [9, 10, 11])}
    for j, (order, cols) in expect.items():
        assert same_rotations(m.rotations[:, j], Rotation.from_euler(order, raw[:, cols], degrees=True).as_quat())
    assert same_rotations(m.rotations[:, 2], np.array([0, 0, 0, 1.0]))
    # the Leg's Yposition replaces its offset's y; x and z stay the offset's
    np.testing.assert_allclose(m.joint_translations[:, 3], [[0.10, 0.15, 0], [0.10, -0.15, 0]])
    np.testing.assert_allclose(m.joint_translations[:, 1], [[0, 0.10, 0]] * 2)
    assert m.fps == 24.0 and m.skeleton.n_joints == 4 and list(m.skeleton.end_parents) == [2, 3]
    back = parse_bvh(format_bvh(m))
    assert back.skeleton.channels == m.skeleton.channels
    np.testing.assert_allclose(_data_rows(format_bvh(m)), raw, atol=1e-9)


def test_euler_to_quat_equals_scipy_for_every_order():
    rng = np.random.default_rng(3)
    angles = rng.uniform(-400, 400, (200, 3))
    for order in ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "XYX", "ZXZ", "X", "Y", "ZX", "YZ"]:
        a = angles[:, : len(order)]
        assert same_rotations(euler_to_quat(a, order), Rotation.from_euler(order, a, degrees=True).as_quat(), 1e-12)


def test_quat_to_matrix_equals_scipy():
    q = Rotation.random(500, random_state=4).as_quat().reshape(5, 100, 4)
    mats = quat_to_matrix(q)
    assert mats.shape == (5, 100, 3, 3)
    np.testing.assert_allclose(mats.reshape(-1, 3, 3), Rotation.from_quat(q.reshape(-1, 4)).as_matrix(), atol=1e-14)


def test_writer_extends_a_channel_layout_that_cannot_hold_the_motion():
    m = parse_bvh(ODD_BVH, units="cm")
    q = m.rotations.copy()
    q[:, 1] = Rotation.from_euler("XYZ", [[10, 20, 30], [-5, 40, 60]], degrees=True).as_quat()  # needs a Y angle
    jt = m.joint_translations.copy()
    jt[:, 2] += [0.0, 0.0, 0.05]  # Head moves: needs positions
    changed = Motion(m.skeleton, m.root_positions, q, m.fps, joint_translations=jt)
    back = parse_bvh(format_bvh(changed))
    assert back.skeleton.channels[1] == ("Zrotation", "Xrotation", "Yrotation")
    assert back.skeleton.channels[2] == ("Xposition", "Yposition", "Zposition")
    assert same_rotations(back.rotations, changed.rotations)
    np.testing.assert_allclose(back.joint_translations, changed.local_translations(), atol=1e-12)


def test_procedural_motion_round_trips_through_bvh(tmp_path):
    sk = chain_skeleton(7, seed=4)  # random topological order, not depth-first
    for animated in (False, True):
        m = smooth_motion(sk, frames=50, animated=animated)
        path = tmp_path / "synthetic.bvh"
        write_bvh(m, path, units="m")
        back = read_bvh(path)  # units='auto' recognises metres
        assert "lengths: m -> m" in back.notes[0]
        order = [sk.index(n) for n in back.skeleton.names]
        a, b = forward_kinematics(m), forward_kinematics(back)
        np.testing.assert_allclose(b.positions, a.positions[:, order], atol=1e-9)
        np.testing.assert_allclose(b.end_positions, a.end_positions, atol=1e-9)
        assert same_rotations(back.rotations, m.rotations[:, order])
        assert back.fps == m.fps


def test_units_explicit_and_figure_span():
    cm = parse_bvh(ODD_BVH, units="cm")
    metres = parse_bvh(ODD_BVH, units="m")
    inches = parse_bvh(ODD_BVH, units="in")
    np.testing.assert_allclose(metres.skeleton.offsets, cm.skeleton.offsets * 100)
    np.testing.assert_allclose(inches.root_positions, cm.root_positions * 2.54)
    # span of ODD_BVH: Head end -> Head -> Spine -> Pelvis -> Leg -> Leg end = 5 + 20 + 10 + |(10,-50,0)| + 40
    assert figure_span(cm.skeleton) == pytest.approx((75 + np.hypot(10, 50)) * 0.01)
    with pytest.raises(ArgumentError, match="units"):
        parse_bvh(ODD_BVH, units="furlong")


def test_frame_time_and_fps_override():
    assert parse_bvh(ODD_BVH.replace("0.0416667", "0.0333333")).fps == 30.0
    assert parse_bvh(ODD_BVH.replace("0.0416667", "0.0123")).fps == pytest.approx(1 / 0.0123)
    m = parse_bvh(ODD_BVH.replace("0.0416667", "0"), fps=60)
    assert m.fps == 60 and "given" in m.notes[2]


def test_load_motion_dispatches_on_suffix(mocap_dir, tmp_path):
    m = load_motion(mocap_dir / "bandai_namco/dataset-1_walk_normal_001.bvh", units="cm")
    assert isinstance(m, Motion) and m.n_frames == 195
    assert load_motion(mocap_dir / "cmu_asfamc/135_08.amc").n_frames == 291
    assert load_motion(mocap_dir / "c3d_org_samples/gait-raw.c3d").positions.shape == (142, 27, 3)
    for bad, message in [
        (tmp_path / "x.txt", "expected a motion file"),
        (mocap_dir / "cmu_asfamc/135.asf", "skeleton"),
        (tmp_path / "missing.bvh", "file not found"),
    ]:
        with pytest.raises(MotionFormatError, match=message):
            load_motion(bad)
    with pytest.raises(MotionFormatError, match="expected options among units, fps for a .bvh file, found colour"):
        load_motion(mocap_dir / "bandai_namco/dataset-1_walk_normal_001.bvh", colour="red")


# ---------------------------------------------------------------- bad input

BAD_CASES = [
    # (description, edit of ODD_BVH, line in the message, words in the message)
    ("empty file", lambda t: "", 1, "expected a 'MOTION' line"),
    ("truncated in a row", lambda t: t[: t.rindex("-35")], 34, "expected 12 values"),
    ("truncated before the rows", lambda t: t[: t.index("10 1 20")], 33, "expected 2 frames"),
    ("wrong channel count", lambda t: t.replace("40 50 15", "40 50"), 33, "expected 12 values"),
    ("too many rows", lambda t: t + "1 2 3 4 5 6 7 8 9 10 11 12\n", 35, "found more data rows"),
    ("non-numeric value", lambda t: t.replace("-20 5", "-20 five"), 34, "found 'five'"),
    ("nan value", lambda t: t.replace("-20 5", "-20 nan"), 34, "finite number"),
    ("missing Frame Time", lambda t: t.replace("Frame Time: 0.0416667\n", ""), 32, "expected 'Frame Time"),
    ("missing Frames", lambda t: t.replace("Frames: 2\n", ""), 31, "expected 'Frames: <count>'"),
    ("zero frame time", lambda t: t.replace("0.0416667", "0"), 32, "Frame Time of 0.0001 to 1 s"),
    ("missing closing brace", lambda t: t.replace("}\nMOTION", "MOTION"), 29, "found the end of the hierarchy"),
    ("extra closing brace", lambda t: t.replace("}\nMOTION", "}\n}\nMOTION"), 30, "expected 'MOTION' after"),
    ("unknown channel", lambda t: t.replace("2 Xrotation Zrotation", "2 Xrotation Wrotation"), 9, "'Wrotation'"),
    ("bad channel count", lambda t: t.replace("CHANNELS 2", "CHANNELS two"), 9, "channel count"),
    ("duplicate channel", lambda t: t.replace("2 Xrotation Zrotation", "2 Xrotation Xrotation"), 9, "twice"),
    ("duplicate joint", lambda t: t.replace("JOINT Leg", "JOINT Spine"), 20, "used twice"),
    ("bad offset", lambda t: t.replace("OFFSET 0 10 0", "OFFSET 0 ten 0"), 8, "the Y offset"),
    ("no HIERARCHY", lambda t: t.replace("HIERARCHY", "HIERARCHIE"), 1, "expected 'HIERARCHY'"),
]


@pytest.mark.parametrize("what, edit, line, words", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_bad_input_names_file_line_and_what_was_expected(what, edit, line, words, tmp_path):
    assert_reported(read_bvh, tmp_path / "bad.bvh", edit(ODD_BVH), line, words)


def test_missing_file_is_a_motion_format_error(tmp_path):
    with pytest.raises(MotionFormatError, match="cannot read file"):
        read_bvh(tmp_path / "nope.bvh")
