"""The session window and its input: PsychoPy window, psychtoolbox keyboard, mouse presses, escape.

Mouse presses are collected from the window's own events (position and time of the press), so a short
click between two frames is never missed. A simulated observer (scripted mode) replaces the participant:
screens then ask it instead of waiting for keys.
"""

from __future__ import annotations

import time

from psychopy import core, prefs, visual

prefs.hardware["keyboard"] = "ptb"  # the event backend mangles key names (../shared/SETUP.md)
from psychopy.hardware import keyboard  # noqa: E402  (after the backend is chosen)

from morphlab.experiment.protocol import Display, Texts  # noqa: E402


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
    observer : object or None
        A simulated observer (scripted mode); None for a participant.
    """

    def __init__(self, display: Display, texts: Texts, observer=None):
        self.display, self.texts, self.observer = display, texts, observer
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
        self.keyboard = keyboard.Keyboard()
        self.presses: list[tuple[float, float, float]] = []  # (time, x, y) in height units
        self.win.winHandle.push_handlers(on_mouse_press=self._on_press)

    def _on_press(self, x, y, button, modifiers):
        if button == 1:  # left button
            w, h = self.win.size
            scale = self.win.getContentScaleFactor() if hasattr(self.win, "getContentScaleFactor") else 1
            w, h = w / scale, h / scale
            self.presses.append((core.getTime(), (x - w / 2) / h, (y - h / 2) / h))

    def clear_input(self) -> None:
        self.keyboard.clearEvents()
        self.keyboard.getKeys()
        self.presses.clear()

    def keys(self) -> list:
        """Key presses since the last call (psychtoolbox KeyPress objects with .name and .tDown)."""
        return self.keyboard.getKeys(waitRelease=False)

    def take_presses(self) -> list[tuple[float, float, float]]:
        out, self.presses = self.presses, []
        return out

    def text(self, text: str, pos=(0, 0), height=0.03, color=None, wrap=1.2, anchor="center", bold=False):
        return visual.TextStim(
            self.win,
            text=text,
            pos=pos,
            height=height,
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
        return self.win.getActualFrameRate(nIdentical=20, nMaxFrames=120, nWarmUpFrames=10, threshold=1)

    def close(self) -> None:
        self.win.close()


def wait_until(target: float) -> None:
    """Sleep, then spin for the last 2 ms, until core.getTime() reaches target (frame pacing without vsync)."""
    rest = target - core.getTime()
    if rest > 0.002:
        time.sleep(rest - 0.002)
    while core.getTime() < target:
        pass
