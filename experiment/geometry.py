"""Display geometry: sizes in degrees of visual angle as pixels on the lab's screen.

The geometry is the screen's visible width (cm), the eye's distance from it (cm) and the screen's resolution
(pixels). An extent of ``deg`` degrees centred on the line of sight covers ``2 * d * tan(deg / 2)`` cm on a flat
screen at distance ``d`` (the exact formula, not the small-angle approximation ``d * deg * pi / 180``, which is
2.3 % short at 30 degrees), times the screen's pixels per cm. "Pixels per degree" is that for one degree.

The resolution is the physical display's: the screen PsychoPy opens its window on (screen 0, as pyglet reports
it), whether the window is full screen or not, because a degree depends on the monitor's pixels per cm and not
on the window's size. Under Xvfb that is the size of the virtual screen (``-screen 0 WIDTHxHEIGHTxDEPTH``).
The width and distance come from the protocol's ``[display]`` table or from a PsychoPy Monitor Center profile
(``display.monitor``); values given in the protocol override the profile's. A profile's own size in pixels is
recorded, not used: the width in cm is the image's, whatever resolution the display runs at.

The numbers need no PsychoPy; only reading a Monitor Center profile imports it (`read_profile`), and finding the
resolution imports pyglet (`screen_resolution`).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from morphlab.errors import InputError
from morphlab.experiment.protocol import Display, Protocol
from morphlab.experiment.screens import layout as page

EXACT = "2 * distance * tan(degrees / 2)"  # how an extent in degrees becomes centimetres (stored with the session)


def extent_cm(degrees: float, distance_cm: float) -> float:
    """Centimetres on a flat screen covered by `degrees` of visual angle centred on the line of sight (exact).

    >>> round(extent_cm(10, 57), 4)
    9.9737
    """
    return 2 * distance_cm * math.tan(math.radians(degrees) / 2)


def pixels(degrees: float, screen_width_cm: float, viewing_distance_cm: float, screen_width_px: int) -> float:
    """Pixels covered by `degrees` of visual angle centred on the screen (exact formula, see the module).

    Parameters
    ----------
    degrees : float
        The extent in degrees of visual angle.
    screen_width_cm, viewing_distance_cm : float
        The screen's visible width and the eye's distance from it.
    screen_width_px : int
        The screen's horizontal resolution (the physical display's, not the window's).
    """
    return extent_cm(degrees, viewing_distance_cm) * screen_width_px / screen_width_cm


def pixels_per_degree(screen_width_cm: float, viewing_distance_cm: float, screen_width_px: int) -> float:
    """Pixels covered by one degree at the centre of the screen (exact formula).

    >>> round(pixels_per_degree(37.5, 57, 1280), 3)
    33.958
    """
    return pixels(1.0, screen_width_cm, viewing_distance_cm, screen_width_px)


@dataclass(frozen=True)
class Geometry:
    """A resolved display geometry."""

    screen_width_cm: float
    viewing_distance_cm: float
    screen_px: tuple[int, int]  # the physical display's resolution
    monitor: str = ""  # the Monitor Center profile read, "" none
    profile: dict | None = None  # what the profile said (width_cm, distance_cm, size_px), for the record

    @property
    def pixels_per_degree(self) -> float:
        return pixels_per_degree(self.screen_width_cm, self.viewing_distance_cm, self.screen_px[0])

    def pixels(self, degrees: float) -> float:
        """Pixels covered by `degrees` centred on the screen."""
        return pixels(degrees, self.screen_width_cm, self.viewing_distance_cm, self.screen_px[0])

    def as_dict(self) -> dict:
        """The geometry as stored with a session (JSON types)."""
        return {
            "screen_width_cm": self.screen_width_cm,
            "viewing_distance_cm": self.viewing_distance_cm,
            "screen_px": list(self.screen_px),
            "monitor": self.monitor,
            "monitor_profile": self.profile,
            "pixels_per_degree": round(self.pixels_per_degree, 4),
            "formula": EXACT,
        }


def read_profile(name: str, source: str | Path) -> dict[str, Any]:
    """A PsychoPy Monitor Center profile's width (cm), distance (cm) and size (pixels), None where it has none.

    Raises
    ------
    InputError
        Naming `source` and ``display.monitor``, for a name that is no profile (the known ones listed) or a
        profile file that cannot be read.
    """
    from psychopy import logging

    logging.console.setLevel(logging.ERROR)  # its notices (a "testMonitor" made on import) would reach stdout
    from psychopy import monitors

    known = sorted(monitors.getAllMonitors())  # the profile files: a name outside them is never opened as a path
    if name not in known:
        raise InputError(
            source,
            "display.monitor",
            f"expected the name of a PsychoPy Monitor Center profile, found {name!r}; the profiles in "
            f"{monitors.calibTools.monitorFolder} are: {', '.join(known) or 'none'}",
        )
    try:
        mon = monitors.Monitor(name, verbose=False, autoLog=False)
        calib = mon.currentCalib
    except Exception as exc:  # noqa: BLE001  (json_tricks and the profile's own checks raise anything)
        raise InputError(source, "display.monitor", f"the profile {name!r} cannot be read ({exc})") from None

    def positive(value: object) -> float | None:
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
            return None
        return float(value) if float(value) > 0 else None

    given = calib.get("sizePix")
    size = [positive(v) for v in given] if isinstance(given, (list, tuple)) and len(given) == 2 else [None]
    return {
        "width_cm": positive(calib.get("width")),
        "distance_cm": positive(calib.get("distance")),
        "size_px": None if None in size else [int(v) for v in size if v is not None],
    }


def screen_resolution() -> tuple[int, int]:
    """The resolution of the screen PsychoPy opens its window on (screen 0 of the default display, as pyglet
    reports it; under Xvfb the virtual screen's size)."""
    import pyglet

    screen = pyglet.canvas.get_display().get_screens()[0]
    return int(screen.width), int(screen.height)


def resolve(display: Display, source: str | Path, screen_px: tuple[int, int]) -> Geometry | None:
    """The display's geometry, or None where the protocol gives none.

    Raises
    ------
    InputError
        For an unknown profile, or a profile lacking the width or the distance the protocol does not give.
    """
    width, distance, profile = display.screen_width_cm, display.viewing_distance_cm, None
    if display.monitor:
        profile = read_profile(display.monitor, source)
        width = width if width is not None else profile["width_cm"]
        distance = distance if distance is not None else profile["distance_cm"]
        for value, what, key in ((width, "width", "screen_width_cm"), (distance, "distance", "viewing_distance_cm")):
            if value is None:
                raise InputError(
                    source,
                    "display.monitor",
                    f"the Monitor Center profile {display.monitor!r} has no screen {what}: set it in Monitor Center "
                    f"or give display.{key}",
                )
    if width is None or distance is None:
        return None
    return Geometry(float(width), float(distance), (int(screen_px[0]), int(screen_px[1])), display.monitor, profile)


def window_size(display: Display, screen_px: tuple[int, int]) -> tuple[int, int]:
    """The window's size in pixels: the screen's when full screen, else ``display.size``."""
    width, height = screen_px if display.fullscreen else display.size
    return width, height


def check_fits(
    display: Display,
    source: str | Path,
    geometry: Geometry | None,
    window_px: tuple[int, int],
    movies: Sequence[tuple[str, int, int]] = (),
) -> None:
    """Refuse sizes in degrees the window cannot show: the movie (``movie_width_deg``, each of `movies` (id,
    width, height) at its aspect ratio) wider or taller than the window, or letters (``text_height_deg``) at
    which the rating page, its proportions kept, would be wider than the window or its button and header
    would not hold a line.

    Raises
    ------
    InputError
        Naming `source` and the field, with the pixels needed and the window's.
    """
    if geometry is None:
        return
    win_w, win_h = window_px
    ppd = f"{geometry.pixels_per_degree:.2f} px per degree"
    if display.movie_width_deg is not None:
        width = geometry.pixels(display.movie_width_deg)
        tallest = max(movies, key=lambda m: m[2] / m[1], default=None)
        height = None if tallest is None else width * tallest[2] / tallest[1]
        if round(width) > win_w or (height is not None and round(height) > win_h):
            shown = f"{round(width)} px wide" if height is None else f"{round(width)}x{round(height)} px"
            movie = "" if tallest is None else f" (movie {tallest[0]}, {tallest[1]}x{tallest[2]} in the set)"
            raise InputError(
                source,
                "display.movie_width_deg",
                f"{display.movie_width_deg:g} degrees is {shown} at {ppd}{movie}; the window is {win_w}x{win_h} "
                "px: give a smaller movie_width_deg, or a larger window",
            )
    if display.text_height_deg is not None:
        letter = geometry.pixels(display.text_height_deg)
        need_w, need_h = page.needed_px(letter, win_h)
        if round(need_w) > win_w or round(need_h) > win_h:
            raise InputError(
                source,
                "display.text_height_deg",
                f"{display.text_height_deg:g} degrees is {letter:.1f} px letters at {ppd}; the rating page at that "
                f"size needs a window of {round(need_w)}x{round(need_h)} px, the window is {win_w}x{win_h} px: give "
                "a smaller text_height_deg, or a larger window",
            )


def check_session(protocol: Protocol, stimuli) -> Geometry | None:
    """The geometry of a session's display, its sizes in degrees checked against the window before it opens.

    Parameters
    ----------
    protocol : Protocol
    stimuli : SessionStimuli
        The session's movies (their sizes: a movie's height in degrees follows its aspect ratio).

    Raises
    ------
    InputError
        For an unknown or incomplete monitor profile, or a movie or text in degrees that the window cannot show.
    """
    display = protocol.display
    if display.screen_width_cm is None and display.viewing_distance_cm is None and not display.monitor:
        return None
    screen_px = screen_resolution()
    geometry = resolve(display, protocol.path, screen_px)
    ids = [sid for block in protocol.blocks for sid in (*block.practice, *block.stimuli)]
    movies = [(sid, stimuli.stimuli[sid].width, stimuli.stimuli[sid].height) for sid in ids]
    check_fits(display, protocol.path, geometry, window_size(display, screen_px), movies)
    return geometry
