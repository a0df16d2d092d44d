"""Rendering parameters: every one has a default, and a protocol's [render] table may set any of them.

    [render]
    style = "avatar"           # "avatar" (shaded body) or "points" (point-light display)
    width = 640                # pixels, even (H.264 yuv420p)
    height = 480
    fps = 60                   # movie frame rate, 1 .. 1000 Hz; the motion is resampled to it (core.ops)
    format = "mp4"             # "mp4" (H.264, yuv420p, constant rate, no audio) or "png" (a folder of frames:
                               # `stimuli render` only; a set is built to be shown, in mp4)
    crf = 18                   # H.264 quality (0 lossless .. 51)
    preset = "superfast"       # x264 speed/size trade-off (about the same quality at a given crf; slower:
                               # smaller files; benchmarks/bench_render.py times the encoder)
    platform = "egl"           # "egl" or "osmesa" (render/platform.py)
    samples = 4                # anti-aliasing samples per pixel: 0 (off), 2, 4, 8 or 16 (MSAA, "auto"); 4, 9 or
                               # 16 (supersampling: a 2x2, 3x3 or 4x4 grid)
    antialias = "auto"         # "auto": multisampling (MSAA) where the OpenGL renderer offers that sample count,
                               # else supersampling on the smallest square grid with at least that many samples;
                               # "msaa" (an error where it is not offered); "supersample": drawn at k times the
                               # size and box-filtered to it in numpy (render/renderer.py says which path a
                               # renderer takes, the manifest's renderer names the one taken)
    background = [0.62, 0.72, 0.82]        # sRGB 0..1 (points: black)
    colors = { shirt = [...], trousers = [...], skin = [...], shoes = [...], dots = [...] }
    points = "body"            # points style: "body" (13 joints: head, shoulders, elbows, wrists, hips,
                               # knees, ankles), "joints" (every skeleton joint); markers: every marker
    dot_size = 0.035           # points style: dot diameter, m
    [render.camera]
    mode = "follow"            # "follow": the figure's horizontal path, smoothed; "fixed": the path's centre
    reference = "facing"       # azimuth 0 is: "facing" (the figure's facing in the first frame), "travel"
                               # (its direction of travel), "world" (+Z)
    azimuth = 25               # degrees about the vertical axis, counter-clockwise seen from above
    elevation = 8              # degrees above the horizontal
    distance = 4.5             # m from the target
    target_height = 0.9        # m above the floor
    fill = 0.7                 # not set by default; 0 < fill <= 0.95: instead of distance and target_height, frame the
                               # figure: its tallest frame fills this share of the frame height, nothing of it is
                               # cut in any frame, centred vertically over the movie (render/camera.py framing);
                               # a table that sets distance or target_height without fill turns it off
    fov = 35                   # vertical field of view, degrees
    smoothing = 0.5            # follow: standard deviation of the Gaussian smoothing of the path, s
    [render.floor]
    pattern = "checker"        # "checker", "grid" or "none"
    tile = 0.5                 # m
    colors = [[0.78, 0.78, 0.76], [0.52, 0.52, 0.50]]
    height = "auto"            # m, or "auto": the feet's lowest level (5th percentile over the frames)
    [render.light]
    azimuth = 40               # degrees, relative to the camera's azimuth (the light comes from over the
    elevation = 55             # camera's shoulder); elevation above the horizontal
    intensity = 1.2
    ambient = 0.45
    shadows = true
    shadow_size = 512          # shadow map texels per side (power of two)
    shadow_extent = "auto"     # m: half-width of the shadowed square around the figure, or "auto": the
                               # smallest that holds the whole figure in every frame, seen from the light

Defaults depend on the style: the points style has a black background, no floor and no shadows unless set. The
table's schema (every field's type, range and default): morphlab.schema.stimuli.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from morphlab.errors import InputError
from morphlab.schema.core import validate
from morphlab.schema.stimuli import (
    GRID_SAMPLES,
    MSAA_SAMPLES,
    CameraTable,
    ColorsTable,
    FloorTable,
    LightTable,
    RenderTable,
)

Color = tuple[float, float, float]
GROUPS = ("camera", "floor", "light", "colors")  # the sub-tables of [render]
# the defaults, as the schema gives them
_CAMERA, _FLOOR, _LIGHT, _COLORS, _RENDER = CameraTable(), FloorTable(), LightTable(), ColorsTable(), RenderTable()


def _color(values: list[float]) -> Color:
    return (values[0], values[1], values[2])


@dataclass(frozen=True)
class Camera:
    mode: str = _CAMERA.mode
    reference: str = _CAMERA.reference
    azimuth: float = _CAMERA.azimuth
    elevation: float = _CAMERA.elevation
    distance: float = _CAMERA.distance
    target_height: float = _CAMERA.target_height
    fov: float = _CAMERA.fov
    smoothing: float = _CAMERA.smoothing
    fill: float | None = _CAMERA.fill


@dataclass(frozen=True)
class Floor:
    pattern: str = _FLOOR.pattern
    tile: float = _FLOOR.tile
    colors: tuple[Color, Color] = (_color(_FLOOR.colors[0]), _color(_FLOOR.colors[1]))
    height: float | str = _FLOOR.height


@dataclass(frozen=True)
class Light:
    azimuth: float = _LIGHT.azimuth
    elevation: float = _LIGHT.elevation
    intensity: float = _LIGHT.intensity
    ambient: float = _LIGHT.ambient
    shadows: bool = _LIGHT.shadows
    shadow_size: int = _LIGHT.shadow_size
    shadow_extent: float | str = _LIGHT.shadow_extent


@dataclass(frozen=True)
class Colors:
    shirt: Color = _color(_COLORS.shirt)
    trousers: Color = _color(_COLORS.trousers)
    skin: Color = _color(_COLORS.skin)
    shoes: Color = _color(_COLORS.shoes)
    dots: Color = _color(_COLORS.dots)


@dataclass(frozen=True)
class RenderSettings:
    """All rendering parameters of one movie (see the module docstring)."""

    style: str = _RENDER.style
    width: int = _RENDER.width
    height: int = _RENDER.height
    fps: float = _RENDER.fps
    format: str = _RENDER.format
    crf: int = _RENDER.crf
    preset: str = _RENDER.preset
    platform: str = _RENDER.platform
    samples: int = _RENDER.samples
    antialias: str = _RENDER.antialias
    background: Color = (0.62, 0.72, 0.82)  # the avatar style's light blue
    colors: Colors = field(default_factory=Colors)
    points: str = _RENDER.points
    dot_size: float = _RENDER.dot_size
    camera: Camera = field(default_factory=Camera)
    floor: Floor = field(default_factory=Floor)
    light: Light = field(default_factory=Light)

    def as_dict(self) -> dict:
        """Every parameter, as plain JSON values (the manifest's "render")."""
        return asdict(self)


# the points style's defaults where they differ: a black background, no floor, no shadows
POINTS = RenderSettings(style="points", background=(0.0, 0.0, 0.0), floor=Floor(pattern="none"),
                        light=Light(shadows=False))  # fmt: skip


def read_render_settings(
    table: Any, source: str | Path, prefix: str = "render", base: RenderSettings | None = None
) -> RenderSettings:
    """RenderSettings from a [render] table (None: the defaults), checked by the schema.

    Parameters
    ----------
    table : dict or None
        The table's values (see the module docstring); absent fields keep ``base``'s (or the defaults).
    source : str or Path
        The file, for error messages.
    prefix : str
        How errors name the table (e.g. "render" or "stimulus[2].render").
    base : RenderSettings, optional
        Settings the table overrides (a stimulus' own table over the set's).

    Returns
    -------
    RenderSettings

    Raises
    ------
    InputError
        Naming the file and field, with what was expected and found.
    """
    return settings_of(validate(RenderTable, {} if table is None else table, source, prefix), source, prefix, base)


def settings_of(
    spec: RenderTable, source: str | Path, prefix: str = "render", base: RenderSettings | None = None
) -> RenderSettings:
    """The settings of a checked [render] table: the fields it sets over ``base`` (None: its style's defaults).

    A camera table that sets distance or target_height without fill turns ``base``'s framing off. InputError
    (naming ``source`` and the field under ``prefix``) when the sample count does not suit the anti-aliasing
    method the table and ``base`` give together.
    """
    if base is None:
        base = POINTS if spec.style == "points" else RenderSettings()
    given = spec.model_fields_set
    out = replace(base, **{k: _value(getattr(spec, k)) for k in given - set(GROUPS)})
    for group in (g for g in GROUPS if g in given):
        table = getattr(spec, group)
        changes = {k: _value(getattr(table, k)) for k in table.model_fields_set}
        if group == "camera" and {"distance", "target_height"} & table.model_fields_set:
            changes["fill"] = None
        out = replace(out, **{group: replace(getattr(out, group), **changes)})
    _check_samples(out, given, source, prefix)
    return out


def _value(value: Any) -> Any:
    """A table's value as the settings hold it: lists (colours, pairs of colours) as tuples."""
    return tuple(_value(v) for v in value) if isinstance(value, list) else value


def _check_samples(settings: RenderSettings, given: set[str], source: str | Path, prefix: str) -> None:
    """The sample count must suit the anti-aliasing method: a square grid to supersample, a power of two else."""
    n, method = settings.samples, settings.antialias
    allowed = GRID_SAMPLES if method == "supersample" else MSAA_SAMPLES
    if n and n not in allowed:
        key = "samples" if "samples" in given else "antialias"
        raise InputError(source, f"{prefix}.{key}", f"expected samples = 0 or one of {', '.join(map(str, allowed))} "
                         f"with antialias = {method!r}, found samples = {n}")  # fmt: skip
