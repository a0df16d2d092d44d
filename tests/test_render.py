"""Offscreen rendering: pixels of a known pose (figure, floor, shadow), point-light dots, OSMesa vs EGL, movies."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from scipy import ndimage

from morphlab.errors import InputError
from morphlab.stimuli import builtin_prototypes
from morphlab.stimuli.core.ops import trim
from morphlab.stimuli.render.figure import avatar, point_lights
from morphlab.stimuli.render.movie import render_movie
from morphlab.stimuli.render.platform import load_pyrender
from morphlab.stimuli.render.renderer import MovieRenderer, RenderContext
from morphlab.stimuli.render.settings import read_render_settings
from morphlab.stimuli.render.skin import skins

pytestmark = pytest.mark.slow  # movies rendered and encoded (not in the quick lane)

W, H = 160, 120
FRONT = {"camera": {"mode": "fixed", "reference": "world", "azimuth": 0, "elevation": 5, "distance": 4.0,
                    "target_height": 0.9, "fov": 40}}  # fmt: skip


@pytest.fixture(scope="module")
def pose():
    """Two frames of the built-in walk around its first frame (a known pose: feet apart, upright)."""
    return trim(builtin_prototypes()["walk"], 0, 2)


def _frame(motion, table, style_figure=avatar):
    settings = read_render_settings({"width": W, "height": H, **FRONT, **table}, "test")
    with MovieRenderer(style_figure(motion), settings) as r:
        return r.frame(0)


def test_known_pose_figure_floor_and_shadow(pose):
    bg = np.array([0.0, 0.0, 1.0])
    plain = _frame(pose, {"background": list(bg), "floor": {"pattern": "none"}, "light": {"shadows": False}})
    figure = np.abs(plain.astype(int) - np.round(bg * 255)).sum(-1) > 30
    rows, cols = np.flatnonzero(figure.any(1)), np.flatnonzero(figure.any(0))
    # the camera looks at the pelvis from 4 m: the figure stands in the middle, about as tall as the pinhole says
    expected = H * 1.73 / 4.0 / (2 * np.tan(np.radians(20)))
    assert 0.75 * expected < rows[-1] - rows[0] < 1.25 * expected
    assert abs((cols[0] + cols[-1]) / 2 - W / 2) < 0.1 * W
    lit = _frame(pose, {"light": {"shadows": False}})
    shadowed = _frame(pose, {})
    below = lit[rows[-1] + 2 :]  # floor below the feet: both checker colours
    assert len(np.unique(below.reshape(-1, 3) // 16, axis=0)) >= 2
    assert below.std() > 10
    dark = (lit.astype(int) - shadowed.astype(int)).sum(-1) > 40
    on_floor = dark & ~figure
    assert on_floor.sum() > 30  # the shadow falls on the floor, beside the figure ...
    r, c = np.nonzero(on_floor)
    feet = rows[-1]
    assert r.max() >= feet - 0.1 * H and r.min() > rows[0] + 0.3 * (feet - rows[0])  # ... at the feet's level
    assert np.abs(c - (cols[0] + cols[-1]) / 2).max() < 0.4 * W


def test_skin_moves_every_part_rigidly(pose):
    """The merged mesh of a frame is each part's own mesh moved by its pose (trimesh as the reference)."""
    fig = point_lights(pose, "joints")
    fig = replace(
        fig, meshes=avatar(pose).meshes[:3] + fig.meshes[3:], colors=("skin", "shirt", "dots") + fig.colors[3:]
    )
    colors = {"skin": np.array([1.0, 0.5, 0.0]), "shirt": np.array([0.0, 0.2, 1.0]), "dots": np.ones(3)}
    kinds = {"skin": "matte", "shirt": "matte", "dots": "glow"}
    merged = skins(fig, colors, kinds)
    assert sorted(merged) == ["glow", "matte"]
    seen = fig.visible[1].copy()
    seen[4] = False
    for skin in merged.values():
        v = skin.vertices(fig.poses[1], seen)
        assert v.dtype == np.float32 and v.shape == (len(skin.part), 10)
        start = 0
        for k, i in enumerate(skin.parts):
            mesh = fig.meshes[i].copy()
            rows = slice(start, start + len(mesh.vertices))
            assert (skin.part[rows] == k).all()
            assert np.isin(skin.faces, np.arange(rows.start, rows.stop)).all(axis=1).sum() == len(mesh.faces)
            if seen[i]:
                mesh.apply_transform(fig.poses[1, i])
                assert np.allclose(v[rows, :3], mesh.vertices, atol=1e-5)
                assert np.allclose(v[rows, 3:6], mesh.vertex_normals, atol=1e-4)
            else:  # a hidden part collapses to a point: its triangles have no area
                assert np.ptp(v[rows, :3], axis=0).max() == 0
            assert np.allclose(v[rows, 6:], [*colors[fig.colors[i]], 1.0])
            start = rows.stop
        assert start == len(skin.part)


