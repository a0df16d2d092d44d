"""BVH (Biovision hierarchy) reader and writer.

Reading: any channel order per joint (kept in Skeleton.channels), position channels on any joint
(they replace the offset on their axes; non-root ones go to Motion.joint_translations), joints with
no channels, end sites (named or not). Lenient where a file is still unambiguous: CRLF or CR line
ends, a UTF-8 byte-order mark, keywords in any case, any blanks ('Frames:12'), names with spaces or
colons (3ds Max 'Bip01 Pelvis', Mixamo 'mixamorig:Hips'). Strict where it is not: a frame split over
lines, more or fewer rows than 'Frames:', a second ROOT each raise MotionFormatError with the line.
Euler channels are intrinsic rotations in channel order, in degrees (BVH's convention, e.g.
'Zrotation Xrotation Yrotation' = scipy's from_euler('ZXY', ...)). Axes are kept as stored: BVH is
Y up; offsets that point along Z (the Hachaj files) are read as they are. Lengths go to metres by
units= ('auto' by figure size, see stimuli.io.units).

Writing: write_bvh puts any Motion into a file Blender or 3ds Max opens, in centimetres by default
(the common BVH unit; BVH has no field to say so). Reading it back with units='cm' (or 'auto' for a
human-sized figure) returns the same motion: positions to the last bit or so, rotations as the same
rotations (the Euler angles themselves may differ by 360 degrees or take the other Euler solution),
the rate exactly. Joints go depth-first, each with its skeleton channel layout where that layout can
hold the motion, otherwise with full XYZ position / ZXY rotation channels. Numbers are written with
repr(), the shortest text that reads back as the same float.
"""

from __future__ import annotations

import io
import re
import warnings
from decimal import Decimal
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from morphlab.errors import ArgumentError
from morphlab.output import write_text
from morphlab.stimuli.core.motion import (
    MAX_FPS,
    MIN_FPS,
    Motion,
    MotionFormatError,
    Skeleton,
    check_rate,
    check_samples,
    rate_problem,
)
from morphlab.stimuli.core.quaternion import AXES, euler_to_quat
from morphlab.stimuli.io.text import finite, normalise, read_text
from morphlab.stimuli.io.units import METRES_PER_UNIT, check_units, resolve_units

_CHANNEL_NAMES = {f"{a}{kind}".lower(): f"{a}{kind}" for kind in ("position", "rotation") for a in AXES}
_FULL_POSITION = ("Xposition", "Yposition", "Zposition")
_FULL_ROTATION = ("Zrotation", "Xrotation", "Yrotation")


# ---------------------------------------------------------------- reading


def read_bvh(path: str | Path, units: str = "auto", fps: float | None = None) -> Motion:
    """Read a BVH file into a Motion (metres, Y up); see the module docstring for the conventions.

    Parameters
    ----------
    path : str or Path
        The BVH file.
    units : {'auto', 'm', 'cm', 'mm', 'in'}
        The file's length unit; 'auto' decides by the figure's size (the rule is in ``io.units``).
    fps : float, optional
        Overrides the file's Frame Time (Hz).

    Returns
    -------
    Motion
        Root positions (F, 3) and local rotations (F, J, 4) in the file's joint order; see ``load_motion``
        for an example.
    """
    path = Path(path)
    text = read_text(path)
    return parse_bvh(text, source=path, units=units, fps=fps, name=path.stem)


def parse_bvh(
    text: str, source: str | Path = "<bvh>", units: str = "auto", fps: float | None = None, name: str = ""
) -> Motion:
    """Parse BVH text (read_bvh without the file); errors name source and line."""
    if fps is not None:
        check_rate(fps, "read_bvh", "fps", ArgumentError)
    check_units(units, "read_bvh")
    text = normalise(text)
    lines = text.split("\n")
    motion_line = next((i for i, line in enumerate(lines) if line.strip().upper() == "MOTION"), None)
    if motion_line is None:
        raise MotionFormatError(source, len(lines), "expected a 'MOTION' line after the hierarchy, found none")
    skeleton, end_of_hierarchy = _parse_hierarchy(lines[:motion_line], source)
    if end_of_hierarchy is not None:
        tok, line = end_of_hierarchy
        second_root = " (a second skeleton: one per file is supported)" if tok.upper() == "ROOT" else ""
        raise MotionFormatError(
            source, line, f"expected 'MOTION' after the root's closing '}}', found {tok!r}{second_root}"
        )
    n_frames, frame_time, time_line, data_start = _parse_motion_header(lines, motion_line, source, fps is None)
    n_channels = sum(len(c) for c in skeleton.channels)
    if n_channels == 0:
        raise MotionFormatError(source, motion_line + 1, "expected at least one channel in the hierarchy, found none")
    data = _parse_frames(text, lines, data_start, n_frames, n_channels, source)

    scale, unit_note = resolve_units(units, skeleton, source)
    if fps is None:
        fps, rate_note = _rate_from_frame_time(frame_time)
        check_rate(fps, source, time_line)
    else:
        rate_note = f"rate: {fps:g} Hz (given; the file's Frame Time: {frame_time})"
    root, rotations, translations = _channels_to_motion(data, skeleton, scale)
    notes = (unit_note, "axes: Y up as stored (BVH convention), not reoriented", rate_note)
    motion = Motion(
        skeleton.scaled(scale), root, rotations, float(fps), joint_translations=translations, name=name, notes=notes
    )
    check_samples(motion, source)
    return motion


