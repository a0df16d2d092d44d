"""ASF/AMC reader: CMU files against SOURCES.md and a per-frame matrix reference, BVH export, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from morphlab.stimuli.core.motion import MotionFormatError, forward_kinematics
from morphlab.stimuli.io import find_asf, format_bvh, parse_amc, parse_asf, parse_bvh, read_amc, read_asf
from morphlab.stimuli.io.asf_amc import _fast_frames, _frames_line_by_line
from tests.motion_errors import assert_reported, format_error

AMC_FRAMES = {
    "135_04": 1316,
    "135_05": 2460,
    "135_06": 3261,
    "135_07": 1472,
    "135_08": 291,
    "135_09": 2150,
    "135_10": 2001,
    "135_11": 2446,
}
CMU_METRES = 0.0254 / 0.45  # :units length 0.45, inches


@pytest.fixture(scope="module")
def asf(mocap_dir):
    return read_asf(mocap_dir / "cmu_asfamc/135.asf")


@pytest.fixture(scope="module")
def motions(mocap_dir, asf):
    return {name: read_amc(mocap_dir / f"cmu_asfamc/{name}.amc", asf) for name in AMC_FRAMES}


def reference_pose(asf, values: dict, to_rad=np.pi / 180):
    """Per-frame matrix ASF forward kinematics: W = W_parent C M C^-1, a bone starts where its parent ends.

    values: {bone: raw AMC values of one frame}. Translation dofs as documented in stimuli.io.asf_amc.
    Returns {bone: start} and {bone: end} in metres.
    """

    def dof_motion(dof, vals):
        rot = [(d[1], v) for d, v in zip(dof, vals, strict=True) if d[0] == "r"]
        m = (
            Rotation.from_euler("".join(a for a, _ in rot), [v * to_rad for _, v in rot]).as_matrix()
            if rot
            else np.eye(3)
        )
        t = np.array([dict(zip(dof, vals, strict=True)).get(f"t{a}", 0.0) for a in "xyz"]) * asf.metres_per_unit
        return m, t, dict(zip(dof, vals, strict=True)).get("l", 0.0) * asf.metres_per_unit

    m, t, _ = dof_motion(asf.root_order, values["root"])
    c = Rotation.from_euler(asf.root_axis_order.lower(), asf.root_orientation, degrees=True).as_matrix()
    world, start, end = {"root": c @ m @ c.T}, {"root": asf.root_position + t}, {"root": asf.root_position + t}
    for bone in asf.bones:
        m, t, stretch = dof_motion(bone.dof, values.get(bone.name, []))
        c = Rotation.from_euler(bone.axis_order.lower(), bone.axis, degrees=True).as_matrix()
        parent = world[bone.parent]
        world[bone.name] = parent @ c @ m @ c.T
        start[bone.name] = end[bone.parent] + parent @ (c @ t)
        end[bone.name] = start[bone.name] + world[bone.name] @ (bone.direction * (bone.length + stretch))
    return start, end


def amc_frame(text: str, number: int) -> dict:
    lines = text.replace("\r\n", "\n").split("\n")
    i = lines.index(str(number)) + 1
    out = {}
    while i < len(lines) and lines[i].strip() and not lines[i].strip().isdigit():
        name, *vals = lines[i].split()
        out[name] = [float(v) for v in vals]
        i += 1
    return out


# ---------------------------------------------------------------- ASF


def test_asf_skeleton_units_dofs_and_limits(asf):
    assert asf.name == "VICON" and len(asf.bones) == 30 and asf.skeleton.n_joints == 31
    assert len(asf.root_order) + sum(len(b.dof) for b in asf.bones) == 62 and sum(bool(b.dof) for b in asf.bones) == 28
    assert asf.metres_per_unit == pytest.approx(CMU_METRES)
    femur = asf.bone("lfemur")
    assert femur.length == pytest.approx(7.12796 * CMU_METRES) and femur.parent == "lhipjoint"
    np.testing.assert_allclose(femur.axis, [0, 0, 20])
    np.testing.assert_allclose(femur.limits, [[-160, 20], [-70, 70], [-60, 70]])
    assert asf.joint_limits()["lfoot"] == {"rx": (-45.0, 90.0), "rz": (-70.0, 20.0)}
    assert "lhipjoint" not in asf.joint_limits()
    # joint offsets: a bone starts at the end of its parent bone
    sk = asf.skeleton
    np.testing.assert_allclose(sk.offsets[sk.index("ltibia")], femur.direction * femur.length)
    np.testing.assert_allclose(sk.offsets[sk.index("lhipjoint")], 0)
    assert len(sk.end_parents) == 7  # toes x2, head, fingers x2, thumbs x2
    assert any("length 0.45" in n for n in asf.notes) and "in -> m" in asf.notes[0]


def test_every_amc_loads_with_sources_md_frames_and_the_cmu_rate(mocap_dir, motions):
    assert sorted(p.stem for p in mocap_dir.glob("cmu_asfamc/*.amc")) == sorted(AMC_FRAMES)
    for name, frames in AMC_FRAMES.items():
        m = motions[name]
        assert (m.n_frames, m.fps) == (frames, 120.0), name
        assert any("assumed 120 Hz" in n for n in m.notes)
    assert read_amc(mocap_dir / "cmu_asfamc/135_08.amc", mocap_dir / "cmu_asfamc/135.asf", fps=60).fps == 60
    assert b"\r\n" in (mocap_dir / "cmu_asfamc/135_06.amc").read_bytes()[:200]  # CRLF files are read


def test_amc_motion_matches_the_per_frame_matrix_reference(mocap_dir, asf, motions):
    for name in ("135_06", "135_08"):
        text = (mocap_dir / f"cmu_asfamc/{name}.amc").read_text()
        pose = forward_kinematics(motions[name])
        sk = asf.skeleton
        for frame in (1, 77, 250):
            start, end = reference_pose(asf, amc_frame(text, frame))
            np.testing.assert_allclose(pose.positions[frame - 1], [start[n] for n in sk.names], atol=1e-9)
            np.testing.assert_allclose(
                pose.end_positions[frame - 1], [end[sk.names[p]] for p in sk.end_parents], atol=1e-9
            )


def test_bone_lengths_constant_and_equal_to_the_asf(asf, motions):
    sk = asf.skeleton
    for name, m in motions.items():
        pose = forward_kinematics(m)
        lengths = np.linalg.norm(pose.positions[:, 1:] - pose.positions[:, sk.parents[1:]], axis=-1)
        np.testing.assert_allclose(
            lengths, np.broadcast_to(np.linalg.norm(sk.offsets[1:], axis=1), lengths.shape), atol=1e-12, err_msg=name
        )


def test_figures_are_human_sized_and_on_the_floor(motions):
    tallest = 0.0
    for name, m in motions.items():
        pose = forward_kinematics(m)
        y = np.concatenate([pose.positions, pose.end_positions], axis=1)[..., 1]
        tallest = max(tallest, (y.max(1) - y.min(1)).max())
        assert abs(np.median(y.min(1))) < 0.06, name
    assert 1.5 < tallest < 2.1  # 135_08 (motorcycle) stays crouched: 1.29 m


def test_amc_to_bvh_gives_the_same_joint_positions(motions):
    for name, m in motions.items():
        back = parse_bvh(format_bvh(m))
        a, b = forward_kinematics(m), forward_kinematics(back)
        assert back.skeleton.names == m.skeleton.names and back.fps == m.fps
        assert np.abs(a.positions - b.positions).max() < 1e-6, name
        assert np.abs(a.end_positions - b.end_positions).max() < 1e-6, name


def test_fast_and_line_by_line_amc_parsers_agree(mocap_dir, asf):
    text = (mocap_dir / "cmu_asfamc/135_07.amc").read_text().replace("\r\n", "\n")
    lines = text.split("\n")
    dof_count = {"root": 6} | {b.name: len(b.dof) for b in asf.bones}
    fast = _fast_frames(text, lines, 3, dof_count)
    slow = _frames_line_by_line(lines, 3, dof_count, "x")
    assert fast is not None and fast.keys() == slow.keys()
    assert all(np.array_equal(fast[k], slow[k]) for k in slow)


def test_find_asf(mocap_dir, tmp_path):
    assert find_asf(mocap_dir / "cmu_asfamc/135_06.amc") == mocap_dir / "cmu_asfamc/135.asf"
    (tmp_path / "a.asf").write_text("x")
    (tmp_path / "b.asf").write_text("x")
    with pytest.raises(MotionFormatError, match=r"load_motion\(\.\.\., asf=\)"):
        find_asf(tmp_path / "walk.amc")


# ---------------------------------------------------------------- dof variety, radians, translations

TOY_ASF = """# a toy skeleton with every kind of dof
:version 1.10
:name toy
:units
  mass 1.0
  length 2.0
  angle rad
