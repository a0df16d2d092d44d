"""Movie playback that keeps the movie's duration on the display's refreshes.

Frames are decoded ahead by ffmpeg (imageio-ffmpeg) in a background thread and uploaded into one texture.
Movie frame k is due at t0 + k/fps on the display clock (t0: the flip of frame 0); every refresh shows the
frame due for the larger part of it (`timing.due_frame`), so a movie lasts its own duration whether or not its
rate divides the refresh rate: frames are held for an extra refresh where the schedule says so, and frames
whose time passed while a flip was late are skipped (decoded, never uploaded). The time of each flip is
recorded, the last one being the blank after the movie. Without vsync (Xvfb, some drivers) flips return at
once; the player then paces them itself at the protocol's refresh rate and says so in the statistics.

The decoded stream is checked against the manifest entry: the size the decoder reports before any frame is
uploaded (the texture has the entry's size), and the number of frames decoded; a movie that differs is an
InputError naming the manifest and the stimulus, so the session stops instead of showing another movie.
"""

from __future__ import annotations

import ctypes
import math
import queue
import sys
import threading
from pathlib import Path

import imageio_ffmpeg
import numpy as np
from psychopy import core, visual
from pyglet import gl

from morphlab.errors import InputError
from morphlab.experiment.screens.ui import Screen, wait_until
from morphlab.experiment.timing import FrameStats, due_frame, held_frames
from morphlab.manifest import MANIFEST, Entry, StimulusSet

_AHEAD = 30  # decoded frames buffered ahead of the display
_PREFILL = 10  # frames decoded before the first flip (ffmpeg starts slower than it runs)
# while a movie plays, a thread waiting for the GIL gets it within this many seconds (Python's default, 5 ms, is
# most of a 144 Hz period: the flip waited for the decoder thread's turn)
_SWITCH = 0.0005


class _Decoder(threading.Thread):
    """Reads RGB frames of one movie into a bounded queue; None marks the end (or an error, kept in .error).
    ``size`` is the (width, height) the decoder reports; a size other than ``expected`` decodes nothing."""

    def __init__(self, path: Path, expected: tuple[int, int]):
        super().__init__(daemon=True)
        self.path, self.stop, self.expected = path, threading.Event(), expected
        self.frames: queue.Queue[bytes | None] = queue.Queue(_AHEAD)  # RGB24 frames
        self.error: Exception | None = None
        self.size: tuple[int, ...] | None = None
        self.ready = threading.Event()  # set once _PREFILL frames wait in the queue, or at the end
        self.start()

    def run(self):
        reader = imageio_ffmpeg.read_frames(str(self.path), pix_fmt="rgb24")
        try:
            self.size = tuple(next(reader)["size"])
            if self.size != self.expected:
                return  # play() refuses the movie
            for frame in reader:
                while not self.stop.is_set():
                    try:
                        self.frames.put(frame, timeout=0.1)
                        if self.frames.qsize() >= _PREFILL:
                            self.ready.set()
                        break
                    except queue.Full:
                        continue
                if self.stop.is_set():
                    break
        except Exception as exc:  # noqa: BLE001  (reported by play())
            self.error = exc
        finally:
            reader.close()
            self.ready.set()
            if not self.stop.is_set():  # a stopped player reads no more
                self.frames.put(None)


