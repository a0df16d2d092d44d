"""The morph job's schema: a morph protocol's [morph] table (protocols/morph_kata.toml; read by
morphlab.stimuli.morph.protocol.read_morph_protocol), and the weight schedules that a set protocol's
[[stimulus]] tables take too.

The bounds of steps and fps keep a job within a workstation's memory: the correspondence DP holds about
DP_BYTES_PER_STEP2 * steps² bytes per prototype (0.8 GB at MAX_STEPS; the paper uses 200), and each output frame
about BYTES_PER_VALUE per channel until the BVH is written; a refused value's message says what it would cost.
"""

from __future__ import annotations

from functools import partial
from typing import Annotated

from pydantic import Field, WithJsonSchema, model_validator

from morphlab.schema.core import Expect, OneOf, Table, Text, fail
from morphlab.stimuli.core.motion import MAX_FPS, MIN_FPS
from morphlab.stimuli.morph.defaults import (
    DEFAULT_LAMBDA,
    DEFAULT_METHOD,
    DEFAULT_REFERENCE,
    DEFAULT_STEPS,
    METHOD_NAMES,
)

SCHEDULES = ("weights", "per_primitive", "ramp", "piecewise")  # a table has at most one
MAX_STEPS = 5000
DP_BYTES_PER_STEP2 = 32
BYTES_PER_VALUE = 100  # measured: 92 bytes per value (kata pair, 100 vs 2000 Hz)


def memory_note(key: str, value: object) -> str:
    """What a refused steps or fps value would cost (said in its error message); "" for other fields."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return ""
    if key == "steps" and isinstance(value, int) and value > MAX_STEPS:
        return f" (steps {value} would need about {gb(DP_BYTES_PER_STEP2 * value**2)} per correspondence)"
    if key == "fps" and MAX_FPS < value < float("inf"):
        return f" ({value:g} Hz would need about {gb(BYTES_PER_VALUE * 60 * value)} per second of a 20-joint motion)"
    return ""


def prototype_index(value: object, n: int, average: bool = False) -> str:
    """What a prototype index (with ``average``: a reference) expects, or "" when ``value`` is one: an integer
    0 .. n - 1, not a bool (with ``average``, "average" too). The check of [morph] reference, of a prototype
    movie's index and of --reference."""
    if (average and value == "average") or (type(value) is int and 0 <= value < n):
        return ""
    return ('"average" or ' if average else "") + f"a prototype index 0 .. {n - 1}"


def gb(n: float) -> str:
    """Bytes in GB, for messages."""
    return f"{n / 1e9:.3g} GB"


# the numeric fields, also checked on the command line (stimuli morph --steps, --fps, --lambda, --pca-components)
Steps = Annotated[
    int, Field(ge=3, le=MAX_STEPS), Expect(f"an integer >= 3 and <= {MAX_STEPS}", partial(memory_note, "steps"))
]
Rate = Annotated[
    float,
    Field(ge=MIN_FPS, le=MAX_FPS),
    Expect(f"a frame rate of {MIN_FPS:g} to {MAX_FPS:g} Hz", partial(memory_note, "fps")),
]
Lambda = Annotated[float, Field(ge=0), Expect("a finite number >= 0")]
Components = Annotated[int, Field(ge=1), Expect("an integer >= 1")]
# "average" or an index, checked against the prototypes by MorphTable (to name the range in the message)
Reference = Annotated[
    str | int,
    Expect('"average" or a prototype index'),
    WithJsonSchema({"anyOf": [{"const": "average"}, {"type": "integer", "minimum": 0}]}),
]
BvhName = Annotated[str, Field(pattern=r"\.[Bb][Vv][Hh]$"), Expect("a .bvh file name in the protocol's folder")]
Segmentation = Annotated[Text | list[Text], Expect("one segmentation file or a list of them, one per prototype")]


class RampTable(Table):
    """ramp = {start, end}: the weights go linearly from start (at the first frame) to end (at the last)."""

    start: list[float]
    end: list[float]


class PiecewiseTable(Table):
    """piecewise = {knots, values}: weight vectors at knots (times from 0 to 1), linear in between."""

    knots: list[float]
    values: list[list[float]]


class ScheduleFields(Table):
    """At most one weight schedule (absent: equal weights), and whether weights outside 0 .. 1 may extrapolate."""

    weights: list[float] | None = Field(None, description="one weight per prototype, constant over the motion")
    per_primitive: list[list[float]] | None = Field(None, description="one weight list per primitive")
    ramp: RampTable | None = None
    piecewise: PiecewiseTable | None = None
    extrapolate: bool = Field(False, description="allow weights outside 0 .. 1 (beyond the prototypes)")

    @model_validator(mode="after")
    def _one_schedule(self) -> ScheduleFields:
        given = [k for k in SCHEDULES if getattr(self, k) is not None]
        if len(given) > 1:
            fail(f"expected one weight schedule, found {', '.join(given)}", given[1])
        for key, rows in (
            ("per_primitive", self.per_primitive),
            ("piecewise", self.piecewise.values if self.piecewise else None),
        ):
            lists = rows or []
            for i, row in enumerate(lists):
                if len(row) != len(lists[0]):
                    at = (key, i) if key == "per_primitive" else (key, "values", i)
                    fail(f"expected {len(lists[0])} weights, as in the first list, found {len(row)}", *at)
        return self


class MorphTable(ScheduleFields):
    """[morph]: the prototypes, their segmentation, the method and its parameters, the weight schedule."""

    prototypes: Annotated[list[Text], Field(min_length=1)] = Field(
        description='motion files (BVH, ASF/AMC), relative to the protocol or "mocap:<path>"'
    )
    segmentation: Segmentation = Field(
        [], description="one file: the template of prototype 0 (the others are segmented like it); a list: one each"
    )
    method: Annotated[str, OneOf(METHOD_NAMES)] = DEFAULT_METHOD
    out: BvhName | None = Field(None, description="the BVH file written (the command line's --out wins)")
    steps: Steps = Field(DEFAULT_STEPS, description="correspondence samples per primitive")
    fps: Rate | None = Field(None, description="output frame rate, Hz (default: the first prototype's)")
    lam: Lambda = Field(DEFAULT_LAMBDA, alias="lambda", description="time-shift penalty per primitive duration²")
    reference: Reference = Field(DEFAULT_REFERENCE, description='"average" or the index of a prototype')
    pca_components: Components | None = Field(None, description="PCA components (default: 99 % of the variance)")

    @model_validator(mode="after")
    def _counts(self) -> MorphTable:
        n = len(self.prototypes)
        segs = [self.segmentation] if isinstance(self.segmentation, str) else self.segmentation
        if len(segs) not in (0, 1, n):
            fail(f"expected one segmentation file or one per prototype ({n}), found {len(segs)} files", "segmentation")
        expected = prototype_index(self.reference, n, average=True)
        if expected:
            fail(f"expected {expected}, found {self.reference!r}", "reference")
        if self.out is not None and self.out.startswith("mocap:"):
            fail(f"expected a .bvh file name in the protocol's folder, found {self.out!r}", "out")
        return self

    @property
    def segmentations(self) -> list[str]:
        """The segmentation files as a list (one file is the template of prototype 0)."""
        return [self.segmentation] if isinstance(self.segmentation, str) else list(self.segmentation)


class MorphDocument(Table):
    """A morph protocol (morphlab stimuli morph): one morph job."""

    morph: MorphTable
