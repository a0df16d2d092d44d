"""Acclaim ASF (skeleton) and AMC (motion) reader, as the CMU database uses them.

ASF conventions followed (Acclaim spec 1.10 and VICON's notes on it):
- `:units length k`: file lengths are k times the local unit, which CMU's files take as inches, so
  metres = value / k * 0.0254 (units='in', what 'auto' picks for CMU; pass units= to override the
  local unit). `angle deg|rad` applies to axis, orientation and limits; an AMC's `:DEGREES` or
  `:RADIANS` header sets the unit of its values (else the ASF's).
- A bone's `axis a b c ORDER` gives its local frame C = rotation about fixed axes in ORDER (XYZ:
  first X, then Y, then Z, i.e. Rz*Ry*Rx); AMC rotation values M likewise rotate about fixed axes
  in `dof` order. The bone's world rotation is W = W_parent * C * M * C^-1 (the usual ASF formula;
  the root uses its `orientation`/`axis` as C and its `order`).
- Each bone becomes one joint placed at the bone's start: its offset from the parent joint is the
  parent bone's direction * length (zero for bones on the root), leaf bones end in an end site.
- Translation dofs: the root's tx ty tz are world positions (added to `position`); a bone's tx ty tz
  move it in its C frame, and `l` lengthens it along its direction (both become joint translations).
- Axes: Y up, as CMU records (nothing reoriented).
- Lenient where unambiguous: CRLF/CR line ends, a byte-order mark, `:units` pairs on one line,
  `degrees`/`radians` spelt out, AMC frames numbered from any start, zero-dof bones left out of
  frames or listed bare, bones in any order within a frame. A bone with dofs missing from a frame,
  an unknown bone or a wrong value count raises MotionFormatError with the line.
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from morphlab.errors import ArgumentError
from morphlab.stimuli.core.motion import Motion, MotionFormatError, Skeleton, check_rate, check_samples
from morphlab.stimuli.core.quaternion import euler_to_quat, quat_conj, quat_mul
from morphlab.stimuli.io.text import finite, normalise, read_text
from morphlab.stimuli.io.units import check_units, resolve_units

DEFAULT_FPS = 120.0  # CMU's capture rate; AMC files store none
DOFS = ("rx", "ry", "rz", "tx", "ty", "tz", "l")
_ROOT_DOFS = ("tx", "ty", "tz", "rx", "ry", "rz")
_ANGLE_UNITS = {"deg": "deg", "degree": "deg", "degrees": "deg", "rad": "rad", "radian": "rad", "radians": "rad"}
_INFINITE = {"inf": np.inf, "+inf": np.inf, "-inf": -np.inf}  # open joint limits


@dataclass(frozen=True, eq=False)
class AsfBone:
    """One ASF bone. direction is a unit vector in the ASF's rest frame; lengths in metres, angles in degrees."""

    name: str
    parent: str  # 'root' for bones on the root
    direction: np.ndarray  # (3,)
    length: float  # metres
    axis: np.ndarray  # (3,) degrees, rotations about fixed axes in axis_order
    axis_order: str  # e.g. 'XYZ'
    dof: tuple[str, ...]  # AMC value order, e.g. ('rx', 'rz')
    limits: np.ndarray  # (len(dof), 2) min, max: degrees for rx ry rz, metres for tx ty tz l; +-inf open


@dataclass(frozen=True, eq=False)
class AsfSkeleton:
    """An ASF file: its bones with dofs and joint limits, and the joint Skeleton that Motions use.

    skeleton has joint 0 'root' and one joint per bone in depth-first order (see the module docstring).
    """

    name: str
    bones: tuple[AsfBone, ...]  # depth-first, parents first
    root_order: tuple[str, ...]  # AMC value order of the root, e.g. ('tx', 'ty', 'tz', 'rx', 'ry', 'rz')
    root_axis_order: str
    root_position: np.ndarray  # (3,) metres
    root_orientation: np.ndarray  # (3,) degrees
    angle_unit: str  # 'deg' or 'rad', as the ASF states it
    metres_per_unit: float  # metres per raw file length unit
    skeleton: Skeleton
    source: str = ""
    notes: tuple[str, ...] = ()

    def bone(self, name: str) -> AsfBone:
        for b in self.bones:
            if b.name == name:
                return b
        raise KeyError(f"ASF {self.source} has no bone {name!r}")

    def joint_limits(self) -> dict[str, dict[str, tuple[float, float]]]:
        """{bone: {dof: (min, max)}} for bones with dofs (degrees / metres)."""
        return {
            b.name: {d: (float(lo), float(hi)) for d, (lo, hi) in zip(b.dof, b.limits, strict=True)}
            for b in self.bones
            if b.dof
        }


