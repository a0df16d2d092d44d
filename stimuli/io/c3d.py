"""C3D marker reader (through ezc3d): point positions in metres, Y up, missing samples as NaN.

- A file with fewer frames than its header declares (truncated) raises MotionFormatError.
- Rate from POINT:RATE (the header's rate if the parameter is absent).
- Units from POINT:UNITS (mm, cm, m, in, also spelt out); without it (or blank) mm, the C3D default;
  units= overrides it.
- Up axis: C3D labs are mostly Z up. POINT:Y_SCREEN names the axis that points up on screen
  (+Z, -Z, +Y, ...; a bare 'Z' counts as +Z); without it Z up is assumed. Z up goes to Y up by a
  rotation of -90 degrees about X: (x, y, z) -> (x, z, -y), so the result stays right-handed; notes
  say which rotation was used.
- Missing samples: ezc3d gives NaN where a residual is negative (the C3D "invalid" flag); points at
  exactly (0, 0, 0), which many systems write for an unseen marker, count as missing too.
- Size: the notes flag markers whose per-frame extent is not a human's (0.4-3 m), the sign of a
  POINT:UNITS that does not match the data; the file's unit is still used.
- Samples farther than 1 km from the origin (MAX_DISTANCE_M) are kept and flagged in the notes, as a
  unit mismatch is; validate() refuses them.
- Every POINT entry is kept, including model outputs some files store as points (angles, forces:
  POINT:ANGLES, POINT:FORCES ... list them); notes count them, since they are not positions.
"""

from __future__ import annotations

import struct
from dataclasses import replace
from pathlib import Path

import numpy as np

from morphlab.errors import ArgumentError
from morphlab.stimuli.core.motion import MarkerMotion, MotionFormatError, check_rate, check_samples
from morphlab.stimuli.io.units import HUMAN_SPAN_M, METRES_PER_UNIT, check_units, unit_named

# rotations taking each up axis to +Y (right-handed, as (x, y, z) -> matrix @ (x, y, z))
_TO_Y_UP = {
    "+Z": np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float),
    "-Z": np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float),
    "+Y": np.eye(3),
    "-Y": np.diag([1.0, -1.0, -1.0]),
    "+X": np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float),
    "-X": np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]], float),
}
_MODEL_OUTPUT_GROUPS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS")


