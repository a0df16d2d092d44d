"""One motion -> one movie: resample to the movie rate, build the figure, render every frame, encode.

An H.264 mp4 (imageio-ffmpeg's ffmpeg: libx264, yuv420p, constant frame rate, no audio, no metadata that
varies between runs) or a folder of PNG frames. Either is written under a temporary name beside the target
and renamed when complete, so an interrupted render never leaves a movie that looks finished.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from morphlab.errors import InputError
from morphlab.stimuli.core.motion import MarkerMotion, Motion
from morphlab.stimuli.core.ops import resample_fps
from morphlab.stimuli.render.figure import Figure, avatar, point_lights
from morphlab.stimuli.render.files import output_digest, part_path, remove
from morphlab.stimuli.render.settings import RenderSettings

if TYPE_CHECKING:  # the renderer (pyrender, OpenGL) loads only when a movie is rendered
    from morphlab.stimuli.render.renderer import RenderContext


@dataclass(frozen=True)
class MovieInfo:
    """What was written: frame count, rate, duration (frames / fps), size, the SHA-256 of the output and the
    OpenGL renderer that drew it (RenderContext.renderer_name: frames of different renderers may differ)."""

    frames: int
    fps: float
    duration_s: float
    width: int
    height: int
    sha256: str
    renderer: str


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


def _mp4_writer(path: Path, settings: RenderSettings):
    import imageio_ffmpeg

    writer = imageio_ffmpeg.write_frames(
        str(path),
        (settings.width, settings.height),
        fps=settings.fps,
        codec="libx264",
        pix_fmt_out="yuv420p",
        quality=None,
        macro_block_size=1,  # sizes are even already; never rescale
        output_params=["-crf", str(settings.crf), "-preset", settings.preset, "-threads", str(ENCODER_THREADS),
                       "-sws_flags", "+bitexact+accurate_rnd", "-an", "-movflags", "+faststart", "-fflags",
                       "+bitexact", "-map_metadata", "-1", "-f", "mp4"],
    )  # fmt: skip
    writer.send(None)
    return writer


def render_movie(
    motion: Motion | MarkerMotion,
    settings: RenderSettings,
    out: str | Path,
    progress: Callable[[int, int], None] | None = None,
    context: RenderContext | None = None,
) -> MovieInfo:
    """Render a motion to ``out`` (an .mp4 file, or a folder of PNG frames when settings.format is "png").

    Parameters
    ----------
    motion : Motion or MarkerMotion
        Any frame rate; it is resampled to settings.fps.
    settings : RenderSettings
    out : path
        The movie file (mp4) or folder (png); replaced only once complete.
    progress : callable, optional
        Called with (frames done, frames in all) after each frame.
    context : RenderContext, optional
        An open context for these settings to render with and keep open (render/renderer.py); by default one is
        opened and closed for this movie.

    Returns
    -------
    MovieInfo
    """
    from morphlab.stimuli.render.renderer import MovieRenderer

    out = Path(out)
    figure = figure_for(motion, settings)
    part = part_path(out)
    remove(part)
    try:
        with MovieRenderer(figure, settings, context) as renderer:
            drawn_by = renderer.renderer_name
            if settings.format == "mp4":
                writer = _mp4_writer(part, settings)
                try:
                    for k in range(figure.n_frames):
                        writer.send(renderer.frame(k))
                        if progress:
                            progress(k + 1, figure.n_frames)
                finally:
                    writer.close()
            else:
                import imageio.v3 as iio

                part.mkdir(parents=True)
                for k in range(figure.n_frames):
                    iio.imwrite(part / f"frame_{k:05d}.png", renderer.frame(k))
                    if progress:
                        progress(k + 1, figure.n_frames)
        digest = output_digest(part)
        if part.is_dir():
            remove(out)
        os.replace(part, out)
    except BaseException:
        remove(part)
        raise
    n = figure.n_frames
    return MovieInfo(n, settings.fps, n / settings.fps, settings.width, settings.height, digest, drawn_by)
