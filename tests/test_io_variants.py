"""Motion files as exporters write them, made here (no copied data): each one loads to forward-kinematics
numbers worked out by hand, or fails with a MotionFormatError naming the file, the line and what was wrong.

BVH: Blender, Mixamo, 3ds Max, MotionBuilder and CMU-conversion habits; ASF/AMC: CMU subjects' variations.
"""

from __future__ import annotations

import numpy as np
import pytest

from morphlab.stimuli.core.motion import forward_kinematics
from morphlab.stimuli.io import format_bvh, load_motion, parse_amc, parse_asf, parse_bvh, read_amc, read_asf, read_bvh
from tests.motion_errors import assert_reported

# ---------------------------------------------------------------- BVH

# the figure: name, parent index, offset (cm), end-site offset (cm) or None; joints in depth-first order
FIGURE = [
    ("Hips", -1, (0, 0, 0), None),
    ("Spine", 0, (0, 20, 0), None),
    ("Head", 1, (0, 50, 0), (0, 20, 0)),
    ("LeftUpLeg", 0, (10, 0, 0), None),
    ("LeftLeg", 3, (0, -45, 0), (0, -45, 0)),
    ("RightUpLeg", 0, (-10, 0, 0), None),
    ("RightLeg", 5, (0, -45, 0), (0, -45, 0)),
]
# frame 1 stands; in frame 2 the figure has moved, turned 90 degrees about Z and lifted its left shin 90 degrees about X
ROOT_CM = [(0, 95, 0), (10, 95, -5)]
ANGLES = [{}, {"Hips": {"Z": 90.0}, "LeftLeg": {"X": 90.0}}]
# world positions by hand (cm): Rz(90) takes (x, y, z) to (-y, x, z), Rx(90) takes (0, -45, 0) to (0, 0, -45)
JOINTS_CM = [
    [(0, 95, 0), (0, 115, 0), (0, 165, 0), (10, 95, 0), (10, 50, 0), (-10, 95, 0), (-10, 50, 0)],
    [(10, 95, -5), (-10, 95, -5), (-60, 95, -5), (10, 105, -5), (55, 105, -5), (10, 85, -5), (55, 85, -5)],
]
ENDS_CM = [[(0, 185, 0), (10, 5, 0), (-10, 5, 0)], [(-80, 95, -5), (55, 105, -50), (100, 85, -5)]]
NAMES = tuple(name for name, *_ in FIGURE)


def figure_bvh(
    cm_per_unit: float = 1.0,
    rename=lambda n: n,
    order: str = "ZXY",
    root_position: bool = True,
    indent: str = "\t",
    frame_time: str = "0.0333333",
    number=repr,
    still: tuple[str, ...] = (),
) -> str:
    """The figure as BVH text: lengths in units of cm_per_unit, rotation channels in order, the joints in still
    without channels (CHANNELS 0), the root without position channels unless root_position (it then stays at
    its OFFSET, ROOT_CM[0])."""
    root_offset = ROOT_CM[0] if not root_position else (0, 0, 0)
    layout = [
        (["Xposition", "Yposition", "Zposition"] if j == 0 and root_position else [])
        + ([] if name in still else [f"{a}rotation" for a in order])
        for j, (name, *_) in enumerate(FIGURE)
    ]
    out = ["HIERARCHY"]

    def nums(v):
        return " ".join(number(x / cm_per_unit) for x in v)

    def joint(j: int, depth: int) -> None:
        name, _, offset, end = FIGURE[j]
        pad = indent * depth
        out.extend(
            [
                f"{pad}{'ROOT' if j == 0 else 'JOINT'} {rename(name)}",
                f"{pad}{{",
                f"{pad}{indent}OFFSET {nums(root_offset if j == 0 else offset)}",
                f"{pad}{indent}CHANNELS {len(layout[j])} {' '.join(layout[j])}".rstrip(),
            ]
        )
        for child in [c for c, f in enumerate(FIGURE) if f[1] == j]:
            joint(child, depth + 1)
        if end is not None:
            out.extend(
                [
                    f"{pad}{indent}End Site",
                    f"{pad}{indent}{{",
                    f"{pad}{indent * 2}OFFSET {nums(end)}",
                    f"{pad}{indent}}}",
                ]
            )
        out.append(f"{pad}}}")

    joint(0, 0)
    out += ["MOTION", f"Frames: {len(ROOT_CM)}", f"Frame Time: {frame_time}"]
    for root, angles in zip(ROOT_CM, ANGLES, strict=True):
        row = []
        for (name, *_), chans in zip(FIGURE, layout, strict=True):
            row += [
                root["XYZ".index(c[0])] / cm_per_unit if c.endswith("position") else angles.get(name, {}).get(c[0], 0.0)
                for c in chans
            ]
        out.append(" ".join(number(float(v)) for v in row))
    return "\n".join(out) + "\n"