def _pixels(points, settings, fig):
    """(row, col) of world points in frame 0, by a pinhole camera at the renderer's camera pose."""
    from morphlab.stimuli.render.camera import camera_poses

    cam = np.linalg.inv(camera_poses(fig, settings.camera)[0])
    c = points @ cam[:3, :3].T + cam[:3, 3]
    f = 0.5 * settings.height / np.tan(np.radians(settings.camera.fov) / 2)
    return 0.5 * settings.height + f * c[:, 1] / c[:, 2], 0.5 * settings.width - f * c[:, 0] / c[:, 2]


@pytest.mark.parametrize("pattern", ["checker", "grid"])
def test_floor_pattern_lies_on_the_floor_tiles(pose, pattern):
    """Tiles where floor(x) + floor(z) is odd are dark (checker); lines run along the tile borders (grid)."""
    camera = {"mode": "fixed", "reference": "world", "elevation": 50, "distance": 3.0, "fov": 40}
    table = {"width": 320, "height": 240, "light": {"shadows": False}, "floor": {"pattern": pattern, "tile": 0.5},
             "camera": camera}  # fmt: skip
    settings = read_render_settings(table, "test")
    fig = avatar(pose)
    with MovieRenderer(fig, settings) as r:
        img = r.frame(0).astype(float).sum(-1)
    with MovieRenderer(fig, replace(settings, floor=replace(settings.floor, pattern="none"))) as r:
        plain = r.frame(0).astype(float)
    body = ndimage.binary_dilation(np.abs(plain - plain[0, 0]).sum(-1) > 0, iterations=3)
    k = np.arange(-6, 7)
    x, z = (a.ravel() for a in np.meshgrid(k, k))
    if pattern == "checker":
        groups = {"dark": (x + z) % 2 == 1, "light": (x + z) % 2 == 0}
        points = np.stack([x + 0.5, np.zeros_like(x), z + 0.5], axis=1) * 0.5
    else:
        groups = {"dark": np.arange(len(x)) % 2 == 0, "light": np.arange(len(x)) % 2 == 1}
        u = np.where(groups["dark"], x, x + 0.5)  # dark: on a border line; light: a tile's centre
        points = np.stack([u, np.zeros_like(x), z + 0.5], axis=1) * 0.5
    points[:, 1] = fig.floor
    rows, cols = (np.round(a).astype(int) for a in _pixels(points, settings, fig))
    inside = (rows >= 0) & (rows < 240) & (cols >= 0) & (cols < 320)
    inside[inside] &= ~body[rows[inside], cols[inside]]
    darkest = ndimage.minimum_filter(img, size=3)  # a grid line a few pixels wide passes within a pixel
    values = {
        g: v[rows[m & inside], cols[m & inside]] for (g, m), v in zip(groups.items(), (darkest, img), strict=True)
    }
    assert min(len(v) for v in values.values()) >= 10
    assert values["dark"].max() < values["light"].min() - 60


def test_distant_floor_is_filtered_not_aliased(pose):
    """Near the horizon many tiles fall in one pixel: the box-filtered pattern shows their mean, not noise."""
    table = {"width": 320, "height": 240, "light": {"shadows": False}, "background": [0.0, 0.0, 1.0],
             "camera": {"elevation": 2, "target_height": 0.5}}  # fmt: skip
    img = _frame(pose, table).astype(float)
    plain = _frame(pose, {**table, "floor": {"pattern": "none"}}).astype(float)
    sky = (plain == plain[0, 0]).all(-1)  # neither the figure nor (in img) the floor
    floor_rows = np.flatnonzero((~sky | (img[..., 2] - img[..., 0] < 100)).all(axis=1))  # no sky seen
    far = img[floor_rows[:6]].sum(-1)[sky[floor_rows[:6]]]
    near = img[-10:].sum(-1)[sky[-10:]]
    assert len(far) > 1000 and far.std() < 0.2 * near.std()