def read_c3d(path: str | Path, units: str = "auto", up: str = "auto") -> MarkerMotion:
    """Read the 3-D points of a C3D file.

    units: the points' length unit ('auto' = POINT:UNITS, else 'm', 'cm', 'mm', 'in').
    up: the recorded up axis ('auto' = from POINT:Y_SCREEN, default '+Z'; or one of +X -X +Y -Y +Z -Z).
    """
    import ezc3d  # imported here: only C3D users need the compiled library

    path = Path(path)
    if not path.is_file():
        raise MotionFormatError(path, None, "file not found")
    check_units(units, "read_c3d")
    if not isinstance(up, str):
        raise ArgumentError("read_c3d", "up", f"expected 'auto' or one of {', '.join(_TO_Y_UP)}, found {up!r}")
    try:
        c3d = ezc3d.c3d(str(path))
    except Exception as exc:  # ezc3d raises bare RuntimeError/IOError types for any bad file
        raise MotionFormatError(path, None, f"not a readable C3D file ({exc})") from None
    point = c3d["parameters"].get("POINT", {})
    points = np.asarray(c3d["data"]["points"], dtype=float)[:3]  # (3, M, F)
    n_points = points.shape[1]
    if n_points == 0:
        raise MotionFormatError(path, "POINT:USED", "expected 3-D points, found none (an analog-only file?)")
    declared = _header_frames(path)
    if declared is not None and points.shape[2] < declared:
        raise MotionFormatError(
            path,
            "header",
            f"expected {declared} frames (the header's first to last frame), found {points.shape[2]} (truncated file?)",
        )

    rate, rate_source = _first(point, "RATE", None), "POINT:RATE"
    if not rate:
        rate, rate_source = c3d["header"]["points"]["frame_rate"], "the header's rate; no POINT:RATE"
    rate = check_rate(float(rate), path, "POINT:RATE")
    labels = _labels(point, n_points)

    written = str(_first(point, "UNITS", "")).strip()
    if units != "auto":
        unit, unit_note = units, f"lengths: {units} (given) -> m"
    elif not written:
        unit, unit_note = "mm", "lengths: mm (no POINT:UNITS; the C3D default) -> m"
    else:
        named = unit_named(written)
        if named is None:
            raise MotionFormatError(
                path,
                "POINT:UNITS",
                f"expected one of {', '.join(METRES_PER_UNIT)}, found {written!r} (load_motion(..., units=) sets it)",
            )
        unit = named
        unit_note = f"lengths: {unit} (POINT:UNITS {written!r}) -> m"
    if up == "auto":
        up = str(_first(point, "Y_SCREEN", "")).strip()
        up, up_source = (up, "POINT:Y_SCREEN") if up else ("+Z", "assumed, no POINT:Y_SCREEN")
    else:
        up_source = "given"
    up = up.strip().upper()
    up = "+" + up if up in ("X", "Y", "Z") else up
    if up not in _TO_Y_UP:
        where, hint = ("up", "") if up_source == "given" else ("POINT:Y_SCREEN", " (load_motion(..., up=) sets it)")
        raise MotionFormatError(path, where, f"expected one of {', '.join(_TO_Y_UP)}, found {up!r}{hint}")

    xyz = np.moveaxis(points, 0, -1).transpose(1, 0, 2)  # (F, M, 3)
    missing = ~np.isfinite(xyz).all(-1) | (xyz == 0).all(-1)
    xyz = xyz @ _TO_Y_UP[up].T * METRES_PER_UNIT[unit]
    xyz[missing] = np.nan
    notes = [
        unit_note,
        f"axes: up was {up} ({up_source}); " + ("kept" if up == "+Y" else f"rotated so that {up} -> +Y (right-handed)"),
        f"rate: {rate:g} Hz ({rate_source})",
        f"missing: {int(missing.sum())} of {missing.size} point samples (residual < 0 or at 0,0,0) set to "
        f"NaN; {int(missing.all(0).sum())} points never seen",
    ]
    model = sorted({lab for g in _MODEL_OUTPUT_GROUPS for lab in _strings(point, g)} & set(labels))
    if model:
        notes.append(
            f"{len(model)} points are model outputs listed in POINT:{'/'.join(_MODEL_OUTPUT_GROUPS)} "
            "(not positions), scaled and rotated like markers"
        )
    extent = _marker_extent(xyz[:, [i for i, lab in enumerate(labels) if lab not in model]])
    lo, hi = HUMAN_SPAN_M
    if np.isfinite(extent) and not lo / 2 <= extent <= hi:  # a wrong POINT:UNITS would go unnoticed
        notes.append(
            f"size: the markers span {extent:.3g} m per frame (median), not a human's {lo / 2:g}-{hi:g} m: "
            "check POINT:UNITS (load_motion(..., units=) sets the unit)"
        )
    motion = MarkerMotion(xyz, labels, rate, name=path.stem, notes=tuple(notes))
    try:
        check_samples(motion, path)
    except MotionFormatError as exc:  # kept, like a wrong POINT:UNITS (the size note): flagged; validate refuses it
        return replace(motion, notes=motion.notes + (f"far sample: {exc.where}: {exc.detail}; validate refuses it",))
    return motion


def _header_frames(path: Path) -> int | None:
    """Frames the C3D header declares, read from the file itself: ezc3d reports the frames it could read, so a
    truncated file would pass for a shorter take. None where the 16-bit header cannot say (65535 or more)."""
    with path.open("rb") as fh:
        head = fh.read(512 * 256)
    block = head[0] if head else 0
    if block < 1 or len(head) <= (block - 1) * 512 + 3:
        return None
    # the parameter section's 4th byte names the processor: 86 (MIPS) stores integers big-endian
    first, last = struct.unpack(">HH" if head[(block - 1) * 512 + 3] == 86 else "<HH", head[6:10])
    return last - first + 1 if 0 < first <= last < 65535 else None


def _marker_extent(xyz: np.ndarray) -> float:
    """Median over frames of the diagonal of the seen markers' bounding box (metres); NaN if never two seen."""
    seen = np.isfinite(xyz[..., 0]).sum(1) >= 2
    if not seen.any():
        return np.nan
    box = np.nanmax(xyz[seen], axis=1) - np.nanmin(xyz[seen], axis=1)
    return float(np.median(np.linalg.norm(box, axis=-1)))


def _first(group: dict, name: str, default):
    value = group.get(name, {}).get("value", [])
    return value[0] if len(value) else default


def _strings(group: dict, name: str) -> list[str]:
    return [str(s).strip() for s in group.get(name, {}).get("value", [])]


def _labels(point: dict, n: int) -> tuple[str, ...]:
    """POINT:LABELS, continued in LABELS2, LABELS3 ... for files with more than 255 points; gaps named."""
    labels, k = _strings(point, "LABELS"), 2
    while len(labels) < n and f"LABELS{k}" in point:
        labels += _strings(point, f"LABELS{k}")
        k += 1
    labels = labels[:n] + [f"point{i + 1}" for i in range(len(labels), n)]
    seen: dict[str, int] = {}
    for i, lab in enumerate(labels):  # labels must be unique to be looked up: number repeats
        lab = lab or f"point{i + 1}"
        seen[lab] = seen.get(lab, 0) + 1
        labels[i] = lab if seen[lab] == 1 else f"{lab}#{seen[lab]}"
    return tuple(labels)
