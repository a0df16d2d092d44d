"""Movie playback locked to the display: every movie frame shown for the same number of refreshes.

Frames are decoded ahead by ffmpeg (imageio-ffmpeg) in a background thread and uploaded into one texture;
frame k is shown on refreshes k*n .. k*n+n-1 (n = refresh rate / movie rate), so no frame is skipped and
the timing of each flip is recorded. Without vsync (Xvfb, some drivers) flips return at once; the player
then paces them itself at the protocol's refresh rate and says so in the statistics.

The decoded stream is checked against the manifest entry: the size the decoder reports before any frame is
uploaded (the texture has the entry's size), and the number of frames decoded; a movie that differs is an
InputError naming the manifest and the stimulus, so the session stops instead of showing another movie.
"""

from __future__ import annotations

import ctypes
import queue
import threading

import imageio_ffmpeg
import numpy as np
from psychopy import core, visual
from pyglet import gl

from morphlab.errors import InputError
from morphlab.experiment.screens.ui import Screen, wait_until
from morphlab.experiment.timing import FrameStats
from morphlab.manifest import MANIFEST, Entry, StimulusSet

_AHEAD = 30  # decoded frames buffered ahead of the display
_PREFILL = 10  # frames decoded before the first flip (ffmpeg starts slower than it runs)


class _Decoder(threading.Thread):
    """Reads RGB frames of one movie into a bounded queue; None marks the end (or an error, kept in .error).
    ``size`` is the (width, height) the decoder reports; a size other than ``expected`` decodes nothing."""

    def __init__(self, path, expected: tuple[int, int]):
        super().__init__(daemon=True)
        self.path, self.frames, self.stop, self.error = path, queue.Queue(_AHEAD), threading.Event(), None
        self.expected, self.size = expected, None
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
        ``native`` (movie pixels 1:1) or ``fullscreen`` (scaled to fit, aspect kept).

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
    times: list[float] = []
    shown = 0
    screen.clear_input()
    decoder.ready.wait()
    try:
        if decoder.size is not None and decoder.size != (w, h):
            raise refuse(f"decodes to {decoder.size[0]}x{decoder.size[1]} pixels, the manifest says {w}x{h}")
        if size_mode == "fullscreen":
            scale = min(win.size[0] / w, win.size[1] / h)
            size = (w * scale, h * scale)
        else:
            size = (w, h)
        image = visual.ImageStim(
            win, image=np.zeros((h, w, 3)), size=size, units="pix", flipVert=True, interpolate=size_mode != "native"
        )
        repeats = max(1, round(refresh_hz / stim.fps))
        period = 1.0 / refresh_hz
        while (frame := decoder.frames.get()) is not None:
            if shown == stim.frames:
                raise refuse(f"decodes to more than {stim.frames} frames, the manifest says {stim.frames}")
            _upload(image, frame, w, h)
            shown += 1
            for _ in range(repeats):
                image.draw()
                if paced and times:  # the next refresh slot after now, as a display with vsync would
                    slot = max(len(times), int(np.ceil((core.getTime() - times[0]) / period)))
                    wait_until(times[0] + slot * period)
                times.append(screen.flip())
                if any(k.name == "escape" for k in screen.keys()):
                    return None
        if decoder.error is not None:
            raise refuse(f"cannot be decoded ({decoder.error})")
        if shown != stim.frames:
            raise refuse(f"decodes to {shown} frames, the manifest says {stim.frames}")
    finally:
        decoder.stop.set()
        win.flip()  # blank screen after the last frame
    return FrameStats(refresh_hz, paced, stim.fps, stim.frames, shown, np.diff(np.asarray(times)))


def _upload(image: visual.ImageStim, frame: bytes, w: int, h: int) -> None:
    """Replace the texture's pixels with one RGB frame (no re-allocation, no float conversion)."""
    gl.glBindTexture(gl.GL_TEXTURE_2D, image._texID)
    gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 1)
    buf = (ctypes.c_ubyte * len(frame)).from_buffer_copy(frame)
    gl.glTexSubImage2D(gl.GL_TEXTURE_2D, 0, 0, 0, w, h, gl.GL_RGB, gl.GL_UNSIGNED_BYTE, buf)
    gl.glBindTexture(gl.GL_TEXTURE_2D, 0)