def _rate_from_frame_time(token: str) -> tuple[float, str]:
    """Rate in Hz from the Frame Time as written.

    Exporters print 1/rate with a few digits (0.0333333, CMU's 0.008333 for 120 Hz, 0.0417 for 24 Hz): an
    integer rate is taken when 1/rate lies within one unit of the last printed digit and within 0.1 %;
    a precise or coarse time (0.0123) keeps its own rate.
    """
    frame_time = float(token)
    rate, whole = 1.0 / frame_time, round(1.0 / frame_time)
    exponent = Decimal(token).as_tuple().exponent  # a letter only for NaN and infinities, never printed as whole
    printed = whole >= 1 and isinstance(exponent, int) and abs(frame_time - 1.0 / whole) <= 10.0**exponent
    if printed and abs(frame_time * whole - 1.0) < 1e-3:
        return float(whole), f"rate: {whole} Hz (Frame Time {token} s, rounded as printed)"
    hint = f"; if {whole} Hz was meant, read it with load_motion(..., fps={whole})" if printed else ""
    return rate, f"rate: {rate:g} Hz (Frame Time {token} s{hint})"


class _Tokens:
    """Whitespace tokens of the hierarchy with their line numbers; braces are tokens of their own."""

    def __init__(self, lines: list[str], source):
        self.items = [
            (tok, i) for i, line in enumerate(lines, 1) for tok in line.replace("{", " { ").replace("}", " } ").split()
        ]
        self.pos, self.source = 0, source
        self.last_line = max(len(lines), 1)

    def peek(self) -> str | None:
        return self.items[self.pos][0] if self.pos < len(self.items) else None

    def next(self, expected: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            raise MotionFormatError(
                self.source,
                self.last_line + 1,
                f"expected {expected}, found the end of the hierarchy (truncated file?)",
            )
        self.pos += 1
        return self.items[self.pos - 1]

    def keyword(self, word: str) -> int:
        tok, line = self.next(f"'{word}'")
        if tok.upper() != word.upper():
            raise MotionFormatError(self.source, line, f"expected '{word}', found {tok!r}")
        return line

    def name(self, what: str) -> tuple[str, int]:
        """Tokens up to the next '{' joined by spaces (some exporters put spaces in names)."""
        parts: list[tuple[str, int]] = []  # (token, line)
        while self.peek() not in ("{", "}", None):
            parts.append(self.next(what))
        if not parts:
            tok, line = self.next(what)
            raise MotionFormatError(self.source, line, f"expected {what}, found {tok!r}")
        return " ".join(tok for tok, _ in parts), parts[-1][1]

    def number(self, what: str) -> float:
        tok, line = self.next(what)
        value = finite(tok)
        if value is None:
            raise MotionFormatError(self.source, line, f"expected {what} (a finite number), found {tok!r}")
        return value

    def offset(self) -> np.ndarray:
        self.keyword("OFFSET")
        return np.array([self.number(f"the {a} offset") for a in AXES])

    def channels(self) -> tuple[str, ...]:
        line = self.keyword("CHANNELS")
        tok, line = self.next("the channel count")
        if not tok.isdecimal() or int(tok) > 6:
            raise MotionFormatError(self.source, line, f"expected a channel count 0-6, found {tok!r}")
        names = []
        for _ in range(int(tok)):
            tok, line = self.next("a channel name")
            canonical = _CHANNEL_NAMES.get(tok.lower())
            if canonical is None:
                raise MotionFormatError(
                    self.source, line, f"expected a channel name (Xposition ... Zrotation), found {tok!r}"
                )
            if canonical in names:
                raise MotionFormatError(self.source, line, f"channel {canonical} appears twice in one joint")
            names.append(canonical)
        return tuple(names)


def _parse_hierarchy(lines: list[str], source) -> tuple[Skeleton, tuple[str, int] | None]:
    """The skeleton in file units (joints depth-first) and the first token after the root's '}', if any."""
    toks = _Tokens(lines, source)
    toks.keyword("HIERARCHY")
    toks.keyword("ROOT")
    names, parents, offsets, channels, end_parents, end_offsets = [], [], [], [], [], []
    stack: list[int] = []

    def open_joint(parent: int) -> None:
        name, line = toks.name("a joint name")
        if name in names:
            raise MotionFormatError(source, line, f"joint name {name!r} used twice")
        toks.keyword("{")
        offset = toks.offset()
        names.append(name)
        parents.append(parent)
        offsets.append(offset)
        channels.append(toks.channels() if (toks.peek() or "").upper() == "CHANNELS" else ())
        stack.append(len(names) - 1)

    open_joint(-1)
    while stack:
        tok, line = toks.next("'JOINT', 'End Site' or '}'")
        word = tok.upper()
        if word == "JOINT":
            open_joint(stack[-1])
        elif word == "END":
            toks.keyword("Site")
            if toks.peek() not in ("{", None):
                toks.name("'{'")  # some exporters name their end sites; the name is not kept
            toks.keyword("{")
            end_offsets.append(toks.offset())
            end_parents.append(stack[-1])
            toks.keyword("}")
        elif word == "}":
            stack.pop()
        else:
            raise MotionFormatError(source, line, f"expected 'JOINT', 'End Site' or '}}', found {tok!r}")
    rest = toks.items[toks.pos] if toks.pos < len(toks.items) else None
    skeleton = Skeleton(
        tuple(names),
        np.array(parents),
        np.array(offsets),
        np.array(end_parents, dtype=int),
        np.array(end_offsets).reshape(-1, 3),
        tuple(channels),
    )
    return skeleton, rest


_FRAMES = re.compile(r"frames\s*:\s*(\S*)", re.IGNORECASE)
_FRAME_TIME = re.compile(r"frame\s+time\s*:\s*(\S*)", re.IGNORECASE)


def _parse_motion_header(lines: list[str], motion_line: int, source, need_time: bool) -> tuple[int, str, int, int]:
    """(Frames, the Frame Time as written, its line, index of the first data line) from the lines after 'MOTION'.

    Spacing and case are free ('frames:12', 'Frame Time:\t.0083'). need_time False (a rate was given): a Frame
    Time of 0 or none readable is let through. A Frame Time must give a rate of MIN_FPS to MAX_FPS.
    """
    i = motion_line + 1

    def next_header(pattern: re.Pattern, expected: str) -> tuple[str, int]:
        nonlocal i
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise MotionFormatError(source, len(lines), f"expected {expected}, found the end of the file")
        i += 1
        found = pattern.fullmatch(lines[i - 1].strip())
        if found is None:
            raise MotionFormatError(source, i, f"expected {expected}, found {lines[i - 1].strip()!r}")
        return found.group(1), i

    count, line = next_header(_FRAMES, "'Frames: <count>'")
    if not count.isdecimal() or not count.isascii():
        raise MotionFormatError(source, line, f"expected 'Frames: <count>' (a whole number), found {count!r}")
    if int(count) < 1:
        raise MotionFormatError(
            source, line, f"expected at least one frame, found 'Frames: {count}' (a skeleton without motion)"
        )
    frame_time, line = next_header(_FRAME_TIME, "'Frame Time: <seconds>'")
    seconds = finite(frame_time)
    if need_time and not (seconds is not None and seconds > 0 and rate_problem(1.0 / seconds) is None):
        raise MotionFormatError(
            source,
            line,
            f"expected a Frame Time of {1 / MAX_FPS:g} to {1 / MIN_FPS:g} s ({MIN_FPS:g} Hz to {MAX_FPS:g} Hz), "
            f"found {frame_time!r} (a file without one can be read with load_motion(..., fps=))",
        )
    return int(count), frame_time, line, i


def _parse_frames(text: str, lines: list[str], start: int, n_frames: int, n_channels: int, source) -> np.ndarray:
    """(Frames, channels) values: one numpy parse of the whole block; a line-by-line pass only to explain errors."""
    block = text.split("\n", start)[-1] if start < len(lines) else ""
    data = None
    if block.strip():
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                data = np.loadtxt(io.StringIO(block), comments=None, ndmin=2, dtype=float)
        except ValueError:
            data = None
    if data is not None and data.shape == (n_frames, n_channels) and np.isfinite(data).all():
        return data
    _explain_frames(lines, start, n_frames, n_channels, source)
    raise MotionFormatError(
        source, start + 1, f"expected {n_frames} rows of {n_channels} numbers, found rows numpy cannot read"
    )


def _explain_frames(lines: list[str], start: int, n_frames: int, n_channels: int, source) -> None:
    """Raise the error for the first bad data line (only called once the fast parse has failed)."""
    rows = 0
    for i in range(start, len(lines)):
        toks = lines[i].split()
        if not toks:
            continue
        rows += 1
        if rows > n_frames:
            raise MotionFormatError(source, i + 1, f"expected {n_frames} frames (Frames:), found more data rows")
        if len(toks) != n_channels:
            raise MotionFormatError(
                source,
                i + 1,
                f"expected {n_channels} values (the sum of CHANNELS; one frame per line), found {len(toks)}",
            )
        bad = next((tok for tok in toks if finite(tok) is None), None)
        if bad is not None:
            raise MotionFormatError(source, i + 1, f"expected a finite number, found {bad!r}")
    if rows < n_frames:
        raise MotionFormatError(
            source, len(lines), f"expected {n_frames} frames (Frames:), found {rows} (truncated file?)"
        )


def _channels_to_motion(data: np.ndarray, skeleton: Skeleton, scale: float):
    """Root positions, local rotations and (if any non-root joint has position channels) joint translations."""
    f, n = len(data), skeleton.n_joints
    animated = any(name.endswith("position") for chans in skeleton.channels[1:] for name in chans)
    kept = n if animated else 1  # without position channels below the root only its row is needed
    translations = np.broadcast_to(skeleton.offsets[:kept] * scale, (f, kept, 3)).copy()
    rotations = np.zeros((f, n, 4))
    rotations[..., 3] = 1.0
    groups: dict[str, tuple[list[int], list[list[int]]]] = {}
    column = 0
    for j, chans in enumerate(skeleton.channels):
        order, cols = "", []
        for c, name in enumerate(chans):
            if name.endswith("position"):
                translations[:, j, AXES.index(name[0])] = data[:, column + c] * scale
            else:
                order += name[0]
                cols.append(column + c)
        if order:
            joints, columns = groups.setdefault(order, ([], []))
            joints.append(j)
            columns.append(cols)
        column += len(chans)
    for order, (joints, columns) in groups.items():
        rotations[:, joints] = euler_to_quat(data[:, np.array(columns)], order)
    return translations[:, 0].copy(), rotations, translations if animated else None


# ---------------------------------------------------------------- writing


def write_bvh(motion: Motion, path: str | Path, units: str = "cm") -> None:
    """Write motion as BVH with lengths in units ('cm' default, or 'm', 'mm', 'in'); read back with the same units.

    The file is written atomically (a temporary file renamed over path): a killed process leaves the old file or
    the new one, never a truncated one. Bad arguments raise morphlab.errors.ArgumentError.

    Parameters
    ----------
    motion : Motion
        Any motion; joints keep their channel order (``Skeleton.channels``).
    path : str or Path
        The file to write.
    units : {'cm', 'm', 'mm', 'in'}
        Length unit of the file.

    Examples
    --------
    See ``load_motion``.
    """
    if not isinstance(path, (str, Path)) or not str(path).strip():
        raise ArgumentError("write_bvh", "path", f"expected a file path, found {type(path).__name__} {path!r}")
    write_text(path, format_bvh(motion, units, "write_bvh"))


def format_bvh(motion: Motion, units: str = "cm", function: str = "format_bvh") -> str:
    """BVH text of motion (see write_bvh)."""
    if not isinstance(motion, Motion):
        raise ArgumentError(function, "motion", f"expected a skeletal Motion, found {type(motion).__name__}")
    if units not in METRES_PER_UNIT:
        raise ArgumentError(function, "units", f"expected one of {', '.join(METRES_PER_UNIT)}, found {units!r}")
    sk = motion.skeleton
    # the reader joins a name's words by single spaces (3ds Max 'Bip01 L Thigh'); other names would not read back
    bad = [n for n in sk.names if " ".join(n.split()) != n or not n or "{" in n or "}" in n]
    if bad:
        raise ArgumentError(
            function, "motion", f"expected BVH joint names of words separated by single spaces, no braces: {bad}"
        )
    problem = rate_problem(motion.fps)
    if problem:
        raise ArgumentError(function, "motion.fps", problem)
    check_samples(motion, f"{function} motion {motion.name!r}")  # the reader would refuse the file
    per_unit = METRES_PER_UNIT[units]
    order = _depth_first(sk)
    translations = motion.local_translations()
    columns, layouts = [], {}
    for j in order:
        layout, values = _joint_channels(
            sk.channels[j], translations[:, j] / per_unit, sk.offsets[j] / per_unit, motion.rotations[:, j]
        )
        layouts[j] = layout
        columns.append(values)
    out = ["HIERARCHY"]
    _write_hierarchy(sk, layouts, per_unit, out)
    out += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {1.0 / motion.fps!r}"]
    data = np.concatenate(columns, axis=1)
    out += [" ".join(map(repr, row)) for row in data.tolist()]
    return "\n".join(out) + "\n"


def _depth_first(sk: Skeleton) -> list[int]:
    children: list[list[int]] = [[] for _ in range(sk.n_joints)]
    for j in range(1, sk.n_joints):
        children[sk.parents[j]].append(j)
    order, stack = [], [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    return order


def _write_hierarchy(sk: Skeleton, layouts: dict, per_unit: float, out: list[str]) -> None:
    """The joints depth-first, as _depth_first orders them; a stack instead of recursion, so any depth works."""
    children: list[list[int]] = [[] for _ in range(sk.n_joints)]
    for j in range(1, sk.n_joints):
        children[sk.parents[j]].append(j)
    ends: list[list[int]] = [[] for _ in range(sk.n_joints)]
    for e, p in enumerate(sk.end_parents):
        ends[p].append(e)
    stack: list[tuple[int, int, bool]] = [(0, 0, False)]  # (joint, depth, its children are written)
    while stack:
        j, depth, closing = stack.pop()
        pad = "\t" * depth
        if closing:
            for e in ends[j]:
                out += [
                    f"{pad}\tEnd Site",
                    f"{pad}\t{{",
                    f"{pad}\t\tOFFSET {_numbers(sk.end_offsets[e] / per_unit)}",
                    f"{pad}\t}}",
                ]
            out.append(f"{pad}}}")
            continue
        out += [
            f"{pad}{'ROOT' if j == 0 else 'JOINT'} {sk.names[j]}",
            f"{pad}{{",
            f"{pad}\tOFFSET {_numbers(sk.offsets[j] / per_unit)}",
            f"{pad}\tCHANNELS {len(layouts[j])}{''.join(' ' + c for c in layouts[j])}",
        ]
        stack.append((j, depth, True))
        stack.extend((c, depth + 1, False) for c in reversed(children[j]))


def _numbers(v: np.ndarray) -> str:
    return " ".join(map(repr, v.tolist()))


def _joint_channels(
    layout: tuple[str, ...], translation: np.ndarray, offset: np.ndarray, quats: np.ndarray
) -> tuple[tuple[str, ...], np.ndarray]:
    """The joint's channel layout (the given one if it can hold the motion) and its (F, channels) values."""
    positions = tuple(c for c in layout if c.endswith("position"))
    rotations = tuple(c for c in layout if c.endswith("rotation"))
    fixed = [a for a in range(3) if AXES[a] + "position" not in positions]
    if fixed and not np.allclose(translation[:, fixed], offset[fixed], rtol=0, atol=1e-9 * (1 + np.abs(offset).max())):
        positions = layout = _FULL_POSITION + rotations  # positions first, as BVH files have them
    angles = _euler_angles(quats, "".join(c[0] for c in rotations))
    if angles is None:
        rotations = _FULL_ROTATION
        layout = positions + rotations
        angles = _euler(quats, "".join(c[0] for c in rotations))
    values = [
        translation[:, AXES.index(c[0])] if c.endswith("position") else angles[:, rotations.index(c)] for c in layout
    ]
    return layout, np.stack(values, axis=1) if values else np.zeros((len(quats), 0))


def _euler(quats: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler angles (F, 3) in degrees, in ``order`` and then the axes it lacks."""
    full = order + "".join(a for a in "ZXY" if a not in order)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gimbal lock: scipy still returns angles that give the rotation
        # scipy-stubs takes the order as a literal of the 24 axis sequences; this one is built at run time
        return Rotation.from_quat(quats).as_euler(full, degrees=True)  # type: ignore[call-overload]


def _euler_angles(quats: np.ndarray, order: str) -> np.ndarray | None:
    """Intrinsic Euler angles (F, len(order)) in degrees, or None if rotations need axes outside order."""
    angles = _euler(quats, order)
    if len(order) < 3 and not np.allclose(angles[:, len(order) :], 0.0, atol=1e-9):
        return None
    return angles[:, : len(order)]
