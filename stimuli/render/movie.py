"""One motion -> one movie: resample to the movie rate, build the figure, render every frame, encode.

An H.264 mp4 (imageio-ffmpeg's ffmpeg: libx264, yuv420p, constant frame rate, no audio, no metadata that
varies between runs) or a folder of PNG frames. Either is written under a temporary name beside the target
and renamed only when complete and verified: ffmpeg exited 0 and the file holds the expected frames at the
expected size (as ffmpeg reads it back), so an interrupted render or a full disk never leaves a movie that
looks finished. Frames written into a run folder (`stimuli render --out frames/`) are each written atomically
and the folder's index says when the movie is complete.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from morphlab.errors import InputError
from morphlab.manifest import movie_digest, probe
from morphlab.output import RunFolder, os_errors, write_bytes
from morphlab.stimuli.core.motion import MarkerMotion, Motion
from morphlab.stimuli.core.ops import resample_fps
from morphlab.stimuli.render.figure import Figure, avatar, point_lights
from morphlab.stimuli.render.files import part_path, remove
from morphlab.stimuli.render.settings import RenderSettings

if TYPE_CHECKING:  # the renderer (pyrender, OpenGL) loads only when a movie is rendered
    from morphlab.stimuli.render.renderer import RenderContext


@dataclass(frozen=True)
class MovieInfo:
    """What was written: frame count, rate, duration (frames / fps), size, the SHA-256 of the output (None for
    frames written into a run folder, which holds its index too), the OpenGL renderer that drew it
    (RenderContext.renderer_name: frames of different renderers may differ) and the camera as placed (the
    settings' camera table, with fill the distance and target height of the framing)."""

    frames: int
    fps: float
    duration_s: float
    width: int
    height: int
    sha256: str | None
    renderer: str
    camera: dict


def _resample_markers(markers: MarkerMotion, fps: float) -> MarkerMotion:
    """Linear interpolation; a marker is hidden in a new frame when either neighbour did not see it."""
    span = (markers.n_frames - 1) / markers.fps
    t = np.arange(int(np.floor(span * fps + 1e-9)) + 1) * markers.fps / fps
    i = np.clip(np.floor(t).astype(int), 0, max(markers.n_frames - 2, 0))
    u = (t - i)[:, None, None]
    p = markers.positions
    j = np.minimum(i + 1, markers.n_frames - 1)
    return replace(markers, positions=p[i] * (1 - u) + p[j] * u, fps=fps)


def figure_for(motion: Motion | MarkerMotion, settings: RenderSettings) -> Figure:
    """The motion at the movie's frame rate, as the figure its style draws."""
    if isinstance(motion, MarkerMotion):
        if settings.style != "points":
            raise InputError(motion.name or "markers", "render.style", 'marker data renders only as style "points"')
        return point_lights(_resample_markers(motion, settings.fps), dot_size=settings.dot_size)
    moving = resample_fps(motion, settings.fps)
    if settings.style == "points":
        return point_lights(moving, settings.points, settings.dot_size)
    return avatar(moving)


# x264's output depends on its thread count, which it sets from the machine's cores unless told: a fixed count
# makes every machine of a build (a dask cluster's, a GPU box) encode the same frames to the same bytes. Three is
# what it chooses on 2 cores. swscale's RGB -> YUV conversion is kept bit-exact for the same reason (its SIMD
# paths may round differently from one CPU to another).
ENCODER_THREADS = 3


class _Mp4Writer:
    """ffmpeg (imageio-ffmpeg's binary, imageio-ffmpeg's command) encoding RGB frames sent down a pipe.

    Run here rather than by imageio_ffmpeg.write_frames, which never looks at ffmpeg's exit status: a movie whose
    end could not be written (a full disk) closed without an error. ``close`` raises an InputError naming
    ``name`` (the movie's final path) with ffmpeg's last message when ffmpeg failed. ffmpeg stays in this
    process's group, so that a signal to a build's group reaches it too."""

    def __init__(self, path: Path, settings: RenderSettings, name: Path | None = None):
        import imageio_ffmpeg

        self.name = name or path
        fps = str(Fraction(settings.fps).limit_denominator())
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-f", "rawvideo", "-vcodec", "rawvideo", "-s",
               f"{settings.width}x{settings.height}", "-pix_fmt", "rgb24", "-r", fps, "-i", "-", "-an", "-vcodec",
               "libx264", "-pix_fmt", "yuv420p", "-v", "error", "-crf", str(settings.crf), "-preset", settings.preset,
               "-threads", str(ENCODER_THREADS), "-sws_flags", "+bitexact+accurate_rnd", "-an", "-movflags",
               "+faststart", "-fflags", "+bitexact", "-map_metadata", "-1", "-f", "mp4", str(path)]  # fmt: skip
        self._log = tempfile.TemporaryFile()
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._log)
        assert self._proc.stdin is not None  # stdin=PIPE
        self._stdin = self._proc.stdin

    def send(self, frame: np.ndarray) -> None:
        try:
            self._stdin.write(np.ascontiguousarray(frame, np.uint8).data)
        except BrokenPipeError:  # ffmpeg stopped: say why
            self.close()
            raise InputError(self.name, None, "cannot write the movie: ffmpeg stopped early") from None

    def close(self) -> None:
        try:
            self._stdin.close()
        except BrokenPipeError:
            pass
        code = self._proc.wait()
        self._log.seek(0)
        last = (self._log.read().decode(errors="replace").strip().splitlines() or ["no message"])[-1]
        self._log.close()
        if code != 0:
            raise InputError(self.name, None, f"cannot write the movie: ffmpeg failed (exit status {code}): {last}")

    def kill(self) -> None:
        """Stop ffmpeg without waiting for the movie (a render that failed)."""
        self._proc.kill()
        self._proc.wait()
        self._log.close()