:root
   order RZ TX RY TY RX TZ
   axis ZYX
   position 1 2 3
   orientation 0.1 -0.2 0.3
:bonedata
  begin
     id 1
     name a
     direction 0 2 0
     length 10
     axis 0.1 0.2 0.3 ZYX
    dof rz rx tx ty tz
    limits (-3.0 3.0)
           (-inf inf)
           (-1 1) (-1 1) (-1 1)
  end
  begin
     id 2
     name b
     direction 1 0 0
     length 5
     axis 0 0 0.5 XYZ
    dof ry l
    limits (-1 1)
           (0 2)
  end
  begin
     id 3
     name c
     direction 0 0 1
     length 3
     axis 0 0 0 YZX
    dof rx ry rz
  end
:hierarchy
  begin
    root a
    a b
    b c
  end
"""

TOY_AMC = """:FULLY-SPECIFIED
:RADIANS
1
root 0.3 10 0.2 20 0.1 30
a 0.5 -0.2 0.1 0.2 0.3
b 0.4 1.5
c 0.1 0.2 0.3
2
root -0.3 11 -0.2 21 -0.1 31
c -0.1 0.5 -0.3
b -0.4 0.5
a -0.5 0.2 -0.1 -0.2 -0.3
"""


def test_any_dof_order_translations_stretch_and_radians():
    asf = parse_asf(TOY_ASF, units="cm")
    m = parse_amc(TOY_AMC.replace("\n", "\r\n"), asf)  # second frame lists the bones in another order
    assert asf.metres_per_unit == pytest.approx(0.005) and asf.angle_unit == "rad"
    np.testing.assert_allclose(asf.bone("a").axis, np.degrees([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(
        asf.bone("a").limits,
        [[np.degrees(-3), np.degrees(3)], [-np.inf, np.inf], [-0.005, 0.005], [-0.005, 0.005], [-0.005, 0.005]],
    )
    np.testing.assert_allclose(asf.bone("b").limits[1], [0, 0.01])
    assert m.joint_translations is not None
    pose = forward_kinematics(m)
    for frame in (1, 2):
        start, end = reference_pose(asf, amc_frame(TOY_AMC, frame), to_rad=1.0)
        np.testing.assert_allclose(pose.positions[frame - 1], [start[n] for n in asf.skeleton.names], atol=1e-12)
        np.testing.assert_allclose(pose.end_positions[frame - 1], [end["c"]], atol=1e-12)
    back = parse_bvh(format_bvh(m), units="cm")  # a 9 cm toy: 'auto' would take its centimetres for metres
    np.testing.assert_allclose(forward_kinematics(back).positions, pose.positions, atol=1e-9)
    degrees = TOY_AMC.replace(":RADIANS", ":DEGREES")
    assert not np.allclose(parse_amc(degrees, asf).rotations, m.rotations)


# ---------------------------------------------------------------- bad input

AMC_CASES = [
    ("unknown bone", lambda t: t.replace("b 0.4 1.5", "elbow 0.4 1.5"), 6, "unknown bone 'elbow'"),
    ("wrong value count", lambda t: t.replace("b 0.4 1.5", "b 0.4"), 6, "expected 2 values for 'b'"),
    ("non-numeric", lambda t: t.replace("c 0.1 0.2 0.3", "c 0.1 x 0.3"), 7, "found 'x'"),
    ("bone missing in a frame", lambda t: t.replace("c -0.1 0.5 -0.3\n", ""), 8, "frame 2 lacks bones: c"),
    ("frame number jump", lambda t: t.replace("\n2\n", "\n3\n"), 8, "expected frame number 2"),
    ("bone twice", lambda t: t.replace("c -0.1 0.5 -0.3", "a 1 1 1 1 1"), 12, "appears twice"),
    ("no frames", lambda t: ":FULLY-SPECIFIED\n", 2, "expected frames"),
    ("value before a frame number", lambda t: t.replace(":RADIANS\n1\n", ":RADIANS\n"), 3, "expected a frame"),
]


@pytest.mark.parametrize("what, edit, line, words", AMC_CASES, ids=[c[0] for c in AMC_CASES])
def test_bad_amc_names_file_line_and_what_was_expected(what, edit, line, words, tmp_path):
    asf = parse_asf(TOY_ASF, units="cm")
    assert_reported(lambda path: read_amc(path, asf), tmp_path / "bad.amc", edit(TOY_AMC), line, words)


def test_bad_value_in_a_real_amc_is_found_by_line(mocap_dir, asf, tmp_path):
    lines = (mocap_dir / "cmu_asfamc/135_08.amc").read_bytes().split(b"\r\n")
    assert lines[4003].startswith(b"rradius")
    lines[4003] = b"rradius 1.0.0"
    path = tmp_path / "135_08.amc"
    path.write_bytes(b"\r\n".join(lines))
    with format_error(path, 4004, "'1.0.0'"):
        read_amc(path, asf)


ASF_CASES = [
    ("unknown bone in hierarchy", lambda t: t.replace("b c\n", "b d\n"), 47, "found 'd'"),
    ("bad dof", lambda t: t.replace("dof ry l", "dof ry q"), 31, "dof tokens"),
    ("limits count", lambda t: t.replace("           (0 2)\n", ""), 32, "expected 2 limit pairs"),
    ("bad axis order", lambda t: t.replace("0 0 0.5 XYZ", "0 0 0.5 XXZ"), 30, "axis order"),
    ("non-numeric direction", lambda t: t.replace("direction 1 0 0", "direction 1 zero 0"), 28, "found 'zero'"),
    ("bone without parent", lambda t: t.replace("    b c\n", ""), 43, "missing: c"),
    ("second parent", lambda t: t.replace("a b\n", "a b c\n"), 47, "second parent"),
    ("missing length", lambda t: t.replace("length 3\n", ""), 35, "expected a 'length'"),
    ("bad angle unit", lambda t: t.replace("angle rad", "angle grad"), 7, "deg or rad"),
]


@pytest.mark.parametrize("what, edit, line, words", ASF_CASES, ids=[c[0] for c in ASF_CASES])
def test_bad_asf_names_file_line_and_what_was_expected(what, edit, line, words, tmp_path):
    assert_reported(lambda path: read_asf(path, units="cm"), tmp_path / "bad.asf", edit(TOY_ASF), line, words)


def test_asf_without_hierarchy_and_bones_cut_off_from_the_root():
    with pytest.raises(MotionFormatError, match="expected a :hierarchy section"):
        parse_asf(TOY_ASF.split(":hierarchy")[0])
    cycle = TOY_ASF.replace("    root a\n", "    root\n    c a\n")
    with pytest.raises(MotionFormatError, match="not connected to the root: a, b, c"):
        parse_asf(cycle, units="cm")
