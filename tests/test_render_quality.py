"""Picture quality of the renderer: anti-aliased edges against a supersampled reference, and framing (fill)."""

from __future__ import annotations

import numpy as np
import pytest

from morphlab.errors import InputError
from morphlab.stimuli import builtin_prototypes
from morphlab.stimuli.core.ops import trim
from morphlab.stimuli.render.camera import FRAME_MARGIN
from morphlab.stimuli.render.figure import avatar
from morphlab.stimuli.render.movie import figure_for
from morphlab.stimuli.render.renderer import MovieRenderer, antialiasing, box_downsample
from morphlab.stimuli.render.settings import read_render_settings

pytestmark = pytest.mark.slow  # frames rendered with and without anti-aliasing (not in the quick lane)

W, H = 160, 120
# the figure against a plain background: its silhouette is every edge there is
PLAIN = {"floor": {"pattern": "none"}, "light": {"shadows": False}}
SIDE = {"mode": "fixed", "reference": "travel", "azimuth": 70, "fill": 0.8}  # the study's three-quarter view


def _render(figure, table: dict, frames=(0,), size=(W, H)):
    settings = read_render_settings({"width": size[0], "height": size[1], **table}, "test")
    with MovieRenderer(figure, settings) as r:
        return [r.frame(k) for k in frames], r.renderer_name


@pytest.fixture(scope="module")
def stride():
    """One mid-stride frame of the built-in walk (arms and legs apart), its 4x4 supersampled reference and the
    silhouette band: the pixels that the figure's edge crosses (partly covered in the 4x-size render)."""
    fig = avatar(trim(builtin_prototypes()["walk"], 60, 62))
    table = {**PLAIN, "camera": SIDE}
    (big,), _ = _render(fig, {**table, "samples": 0}, size=(4 * W, 4 * H))
    big = big.astype(float)
    reference = big.reshape(H, 4, W, 4, 3).mean(axis=(1, 3))  # the box filter, in floating point
    coverage = (np.abs(big - big[0, 0]).sum(-1) > 0).reshape(H, 4, W, 4).mean(axis=(1, 3))
    band = (coverage > 0) & (coverage < 1)
    assert band.sum() > 200  # a figure of ~100 px height has a few hundred edge pixels
    return fig, table, reference, band


def _band_error(img: np.ndarray, reference: np.ndarray, band: np.ndarray) -> tuple[float, float]:
    """(mean absolute error in 8-bit levels, PSNR in dB) over the silhouette band."""
    diff = img.astype(float)[band] - reference[band]
    return float(np.abs(diff).mean()), float(10 * np.log10(255**2 / (diff**2).mean()))


@pytest.mark.parametrize(
    "table, path",
    [({}, "MSAA 4x"), ({"antialias": "supersample"}, "supersampling 2x2")],
    ids=["default", "supersample"],
)
def test_antialiased_edges_are_near_a_4x4_supersampled_reference(stride, table, path):
    """On the silhouette band the default (4 samples: MSAA where offered) and 2x2 supersampling stay within 12
    levels (mean absolute error, 8-bit) and above 24 dB of the 4x4 reference; no anti-aliasing is at least twice
    as far. The tolerance's reason: on llvmpipe (Mesa 22.3) at 160x120 this frame measured MSAA 4x 8.6 levels /
    26.8 dB, 2x2 supersampling 8.9 / 26.3, none 25.7 / 17.8 (3x 3 supersampling 5.8 / 30.1); four samples per
    pixel cannot come nearer than about a quarter step of coverage."""
    fig, plain, reference, band = stride
    (img,), name = _render(fig, {**plain, **table})
    (off,), off_name = _render(fig, {**plain, "samples": 0})
    assert name.endswith(path) and off_name.endswith("no anti-aliasing")
    error, psnr = _band_error(img, reference, band)
    error_off, _ = _band_error(off, reference, band)
    assert error <= 12 and psnr >= 24, (error, psnr)
    assert error_off >= 2 * error, (error_off, error)


def test_16_samples_supersampled_are_the_reference_itself(stride):
    """A 4x4 supersampled frame is the 4x-size frame box-filtered: equal to the reference up to rounding,
    everywhere (the same drawing at four times the size, the filter applied in the renderer)."""
    fig, plain, reference, _ = stride
    (img,), name = _render(fig, {**plain, "antialias": "supersample", "samples": 16})
    assert name.endswith("supersampling 4x4")
    assert np.abs(img - reference).max() <= 0.5


def test_box_downsample_is_the_rounded_block_mean():
    rng = np.random.default_rng(3)
    for k in (2, 3, 4):
        img = rng.integers(0, 256, (5 * k, 7 * k, 3), dtype=np.uint8)
        img[:k, :k] = 255  # the largest sums (16 x 255) fit
        mean = img.reshape(5, k, 7, k, 3).astype(float).mean(axis=(1, 3))
        out = box_downsample(img, k)
        assert out.dtype == np.uint8 and out.shape == (5, 7, 3)
        assert np.array_equal(out, np.floor(mean + 0.5))


@pytest.mark.parametrize(
    "table, offered, expected",
    [
        ({}, (4,), (4, 1)),  # llvmpipe: only 4
        ({"samples": 2}, (4,), (0, 2)),  # not offered: the smallest square grid with at least 2
        ({"samples": 8}, (4,), (0, 3)),
        ({"samples": 16}, (), (0, 4)),  # a renderer without multisampling
        ({"samples": 8}, (2, 4, 8, 16, 32), (8, 1)),  # NVIDIA
        ({"samples": 9, "antialias": "supersample"}, (2, 4, 8), (0, 3)),
        ({"antialias": "supersample"}, (4,), (0, 2)),
        ({"samples": 0, "antialias": "msaa"}, (), (0, 1)),
    ],
)
def test_the_antialiasing_path_follows_what_the_renderer_offers(table, offered, expected):
    assert antialiasing(read_render_settings(table, "test"), offered) == expected