def test_point_lights_show_one_dot_per_point(pose):
    img = _frame(pose, {"style": "points", "dot_size": 0.05}, point_lights)
    # dots 2-3 px across: anti-aliased, a dot's brightest pixel may be half covered, so lit is a quarter on
    _, n = ndimage.label(img.max(-1) > 64)
    assert n == 13


def test_marker_figure_hides_unseen_markers():
    from morphlab.stimuli.core.motion import MarkerMotion

    p = np.zeros((3, 2, 3))
    p[:, :, 1] = 1.0
    p[:, 1, 0] = 0.5
    p[1, 1] = np.nan
    fig = point_lights(MarkerMotion(p, ("a", "b"), 50.0))
    assert fig.visible.tolist() == [[True, True], [True, False], [True, True]]


def test_osmesa_and_egl_agree(tmp_path):
    script = (
        "import sys, numpy as np\n"
        "from morphlab.stimuli import builtin_prototypes\n"
        "from morphlab.stimuli.core.ops import trim\n"
        "from morphlab.stimuli.render.figure import avatar\n"
        "from morphlab.stimuli.render.renderer import MovieRenderer\n"
        "from morphlab.stimuli.render.settings import read_render_settings\n"
        f"s = read_render_settings({{'width': {W}, 'height': {H}, 'platform': sys.argv[1]}}, 'test')\n"
        "with MovieRenderer(avatar(trim(builtin_prototypes()['walk'], 0, 2)), s) as r:\n"
        "    np.save(sys.argv[2], r.frame(0))\n"
    )
    frames = {}
    for platform in ("egl", "osmesa"):
        out = tmp_path / f"{platform}.npy"
        run = subprocess.run([sys.executable, "-c", script, platform, str(out)], capture_output=True, text=True)
        assert run.returncode == 0, run.stderr[-2000:]
        frames[platform] = np.load(out).astype(int)
    diff = np.abs(frames["egl"] - frames["osmesa"])
    assert diff.mean() < 1.0 and np.percentile(diff, 99) < 20


def test_platform_errors_say_what_to_do():
    with pytest.raises(InputError, match="egl, osmesa"):
        load_pyrender("vulkan")
    script = (
        "import os; os.environ['EGL_DEVICE_ID'] = '99'\n"
        "from morphlab.stimuli.render.platform import open_platform\n"
        "open_platform('egl', 64, 48)\n"
    )
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert run.returncode != 0
    last = run.stderr.strip().splitlines()[-1]
    assert "RenderPlatformError" in last and "install" in last and "osmesa" in last


def test_movie_decodes_to_declared_frames_size_and_rate(tmp_path, pose):
    import imageio_ffmpeg

    walk = trim(builtin_prototypes()["walk"], 0, 25)  # 25 frames at 120 Hz: 0.2 s -> 7 frames at 30 fps
    settings = read_render_settings({"width": 64, "height": 48, "fps": 30}, "test")
    info = render_movie(walk, settings, tmp_path / "m.mp4")
    assert (info.frames, info.width, info.height) == (7, 64, 48) and info.duration_s == pytest.approx(7 / 30)
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "m.mp4"))
    meta = next(reader)
    assert meta["size"] == (64, 48) and meta["fps"] == 30 and meta["pix_fmt"].startswith("yuv420p")
    assert meta.get("audio_codec") is None
    assert sum(1 for _ in reader) == 7
    assert [p.name for p in tmp_path.iterdir()] == ["m.mp4"]  # no temporary file left
    frames = render_movie(walk, replace(settings, format="png"), tmp_path / "frames")
    assert frames.frames == 7 and len(list((tmp_path / "frames").glob("frame_*.png"))) == 7


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs 2 or more cores to compare with one")
def test_a_movie_is_byte_identical_on_one_core_and_on_all(tmp_path):
    """x264 and llvmpipe size their thread pools by the cores a process may use; the movie must not depend on it
    (a dask cluster's machines, a build's workers)."""
    from morphlab.stimuli import write_bvh

    write_bvh(trim(builtin_prototypes()["walk"], 0, 120), tmp_path / "walk.bvh")
    shas = []
    for cores in (os.sched_getaffinity(0), {min(os.sched_getaffinity(0))}):
        out = tmp_path / f"walk{len(cores)}.mp4"
        cmd = [sys.executable, "-m", "morphlab.cli", "stimuli", "render", str(tmp_path / "walk.bvh"), "--size",
               "320x240", "--fps", "60", "--out", str(out)]  # fmt: skip
        run = subprocess.run(cmd, capture_output=True, text=True, preexec_fn=lambda c=cores: os.sched_setaffinity(0, c))
        assert run.returncode == 0, run.stderr[-2000:]
        shas.append(hashlib.sha256(out.read_bytes()).hexdigest())
    assert shas[0] == shas[1]


