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

Only frame numbers and names live in these files, never motion data. Schema: morphlab.schema.segmentation.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from morphlab.errors import InputError, load_toml
from morphlab.schema.core import validate
from morphlab.schema.segmentation import SegmentationDocument
from morphlab.stimuli.core.motion import MarkerMotion, Motion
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

    def check_motion(self, motion: Motion | MarkerMotion) -> None:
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
    """Read and validate a segmentation file (see module docstring; schema: morphlab.schema.segmentation); errors
    name the file and field."""
    path = Path(path)
    spec = validate(SegmentationDocument, load_toml(path), path).segmentation
    return SegmentationFile(
        Segmentation(np.array(spec.boundaries), tuple(spec.names)),
        spec.motion,
        spec.fps,
        spec.frames,
        spec.method,
        tuple(spec.notes),
        tuple(spec.joints),
        str(path),
    )
