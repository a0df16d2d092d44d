"""Rendering speed: frames per second of render, encode and the whole pipeline, as ratios to the movie's rate.

    python benchmarks/bench_render.py [--frames 120] [--sizes 640x480,1280x720] [--platform egl] [--set]
                                      [--protocol protocols/stimuli_kata.toml ...] [--repeat 5] [--aa-cost]

The motion is the built-in walk at the movie rate (60 fps). Side by side in the same run: the way many labs
make such movies in Python today, a matplotlib 3-D stick figure of the same joints written with matplotlib's
FFMpegWriter (imageio-ffmpeg's ffmpeg). Rows:
- render: frames drawn and read back (one renderer, one scene; after a first frame that compiles shaders), with
  the default anti-aliasing (4 samples: MSAA where offered), without (samples = 0) and supersampled 2x2;
- encode: H.264 encoding of already rendered frames (imageio-ffmpeg, crf 18);
- pipeline: render_movie end to end (figure, context, render, encode, rename);
- --set: the built-in locomotion set (7 movies) built with --jobs 2, aggregate movie frames per second, from the
  call to the finished manifest (worker start-up included);
- --protocol: the same for a study's set protocol at its own settings (e.g. the kata and locomotion sets);
  --repeat N builds each N times and prints the median and the range (a shared machine's speed varies);
- --aa-cost: the study's sets (protocols/stimuli_locomotion.toml and stimuli_kata.toml, or those given with
  --protocol; their motion capture in MORPHLAB_MOCAP_DIR) built at 640x480 60 fps with --jobs 2, anti-aliased
  (their default) and with samples = 0, as movie seconds per wall second, and the anti-aliasing's cost (wall
  time with over without); with --sizes "" nothing else is timed.
A ratio of 1.0 is real time; the host's speed (a fixed pure-Python loop) is printed before and after, since a
shared machine's speed varies. The same script runs unchanged on a GPU machine (pyrender's EGL platform on the
NVIDIA EGL device; EGL_DEVICE_ID picks another GPU): the OpenGL renderer line says which device drew.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from morphlab.stimuli import builtin_prototypes, forward_kinematics, resample_fps
from morphlab.stimuli.core.ops import trim
from morphlab.stimuli.render.figure import avatar, point_lights
from morphlab.stimuli.render.movie import _Mp4Writer, render_movie
from morphlab.stimuli.render.renderer import MovieRenderer
from morphlab.stimuli.render.settings import read_render_settings

FPS = 60.0


def _rate(n: int, seconds: float) -> str:
    fps = n / seconds
    return f"{fps:7.1f} fps  {fps / FPS:5.2f}x"


def host_speed(seconds: float = 1.0) -> float:
    """Rounds per second of a fixed pure-Python loop: how fast this (possibly shared) CPU is right now, so that
    runs on one machine at different times can be told apart."""
    t, rounds = time.perf_counter(), 0
    while time.perf_counter() - t < seconds:
        sum(i * i for i in range(1000))
        rounds += 1
    return rounds / (time.perf_counter() - t)


def bench_renderer(figure, settings, n: int) -> float:
    with MovieRenderer(figure, settings) as r:
        r.frame(0)
        t = time.perf_counter()
        for k in range(n):
            r.frame(k % figure.n_frames)
        return time.perf_counter() - t


def bench_encode(frames: list[np.ndarray], settings, tmp: Path) -> float:
    t = time.perf_counter()
    writer = _Mp4Writer(tmp / "encode.mp4", settings)
    for f in frames:
        writer.send(f)
    writer.close()
    return time.perf_counter() - t


def matplotlib_peer(motion, width: int, height: int, tmp: Path) -> tuple[float, float]:
    """(draw-only seconds, draw+write seconds) of a matplotlib 3-D stick figure, FFMpegWriter."""
    import imageio_ffmpeg
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FFMpegWriter

    matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
    pos = forward_kinematics(motion).positions
    parents = motion.skeleton.parents
    dpi = 100
    fig = plt.figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    ax = fig.add_subplot(projection="3d")
    lines = [ax.plot([], [], [], "b-", lw=3)[0] for _ in parents[1:]]
    lo, hi = pos.reshape(-1, 3).min(0), pos.reshape(-1, 3).max(0)
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[2], hi[2]), zlim=(lo[1], hi[1]))

    def draw(k):
        for line, j in zip(lines, range(1, len(parents)), strict=True):
            p = pos[k, [parents[j], j]]
            line.set_data_3d(p[:, 0], p[:, 2], p[:, 1])

    t = time.perf_counter()
    for k in range(len(pos)):
        draw(k)
        fig.canvas.draw()
        np.asarray(fig.canvas.buffer_rgba())
    drawn = time.perf_counter() - t
    writer = FFMpegWriter(fps=FPS, codec="libx264", extra_args=["-pix_fmt", "yuv420p", "-crf", "18"])
    t = time.perf_counter()
    with writer.saving(fig, str(tmp / "mpl.mp4"), dpi):
        for k in range(len(pos)):
            draw(k)
            writer.grab_frame()
    written = time.perf_counter() - t
    plt.close(fig)
    return drawn, written


def bench_set(protocol: Path, out: Path, overrides: dict | None = None) -> tuple[int, float]:
    """(movie frames, seconds) of building a set protocol with --jobs 2 into a new folder."""
    n, _, seconds = bench_set_movies(protocol, out, overrides)
    return n, seconds


def bench_set_movies(protocol: Path, out: Path, overrides: dict | None = None) -> tuple[int, float, float]:
    """(movie frames, movie seconds, wall seconds) of building a set protocol with --jobs 2 into a new folder."""
    from morphlab.stimuli.render.build import build_set

    t = time.perf_counter()
    doc = build_set(protocol, out, jobs=2, progress=False, overrides=overrides)
    seconds = time.perf_counter() - t
    return sum(e["frames"] for e in doc["stimuli"]), sum(e["duration_s"] for e in doc["stimuli"]), seconds


STUDY_SETS = ("stimuli_locomotion.toml", "stimuli_kata.toml")
AA_SIZE = {"width": 640, "height": 480, "fps": FPS}


def aa_cost(protocols: list[Path], tmp: Path, repeat: int) -> None:
    """Print each set's build speed anti-aliased and not (median of ``repeat`` builds each) and the cost."""
    print(f"\nanti-aliasing cost: sets at 640x480 {FPS:g} fps, --jobs 2; ratio = movie seconds per wall second")
    for protocol in protocols:
        walls = {}
        for label, extra in (("anti-aliased (default)", {}), ("samples = 0", {"samples": 0})):
            runs = [bench_set_movies(protocol, tmp / f"{protocol.stem}-{len(walls)}-{k}", {**AA_SIZE, **extra})
                    for k in range(repeat)]  # fmt: skip
            frames, movie = runs[0][:2]
            walls[label] = float(np.median([r[2] for r in runs]))
            print(f"  {protocol.name:26s} {label:24s} {movie / walls[label]:5.2f}x real time  ({frames} frames, "
                  f"{movie:.1f} s of movie in {walls[label]:.1f} s)")  # fmt: skip
        cost = walls["anti-aliased (default)"] / walls["samples = 0"]
        print(f"  {protocol.name:26s} anti-aliasing cost: {cost:.2f}x the wall time of samples = 0")