def write(tmp_path, text: str, name: str = "take.bvh", newline: str = "\n", prefix: str = ""):
    path = tmp_path / name
    path.write_bytes((prefix + text.replace("\n", newline)).encode("utf-8"))
    return path


def assert_figure(motion, metres_per_cm: float = 0.01, shift_cm=(0, 0, 0)) -> None:
    """FK of motion equals the hand-computed figure (frame 2 shifted by shift_cm, for a root that cannot move)."""
    pose = forward_kinematics(motion)
    shift = np.array([[0, 0, 0], shift_cm], float)[:, None]
    np.testing.assert_allclose(pose.positions, (np.array(JOINTS_CM, float) + shift) * metres_per_cm, atol=1e-9)
    np.testing.assert_allclose(pose.end_positions, (np.array(ENDS_CM, float) + shift) * metres_per_cm, atol=1e-9)


def _lower_keywords(text: str) -> str:
    for word in ("HIERARCHY", "ROOT", "JOINT", "OFFSET", "CHANNELS", "End Site", "MOTION", "Frames:", "Frame Time:"):
        text = text.replace(word, word.lower())
    return text


EXPORTERS = {
    # MotionBuilder / generic: cm, ZXY, tabs
    "motionbuilder": dict(text=figure_bvh()),
    "mixamo": dict(text=figure_bvh(rename=lambda n: f"mixamorig:{n}"), names=tuple(f"mixamorig:{n}" for n in NAMES)),
    # Blender writes metres by default, XYZ order, 24 Hz as 0.041667
    "blender": dict(text=figure_bvh(cm_per_unit=100, order="XYZ", frame_time="0.041667"), fps=24.0),
    # 3ds Max Biped: inches, names with spaces, '.033333' without the leading zero, CRLF
    "3ds max": dict(
        text=figure_bvh(cm_per_unit=2.54, rename=lambda n: f"Bip01 {n}", frame_time=".033333"),
        newline="\r\n",
        names=tuple(f"Bip01 {n}" for n in NAMES),
    ),
    # CMU conversions: ZYX order, 120 Hz as 0.008333
    "cmu conversion": dict(text=figure_bvh(order="ZYX", frame_time="0.008333"), fps=120.0),
    "old mac line ends": dict(text=figure_bvh(), newline="\r"),
    "utf-8 bom": dict(text=figure_bvh(), prefix="\ufeff", newline="\r\n"),
    "scientific notation": dict(text=figure_bvh(number=lambda x: f"{x:.6e}", frame_time="3.333333e-02")),
    "multiple spaces, trailing blanks": dict(
        text=figure_bvh(indent="    ").replace(" ", "  ").replace("\n", " \t\n") + "\n\n  \n"
    ),
    "lowercase keywords": dict(text=_lower_keywords(figure_bvh())),
    "end site in capitals": dict(text=figure_bvh().replace("End Site", "END SITE")),
    "named end sites": dict(text=figure_bvh().replace("End Site", "End Site Toe_end")),
    "joints without channels": dict(text=figure_bvh(still=("Spine", "RightUpLeg"))),
    "channels line left out": dict(text=figure_bvh(still=("Spine",)).replace("CHANNELS 0\n", "")),
    "loose header spacing": dict(
        text=figure_bvh().replace("Frames: 2", "FRAMES:2").replace("Frame Time: ", "Frame Time:\t")
    ),
}


@pytest.mark.parametrize("exporter", EXPORTERS)
def test_bvh_as_exporters_write_it_gives_the_hand_computed_pose(exporter, tmp_path):
    case = EXPORTERS[exporter]
    path = write(tmp_path, case["text"], newline=case.get("newline", "\n"), prefix=case.get("prefix", ""))
    m = read_bvh(path)
    assert m.skeleton.names == case.get("names", NAMES)
    assert m.n_frames == 2 and m.fps == case.get("fps", 30.0), m.notes
    assert_figure(m)
    back = parse_bvh(format_bvh(m))  # names with colons or spaces are written as they were read
    assert back.skeleton.names == m.skeleton.names and back.fps == m.fps
    assert_figure(back)


def test_root_without_position_channels_stays_at_its_offset(tmp_path):
    m = read_bvh(write(tmp_path, figure_bvh(root_position=False)))
    assert m.skeleton.channels[0] == ("Zrotation", "Xrotation", "Yrotation")
    assert_figure(m, shift_cm=(-10, 0, 5))  # frame 2 turns in place instead of moving by (10, 0, -5)