# ---------------------------------------------------------------- ASF


def read_asf(path: str | Path, units: str = "auto") -> AsfSkeleton:
    """Read an ASF skeleton (metres, degrees). units: the local unit behind `:units length` ('in' for CMU)."""
    check_units(units, "read_asf")
    path = Path(path)
    return parse_asf(read_text(path), source=path, units=units)


def _asf_lines(text: str) -> list[tuple[int, list[str]]]:
    """(line number, tokens) of non-empty lines; '#' starts a comment, commas and parentheses are blanks."""
    out = []
    for i, line in enumerate(text.split("\n"), 1):
        toks = re.sub(r"[(),]", " ", line.split("#", 1)[0]).split()
        if toks:
            out.append((i, toks))
    return out


def _float(tok: str, source, line: int | None, what: str, allow_inf: bool = False) -> float:
    value = finite(tok)
    if value is None and allow_inf:
        value = _INFINITE.get(tok.lower())
    if value is None:
        raise MotionFormatError(source, line, f"expected {what} (a finite number), found {tok!r}")
    return value


def _floats(toks: list[str], n: int, source, line: int | None, what: str) -> np.ndarray:
    if len(toks) < n:
        raise MotionFormatError(source, line, f"expected {n} numbers for {what}, found {len(toks)}")
    return np.array([_float(t, source, line, what) for t in toks[:n]])


def _axis_order(tok: str, source, line: int | None) -> str:
    order = tok.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise MotionFormatError(source, line, f"expected an axis order such as XYZ, found {tok!r}")
    return order


def parse_asf(text: str, source: str | Path = "<asf>", units: str = "auto") -> AsfSkeleton:
    """Parse ASF text (read_asf without the file)."""
    with np.errstate(over="ignore", invalid="ignore"):  # overflow is caught as non-finite values below
        return _parse_asf(text, source, units)


