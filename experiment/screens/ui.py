"""The session window and its input: PsychoPy window, psychtoolbox keyboard, mouse presses, escape.

Mouse presses are collected from the window's own events (position and time of the press), so a short
click between two frames is never missed. A simulated observer (scripted mode) replaces the participant:
screens then ask it instead of waiting for keys.

The screen's geometry (`experiment.geometry`) is resolved before the window opens, and sizes in degrees the
window cannot show are refused then: the movie's width (``movie_width_px``) and the letter height of every text
(``text_height``, in height units) follow from it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from psychopy import core, logging, prefs, visual

logging.console.setLevel(logging.ERROR)  # PsychoPy's font and monitor notices would bury the session's warnings
prefs.hardware["keyboard"] = "ptb"  # the event backend mangles key names (../shared/SETUP.md)
from psychopy.hardware import keyboard  # noqa: E402  (after the backend is chosen)
from pyglet.window import key as pyglet_key  # noqa: E402

from morphlab.experiment import geometry  # noqa: E402
from morphlab.experiment.protocol import Display, Texts  # noqa: E402
from morphlab.experiment.screens.layout import MARGIN  # noqa: E402

if TYPE_CHECKING:
    from morphlab.experiment.simulate import SimulatedObserver

# A press of the left mouse button at (x, y) in height units, or a key by name; each with its time (core.getTime)
Input = tuple[float, Literal["press"], tuple[float, float]] | tuple[float, Literal["key"], str]

MESSAGE = 0.03  # letter height of the messages (height units) where the protocol gives none in degrees
MESSAGE_WRAP = 40  # their line width, in letter heights (1.2 at MESSAGE)


class Escaped(Exception):
    """The participant pressed Escape and confirmed: the session ends cleanly."""


class Screen:
    """The open window with keyboard and mouse, the protocol's texts and colours.

    Parameters
    ----------
    display : Display
        The protocol's display settings.
    texts : Texts
        The protocol's texts (escape confirmation, keys).
    observer : SimulatedObserver or None
        A simulated observer (scripted mode); None for a participant.
    source : str or Path
        The protocol file, named in errors.

    Raises
    ------
    InputError
        Before the window opens: an unknown or incomplete monitor profile, or a movie or text in degrees wider
        than the window (`geometry.check_fits`; a session checks the movies' heights too, `geometry.check_session`).
    """

    def __init__(
        self, display: Display, texts: Texts, observer: SimulatedObserver | None = None, source: str | Path = "protocol"
    ):
        self.display, self.texts, self.observer = display, texts, observer
        self.screen_px = geometry.screen_resolution()
        # the schema gives every protocol with a size in degrees the geometry (resolve returns it)
        self.geometry = geo = geometry.resolve(display, source, self.screen_px)
        geometry.check_fits(display, source, geo, geometry.window_size(display, self.screen_px))
        self.movie_width_px = (
            None if display.movie_width_deg is None or geo is None else geo.pixels(display.movie_width_deg)
        )
        self.win = visual.Window(
            size=display.size,
            fullscr=display.fullscreen,
            pos=None if display.fullscreen else (0, 0),
            units="height",
            color=display.background,
            checkTiming=False,  # measured by measure_refresh below (Xvfb: no vsync, the check would fail)
            allowGUI=False,
        )
        self.win.mouseVisible = observer is None
        self.win.winHandle.activate()  # keyboard focus: without a window manager (Xvfb) nobody else gives it
        self.keyboard = keyboard.Keyboard()
        self.inputs: list[Input] = []  # in the order they happened
        # called at once with each key name; returns True when it consumed the key
        self.on_key: Callable[[str], bool] | None = None
        self.win.winHandle.push_handlers(on_mouse_press=self._on_press, on_key_press=self._on_key)
        # every text's letter height in height units (the window's height in pixels), None: each its own
        self.text_height: float | None = None
        if display.text_height_deg is not None and geo is not None:
            self.text_height = geo.pixels(display.text_height_deg) / float(self.win.size[1])

    def _on_press(self, x, y, button, modifiers):
        if button == 1:  # left button
            w, h = self.win.size
            scale = self.win.getContentScaleFactor() if hasattr(self.win, "getContentScaleFactor") else 1
            w, h = w / scale, h / scale
            self.inputs.append((core.getTime(), "press", ((x - w / 2) / h, (y - h / 2) / h)))

    def _on_key(self, symbol, modifiers):
        name = pyglet_key.symbol_string(symbol).lower().lstrip("_")
        name = {"enter": "return"}.get(name, name.removeprefix("num_") if name[4:].isdigit() else name)
        if self.on_key is None or not self.on_key(name):
            self.inputs.append((core.getTime(), "key", name))

    def take_inputs(self) -> list[Input]:
        """Mouse and key presses from the window's own events since the last call, in order.

        The rating page reads these rather than the psychtoolbox queue: they arrive in the same order as
        the text the text box receives, so a click, a key and a typed letter are never reordered.
        """
        out, self.inputs = self.inputs, []
        return out

    def clear_input(self) -> None:
        self.keyboard.clearEvents()
        self.keyboard.getKeys()
        self.inputs.clear()

    def keys(self) -> list:
        """Keys pressed and released since the last call (KeyPress objects; .tDown is the press time).

        Taken on release: PsychoPy 2026.2's getKeys(waitRelease=False) drops a key pressed and released
        between two polls, so a quick tap on a slow frame would be lost.
        """
        return self.keyboard.getKeys(waitRelease=True)

    def text(self, text: str, pos=(0, 0), height=None, color=None, wrap=None, anchor="center", bold=False):
        """A text stimulus; `height` and `wrap` default to the messages' (`MESSAGE`, or the protocol's letter
        height in degrees, its lines at most the window's width)."""
        letter = height or self.text_height or MESSAGE
        if wrap is None:
            wrap = MESSAGE_WRAP * MESSAGE
            if self.text_height is not None:
                wrap = min(MESSAGE_WRAP * letter, self.win.size[0] / self.win.size[1] - 2 * MARGIN)
        return visual.TextStim(
            self.win,
            text=text,
            pos=pos,
            height=letter,
            color=color or self.display.foreground,
            wrapWidth=wrap,
            font=self.display.font,
            anchorHoriz=anchor,
            alignText=anchor if anchor in ("left", "right") else "center",
            bold=bold,
        )

    def flip(self) -> float:
        self.win.flip()
        return core.getTime()

    def message(self, text: str) -> None:
        """Show a text until the advance key (the observer advances after a moment); Escape asks first."""
        stim = self.text(text)
        self.clear_input()
        shown = self.flip_with(stim)
        while True:
            if self.observer is not None and core.getTime() - shown > self.observer.read_s:
                return
            for k in self.keys():
                if k.name == "escape":
                    self.confirm_escape()
                elif k.name == self.texts.advance_key:
                    return
            self.flip_with(stim)

    def flip_with(self, *stims) -> float:
        for s in stims:
            s.draw()
        return self.flip()

    def confirm_escape(self) -> None:
        """Ask whether to end the session; raise Escaped on yes, return on no."""
        stim = self.text(self.texts.escape_confirm, color="orange")
        self.clear_input()
        while True:
            for k in self.keys():
                if k.name == self.texts.confirm_yes_key:
                    raise Escaped
                if k.name in (self.texts.confirm_no_key, "escape"):
                    self.clear_input()
                    return
            self.flip_with(stim)

    def measure_refresh(self) -> float | None:
        """The display's measured refresh rate in Hz, or None when flips are not regular."""
        return self.win.getActualFrameRate(nIdentical=10, nMaxFrames=80, nWarmUpFrames=10, threshold=1)

    def close(self) -> None:
        self.win.close()


def wait_until(target: float) -> None:
    """Sleep, then spin for the last 2 ms, until core.getTime() reaches target (frame pacing without vsync)."""
    rest = target - core.getTime()
    if rest > 0.002:
        time.sleep(rest - 0.002)
    while core.getTime() < target:
        pass
