"""Movie playback in a headless 60 Hz run: morphlab's display-locked player beside PsychoPy's own MovieStim.

    .venv/bin/python benchmarks/bench_playback.py [--stimuli DIR] [--size 640x480]

Movies: the paper's two kinds, a 30 s kata movie and a 2 s gait movie, 60 fps H.264 at the given size
(made here with imageio-ffmpeg: a moving bar, every frame different); with --stimuli, the first kata_*
and loco_* movies of a built set. Both players run in one process, in one 1280x1024 window on an Xvfb
this script starts, at native movie size:

- morphlab (experiment/screens/movie.py): frames decoded ahead in a thread, one texture upload per movie
  frame, flips paced at 60 Hz by the clock because Xvfb has no vsync;
- PsychoPy MovieStim (ffpyplayer, noAudio=True) played the plain way: ``play()``, then ``draw(); flip()``
  until ``isFinished``.

Reported per player and movie: movie frames that reached the screen, the share of all movie frames shown
on time (one frame duration after the frame before it, within half a refresh period: seen for the intended
time, no judder or skip), dropped 60 Hz flips (intervals > 1.5 periods: the screen kept an image too long)
and the playing time (morphlab shows every frame, so a late flip lengthens the movie by one period; MovieStim
keeps to its clock and skips frames instead). Xvfb has no vertical retrace, so no flip ever waits for
one: the 60 Hz rhythm exists only as far as the pacing clock and the CPU keep it, and a flip is late
whenever another process holds the CPU (the machine is shared) or a frame takes longer than 16.7 ms to
upload and draw in software (Mesa llvmpipe). On a lab display with vsync the same code waits for the
retrace instead.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REFRESH = 60.0


def _movie(path: Path, seconds: float, size: tuple[int, int]) -> Path:
    import imageio_ffmpeg

    w, h = size
    writer = imageio_ffmpeg.write_frames(
        str(path), (w, h), fps=REFRESH, codec="libx264", pix_fmt_out="yuv420p", output_params=["-crf", "20"]
    )
    writer.send(None)
    for i in range(round(seconds * REFRESH)):
        img = np.zeros((h, w, 3), np.uint8)
        img[:, (i * 4) % w : (i * 4) % w + 8] = 255
        img[h // 3 :, : (i % 60) * w // 60, 1] = 160
        writer.send(img)
    writer.close()
    return path


def _stats(times: list[float], frame_of_flip: list[int], n_frames: int, fps: float) -> dict:
    """Frames shown, share on time, dropped 60 Hz flips, playing time.

    A movie frame is on time when it came one movie-frame duration (within half a refresh period) after
    the frame before it: the participant saw it for the intended time, with no judder or skip before it.
    """
    times = np.asarray(times)
    first: dict[int, float] = {}
    for t, k in zip(times, frame_of_flip, strict=True):
        first.setdefault(k, t)
    period = 1 / REFRESH
    on_time = sum(k == 0 or (k - 1 in first and abs(first[k] - first[k - 1] - 1 / fps) < period / 2) for k in first)
    intervals = np.diff(times)
    return {
        "shown": len(first),
        "frames": n_frames,
        "on_time": on_time / n_frames,
        "dropped_flips": int(np.sum(np.maximum(np.rint(intervals[intervals > 1.5 * period] / period) - 1, 1))),
        "flips": len(times),
        "seconds": float(times[-1] - times[0] + period),
    }


def _child(movies: list[str]) -> None:
    """Runs under the Xvfb: both players on each movie; one JSON line per result."""
    from psychopy import core, logging, visual

    from morphlab.experiment.protocol import Display, Texts
    from morphlab.experiment.screens.movie import play
    from morphlab.experiment.screens.ui import Screen
    from morphlab.manifest import Entry, StimulusSet, probe

    logging.console.setLevel(logging.ERROR)
    display = Display(False, (1280, 1024), "native", REFRESH, "black", "white", "DejaVu Sans")
    texts = Texts(*[""] * 9, "space", "y", "n")
    screen = Screen(display, texts)
    for path in movies:
        movie = Path(path)
        found = probe(movie)
        n, w, h, fps = found.frames, found.width, found.height, found.fps
        stim = Entry(movie.stem, "", "", movie.name, movie, "", "", fps, n, n / fps, w, h, None, {})
        stats = play(screen, StimulusSet(movie.parent, "", True, {stim.id: stim}, {}), stim, REFRESH, True, "native")
        times = np.concatenate([[0.0], np.cumsum(stats.intervals)])
        repeats = max(1, round(REFRESH / stim.fps))
        ours = _stats(list(times), [i // repeats for i in range(len(times))], n, stim.fps)
        print(json.dumps({"movie": Path(path).name, "player": "morphlab", **ours}), flush=True)

        mov = visual.MovieStim(screen.win, path, noAudio=True, size=(w, h), units="pix")
        mov.play()
        times, frames = [], []
        while not mov.isFinished:
            mov.draw()
            screen.win.flip()
            times.append(core.getTime())
            frames.append(max(0, round(mov.pts * fps)))
        mov.unload()
        peer = _stats(times, frames, n, stim.fps)
        print(json.dumps({"movie": Path(path).name, "player": "PsychoPy MovieStim", **peer}), flush=True)
    screen.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--stimuli", help="a built stimulus set: its first kata_* and loco_* movies are used")
    parser.add_argument("--size", default="640x480", help="size of the generated movies (default 640x480)")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(args.child)
        return 0
    tmp = Path(tempfile.mkdtemp(prefix="bench_playback_"))
    if args.stimuli:
        manifest = json.loads((Path(args.stimuli) / "manifest.json").read_text())
        movies = [
            str(Path(args.stimuli) / next(s["file"] for s in manifest["stimuli"] if s["id"].startswith(prefix)))
            for prefix in ("kata_", "loco_")
            if any(s["id"].startswith(prefix) for s in manifest["stimuli"])
        ]
    else:
        size = tuple(int(v) for v in args.size.split("x"))
        movies = [str(_movie(tmp / "kata_30s.mp4", 30, size)), str(_movie(tmp / "gait_2s.mp4", 2, size))]
    read, write = os.pipe()
    xvfb = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
        pass_fds=(write,),
        stderr=subprocess.DEVNULL,
    )
    os.close(write)
    with os.fdopen(read) as fh:
        env = dict(os.environ, DISPLAY=f":{fh.readline().strip()}", HOME=str(tmp))
    try:
        out = subprocess.run(
            [sys.executable, __file__, "--child", *movies], env=env, capture_output=True, text=True, check=False
        )
    finally:
        xvfb.terminate()
        xvfb.wait(10)
    rows = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    if not rows:
        print(out.stderr[-3000:], file=sys.stderr)
        return 1
    print(
        f"headless {REFRESH:g} Hz run (Xvfb, no vsync), load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    )
    print(f"{'movie':16s} {'player':20s} {'shown':>11s} {'on time':>8s} {'dropped flips':>14s} {'seconds':>8s}")
    for r in rows:
        print(
            f"{r['movie']:16s} {r['player']:20s} {r['shown']:>5d}/{r['frames']:<5d} {r['on_time']:8.1%} "
            f"{r['dropped_flips']:>14d} {r['seconds']:8.2f}"
        )
    print(
        "cause of drops: Xvfb has no vertical retrace, so flips are paced by the clock; a flip is late when the "
        "shared CPUs are busy or software rendering (llvmpipe) of a frame takes longer than one period"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
