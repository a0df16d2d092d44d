"""A segmentation file's schema (protocols/segmentation/*.toml; read by
morphlab.stimuli.morph.segmentation_file.read_segmentation): the primitive boundaries of one motion."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, model_validator

from morphlab.resources import inside_mocap
from morphlab.schema.core import Expect, Table, Text, fail

MIN_FRAMES = 2


class SegmentationTable(Table):
    """[segmentation]: frame numbers and names of one motion's primitives (never motion data)."""

    motion: Annotated[str, Expect("the motion file name (text)")] = Field(
        description="the file the frames refer to, relative to the motion-capture folder"
    )
    fps: Annotated[float, Field(gt=0), Expect("a frame rate in Hz (a number > 0)")] = Field(
        description="its frame rate (checked against the motion when both are known)"
    )
    frames: Annotated[int, Field(ge=MIN_FRAMES), Expect(f"the motion's frame count (an integer >= {MIN_FRAMES})")] = (
        Field(description="its frame count")
    )
    method: Annotated[str, Expect("text")] = Field("", description="how the boundaries were found (free text)")
    boundaries: Annotated[list[int], Field(min_length=2)] = Field(
        description="n+1 increasing frame indices (0-based); primitive i runs from boundaries[i] to boundaries[i+1]"
    )
    names: list[str] = Field(description="n primitive names")
    notes: list[str] = Field([], description="n+1 notes: how each boundary was found")
    joints: Annotated[list[Text], Expect("a list of joint names")] = Field(
        [], description="joints whose key events carry the boundaries to other performances (segment_like)"
    )

    @model_validator(mode="after")
    def _frames(self) -> SegmentationTable:
        if not inside_mocap(self.motion):
            fail(f"expected a path inside the motion-capture folder, found {self.motion!r}", "motion")
        bounds = self.boundaries
        for k, b in enumerate(bounds):
            if not 0 <= b < self.frames or (k and b <= bounds[k - 1]):
                fail(
                    f"expected increasing frames in 0 .. {self.frames - 1}, found {b} after "
                    f"{bounds[k - 1] if k else '-'}",
                    "boundaries",
                    k,
                )
        if len(self.names) != len(bounds) - 1:
            fail(f"expected {len(bounds) - 1} names (one per primitive), found {len(self.names)}", "names")
        if self.notes and len(self.notes) != len(bounds):
            fail(f"expected {len(bounds)} notes (one per boundary), found {len(self.notes)}", "notes")
        return self


class SegmentationDocument(Table):
    """A segmentation file: where one motion's primitives begin and end."""

    segmentation: SegmentationTable