def play(
    screen: Screen, sset: StimulusSet, stim: Entry, refresh_hz: float, paced: bool, size_mode: str
) -> FrameStats | None:
    """Show one movie once; its frame statistics, or None when Escape interrupted it.

    Parameters
    ----------
    screen : Screen
    sset : StimulusSet
        The set the movie belongs to (named in errors).
    stim : Entry
        The movie (width, height, frame count and fps from the manifest).
    refresh_hz : float
        Refresh rate frames are counted against (measured, or the protocol's when paced).
    paced : bool
        Pace flips by the clock (no vsync).
    size_mode : str
        ``native`` (movie pixels 1:1) or ``fullscreen`` (scaled to fit, aspect kept); with ``movie_width_deg``
        the movie is that wide (``screen.movie_width_px``), its height by its aspect ratio.

    Raises
    ------
    InputError
        When the movie cannot be decoded, or decodes to another size or number of frames than the entry's.
    """
    win = screen.win
    w, h = stim.width, stim.height

    def refuse(what: str) -> InputError:
        return InputError(sset.folder / MANIFEST, f"stimulus {stim.id}", f"movie {stim.file!r} {what}")

    decoder = _Decoder(stim.path, (w, h))
    times: list[float] = []  # flip times, the last one the blank after the movie
    refreshes: list[int] = []  # the refresh number of each flip
    shown: list[int] = []  # the movie frame of each flip
    decoded = 0

    def take() -> bytes:
        """The next decoded frame; InputError when the movie ends (or fails) before the manifest's count."""
        nonlocal decoded
        frame = decoder.frames.get()
        if frame is None:
            if decoder.error is not None:
                raise refuse(f"cannot be decoded ({decoder.error})")
            raise refuse(f"decodes to {decoded} frames, the manifest says {stim.frames}")
        decoded += 1
        return frame

    screen.clear_input()
    decoder.ready.wait()
    switch = sys.getswitchinterval()
    sys.setswitchinterval(_SWITCH)
    try:
        if decoder.size is not None and decoder.size != (w, h):
            raise refuse(f"decodes to {decoder.size[0]}x{decoder.size[1]} pixels, the manifest says {w}x{h}")
        if screen.movie_width_px is not None:
            size = (screen.movie_width_px, screen.movie_width_px * h / w)
        elif size_mode == "fullscreen":
            scale = min(win.size[0] / w, win.size[1] / h)
            size = (w * scale, h * scale)
        else:
            size = (w, h)
        native = size_mode == "native" and screen.movie_width_px is None
        image = visual.ImageStim(
            win, image=np.zeros((h, w, 3)), size=size, units="pix", flipVert=True, interpolate=not native
        )
        period = 1.0 / refresh_hz
        refresh, current = 0, -1  # refresh number of the coming flip (0: frame 0's), frame in the texture
        while (k := due_frame(refresh, stim.fps, refresh_hz)) < stim.frames:
            while decoded <= k:  # frames whose time has passed are taken from the decoder, never uploaded
                frame = take()
            if k != current:
                _upload(image, frame, w, h)
                current = k
            image.draw()
            if times:  # the refresh the flip can still reach: later than planned when the upload outlasted it
                refresh = max(refresh, _next_refresh(times, refreshes, period))
                if due_frame(refresh, stim.fps, refresh_hz) >= stim.frames:
                    break  # past the movie's end: the blank instead
            _flip(screen, times, refreshes, refresh, paced, period)
            shown.append(k)
            if any(key.name == "escape" for key in screen.keys()):
                return None
            refresh = _next_refresh(times, refreshes, period)
        _flip(screen, times, refreshes, refresh, paced, period)  # the blank, due at t0 + frames / fps
        while decoded < stim.frames:  # frames skipped at the end are counted too
            take()
        if decoder.frames.get() is not None:
            raise refuse(f"decodes to more than {stim.frames} frames, the manifest says {stim.frames}")
        if decoder.error is not None:
            raise refuse(f"cannot be decoded ({decoder.error})")
    finally:
        sys.setswitchinterval(switch)
        decoder.stop.set()
        win.flip()  # a blank screen also when the movie was refused or interrupted
    held = held_frames(shown, refreshes, stim.frames, stim.fps, refresh_hz)
    return FrameStats(refresh_hz, paced, stim.fps, stim.frames, len(set(shown)), np.diff(np.asarray(times)), held)


def _next_refresh(times: list[float], refreshes: list[int], period: float) -> int:
    """The first refresh a flip requested now can reach: the one after the last flip's, or later when the work
    since the last flip outlasted it."""
    return refreshes[-1] + max(1, math.ceil((core.getTime() - times[-1]) / period))


def _flip(screen: Screen, times: list[float], refreshes: list[int], refresh: int, paced: bool, period: float):
    """Flip for refresh number `refresh` and record when it happened and which refresh it was: paced, at its
    slot on the clock of the first flip; with vsync, where the display put it (a late flip counts as later)."""
    if paced and times:
        wait_until(times[0] + refresh * period)
    times.append(screen.flip())
    if len(times) > 1:
        refresh = refreshes[-1] + max(1, round((times[-1] - times[-2]) / period))
    refreshes.append(refresh)


def _upload(image: visual.ImageStim, frame: bytes, w: int, h: int) -> None:
    """Replace the texture's pixels with one RGB frame (no re-allocation, no float conversion)."""
    gl.glBindTexture(gl.GL_TEXTURE_2D, image._texID)
    gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 1)
    buf = (ctypes.c_ubyte * len(frame)).from_buffer_copy(frame)
    gl.glTexSubImage2D(gl.GL_TEXTURE_2D, 0, 0, 0, w, h, gl.GL_RGB, gl.GL_UNSIGNED_BYTE, buf)
    gl.glBindTexture(gl.GL_TEXTURE_2D, 0)