def builtin_set(tmp: Path) -> Path:
    """The built-in locomotion set protocol with its motions written beside it."""
    from morphlab.resources import protocol_file
    from morphlab.stimuli import write_bvh
    from morphlab.stimuli.render.demo_set import PROTOCOL, SEGMENTATIONS

    for name in (PROTOCOL, *SEGMENTATIONS):
        (tmp / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp / name).write_text(protocol_file(name).read_text())
    (tmp / "motions").mkdir(exist_ok=True)
    for name, m in builtin_prototypes().items():
        write_bvh(m, tmp / "motions" / f"loco_{name}.bvh")
    return tmp / PROTOCOL


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--sizes", default="640x480,1280x720")
    ap.add_argument("--platform", default="egl", choices=("egl", "osmesa"))
    ap.add_argument("--set", action="store_true", help="also build the built-in locomotion set with --jobs 2")
    ap.add_argument("--protocol", action="append", default=[], help="also build this set protocol with --jobs 2")
    ap.add_argument("--repeat", type=int, default=1, help="builds of each --protocol set (median and range)")
    ap.add_argument("--aa-cost", action="store_true", help="build the study's sets (or --protocol's) at 640x480 "
                    "60 fps with --jobs 2, anti-aliased and with samples = 0, and print the cost")  # fmt: skip
    args = ap.parse_args()
    motion = trim(resample_fps(builtin_prototypes()["walk"], FPS), 0, args.frames)
    load = os.getloadavg()[0]
    print(f"host speed {host_speed():.0f} loop rounds/s before the run (see host_speed)")
    print(f"{os.cpu_count()} cores, load average {load:.1f} before the run; {args.frames} frames at {FPS:g} fps; "
          f"ratio = frames per second / {FPS:g}")  # fmt: skip
    figures = {"avatar": avatar(motion), "points": point_lights(motion)}
    with MovieRenderer(figures["points"], read_render_settings({"width": 64, "height": 48, "platform": args.platform},
                                                          "bench")) as r:  # fmt: skip
        print(f"OpenGL renderer: {r.renderer_name} (a GPU run must name the GPU here)")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for size in filter(None, args.sizes.split(",")):  # --sizes "": only the set builds
            w, h = (int(v) for v in size.split("x"))
            base = {"width": w, "height": h, "fps": FPS, "platform": args.platform}
            rows = {
                "avatar + shadow (default AA)": ("avatar", {}),
                "avatar + shadow, samples 0": ("avatar", {"samples": 0}),
                "avatar + shadow, 2x2 super": ("avatar", {"antialias": "supersample"}),
                "avatar, no shadow": ("avatar", {"light": {"shadows": False}}),
                "point lights": ("points", {"style": "points"}),
            }
            print(f"\n{w}x{h}")
            for label, (kind, extra) in rows.items():
                seconds = bench_renderer(figures[kind], read_render_settings({**base, **extra}, "bench"), args.frames)
                print(f"  render    {label:28s} {_rate(args.frames, seconds)}")
            settings = read_render_settings(base, "bench")
            with MovieRenderer(figures["avatar"], settings) as r:
                frames = [r.frame(k) for k in range(args.frames)]
            seconds = bench_encode(frames, settings, tmp)
            print(f"  encode    {'H.264 crf 18 (imageio-ffmpeg)':28s} {_rate(args.frames, seconds)}")
            t = time.perf_counter()
            render_movie(motion, settings, tmp / "pipeline.mp4")
            print(f"  pipeline  {'avatar + shadow -> mp4':28s} {_rate(args.frames, time.perf_counter() - t)}")
            drawn, written = matplotlib_peer(motion, w, h, tmp)
            print(f"  peer      {'matplotlib 3-D stick, draw':28s} {_rate(args.frames, drawn)}")
            print(f"  peer      {'matplotlib + FFMpegWriter':28s} {_rate(args.frames, written)}")
            if args.set:
                n, seconds = bench_set(builtin_set(tmp / f"set{w}"), tmp / f"set{w}" / "out", {"width": w, "height": h})
                print(f"  set       {'built-in locomotion, --jobs 2':28s} {_rate(n, seconds)}  ({n} frames)")
        if args.aa_cost:
            root = Path(__file__).resolve().parents[1] / "protocols"
            aa_cost([Path(p) for p in args.protocol] or [root / n for n in STUDY_SETS], tmp, args.repeat)
        elif args.protocol:
            print("\nset protocols at their own settings, --jobs 2")
            for protocol in map(Path, args.protocol):
                runs = [bench_set(protocol, tmp / f"{protocol.stem}{k}") for k in range(args.repeat)]
                n, times = runs[0][0], sorted(seconds for _, seconds in runs)
                spread = ""
                if len(times) > 1:
                    spread = f", {n / times[-1] / FPS:.2f}x .. {n / times[0] / FPS:.2f}x over {len(times)} builds"
                print(f"  set       {protocol.name:28s} {_rate(n, float(np.median(times)))}  ({n} frames in "
                      f"{np.median(times):.1f} s{spread})")  # fmt: skip
    print(f"\nload average after the run: {os.getloadavg()[0]:.1f} (other processes share the CPU); "
          f"host speed {host_speed():.0f} loop rounds/s")  # fmt: skip


if __name__ == "__main__":
    main()