def test_units_auto_takes_the_unit_of_a_human_figure_and_says_so(tmp_path):
    """The 2 m-span figure in m, cm, mm and inches; a child (1 m span) in m and mm; a tall adult with raised
    arms (2.4 m span) in inches, where a child in cm would look the same, so the note names that reading."""
    for cm_per_unit, unit, metres_per_cm in [
        (100, "m", 0.01),
        (1, "cm", 0.01),
        (0.1, "mm", 0.01),
        (2.54, "in", 0.01),
        (200, "m", 0.005),
        (0.2, "mm", 0.005),
        (2.54 / 1.2, "in", 0.012),
    ]:
        path = write(tmp_path, figure_bvh(cm_per_unit=cm_per_unit))
        m = read_bvh(path)
        assert m.notes[0].startswith(f"lengths: {unit} -> m (units='auto': figure span "), m.notes[0]
        assert "load_motion(..., units=)" in m.notes[0]
        assert_figure(m, metres_per_cm)
    assert "as cm it would be 0.945 m" in m.notes[0]
    overridden = read_bvh(path, units="cm")
    assert overridden.notes[0] == "lengths: cm (given) -> m"
    np.testing.assert_allclose(overridden.skeleton.offsets, m.skeleton.offsets / 2.54)


BVH_ERRORS = [
    # (what, edit of the MotionBuilder file, line, words)
    (
        "a frame split over two lines",
        lambda t: t.replace("-5.0 90.0 0.0 0.0 ", "-5.0 90.0\n0.0 0.0 "),
        53,
        ["expected 24 values", "one frame per line", "found 4"],
    ),
    ("more frames than declared", lambda t: t + t.split("\n")[-2] + "\n", 54, ["expected 2 frames", "more data rows"]),
    ("fewer frames than declared", lambda t: t.replace("Frames: 2", "Frames: 3"), 54, ["expected 3 frames", "found 2"]),
    ("Frames: 0", lambda t: t.replace("Frames: 2", "Frames: 0"), 50, ["at least one frame", "'Frames: 0'"]),
    ("a fractional frame count", lambda t: t.replace("Frames: 2", "Frames: 2.0"), 50, ["whole number", "'2.0'"]),
    ("a comma decimal", lambda t: t.replace("95.0", "95,0", 1), 52, ["finite number", "'95,0'"]),
    (
        "a second skeleton",
        lambda t: t.replace("MOTION", "ROOT Prop\n{\nOFFSET 0 0 0\n}\nMOTION"),
        49,
        ["expected 'MOTION'", "'ROOT'", "second skeleton"],
    ),
    (
        "a negative Frame Time",
        lambda t: t.replace("0.0333333", "-0.0333333"),
        51,
        ["Frame Time of 0.0001 to 1 s", "'-0.0333333'", "fps="],
    ),
    (
        "an offset with two numbers",
        lambda t: t.replace("OFFSET 0.0 20.0 0.0", "OFFSET 0.0 20.0"),
        9,
        ["the Z offset", "'CHANNELS'"],
    ),
    (
        "too few channel names",
        lambda t: t.replace(
            "CHANNELS 3 Zrotation Xrotation Yrotation\n\t\tJOINT Head", "CHANNELS 3 Zrotation Xrotation\n\t\tJOINT Head"
        ),
        10,
        ["channel name", "'JOINT'"],
    ),
]


@pytest.mark.parametrize("what, edit, line, words", BVH_ERRORS, ids=[c[0] for c in BVH_ERRORS])
def test_bvh_that_cannot_be_read_unambiguously_is_reported(what, edit, line, words, tmp_path):
    assert_reported(read_bvh, tmp_path / "bad.bvh", edit(figure_bvh(number=lambda x: repr(float(x)))), line, *words)


def test_frame_times_as_printed_give_the_rate_meant():
    from morphlab.stimuli.io.bvh import _rate_from_frame_time

    for token, rate in [
        ("0.008333", 120),
        ("0.0083333", 120),
        (".033333", 30),
        ("0.0416667", 24),
        ("0.0417", 24),
        ("0.04", 25),
        ("0.01", 100),
        ("1.666667e-02", 60),
        ("0.00416667", 240),
    ]:
        assert _rate_from_frame_time(token)[0] == rate, token
    # precise or coarse times keep their own rate
    for token in ("0.0123", "0.033", "0.008340000"):
        assert _rate_from_frame_time(token)[0] == pytest.approx(1 / float(token)), token
    assert _rate_from_frame_time("0.033")[1] == (
        "rate: 30.303 Hz (Frame Time 0.033 s; if 30 Hz was meant, read it with load_motion(..., fps=30))"
    )