def _parse_asf(text: str, source, units: str) -> AsfSkeleton:
    lines = _asf_lines(normalise(text))
    sections: dict[str, list[tuple[int, list[str]]]] = {}
    current = None
    for line, toks in lines:
        if toks[0].startswith(":"):
            current = toks[0].lower()
            sections.setdefault(current, []).append((line, toks[1:]))
        elif current is None:
            raise MotionFormatError(source, line, f"expected a ':keyword' section, found {toks[0]!r}")
        else:
            sections[current].append((line, toks))
    for required in (":bonedata", ":hierarchy"):
        if required not in sections:
            raise MotionFormatError(source, None, f"expected a {required} section, found none")

    length_factor, angle_unit = 1.0, "deg"
    for line, toks in sections.get(":units", []):  # 'key value' pairs, one or several per line
        if len(toks) % 2:
            raise MotionFormatError(source, line, f"expected 'key value' pairs in :units, found {' '.join(toks)!r}")
        for key, value in zip(toks[::2], toks[1::2], strict=True):
            if key.lower() == "length":
                length_factor = _float(value, source, line, "the length multiplier")
                if length_factor <= 0:
                    raise MotionFormatError(source, line, f"expected a positive length multiplier, found {value!r}")
            elif key.lower() == "angle":
                unit = _ANGLE_UNITS.get(value.lower())
                if unit is None:
                    raise MotionFormatError(source, line, f"expected angle deg or rad, found {value!r}")
                angle_unit = unit
    to_deg = 1.0 if angle_unit == "deg" else 180.0 / np.pi

    root = {
        "order": ["TX", "TY", "TZ", "RX", "RY", "RZ"],
        "axis": ["XYZ"],
        "position": ["0", "0", "0"],
        "orientation": ["0", "0", "0"],
    }
    root_lines = {}
    for line, toks in sections.get(":root", [])[1:]:
        root[toks[0].lower()] = toks[1:]
        root_lines[toks[0].lower()] = line
    root_line = root_lines.get("order", sections.get(":root", [(None,)])[0][0])
    root_order = tuple(t.lower() for t in root["order"])
    if any(d not in _ROOT_DOFS for d in root_order) or len(set(root_order)) != len(root_order):
        raise MotionFormatError(
            source, root_line, f"expected root order tokens among TX TY TZ RX RY RZ, found {' '.join(root['order'])!r}"
        )
    root_axis = _axis_order(root["axis"][0] if root["axis"] else "", source, root_lines.get("axis", root_line))
    raw_position = _floats(root["position"], 3, source, root_lines.get("position", root_line), "the root position")
    orientation = (
        _floats(root["orientation"], 3, source, root_lines.get("orientation", root_line), "the root orientation")
        * to_deg
    )

    raw_bones = _parse_bonedata(sections[":bonedata"], source, to_deg)
    parent_of = _parse_hierarchy(sections[":hierarchy"], raw_bones, source)
    order = _depth_first(parent_of, [b["name"] for b in raw_bones], source)
    by_name = {b["name"]: b for b in raw_bones}

    names = ("root",) + tuple(order)
    index = {n: i for i, n in enumerate(names)}
    raw_offsets = np.zeros((len(names), 3))
    raw_offsets[0] = raw_position
    for j, name in enumerate(order, 1):
        p = parent_of[name]
        if p != "root":
            raw_offsets[j] = by_name[p]["direction"] * by_name[p]["length"]
    leaves = [n for n in order if n not in parent_of.values()]
    raw_end = np.array([by_name[n]["direction"] * by_name[n]["length"] for n in leaves]).reshape(-1, 3)
    end_parents = np.array([index[n] for n in leaves], dtype=int)
    parents = np.array([-1] + [index[parent_of[n]] for n in order])
    # joints with translation dofs (or a parent with 'l') get position channels
    moving = {
        n
        for n in order
        if {"tx", "ty", "tz"} & set(by_name[n]["dof"]) or parent_of[n] != "root" and "l" in by_name[parent_of[n]]["dof"]
    }
    channels = (("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"),) + tuple(
        (("Xposition", "Yposition", "Zposition") if n in moving else ()) + ("Zrotation", "Yrotation", "Xrotation")
        for n in order
    )
    raw_skeleton = Skeleton(names, parents, raw_offsets / length_factor, end_parents, raw_end / length_factor, channels)
    scale, unit_note = resolve_units(units, raw_skeleton, source)
    m_per_raw = scale / length_factor
    numbers = [raw_skeleton.offsets, raw_skeleton.end_offsets, orientation] + [b["axis"] for b in raw_bones]
    if not all(np.isfinite(v).all() for v in numbers):
        raise MotionFormatError(
            source, None, "expected values that convert to finite angles and lengths, found some too large (overflow)"
        )
    bones = tuple(
        AsfBone(
            n,
            parent_of[n],
            by_name[n]["direction"],
            by_name[n]["length"] * m_per_raw,
            by_name[n]["axis"],
            by_name[n]["axis_order"],
            by_name[n]["dof"],
            _scale_limits(by_name[n]["dof"], by_name[n]["limits"], m_per_raw),
        )
        for n in order
    )
    name = (sections.get(":name", [(0, [])])[0][1] or [Path(str(source)).stem])[0]
    notes = (
        f"{unit_note} (ASF :units length {length_factor:g}: raw / {length_factor:g} = local unit)",
        f"angles: ASF in {angle_unit}",
        "axes: Y up as recorded, not reoriented",
    )
    return AsfSkeleton(
        name,
        bones,
        root_order,
        root_axis,
        raw_position * m_per_raw,
        orientation,
        angle_unit,
        m_per_raw,
        raw_skeleton.scaled(scale),
        str(source),
        notes,
    )


