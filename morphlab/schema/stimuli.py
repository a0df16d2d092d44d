"""The stimulus-set protocol's schema (protocols/stimuli_*.toml; read by
morphlab.stimuli.render.protocol.read_set_protocol): the [morph] table of a morph protocol, [stimuli], the
rendering parameters [render] (with [render.camera], [render.floor], [render.light], [render.colors]; read by
morphlab.stimuli.render.settings.read_render_settings, which also gives the style's defaults) and optional
[[stimulus]] movies.

The models hold every field's type, range and default and the rules within the file; the reader checks what needs
more than the file: the prototype files, movie paths inside the set folder (a link out of it), the weights
against the engine's schedule, every id and file once (ids default to the prototype files' names), and the sample
count against the settings a stimulus inherits.
"""

from __future__ import annotations

from string import Formatter
from typing import Annotated, Literal

from pydantic import AfterValidator, Field, model_validator

from morphlab.manifest import FPS_RANGE, ID
from morphlab.schema.core import ArrayOfTables, Expect, OneOf, Range, Table, fail, found
from morphlab.schema.morph import MorphTable, ScheduleFields, prototype_index
from morphlab.stimuli.morph.defaults import METHOD_NAMES

PROTOTYPE = "prototype"  # the method of a prototype movie (a unit-weight morph), in the protocol and the manifest
STYLES = ("avatar", "points")
FORMATS = ("mp4", "png")
CAMERA_MODES = ("follow", "fixed")
REFERENCES = ("facing", "travel", "world")
PATTERNS = ("checker", "grid", "none")
POINT_SETS = ("body", "joints")
ANTIALIAS = ("auto", "msaa", "supersample")
MSAA_SAMPLES = (2, 4, 8, 16)  # what GL drivers offer (llvmpipe: 4 only, NVIDIA: up to 32)
GRID_SAMPLES = (4, 9, 16)  # supersampling: k x k samples per pixel
SAMPLES = (0, *sorted({*MSAA_SAMPLES, *GRID_SAMPLES}))
MAX_FILL = 0.95  # a fuller frame leaves no room for the framing margin (render/camera.py)
PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow")
SHADOW_SIZES = tuple(2**k for k in range(6, 14))  # 64 .. 8192 texels


def _one_placeholder(pattern: str) -> str:
    """A movie's file pattern has {id} as its only placeholder: no attribute, index, conversion or format spec,
    so that a pattern cannot reach into Python objects."""
    try:
        fields = list(Formatter().parse(pattern))
    except ValueError:
        fields = None
    if fields is None or any(f is not None and (f != "id" or spec or conv) for _, f, spec, conv in fields):
        fail(f"expected {{id}} as the only placeholder (no . [ ! :), found {pattern!r}")
    return pattern


def movie_file(pattern: str, sid: str) -> str:
    """A checked file pattern with the stimulus id put in ({{ and }} are braces)."""
    return "".join(text + (sid if f is not None else "") for text, f, _, _ in Formatter().parse(pattern))


Name = Annotated[str, Field(pattern=f"^{ID.pattern}$"), Expect("a name of letters, digits and _ . + - (not first)")]
FilePattern = Annotated[
    str, Field(pattern=r"\S"), Expect("a file name such as '{id}.mp4'"), AfterValidator(_one_placeholder)
]
Color = Annotated[
    list[Annotated[float, Range(0, 1)]],
    Field(min_length=3, max_length=3),
    Expect("an sRGB colour [r, g, b] with values in 0 .. 1"),
]
Pixels = Annotated[
    int, Field(ge=2, le=8192, multiple_of=2), Expect("an even number of pixels >= 2 (H.264 yuv420p needs even sizes)")
]
Seconds = Annotated[float, Range(0, open_lo=True, what="a duration in s")]


class CameraTable(Table):
    """[render.camera]: where the camera is and what it follows."""

    mode: Annotated[str, OneOf(CAMERA_MODES)] = "follow"
    reference: Annotated[str, OneOf(REFERENCES)] = "facing"
    azimuth: Annotated[float, Range(-360, 360)] = 25.0
    elevation: Annotated[float, Range(-89, 89)] = 8.0
    distance: Annotated[float, Range(0, 1000, open_lo=True)] = 4.5
    target_height: Annotated[float, Range(-100, 100)] = 0.9
    fov: Annotated[float, Range(1, 170)] = 35.0
    smoothing: Annotated[float, Range(0, 60)] = 0.5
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

    pattern: Annotated[str, OneOf(PATTERNS)] = "checker"
    tile: Annotated[float, Range(0, 100, open_lo=True)] = 0.5
    colors: Annotated[
        list[Color], Field(min_length=2, max_length=2), Expect("two sRGB colours [[r, g, b], [r, g, b]] in 0 .. 1")
    ] = [[0.78, 0.78, 0.76], [0.52, 0.52, 0.50]]
    height: Annotated[
        Annotated[float, Range(-100, 100)] | Literal["auto"], Expect('"auto" or a height in m (-100 .. 100)')
    ] = "auto"


