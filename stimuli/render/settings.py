"""Rendering parameters: every one has a default, and a protocol's [render] table may set any of them.

    [render]
    style = "avatar"           # "avatar" (shaded body) or "points" (point-light display)
    width = 640                # pixels, even (H.264 yuv420p)
    height = 480
    fps = 60                   # movie frame rate, 1 .. 1000 Hz; the motion is resampled to it (core.ops)
    format = "mp4"             # "mp4" (H.264, yuv420p, constant rate, no audio) or "png" (a folder of frames)
    crf = 18                   # H.264 quality (0 lossless .. 51)
    preset = "superfast"       # x264 speed/size trade-off (about the same quality at a given crf; slower:
                               # smaller files). 640x480: 6 ms of CPU per frame against veryfast's 8, PSNR to the
                               # rendered frames 39.8 against 38.5 dB, files 1.6x larger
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

Defaults depend on the style: the points style has a black background, no floor and no shadows unless set.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

from morphlab.errors import InputError
from morphlab.manifest import FPS_RANGE

STYLES = ("avatar", "points")
FORMATS = ("mp4", "png")
CAMERA_MODES = ("follow", "fixed")
REFERENCES = ("facing", "travel", "world")
PATTERNS = ("checker", "grid", "none")
POINT_SETS = ("body", "joints")
ANTIALIAS = ("auto", "msaa", "supersample")
MSAA_SAMPLES = (2, 4, 8, 16)  # what GL drivers offer (llvmpipe: 4 only, NVIDIA: up to 32)
GRID_SAMPLES = (4, 9, 16)  # supersampling: k x k samples per pixel
MAX_FILL = 0.95  # a fuller frame leaves no room for the framing margin (render/camera.py)
PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow")

Color = tuple[float, float, float]


@dataclass(frozen=True)
class Camera:
    mode: str = "follow"
    reference: str = "facing"
    azimuth: float = 25.0
    elevation: float = 8.0
    distance: float = 4.5
    target_height: float = 0.9
    fov: float = 35.0
    smoothing: float = 0.5
    fill: float | None = None


@dataclass(frozen=True)
class Floor:
    pattern: str = "checker"
    tile: float = 0.5
    colors: tuple[Color, Color] = ((0.78, 0.78, 0.76), (0.52, 0.52, 0.50))
    height: float | str = "auto"


@dataclass(frozen=True)
class Light:
    azimuth: float = 40.0
    elevation: float = 55.0
    intensity: float = 1.2
    ambient: float = 0.45
    shadows: bool = True
    shadow_size: int = 512
    shadow_extent: float | str = "auto"


@dataclass(frozen=True)
class Colors:
    shirt: Color = (0.42, 0.55, 0.72)
    trousers: Color = (0.22, 0.26, 0.36)
    skin: Color = (0.86, 0.69, 0.57)
    shoes: Color = (0.16, 0.15, 0.15)
    dots: Color = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class RenderSettings:
    """All rendering parameters of one movie (see the module docstring)."""

    style: str = "avatar"
    width: int = 640
    height: int = 480
    fps: float = 60.0
    format: str = "mp4"
    crf: int = 18
    preset: str = "superfast"
    platform: str = "egl"
    samples: int = 4
    antialias: str = "auto"
    background: Color = (0.62, 0.72, 0.82)
    colors: Colors = field(default_factory=Colors)
    points: str = "body"
    dot_size: float = 0.035
    camera: Camera = field(default_factory=Camera)
    floor: Floor = field(default_factory=Floor)
    light: Light = field(default_factory=Light)

    def as_dict(self) -> dict:
        """Every parameter, as plain JSON values (the manifest's "render")."""
        return asdict(self)


_POINTS_DEFAULTS = {"background": (0.0, 0.0, 0.0)}


def _number(lo: float, hi: float = math.inf, integer: bool = False, open_lo: bool = False):
    def check(v):
        if isinstance(v, bool) or not isinstance(v, int if integer else (int, float)) or not math.isfinite(v):
            return None
        ok = (v > lo if open_lo else v >= lo) and v <= hi
        return (int(v) if integer else float(v)) if ok else None

    kind = "an integer" if integer else "a number"
    bound = f"> {lo:g}" if open_lo else f">= {lo:g}"
    return check, f"{kind} {bound}" + (f" and <= {hi:g}" if hi < math.inf else "")


def _choice(options):
    return (lambda v: v if v in options else None), f"one of {', '.join(map(repr, options))}"


def _count(options):
    """An integer among ``options`` (not a bool or a float, which ``in`` would let through: False == 0)."""
    return (
        lambda v: v if isinstance(v, int) and not isinstance(v, bool) and v in options else None
    ), f"one of {', '.join(map(str, options))}"


def _color():
    def check(v):
        if (
            isinstance(v, list)
            and len(v) == 3
            and all(isinstance(c, (int, float)) and not isinstance(c, bool) and 0 <= c <= 1 for c in v)
        ):
            return tuple(float(c) for c in v)
        return None

    return check, "an sRGB colour [r, g, b] with values in 0 .. 1"


def _even():
    def check(v):
        return v if isinstance(v, int) and not isinstance(v, bool) and v >= 2 and v % 2 == 0 and v <= 8192 else None

    return check, "an even number of pixels >= 2 (H.264 yuv420p needs even sizes)"


def _power_of_two():
    def check(v):
        return v if isinstance(v, int) and not isinstance(v, bool) and 64 <= v <= 8192 and v & (v - 1) == 0 else None

    return check, "a power of two between 64 and 8192"


def _bool():
    return (lambda v: v if isinstance(v, bool) else None), "true or false"


def _auto(number, what: str):
    """A number check that also accepts "auto"."""
    return (lambda v: v if v == "auto" else number[0](v)), f'"auto" or {what} ({number[1]})'


def _floor_colors():
    col = _color()[0]

    def check(v):
        if isinstance(v, list) and len(v) == 2 and all(col(c) is not None for c in v):
            return tuple(col(c) for c in v)
        return None

    return check, "two sRGB colours [[r, g, b], [r, g, b]]"


CHECKS = {
    None: {
        "style": _choice(STYLES),
        "width": _even(),
        "height": _even(),
        "fps": _number(*FPS_RANGE),  # what a set's manifest accepts
        "format": _choice(FORMATS),
        "crf": _number(0, 51, integer=True),
        "preset": _choice(PRESETS),
        "platform": _choice(("egl", "osmesa")),
        "samples": _count((0, *sorted({*MSAA_SAMPLES, *GRID_SAMPLES}))),
        "antialias": _choice(ANTIALIAS),
        "background": _color(),
        "points": _choice(POINT_SETS),
        "dot_size": _number(0, 1, open_lo=True),
    },
    "camera": {
        "mode": _choice(CAMERA_MODES),
        "reference": _choice(REFERENCES),
        "azimuth": _number(-360, 360),
        "elevation": _number(-89, 89),
        "distance": _number(0, 1000, open_lo=True),
        "target_height": _number(-100, 100),
        "fov": _number(1, 170),
        "smoothing": _number(0, 60),
        "fill": _number(0, MAX_FILL, open_lo=True),
    },
    "floor": {
        "pattern": _choice(PATTERNS),
        "tile": _number(0, 100, open_lo=True),
        "colors": _floor_colors(),
        "height": _auto(_number(-100, 100), "a height in m"),
    },
    "light": {
        "azimuth": _number(-360, 360),
        "elevation": _number(1, 90),
        "intensity": _number(0, 100),
        "ambient": _number(0, 10),
        "shadows": _bool(),
        "shadow_size": _power_of_two(),
        "shadow_extent": _auto(_number(0, 1000, open_lo=True), "a half-width in m"),
    },
    "colors": {name: _color() for name in ("shirt", "trousers", "skin", "shoes", "dots")},
}
_TYPES = {"camera": Camera, "floor": Floor, "light": Light, "colors": Colors}


def render_settings(table: dict | None, source, prefix: str = "render", base: RenderSettings | None = None):
    """RenderSettings from a [render] table (None: the defaults), each field checked.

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
    table = {} if table is None else table
    if not isinstance(table, dict):
        raise InputError(source, prefix, f"expected a table, found {table!r}")
    style = table.get("style", base.style if base else "avatar")
    if base is None and style == "points":
        base = RenderSettings(
            style="points",
            background=_POINTS_DEFAULTS["background"],
            floor=Floor(pattern="none"),
            light=Light(shadows=False),
        )
    out = base or RenderSettings()
    for group, checks in CHECKS.items():
        values = table if group is None else table.get(group, {})
        where = prefix if group is None else f"{prefix}.{group}"
        if not isinstance(values, dict):
            raise InputError(source, where, f"expected a table, found {values!r}")
        known = set(checks) | (set(_TYPES) if group is None else set())
        unknown = sorted(set(values) - known)
        if unknown:
            raise InputError(
                source, f"{where}.{unknown[0]}", f"unknown field; expected one of {', '.join(sorted(known))}"
            )
        changes = {}
        for key, (check, what) in checks.items():
            if key in values:
                value = check(values[key])
                if value is None:
                    raise InputError(source, f"{where}.{key}", f"expected {what}, found {values[key]!r}")
                changes[key] = value
        if group == "camera":
            _framing(values, changes, source, where)
        if group is None:
            out = replace(out, **changes)
        elif changes:
            out = replace(out, **{group: replace(getattr(out, group), **changes)})
    _check_samples(out, table, source, prefix)
    return out


def _framing(values: dict, changes: dict, source, where: str) -> None:
    """fill decides the distance and the aim's height: not both in one table; either without fill turns it off."""
    placed = sorted({"distance", "target_height"} & set(values))
    if "fill" in values and placed:
        raise InputError(source, f"{where}.fill", f"expected either fill or {' and '.join(placed)} (fill chooses "
                         f"the distance and the target height), found both")  # fmt: skip
    if placed:
        changes["fill"] = None


def _check_samples(settings: RenderSettings, table: dict, source, prefix: str) -> None:
    """The sample count must suit the anti-aliasing method: a square grid to supersample, a power of two else."""
    n, method = settings.samples, settings.antialias
    allowed = GRID_SAMPLES if method == "supersample" else MSAA_SAMPLES
    if n and n not in allowed:
        field = "samples" if "samples" in table else "antialias"
        raise InputError(source, f"{prefix}.{field}", f"expected samples = 0 or one of {', '.join(map(str, allowed))} "
                         f"with antialias = {method!r}, found samples = {n}")  # fmt: skip