# ---------------------------------------------------------------- ASF / AMC

# two bones on the root: lhipjoint (no dof) 2 units along +x, lfemur 9 units down from its end; 'length 0.45':
# lengths are raw / 0.45 inches. Rotations are hand-computed below.
CMU_ASF = """# AST/ASF file generated using VICON BodyLanguage
# -----------------------------------------------
:version 1.10
:name VICON
:units
  mass 1.0
  length 0.45
  angle deg
:documentation
   .ast/.asf automatically generated from VICON data using
   VICON BodyBuilder and BodyLanguage model FoxedUp or BRILLIANT.MOD
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name lhipjoint
     direction 1 0 0
     length 2
     axis 0 0 0  XYZ
  end
  begin
     id 2
     name lfemur
     direction 0 -1 0
     length 9
     axis 0 0 20  XYZ
    dof rx ry rz
    limits (-160.0 20.0)
           (-70.0 70.0)
           (-60.0 70.0)
  end
:hierarchy
  begin
    root lhipjoint
    lhipjoint lfemur
  end
"""
# frame 1: root at (1, 2, 3), lfemur rx 90; frame 2: root turned rz 90, lfemur straight
CMU_AMC = """#!OML:ASF H:\\Capture day 1\\Session 1\\male.ASF
:FULLY-SPECIFIED
:DEGREES
1
root 1 2 3 0 0 0
lfemur 90 0 0
2
root 1 2 3 0 0 90
lfemur 0 0 0
"""
S20, C20 = np.sin(np.radians(20)), np.cos(np.radians(20))
# joints root, lhipjoint, lfemur and the lfemur end, in raw units. Frame 1: W = C Rx(90) C^-1 with C = Rz(20) takes
# the direction (0, -1, 0) to (-S20 C20, -S20^2, -C20); frame 2: Rz(90) takes (2, 0, 0) to (0, 2, 0), (0, -9, 0) to
# (9, 0, 0)
AMC_JOINTS = [[(1, 2, 3), (1, 2, 3), (3, 2, 3)], [(1, 2, 3), (1, 2, 3), (1, 4, 3)]]
AMC_ENDS = [[(3 - 9 * S20 * C20, 2 - 9 * S20**2, 3 - 9 * C20)], [(10, 4, 3)]]


def assert_amc_figure(motion, metres_per_raw: float) -> None:
    pose = forward_kinematics(motion)
    np.testing.assert_allclose(pose.positions, np.array(AMC_JOINTS) * metres_per_raw, atol=1e-12)
    np.testing.assert_allclose(pose.end_positions, np.array(AMC_ENDS) * metres_per_raw, atol=1e-12)


CMU_METRES = 0.0254 / 0.45
AMC_VARIANTS = {
    # (ASF edit, AMC edit, metres per raw unit)
    "cmu": (str, str, CMU_METRES),
    "frames numbered from 0": (str, lambda t: t.replace("\n1\n", "\n0\n").replace("\n2\n", "\n1\n"), CMU_METRES),
    "zero-dof bone listed without values": (str, lambda t: t.replace("lfemur", "lhipjoint\nlfemur"), CMU_METRES),
    "root order with rotations first": (
        lambda t: t.replace("order TX TY TZ RX RY RZ", "order RX RY RZ TX TY TZ"),
        lambda t: t.replace("1 2 3 0 0 0", "0 0 0 1 2 3").replace("1 2 3 0 0 90", "0 0 90 1 2 3"),
        CMU_METRES,
    ),
    "AMC in radians": (str, lambda t: t.replace(":DEGREES", ":RADIANS").replace(" 90", f" {np.pi / 2!r}"), CMU_METRES),
    "ASF in radians, AMC without a unit": (
        lambda t: t.replace("angle deg", "angle rad").replace("0 0 20  XYZ", f"0 0 {float(np.radians(20))!r} XYZ"),
        lambda t: t.replace(":DEGREES\n", "").replace(" 90", f" {np.pi / 2!r}"),
        CMU_METRES,
    ),
    # all lengths x 100, in mm: 'auto' must see a 1.1 m figure
    "units on one line, length 1, millimetres": (
        lambda t: (
            t.replace(":units\n  mass 1.0\n  length 0.45\n  angle deg", ":units length 1 angle deg")
            .replace("length 2\n", "length 200\n")
            .replace("length 9\n", "length 900\n")
        ),
        lambda t: t.replace("root 1 2 3", "root 100 200 300"),
        0.1,
    ),
    "CRLF and a byte-order mark": (lambda t: "\ufeff" + t.replace("\n", "\r\n"),) * 2 + (CMU_METRES,),
}


