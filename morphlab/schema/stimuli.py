"""The stimulus-set protocol's schema (protocols/stimuli_*.toml; read by
morphlab.stimuli.render.protocol.read_set_protocol): the [morph] table of a morph protocol, [stimuli], the
rendering parameters [render] (with [render.camera], [render.floor], [render.light], [render.colors]; values
and defaults: morphlab.stimuli.render.settings) and optional [[stimulus]] movies.

The reader still checks what needs more than the file (the prototype files, movie paths inside the set folder,
the weights against the prototypes' count, every id once, the sample count against the settings a stimulus
inherits); these models check every field's type, range and the rules within one table.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from morphlab.manifest import FPS_RANGE, ID
from morphlab.schema.core import ArrayOfTables, Expect, OneOf, Range, Table, Text, fail
from morphlab.schema.morph import MorphTable, ScheduleFields
from morphlab.stimuli.morph.defaults import METHOD_NAMES
from morphlab.stimuli.render.protocol import PROTOTYPE
from morphlab.stimuli.render.settings import (
    ANTIALIAS,
    CAMERA_MODES,
    FORMATS,
    GRID_SAMPLES,
    MAX_FILL,
    MSAA_SAMPLES,
    PATTERNS,
    POINT_SETS,
    PRESETS,
    REFERENCES,
    STYLES,
    Camera,
    Colors,
    Floor,
    Light,
    RenderSettings,
)

Name = Annotated[str, Field(pattern=f"^{ID.pattern}$"), Expect("a name of letters, digits and _ . + - (not first)")]
Color = Annotated[
    list[Annotated[float, Range(0, 1)]],
    Field(min_length=3, max_length=3),
    Expect("an sRGB colour [r, g, b] with values in 0 .. 1"),
]
Pixels = Annotated[
    int, Field(ge=2, le=8192, multiple_of=2), Expect("an even number of pixels >= 2 (H.264 yuv420p needs even sizes)")
]
Seconds = Annotated[float, Range(0, open_lo=True, what="a duration in s")]
SAMPLES = (0, *sorted({*MSAA_SAMPLES, *GRID_SAMPLES}))
SHADOW_SIZES = tuple(2**k for k in range(6, 14))  # 64 .. 8192 texels


class CameraTable(Table):
    """[render.camera]: where the camera is and what it follows."""

    mode: Annotated[str, OneOf(CAMERA_MODES)] = Camera.mode
    reference: Annotated[str, OneOf(REFERENCES)] = Camera.reference
    azimuth: Annotated[float, Range(-360, 360)] = Camera.azimuth
    elevation: Annotated[float, Range(-89, 89)] = Camera.elevation
    distance: Annotated[float, Range(0, 1000, open_lo=True)] = Camera.distance
    target_height: Annotated[float, Range(-100, 100)] = Camera.target_height
    fov: Annotated[float, Range(1, 170)] = Camera.fov
    smoothing: Annotated[float, Range(0, 60)] = Camera.smoothing
    fill: Annotated[float, Range(0, MAX_FILL, open_lo=True)] | None = Field(
        None, description="the share of the frame height the figure fills (instead of distance and target_height)"
    )

    @model_validator(mode="after")
    def _framing(self) -> CameraTable:
        placed = sorted({"distance", "target_height"} & self.model_fields_set)
        if self.fill is not None and placed:
            fail(
                f"expected either fill or {' and '.join(placed)} (fill chooses the distance and the target "
                "height), found both",
                "fill",
            )
        return self


class FloorTable(Table):
    """[render.floor]: the floor's pattern, tiles and height."""

    pattern: Annotated[str, OneOf(PATTERNS)] = Floor.pattern
    tile: Annotated[float, Range(0, 100, open_lo=True)] = Floor.tile
    colors: Annotated[list[Color], Field(min_length=2, max_length=2)] = [list(c) for c in Floor.colors]
    height: Annotated[
        Annotated[float, Range(-100, 100)] | Literal["auto"], Expect('"auto" or a height in m (-100 .. 100)')
    ] = Floor.height


class LightTable(Table):
    """[render.light]: the key light (relative to the camera), ambient light and shadows."""

    azimuth: Annotated[float, Range(-360, 360)] = Light.azimuth
    elevation: Annotated[float, Range(1, 90)] = Light.elevation
    intensity: Annotated[float, Range(0, 100)] = Light.intensity
    ambient: Annotated[float, Range(0, 10)] = Light.ambient
    shadows: bool = Light.shadows
    shadow_size: Annotated[int, OneOf(SHADOW_SIZES)] = Light.shadow_size
    shadow_extent: Annotated[
        Annotated[float, Range(0, 1000, open_lo=True)] | Literal["auto"],
        Expect('"auto" or a half-width in m (> 0 and <= 1000)'),
    ] = Light.shadow_extent