def _scale_limits(dof: tuple[str, ...], limits: np.ndarray, m_per_raw: float) -> np.ndarray:
    lengths = np.array([d[0] != "r" for d in dof], dtype=bool)
    out = limits.copy()
    out[lengths] *= m_per_raw
    return out


def _parse_bonedata(entries: list[tuple[int, list[str]]], source, to_deg: float) -> list[dict[str, Any]]:
    bones: list[dict[str, Any]] = []
    bone: dict[str, Any] | None = None  # the bone being read: its fields as read so far
    key = None
    for line, toks in entries[1:]:
        word = toks[0].lower()
        if word == "begin":
            if bone is not None:
                raise MotionFormatError(source, line, "expected 'end' before the next 'begin'")
            bone, key = {"line": line, "dof": (), "limits": [], "axis": np.zeros(3), "axis_order": "XYZ"}, None
            continue
        if bone is None:
            raise MotionFormatError(source, line, f"expected 'begin' of a bone, found {toks[0]!r}")
        if word == "end":
            bones.append(_finish_bone(bone, source, line, to_deg))
            bone = None
        elif word == "name" and len(toks) > 1:
            bone["name"] = toks[1]
        elif word == "direction":
            d = _floats(toks[1:], 3, source, line, "the direction")
            if not np.any(d):
                raise MotionFormatError(source, line, "expected a non-zero direction, found 0 0 0")
            d = d / np.abs(d).max()  # scaled first: the norm of huge numbers overflows
            bone["direction"] = d / np.linalg.norm(d)
        elif word == "length":
            bone["length"] = _floats(toks[1:], 1, source, line, "the length")[0]
            if bone["length"] < 0:
                raise MotionFormatError(source, line, f"expected a length >= 0, found {toks[1]!r}")
        elif word == "axis":
            bone["axis"] = _floats(toks[1:], 3, source, line, "the axis angles") * to_deg
            bone["axis_order"] = _axis_order(toks[4] if len(toks) > 4 else "", source, line)
        elif word == "dof":
            dof = tuple(t.lower() for t in toks[1:])
            if any(d not in DOFS for d in dof) or len(set(dof)) != len(dof):
                raise MotionFormatError(
                    source, line, f"expected dof tokens among {' '.join(DOFS)}, found {' '.join(toks[1:])!r}"
                )
            bone["dof"] = dof
        elif word == "limits":
            key = "limits"
            bone["limits"].append((line, toks[1:]))
        elif key == "limits" and (finite(toks[0]) is not None or toks[0].lower() in _INFINITE):
            bone["limits"].append((line, toks))
        else:
            key = None  # id, bodymass, cofmass and other keys carry nothing we use
    if bone is not None:
        raise MotionFormatError(source, entries[-1][0], "expected 'end' of the last bone, found the end of :bonedata")
    seen = set()
    for b in bones:
        if b["name"] in seen or b["name"] == "root":
            why = "is the root's name" if b["name"] == "root" else "is used by an earlier bone"
            raise MotionFormatError(
                source, b["line"], f"expected a bone name of its own, found {b['name']!r}, which {why}"
            )
        seen.add(b["name"])
    return bones


def _finish_bone(bone: dict[str, Any], source, line: int, to_deg: float) -> dict[str, Any]:
    for key in ("name", "direction", "length"):
        if key not in bone:
            raise MotionFormatError(source, bone["line"], f"expected a '{key}' in the bone starting here, found none")
    pairs = [(ln, toks[k : k + 2]) for ln, toks in bone["limits"] for k in range(0, len(toks), 2)]
    dof = bone["dof"]
    if pairs and len(pairs) != len(dof):
        raise MotionFormatError(
            source, bone["limits"][0][0], f"expected {len(dof)} limit pairs for dof {' '.join(dof)}, found {len(pairs)}"
        )
    limits = np.array([[-np.inf, np.inf]] * len(dof))
    for k, (ln, pair) in enumerate(pairs):
        if len(pair) != 2:
            raise MotionFormatError(source, ln, f"expected limits as (min max), found {' '.join(pair)!r}")
        limits[k] = [_float(t, source, ln, "a limit", allow_inf=True) for t in pair]
        if dof[k][0] == "r":
            limits[k] *= to_deg
    bone["limits"] = limits
    return bone