def _png(frame: np.ndarray) -> bytes:
    import imageio.v3 as iio

    return iio.imwrite("<bytes>", frame, extension=".png")


def _verify(movie: Path, name: Path, settings: RenderSettings, frames: int) -> None:
    """The movie as ffmpeg (or the PNG headers) reads it back has the frames and size it was given."""
    found = probe(movie)
    if (found.frames, found.width, found.height) != (frames, settings.width, settings.height):
        raise InputError(
            name,
            None,
            f"the written movie reads back as {found.frames} frames of {found.width}x{found.height}, expected "
            f"{frames} of {settings.width}x{settings.height}; it was not kept",
        )


def render_movie(
    motion: Motion | MarkerMotion,
    settings: RenderSettings,
    out: str | Path | RunFolder,
    progress: Callable[[int, int], None] | None = None,
    context: RenderContext | None = None,
) -> MovieInfo:
    """Render a motion to ``out`` (an .mp4 file, or a folder of PNG frames when settings.format is "png").

    Parameters
    ----------
    motion : Motion or MarkerMotion
        Any frame rate; it is resampled to settings.fps.
    settings : RenderSettings
    out : path or RunFolder
        The movie file (mp4) or folder (png); replaced only once complete and verified. A RunFolder (png):
        the frames are written into it, each registered.
    progress : callable, optional
        Called with (frames done, frames in all) after each frame.
    context : RenderContext, optional
        An open context for these settings to render with and keep open (render/renderer.py); by default one is
        opened and closed for this movie.

    Returns
    -------
    MovieInfo

    Raises
    ------
    InputError
        Naming ``out``, when the movie cannot be written (ffmpeg failed, a full disk) or does not read back as
        written; nothing is left under its name then.
    """
    from morphlab.stimuli.render.renderer import MovieRenderer

    run = out if isinstance(out, RunFolder) else None
    if run is not None and settings.format != "png":
        raise ValueError("render_movie: a RunFolder takes PNG frames only")
    out = out.folder if isinstance(out, RunFolder) else Path(out)
    figure = figure_for(motion, settings)
    n = figure.n_frames
    part = part_path(out)
    if run is None:
        remove(part)
    try:
        with os_errors(out), MovieRenderer(figure, settings, context) as renderer:
            drawn_by, camera = renderer.renderer_name, asdict(renderer.camera)
            if settings.format == "mp4":
                writer = _Mp4Writer(part, settings, out)
                try:
                    for k in range(n):
                        writer.send(renderer.frame(k))
                        if progress:
                            progress(k + 1, n)
                except BaseException:
                    writer.kill()
                    raise
                writer.close()
            else:
                names = [f"frame_{k:05d}.png" for k in range(n)]
                write: Callable[[Path, bytes], object]
                if run is None:  # the whole folder is renamed when complete
                    part.mkdir(parents=True)
                    targets, write = [part / name for name in names], Path.write_bytes
                else:  # each frame in place, atomically; the run's index says when all are there
                    targets, write = run.paths(names), write_bytes
                for k, target in enumerate(targets):
                    write(target, _png(renderer.frame(k)))
                    if progress:
                        progress(k + 1, n)
            _verify(out if run is not None else part, out, settings, n)
            digest = None if run is not None else movie_digest(part)
            if run is None:
                if part.is_dir():
                    remove(out)
                os.replace(part, out)
    except BaseException:
        if run is None:
            remove(part)
        raise
    return MovieInfo(n, settings.fps, n / settings.fps, settings.width, settings.height, digest, drawn_by, camera)
