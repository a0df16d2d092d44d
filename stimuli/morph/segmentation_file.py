"""Reading segmentation files (protocols/segmentation/*.toml): primitive boundaries of one motion.

Format (all fields in one [segmentation] table):

    [segmentation]
    motion = "hachaj_kata_pairs/pinian_nidan.bvh"  # the file the frames refer to, relative to the mocap folder
    fps = 100.0                  # its frame rate (checked against the motion when both are known)
    frames = 3269                # its frame count
    method = "..."               # how the boundaries were found (free text)
    boundaries = [0, 165, ...]   # n+1 increasing frame indices (0-based); primitive i is boundaries[i..i+1]
    names = ["...", ...]         # n primitive names
    notes = ["...", ...]         # optional: n+1 notes, how each boundary was found
    joints = ["LeftHand", ...]   # optional: joints whose key events carry the boundaries to other performances
                                 # (morphlab.stimuli.morph.segmentation.segment_like; default its KATA_JOINTS)

Only frame numbers and names live in these files, never motion data.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from morphlab.errors import InputError, load_toml
from morphlab.stimuli.core.motion import Motion
from morphlab.stimuli.morph.segmentation import Segmentation


@dataclass(frozen=True, eq=False)
class SegmentationFile:
    """A segmentation file's content."""

    segmentation: Segmentation
    motion: str
    fps: float
    frames: int
    method: str = ""
    notes: tuple[str, ...] = ()
    joints: tuple[str, ...] = ()  # key-event joints for segment_like; () = its default
    source: str = ""

    def check_motion(self, motion: Motion) -> None:
        """Raise InputError when motion is not the one the frames refer to (frame count and rate)."""
        for key, mine, theirs in (("frames", self.frames, motion.n_frames), ("fps", self.fps, motion.fps)):
            if abs(mine - theirs) > 1e-6 * mine:
                raise InputError(
                    self.source,
                    f"segmentation.{key}",
                    f"the boundaries refer to {self.motion}, "
                    f"{self.frames} frames at {self.fps:g} Hz; found a motion of {motion.n_frames} "
                    f"frames at {motion.fps:g} Hz",
                )


def read_segmentation(path: str | Path) -> SegmentationFile:
    """Read and validate a segmentation file (see module docstring); errors name the file and field."""
    path = Path(path)
    data = load_toml(path)
    table = data.get("segmentation")
    if not isinstance(table, dict):
        raise InputError(path, "segmentation", "expected a [segmentation] table")
    known = ("motion", "fps", "frames", "method", "boundaries", "names", "notes", "joints")
    unknown = set(table) - set(known)
    if unknown:
        raise InputError(path, f"segmentation.{sorted(unknown)[0]}", f"unknown field (expected {', '.join(known)})")

    def field(name, kind, what):
        if name not in table:
            raise InputError(path, f"segmentation.{name}", f"missing; expected {what}")
        value = table[name]
        if not isinstance(value, kind) or isinstance(value, bool):
            raise InputError(path, f"segmentation.{name}", f"expected {what}, found {value!r}")
        return value

    motion = field("motion", str, "the motion file name (text)")
    fps = float(field("fps", (int, float), "the frame rate in Hz (a number)"))
    frames = field("frames", int, "the motion's frame count (an integer)")
    if not fps > 0:
        raise InputError(path, "segmentation.fps", f"expected a positive frame rate, found {fps:g}")
    if frames < 2:
        raise InputError(path, "segmentation.frames", f"expected at least 2 frames, found {frames}")
    bounds = field("boundaries", list, "a list of frame indices")
    if len(bounds) < 2 or not all(isinstance(b, int) and not isinstance(b, bool) for b in bounds):
        raise InputError(
            path, "segmentation.boundaries", f"expected at least 2 integer frame indices, found {bounds!r}"
        )
    for k in range(len(bounds)):
        if not 0 <= bounds[k] < frames or (k and bounds[k] <= bounds[k - 1]):
            raise InputError(
                path,
                f"segmentation.boundaries[{k}]",
                f"expected increasing frames in 0 .. {frames - 1}, "
                f"found {bounds[k]} after {bounds[k - 1] if k else '-'}",
            )
    names = field("names", list, f"a list of {len(bounds) - 1} primitive names")
    if len(names) != len(bounds) - 1 or not all(isinstance(n, str) for n in names):
        raise InputError(
            path, "segmentation.names", f"expected {len(bounds) - 1} names (one per primitive), found {len(names)}"
        )
    notes = table.get("notes", [])
    if (
        not isinstance(notes, list)
        or (notes and len(notes) != len(bounds))
        or not all(isinstance(n, str) for n in notes)
    ):
        raise InputError(
            path, "segmentation.notes", f"expected {len(bounds)} notes (one per boundary), found {notes!r}"
        )
    method = table.get("method", "")
    if not isinstance(method, str):
        raise InputError(path, "segmentation.method", f"expected text, found {method!r}")
    joints = table.get("joints", [])
    if not isinstance(joints, list) or not all(isinstance(j, str) for j in joints):
        raise InputError(path, "segmentation.joints", f"expected a list of joint names, found {joints!r}")
    return SegmentationFile(
        Segmentation(np.array(bounds), tuple(names)),
        motion,
        fps,
        frames,
        method,
        tuple(notes),
        tuple(joints),
        str(path),
    )