def _parse_hierarchy(entries: list[tuple[int, list[str]]], bones: list[dict], source) -> dict[str, str]:
    known = {b["name"] for b in bones}
    parent_of: dict[str, str] = {}
    for line, toks in entries[1:]:
        if toks[0].lower() in ("begin", "end"):
            continue
        parent, children = toks[0], toks[1:]
        for name in [parent] + children:
            if name != "root" and name not in known:
                raise MotionFormatError(source, line, f"expected a bone defined in :bonedata, found {name!r}")
        for child in children:
            if child == "root" or child in parent_of:
                raise MotionFormatError(source, line, f"bone {child!r} gets a second parent")
            parent_of[child] = parent
    missing = sorted(known - set(parent_of))
    if missing:
        raise MotionFormatError(
            source, entries[0][0], f"expected every bone in :hierarchy, missing: {', '.join(missing)}"
        )
    return parent_of


def _depth_first(parent_of: dict[str, str], file_order: list[str], source) -> list[str]:
    """Bones depth-first from the root (children in file order); bones in a cycle never reach the root."""
    children: dict[str, list[str]] = {}
    for name in file_order:
        children.setdefault(parent_of[name], []).append(name)
    order, stack = [], list(reversed(children.get("root", [])))
    while stack:
        name = stack.pop()
        order.append(name)
        stack.extend(reversed(children.get(name, [])))
    if len(order) != len(file_order):
        cut = sorted(set(file_order) - set(order))
        raise MotionFormatError(source, ":hierarchy", f"bones not connected to the root: {', '.join(cut)}")
    return order


# ---------------------------------------------------------------- AMC


def read_amc(path: str | Path, asf: AsfSkeleton | str | Path, fps: float | None = None, units: str = "auto") -> Motion:
    """Read an AMC motion for its ASF skeleton (an AsfSkeleton, or the ASF's path read with units=).

    fps: the capture rate in Hz (AMC stores none; default 120, CMU's rate).
    """
    if not isinstance(asf, (AsfSkeleton, str, os.PathLike)):
        raise ArgumentError("read_amc", "asf", f"expected an AsfSkeleton or the ASF's path, found {type(asf).__name__}")
    if not isinstance(asf, AsfSkeleton):
        asf = read_asf(asf, units=units)
    path = Path(path)
    return parse_amc(read_text(path), asf, source=path, fps=fps, name=path.stem)


def parse_amc(
    text: str, asf: AsfSkeleton, source: str | Path = "<amc>", fps: float | None = None, name: str = ""
) -> Motion:
    """Parse AMC text for asf (read_amc without the file)."""
    text = normalise(text)
    if fps is not None:
        check_rate(fps, "read_amc", "fps", ArgumentError)
    lines = text.split("\n")
    start, angle_unit = 0, asf.angle_unit
    while start < len(lines) and (not lines[start].strip() or lines[start].lstrip()[:1] in "#:"):
        flag = lines[start].strip().upper()
        angle_unit = {":DEGREES": "deg", ":RADIANS": "rad"}.get(flag, angle_unit)
        start += 1
    if start >= len(lines):
        raise MotionFormatError(source, len(lines), "expected frames (a frame number line), found none")
    dof_count = {"root": len(asf.root_order)} | {b.name: len(b.dof) for b in asf.bones}
    values = _fast_frames(text, lines, start, dof_count)
    if values is None:
        values = _frames_line_by_line(lines, start, dof_count, source)
    to_deg = 1.0 if angle_unit == "deg" else 180.0 / np.pi
    with np.errstate(over="ignore", invalid="ignore"):
        root, rotations, translations = _amc_to_motion(asf, values, to_deg)
    if not (
        np.isfinite(rotations).all()
        and np.isfinite(root).all()
        and (translations is None or np.isfinite(translations).all())
    ):
        raise MotionFormatError(
            source, None, "expected values that convert to finite angles and metres, found some too large (overflow)"
        )
    rate_note = (
        f"rate: {fps:g} Hz (given)"
        if fps is not None
        else f"rate: AMC stores none; assumed {DEFAULT_FPS:g} Hz (CMU's rate; load_motion(..., fps=) sets another)"
    )
    notes = asf.notes + (f"AMC angles in {angle_unit}", rate_note)
    motion = Motion(
        asf.skeleton,
        root,
        rotations,
        float(fps or DEFAULT_FPS),
        joint_translations=translations,
        name=name,
        notes=notes,
    )
    check_samples(motion, source)
    return motion