@pytest.mark.parametrize("variant", AMC_VARIANTS)
def test_asf_amc_variants_give_the_hand_computed_pose(variant, tmp_path):
    edit_asf, edit_amc, metres_per_raw = AMC_VARIANTS[variant]
    (tmp_path / "07.asf").write_bytes(edit_asf(CMU_ASF).encode())
    (tmp_path / "07_01.amc").write_bytes(edit_amc(CMU_AMC).encode())
    m = load_motion(tmp_path / "07_01.amc")  # finds 07.asf by the subject prefix
    assert m.n_frames == 2 and m.fps == 120.0 and m.skeleton.names == ("root", "lhipjoint", "lfemur")
    unit = "in" if metres_per_raw == CMU_METRES else "mm"
    assert m.notes[0].startswith(f"lengths: {unit} -> m"), m.notes[0]
    assert_amc_figure(m, metres_per_raw)


AMC_ERRORS = [
    (
        "a bone with dofs missing from a frame",
        lambda t: t.replace("lfemur 0 0 0\n", ""),
        7,
        ["frame 2 lacks bones: lfemur"],
    ),
    ("a bone the ASF does not have", lambda t: t.replace("lfemur 90", "rfemur 90"), 6, ["unknown bone 'rfemur'"]),
    (
        "values for a zero-dof bone",
        lambda t: t.replace("lfemur 90", "lhipjoint 1\nlfemur 90"),
        6,
        ["expected 0 values for 'lhipjoint'", "found 1"],
    ),
    ("frames out of order", lambda t: t.replace("\n2\n", "\n4\n"), 7, ["expected frame number 2", "found 4"]),
]


@pytest.mark.parametrize("what, edit, line, words", AMC_ERRORS, ids=[c[0] for c in AMC_ERRORS])
def test_amc_errors_name_the_line(what, edit, line, words, tmp_path):
    asf = parse_asf(CMU_ASF)
    assert_reported(lambda path: read_amc(path, asf), tmp_path / "bad.amc", edit(CMU_AMC), line, *words)


ASF_ERRORS = [
    ("an angle unit it does not know", lambda t: t.replace("angle deg", "angle grad"), 8, ["deg or rad", "'grad'"]),
    ("a length multiplier of zero", lambda t: t.replace("length 0.45", "length 0"), 7, ["positive length multiplier"]),
    ("a bone without direction", lambda t: t.replace("     direction 0 -1 0\n", ""), 25, ["'direction'"]),
    ("a zero direction", lambda t: t.replace("direction 0 -1 0", "direction 0 0 0"), 28, ["non-zero direction"]),
    (
        "a root order with a bone dof",
        lambda t: t.replace("TX TY TZ RX RY RZ", "TX TY TZ RX RY L"),
        13,
        ["root order", "'TX TY TZ RX RY L'"],
    ),
    (
        "a bone name used twice",
        lambda t: t.replace("name lfemur", "name lhipjoint"),
        25,
        ["found 'lhipjoint'", "earlier bone"],
    ),
    ("a bone named root", lambda t: t.replace("name lfemur", "name root"), 25, ["found 'root'", "the root's name"]),
]


@pytest.mark.parametrize("what, edit, line, words", ASF_ERRORS, ids=[c[0] for c in ASF_ERRORS])
def test_asf_errors_name_the_line(what, edit, line, words, tmp_path):
    assert_reported(read_asf, tmp_path / "bad.asf", edit(CMU_ASF), line, *words)


def test_asf_words_for_units_are_read_leniently():
    spelled = CMU_ASF.replace("angle deg", "angle degrees")
    assert parse_asf(spelled).angle_unit == "deg"
    radians = parse_asf(CMU_ASF.replace("angle deg", "angle Radians"))
    np.testing.assert_allclose(radians.bone("lfemur").axis, [0, 0, np.degrees(20)])


def test_amc_of_a_skeleton_without_dofs_still_counts_its_frames():
    still = CMU_ASF.replace("order TX TY TZ RX RY RZ", "order")
    still = still[: still.index("    dof rx")] + still[still.index("  end\n:hierarchy") :]  # lfemur's dof and limits
    m = parse_amc("1\n2\nlhipjoint\n3\n", parse_asf(still))
    assert m.n_frames == 3
    np.testing.assert_allclose(forward_kinematics(m).positions[:, 2], [[2 * CMU_METRES, 0, 0]] * 3, atol=1e-12)