class LightTable(Table):
    """[render.light]: the key light (relative to the camera), ambient light and shadows."""

    azimuth: Annotated[float, Range(-360, 360)] = 40.0
    elevation: Annotated[float, Range(1, 90)] = 55.0
    intensity: Annotated[float, Range(0, 100)] = 1.2
    ambient: Annotated[float, Range(0, 10)] = 0.45
    shadows: bool = True
    shadow_size: Annotated[int, OneOf(SHADOW_SIZES)] = 512
    shadow_extent: Annotated[
        Annotated[float, Range(0, 1000, open_lo=True)] | Literal["auto"],
        Expect('"auto" or a half-width in m (> 0 and <= 1000)'),
    ] = "auto"


class ColorsTable(Table):
    """[render.colors]: the avatar's colours and the points' colour."""

    shirt: Color = [0.42, 0.55, 0.72]
    trousers: Color = [0.22, 0.26, 0.36]
    skin: Color = [0.86, 0.69, 0.57]
    shoes: Color = [0.16, 0.15, 0.15]
    dots: Color = [1.0, 1.0, 1.0]


class RenderTable(Table):
    """[render]: every rendering parameter of the movies (a stimulus' own render table overrides it)."""

    style: Annotated[str, OneOf(STYLES)] = "avatar"
    width: Pixels = 640
    height: Pixels = 480
    fps: Annotated[float, Range(*FPS_RANGE, what="a frame rate in Hz")] = 60.0
    format: Annotated[str, OneOf(FORMATS)] = "mp4"
    crf: Annotated[int, Range(0, 51)] = 18
    preset: Annotated[str, OneOf(PRESETS)] = "superfast"
    platform: Annotated[str, OneOf(("egl", "osmesa"))] = "egl"
    samples: Annotated[int, OneOf(SAMPLES)] = 4
    antialias: Annotated[str, OneOf(ANTIALIAS)] = "auto"
    background: Color | None = Field(None, description="sRGB 0..1 (default: light blue; points style: black)")
    colors: ColorsTable | None = None
    points: Annotated[str, OneOf(POINT_SETS)] = "body"
    dot_size: Annotated[float, Range(0, 1, open_lo=True)] = 0.035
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
    file: FilePattern = Field("{id}.mp4", description="each movie's path in the set folder; {id}: the stimulus id")
    duration: Seconds | None = Field(None, description="seconds of each movie from its start (default: all)")


class StimulusTable(ScheduleFields):
    """[[stimulus]]: one more movie, e.g. of a sweep: a method (or a prototype) and any one schedule."""

    id: Name
    method: Annotated[str, OneOf((*METHOD_NAMES, PROTOTYPE))]
    prototype: Annotated[int, Range(0)] | None = Field(None, description='the index, for method = "prototype"')
    file: FilePattern | None = Field(None, description="default: [stimuli]'s")
    duration: Seconds | None = Field(None, description="default: [stimuli]'s")
    render: RenderTable | None = Field(None, description="overrides [render]")


class StimuliDocument(Table):
    """A stimulus-set protocol (morphlab stimuli build): the morph, the movies and how they are rendered."""

    morph: MorphTable
    stimuli: StimuliTable | None = None
    render: RenderTable | None = None
    stimulus: Annotated[list[StimulusTable], ArrayOfTables("movie")] = []

    @model_validator(mode="after")
    def _movies(self) -> StimuliDocument:
        n = len(self.morph.prototypes)
        table = self.stimuli or StimuliTable()
        names = table.prototype_names
        if names is not None and len(names) not in (0, n):
            fail(
                f"expected {n} names (one per prototype) or [], found {len(names)} ({found(names)})",
                "stimuli",
                "prototype_names",
            )
        for i, s in enumerate(self.stimulus):
            expected = prototype_index(s.prototype, n)
            if s.method == PROTOTYPE and expected:
                fail(f"expected {expected}, found {found(s.prototype)}", "stimulus", i, "prototype")
        if not (table.methods or names is None or names or self.stimulus):
            fail("expected at least one stimulus (methods, prototype_names or [[stimulus]])", "stimuli")
        return self