def _first_frame_layout(lines: list[str], start: int) -> list[str]:
    names = []
    for line in lines[start + 1 :]:
        toks = line.split()
        if len(toks) == 1 and toks[0].isdecimal():
            break
        if toks:
            names.append(toks[0])
    return names


def _fast_frames(text: str, lines: list[str], start: int, dof_count: dict[str, int]) -> dict | None:
    """{bone: (F, n) values} (every bone, zero-dof ones (F, 0)) when every frame lists the same bones in the same
    order; None otherwise.

    Vectorised over the file's bytes: token and line boundaries, each line's token count and each bone
    name are checked against the first frame's layout, then the names are blanked out and all numbers
    parsed at once. Anything unusual gives None, and the line-by-line reader takes over (it also
    explains errors).
    """
    if not lines[start].strip().isdecimal():
        return None
    layout = _first_frame_layout(lines, start)
    if (
        any(n not in dof_count for n in layout)
        or len(set(layout)) != len(layout)
        or set(layout) != {n for n, k in dof_count.items() if k}
    ):
        return None
    raw = np.frombuffer(text.split("\n", start)[-1].encode("utf-8"), np.uint8).copy()
    blank = raw <= 32
    if not len(raw) or raw.max() > 126 or np.any(blank & (raw != 32) & (raw != 9) & (raw != 10)):
        return None  # leave non-ASCII and odd control characters to the slow reader
    starts = np.flatnonzero(~blank & np.r_[True, blank[:-1]])
    ends = np.flatnonzero(~blank & np.r_[blank[1:], True]) + 1
    line_of = np.searchsorted(np.flatnonzero(raw == 10), starts)
    firsts = np.flatnonzero(np.r_[True, line_of[1:] != line_of[:-1]])  # first token of each line
    per_line = np.array([1] + [1 + dof_count[n] for n in layout])
    n_frames, rem = divmod(len(firsts), len(per_line))
    if rem or not np.array_equal(np.diff(np.r_[firsts, len(starts)]), np.tile(per_line, n_frames)):
        return None
    firsts = firsts.reshape(n_frames, len(per_line))
    for k, name in enumerate(layout, 1):
        s, e = starts[firsts[:, k]], ends[firsts[:, k]]
        span = s[:, None] + np.arange(len(name))
        if np.any(e - s != len(name)) or np.any(raw[span] != np.frombuffer(name.encode(), np.uint8)):
            return None
        raw[span] = 32  # blank the names: what is left is numbers only
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            numbers = np.fromstring(raw.tobytes().decode("ascii"), sep=" ")
    except (ValueError, DeprecationWarning):
        return None
    if numbers.size != (per_line.sum() - len(layout)) * n_frames or not np.isfinite(numbers).all():
        return None
    numbers = numbers.reshape(n_frames, -1)
    if not np.array_equal(numbers[:, 0], numbers[0, 0] + np.arange(n_frames)):
        return None
    columns = dict(
        zip(layout, np.cumsum(np.r_[1, per_line[1:-1] - 1]), strict=True)
    )  # each bone's first value in a row
    return {
        n: numbers[:, columns[n] : columns[n] + k] if n in columns else np.zeros((n_frames, 0))
        for n, k in dof_count.items()
    }