def test_a_shared_context_renders_each_movie_as_its_own():
    """Movies drawn one after another with one RenderContext (as a build's worker does) get the frames that their
    own contexts give, and each leaves nothing behind in it."""
    settings = read_render_settings({"width": W, "height": H, **FRONT}, "test")
    walk, limp = (trim(m, 0, 2) for m in builtin_prototypes().values())
    movies = [
        (point_lights(limp), replace(settings, style="points")),
        (avatar(walk), settings),
        (avatar(limp), settings),
    ]
    own = []
    for fig, st in movies:
        with MovieRenderer(fig, st) as r:
            own.append(r.frame(1))
    shared = RenderContext(settings)
    try:
        for (fig, st), expected in zip(movies, own, strict=True):
            with MovieRenderer(fig, st, shared) as r:
                assert np.array_equal(r.frame(1), expected)
            assert shared.renderer._meshes == set() and shared.renderer._shadow_textures == set()
        with pytest.raises(InputError, match="context"):  # made for other settings
            MovieRenderer(movies[1][0], replace(settings, width=2 * W), shared)
    finally:
        shared.close()
    assert shared.renderer is None and shared.platform is None


def test_failed_render_leaves_no_movie(tmp_path, monkeypatch):
    from morphlab.stimuli.render import renderer

    def broken(self, k):
        if k == 2:
            raise RuntimeError("interrupted")
        return np.zeros((48, 64, 3), np.uint8)

    monkeypatch.setattr(renderer.MovieRenderer, "frame", broken)
    walk = trim(builtin_prototypes()["walk"], 0, 25)
    with pytest.raises(RuntimeError):
        render_movie(walk, read_render_settings({"width": 64, "height": 48, "fps": 30}, "test"), tmp_path / "m.mp4")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("source", ["builtin walk", "hachaj_kata_pairs/pinian_nidan.bvh"])