def test_msaa_asked_for_where_not_offered_says_what_is():
    with pytest.raises(InputError, match="render.samples: this OpenGL renderer multisamples with 4 samples, not 8"):
        antialiasing(read_render_settings({"samples": 8, "antialias": "msaa"}, "test"), (4,))


def _masks(figure, table: dict) -> np.ndarray:
    """(F, H, W): where each frame of the (anti-aliased) movie shows the figure over the plain background."""
    frames, _ = _render(figure, {**PLAIN, "background": [0.0, 0.0, 1.0], **table}, range(figure.n_frames))
    return np.stack([np.abs(f.astype(int) - [0, 0, 255]).sum(-1) > 24 for f in frames])


def _extent(masks: np.ndarray) -> tuple[np.ndarray, int]:
    """(per frame: the figure's height / the frame height, the least distance in pixels from any border)."""
    heights, gap = [], min(masks.shape[1:])
    for m in masks:
        rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
        heights.append((rows[-1] - rows[0] + 1) / m.shape[0])
        gap = min(gap, rows[0], m.shape[0] - 1 - rows[-1], cols[0], m.shape[1] - 1 - cols[-1])
    return np.array(heights), gap


FILL_TOLERANCE = 0.03  # of the frame height: a pixel of edge either way, and the parts' boxes (hull_points)
MARGIN_PX = int(FRAME_MARGIN * H)  # 3 px kept clear at 160x120


@pytest.mark.parametrize(
    "source, camera, seconds",
    [
        ("builtin walk", {"mode": "follow", "reference": "travel", "azimuth": 70}, None),  # the locomotion set's
        ("builtin walk", {"mode": "fixed", "reference": "travel", "azimuth": 70}, 0.6),  # half a cycle in place
        ("builtin walk", {"mode": "fixed", "reference": "world", "azimuth": 0, "elevation": 25}, 0.6),
        ("hachaj_kata_pairs/pinian_nidan.bvh", {"mode": "follow", "azimuth": 20, "elevation": 10}, None),  # kata's
    ],
)
def test_fill_frames_the_tallest_frame_and_cuts_nothing(mocap_dir, source, camera, seconds):
    """Over every frame of the movie (10 fps), the figure never comes within MARGIN_PX - 1 of a border and its
    tallest frame is ``fill`` of the frame height, within FILL_TOLERANCE (measured at 160x120 on llvmpipe:
    0.70, 0.69, 0.69 and 0.69 for fill 0.7)."""
    from morphlab.stimuli.io.load import load_motion

    motion = builtin_prototypes()["walk"] if source == "builtin walk" else load_motion(mocap_dir / source)
    if seconds is not None:
        motion = trim(motion, 0, int(seconds * motion.fps))
    table = {"fps": 10, "camera": {**camera, "fill": 0.7}}
    fig = figure_for(motion, read_render_settings(table, "test"))
    heights, gap = _extent(_masks(fig, table))
    assert gap >= MARGIN_PX - 1, gap
    assert abs(heights.max() - 0.7) <= FILL_TOLERANCE, heights.max()


def test_fill_backs_off_rather_than_cut_a_figure_that_leaves_a_fixed_camera():
    """A fixed camera over 4 s of walking (about 5 m): at fill 0.7 the walk would leave the frame, so the camera
    moves back until the figure stays MARGIN_PX from the side borders: smaller than asked, nothing cut, and the
    margin reached (not a camera backed off further than needed)."""
    table = {"fps": 10, "camera": {"mode": "fixed", "reference": "travel", "azimuth": 70, "fill": 0.7}}
    fig = figure_for(builtin_prototypes()["walk"], read_render_settings(table, "test"))
    heights, gap = _extent(_masks(fig, table))
    assert heights.max() < 0.6
    assert MARGIN_PX - 1 <= gap <= MARGIN_PX + 2, gap


def test_a_movie_records_the_camera_as_placed(tmp_path):
    """render_movie's MovieInfo (a manifest entry's render.camera) has the framing's distance and target height
    when fill frames the figure, and the settings' own camera otherwise."""
    from dataclasses import asdict

    from morphlab.stimuli.render.camera import framing
    from morphlab.stimuli.render.movie import render_movie

    walk = trim(builtin_prototypes()["walk"], 0, 30)
    for camera in ({"fill": 0.6, "azimuth": 70}, {"distance": 3.0, "azimuth": 70}):
        settings = read_render_settings({"width": 64, "height": 48, "fps": 20, "camera": camera}, "test")
        info = render_movie(walk, settings, tmp_path / "m.mp4")
        if "fill" in camera:
            d, h = framing(figure_for(walk, settings), settings.camera, 64 / 48)
            assert 1.0 < d < 20.0 and 0.5 < h < 1.3  # a figure of ~1.75 m
            assert info.camera == {**asdict(settings.camera), "distance": d, "target_height": h}
        else:
            assert info.camera == asdict(settings.camera)


def test_a_supersampled_frame_larger_than_the_renderer_allows_is_refused():
    """8192 px at 4x4 would be 32768 px across: more than a renderbuffer may be (llvmpipe: 16384)."""
    from morphlab.stimuli.render.renderer import RenderContext

    settings = read_render_settings({"width": 8192, "height": 64, "antialias": "supersample", "samples": 16}, "test")
    with pytest.raises(InputError, match="render.samples: supersampling 4x4 draws 32768 pixels across, more than"):
        RenderContext(settings)