def _frames_line_by_line(lines: list[str], start: int, dof_count: dict[str, int], source) -> dict:
    """General AMC reader (bones in any order per frame): {bone: (F, n) values} of every bone; raises the error
    of the first bad line."""
    required = {n for n, k in dof_count.items() if k}
    frames: list[dict[str, list[float]]] = []
    frame_line, number = None, None

    def close_frame():
        missing = required - set(frames[-1])
        if missing:
            raise MotionFormatError(
                source,
                frame_line,
                f"frame {number} lacks bones: {', '.join(sorted(missing))} "
                "(every bone with dofs must appear in every frame)",
            )

    for i in range(start, len(lines)):
        toks = lines[i].split()
        if not toks:
            continue
        if len(toks) == 1 and toks[0].isdecimal():
            if frames:
                close_frame()
            if number is not None and int(toks[0]) != number + 1:
                raise MotionFormatError(source, i + 1, f"expected frame number {number + 1}, found {toks[0]}")
            frames.append({})
            frame_line, number = i + 1, int(toks[0])
            continue
        bone = toks[0]
        if not frames:
            raise MotionFormatError(source, i + 1, f"expected a frame number, found {lines[i].strip()[:40]!r}")
        if bone not in dof_count:
            raise MotionFormatError(source, i + 1, f"expected a bone of the ASF, found unknown bone {bone!r}")
        if bone in frames[-1]:
            raise MotionFormatError(source, i + 1, f"bone {bone!r} appears twice in frame {number}")
        if len(toks) - 1 != dof_count[bone]:
            raise MotionFormatError(
                source, i + 1, f"expected {dof_count[bone]} values for {bone!r} (its dof), found {len(toks) - 1}"
            )
        vals = [finite(tok) for tok in toks[1:]]
        numbers = [v for v in vals if v is not None]
        if len(numbers) < len(vals):
            bad = toks[1 + vals.index(None)]
            raise MotionFormatError(source, i + 1, f"expected a finite number for {bone!r}, found {bad!r}")
        frames[-1][bone] = numbers
    if not frames:
        raise MotionFormatError(source, len(lines), "expected frames (a frame number line), found none")
    close_frame()
    return {
        n: np.array([f.get(n, []) for f in frames], dtype=float).reshape(len(frames), k) for n, k in dof_count.items()
    }


def _amc_to_motion(asf: AsfSkeleton, values: dict, to_deg: float):
    """Root positions, local rotations L = C M C^-1 and (if any bone translates) joint translations."""
    sk = asf.skeleton
    f = len(values["root"])
    rotations = np.zeros((f, sk.n_joints, 4))
    translations = np.broadcast_to(sk.offsets, (f, sk.n_joints, 3)).copy()
    entries = [("root", asf.root_order, asf.root_axis_order, asf.root_orientation)] + [
        (b.name, b.dof, b.axis_order, b.axis) for b in asf.bones
    ]
    animated = False
    for j, (name, dof, axis_order, axis) in enumerate(entries):
        v = values[name]
        rot = [k for k, d in enumerate(dof) if d[0] == "r"]
        # fixed-axis (extrinsic) order abc equals intrinsic CBA with the angles reversed
        m = euler_to_quat(v[:, rot[::-1]] * to_deg, "".join(dof[k][1] for k in rot[::-1]).upper())
        c = Rotation.from_euler(axis_order.lower(), axis, degrees=True).as_quat()
        rotations[:, j] = quat_mul(quat_mul(c, m), quat_conj(c))
        t = np.zeros((f, 3))
        for k, d in enumerate(dof):
            if d[0] == "t":
                t[:, "xyz".index(d[1])] = v[:, k] * asf.metres_per_unit
        if j == 0:
            translations[:, 0] += t
            continue
        if np.any(t):
            translations[:, j] += Rotation.from_quat(c).apply(t)
            animated = True
        if "l" in dof:
            bone = asf.bones[j - 1]
            children = sk.children(j)
            if not len(children):
                raise MotionFormatError(
                    asf.source, f"bone {name}", "an 'l' dof on a leaf bone (its end site would move) is not supported"
                )
            stretch = v[:, dof.index("l")] * asf.metres_per_unit
            translations[:, children] += (stretch[:, None] * bone.direction[None])[:, None]
            animated = True
    return translations[:, 0].copy(), rotations, translations if animated else None