class ColorsTable(Table):
    """[render.colors]: the avatar's colours and the points' colour."""

    shirt: Color = list(Colors.shirt)
    trousers: Color = list(Colors.trousers)
    skin: Color = list(Colors.skin)
    shoes: Color = list(Colors.shoes)
    dots: Color = list(Colors.dots)


class RenderTable(Table):
    """[render]: every rendering parameter of the movies (a stimulus' own render table overrides it)."""

    style: Annotated[str, OneOf(STYLES)] = RenderSettings.style
    width: Pixels = RenderSettings.width
    height: Pixels = RenderSettings.height
    fps: Annotated[float, Range(*FPS_RANGE, what="a frame rate in Hz")] = RenderSettings.fps
    format: Annotated[str, OneOf(FORMATS)] = RenderSettings.format
    crf: Annotated[int, Range(0, 51)] = RenderSettings.crf
    preset: Annotated[str, OneOf(PRESETS)] = RenderSettings.preset
    platform: Annotated[str, OneOf(("egl", "osmesa"))] = RenderSettings.platform
    samples: Annotated[int, OneOf(SAMPLES)] = RenderSettings.samples
    antialias: Annotated[str, OneOf(ANTIALIAS)] = RenderSettings.antialias
    background: Color | None = Field(None, description="sRGB 0..1 (default: light blue; points style: black)")
    colors: ColorsTable | None = None
    points: Annotated[str, OneOf(POINT_SETS)] = RenderSettings.points
    dot_size: Annotated[float, Range(0, 1, open_lo=True)] = RenderSettings.dot_size
    camera: CameraTable | None = None
    floor: FloorTable | None = None
    light: LightTable | None = None

    @model_validator(mode="after")
    def _samples(self) -> RenderTable:
        if {"samples", "antialias"} <= self.model_fields_set and self.samples:  # else the inherited settings decide
            allowed = GRID_SAMPLES if self.antialias == "supersample" else MSAA_SAMPLES
            if self.samples not in allowed:
                fail(
                    f"expected samples = 0 or one of {', '.join(map(str, allowed))} with antialias = "
                    f"{self.antialias!r}, found samples = {self.samples}",
                    "samples",
                )
        return self


class StimuliTable(Table):
    """[stimuli]: the set's block, its ids' prefix, a movie per method and per prototype, where movies go."""

    block: Name = Field("stimuli", description="the block of the session and analysis")
    prefix: Name | None = Field(None, description="stimulus ids: <prefix>_<method>, <prefix>_<prototype name>")
    methods: list[Annotated[str, OneOf(METHOD_NAMES)]] = Field(
        list(METHOD_NAMES), description="one movie per method with [morph]'s schedule"
    )
    prototype_names: list[Name] | None = Field(
        None, description="one movie per prototype, named so; [] for none (default: the files' names)"
    )
    file: Text = Field("{id}.mp4", description="each movie's path in the set folder; {id}: the stimulus id")
    duration: Seconds | None = Field(None, description="seconds of each movie from its start (default: all)")


class StimulusTable(ScheduleFields):
    """[[stimulus]]: one more movie, e.g. of a sweep: a method (or a prototype) and any one schedule."""

    id: Name
    method: Annotated[str, OneOf((*METHOD_NAMES, PROTOTYPE))]
    prototype: Annotated[int, Range(0)] | None = Field(None, description='the index, for method = "prototype"')
    file: Text | None = None
    duration: Seconds | None = None
    render: RenderTable | None = None


class StimuliDocument(Table):
    """A stimulus-set protocol (morphlab stimuli build): the morph, the movies and how they are rendered."""

    morph: MorphTable
    stimuli: StimuliTable | None = None
    render: RenderTable | None = None
    stimulus: Annotated[list[StimulusTable], ArrayOfTables("movie")] = []

    @model_validator(mode="after")
    def _prototypes(self) -> StimuliDocument:
        n = len(self.morph.prototypes)
        names = self.stimuli.prototype_names if self.stimuli else None
        if names is not None and len(names) not in (0, n):
            fail(f"expected {n} names (one per prototype) or [], found {len(names)}", "stimuli", "prototype_names")
        for i, s in enumerate(self.stimulus):
            if s.method == PROTOTYPE and (s.prototype is None or s.prototype >= n):
                fail(f"expected a prototype index 0 .. {n - 1}, found {s.prototype}", "stimulus", i, "prototype")
        return self