def test_the_fitted_shadow_square_holds_the_whole_figure_in_every_frame(mocap_dir, source):
    """shadow_extent "auto": no vertex of the figure, in any frame, lies outside the shadow square seen from the
    light (it would cast no shadow), and the square is not much larger than the figure needs."""
    from morphlab.stimuli.core.ops import resample_fps
    from morphlab.stimuli.io.load import load_motion
    from morphlab.stimuli.render.renderer import SHADOW_CENTRE, SHADOW_MARGIN, shadow_extent

    motion = builtin_prototypes()["walk"] if source == "builtin walk" else load_motion(mocap_dir / source)
    fig = avatar(resample_fps(motion, 10))
    (skin,) = skins(fig, {n: np.ones(3) for n in fig.colors}, {n: "matte" for n in fig.colors}).values()
    verts = np.stack([skin.vertices(fig.poses[k], fig.visible[k])[:, :3] for k in range(fig.n_frames)])
    rel = verts - (fig.focus + SHADOW_CENTRE * np.array([0.0, 1.0, 0.0]))[:, None]
    rng = np.random.default_rng(1)
    for towards in [np.array([0.0, 1.0, 0.0]), *rng.normal(size=(4, 3)) * [1, 0, 1] + [0, 1.2, 0]]:
        t = towards / np.linalg.norm(towards)
        e1 = np.cross(t, [1.0, 0.0, 0.0] if abs(t[0]) < 0.9 else [0.0, 0.0, 1.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(t, e1)
        ext = shadow_extent(fig, towards)
        across = np.maximum(np.abs(rel @ e1), np.abs(rel @ e2))  # the square's own coordinates, any rotation
        assert across.max() <= ext - SHADOW_MARGIN + 1e-9
        assert ext < 1.5 * np.hypot(rel @ e1, rel @ e2).max() + SHADOW_MARGIN  # tight: bounding spheres only


@pytest.mark.parametrize(
    "table, field",
    [
        ({"width": 0}, "render.width"),
        ({"height": 241}, "render.height"),
        ({"fps": 0}, "render.fps"),
        ({"style": "stick"}, "render.style"),
        ({"camera": {"fov": 0}}, "render.camera.fov"),
        ({"light": {"shadow_size": 1000}}, "render.light.shadow_size"),
        ({"light": {"shadow_extent": "wide"}}, "render.light.shadow_extent"),
        ({"light": {"shadow_extent": 0}}, "render.light.shadow_extent"),
        ({"floor": {"colors": [[1, 1, 1]]}}, "render.floor.colors"),
        ({"colour": [1, 1, 1]}, "render.colour"),
        ({"samples": 3}, "render.samples"),
        ({"samples": True}, "render.samples"),  # True == 1 and False == 0: no bools for counts
        ({"samples": 4.0}, "render.samples"),
        ({"samples": 9}, "render.samples"),  # a square grid: only to supersample
        ({"samples": 8, "antialias": "supersample"}, "render.samples"),
        ({"antialias": "supersample", "samples": 2}, "render.samples"),
        ({"antialias": "fxaa"}, "render.antialias"),
        ({"camera": {"fill": 0}}, "render.camera.fill"),
        ({"camera": {"fill": 0.96}}, "render.camera.fill"),
        ({"camera": {"fill": "tall"}}, "render.camera.fill"),
        ({"camera": {"fill": 0.7, "distance": 4}}, "render.camera.fill"),
        ({"camera": {"fill": 0.7, "target_height": 1}}, "render.camera.fill"),
    ],
)
def test_bad_render_settings_name_the_field(table, field):
    with pytest.raises(InputError) as err:
        read_render_settings(table, "study.toml")
    assert f"study.toml, {field}" in str(err.value)


def test_supersampling_named_by_a_table_over_a_grid_count_names_antialias():
    base = read_render_settings({"antialias": "supersample", "samples": 9}, "set.toml")
    with pytest.raises(InputError, match=r"set.toml, stimulus\[1\].render.antialias: .* found samples = 9"):
        read_render_settings({"antialias": "auto"}, "set.toml", "stimulus[1].render", base=base)


def test_a_table_that_places_the_camera_turns_the_framing_off():
    framed = read_render_settings({"camera": {"fill": 0.7}}, "set.toml")
    assert framed.camera.fill == 0.7 and read_render_settings({"width": 64}, "x", base=framed).camera.fill == 0.7
    placed = read_render_settings({"camera": {"distance": 3.0}}, "x", base=framed).camera
    assert placed.fill is None and placed.distance == 3.0


def test_render_command_quick_look(tmp_path, mocap_dir):
    out = tmp_path / "gait.mp4"
    cmd = [sys.executable, "-m", "morphlab.cli", "stimuli", "render", str(mocap_dir / "c3d_org_samples/gait-raw.c3d"),
           "--style", "points", "--size", "64x48", "--fps", "10", "--out", str(out)]  # fmt: skip
    run = subprocess.run(cmd, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    assert out.stat().st_size > 0 and "frames at 10 fps" in run.stdout
    bad = subprocess.run(cmd[:-2] + ["--size", "63x48", "--out", str(out)], capture_output=True, text=True)
    assert bad.returncode == 2 and "render.width" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("family", ["hachaj_kata_pairs/pinian_nidan.bvh", "cmu_asfamc/135_06.amc",
                                    "bandai_namco/dataset-1_walk_normal_001.bvh"])  # fmt: skip
def test_avatar_for_every_skeleton_family(mocap_dir, family):
    from morphlab.stimuli.io.load import load_motion

    motion = load_motion(mocap_dir / family)
    fig = avatar(trim(motion, 0, 3))
    assert fig.poses.shape == (3, 17, 4, 4) and 1.4 < fig.height < 2.1
    assert np.isfinite(fig.poses).all()


def test_avatar_for_generic_joint_names():
    walk = trim(builtin_prototypes()["walk"], 0, 3)
    names = tuple(f"mixamorig:{n}" for n in walk.skeleton.names)
    renamed = replace(walk, skeleton=replace(walk.skeleton, names=names))
    from morphlab.stimuli.physics.body_model import detect_family

    assert detect_family(renamed.skeleton) == "generic"
    assert np.allclose(avatar(renamed).poses, avatar(walk).poses)
