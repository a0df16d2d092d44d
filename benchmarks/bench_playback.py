"""Movie playback in a headless run: morphlab's player beside PsychoPy's own MovieStim, at one or several
refresh rates.

    .venv/bin/python benchmarks/bench_playback.py [--stimuli DIR] [--size 640x480]
    .venv/bin/python benchmarks/bench_playback.py --rates [--size 640x480]

Default: the paper's two kinds of movie, a 30 s kata movie and a 2 s gait movie, 60 fps H.264 at the given size
(made here with imageio-ffmpeg: a moving bar, every frame different; with --stimuli, the first kata_* and loco_*
movies of a built set), at 60 Hz. --rates: the 2 s 60 fps gait movie at 60, 75, 100, 120 and 144 Hz, the rates
of lab displays, of which only 60 and 120 are multiples of the movie rate. Both players run in one process, in
one 1280x1024 window on an Xvfb this script starts, at native movie size:

- morphlab (experiment/screens/movie.py): frame k due at t0 + k/fps, each refresh showing the frame due for most
  of it (frames held or skipped to keep the duration), decoded ahead in a thread, one texture upload per frame
  shown, flips paced at the refresh rate by the clock because Xvfb has no vsync;
- PsychoPy MovieStim (ffpyplayer, noAudio=True) played the plain way, ``play()``, then ``draw(); flip()`` until
  ``isFinished``, its flips paced at the same rate by the same kind of clock.

Reported per player and case: movie frames that reached the screen, refreshes missed (flip intervals > 1.5
periods), the intended duration (frames / fps), the actual one (first frame's flip to the blank's) and their
difference. Xvfb has no vertical retrace: the refresh rhythm exists only as far as the pacing clock and the CPU
keep it, and a flip is late whenever another process holds the CPU (the machine is shared) or a frame takes
longer than a period to upload and draw in software (Mesa llvmpipe). On a lab display with vsync the same code
waits for the retrace instead.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

FPS = 60.0
RATES = (60.0, 75.0, 100.0, 120.0, 144.0)


def _movie(path: Path, seconds: float, size: tuple[int, int]) -> Path:
    import imageio_ffmpeg

    w, h = size
    writer = imageio_ffmpeg.write_frames(
        str(path), (w, h), fps=FPS, codec="libx264", pix_fmt_out="yuv420p", output_params=["-crf", "20"]
    )
    writer.send(None)
    for i in range(round(seconds * FPS)):
        img = np.zeros((h, w, 3), np.uint8)
        img[:, (i * 4) % w : (i * 4) % w + 8] = 255
        img[h // 3 :, : (i % 60) * w // 60, 1] = 160
        writer.send(img)
    writer.close()
    return path


def _row(times: list[float], shown: int, frames: int, fps: float, hz: float) -> dict:
    """times: every flip, the last the blank after the movie."""
    intervals = np.diff(np.asarray(times))
    late = intervals[intervals > 1.5 / hz]
    return {
        "shown": shown,
        "frames": frames,
        "missed": int(np.sum(np.maximum(np.rint(late * hz) - 1, 1))),
        "intended": frames / fps,
        "actual": float(times[-1] - times[0]),
    }


def _child(cases: list[str]) -> None:
    """Runs under the Xvfb: both players on each case (movie@hz); one JSON line per result."""
    from dataclasses import replace

    from psychopy import core, logging, visual

    from morphlab.experiment.protocol import read_protocol
    from morphlab.experiment.screens.movie import play
    from morphlab.experiment.screens.ui import Screen, wait_until
    from morphlab.manifest import Entry, StimulusSet, probe

    logging.console.setLevel(logging.ERROR)
    protocol = read_protocol(Path(__file__).resolve().parents[1] / "protocols" / "session_demo.toml")
    screen = Screen(replace(protocol.display, fullscreen=False, size=(1280, 1024)), protocol.texts)
    for case in cases:
        path, hz = case.rsplit("@", 1)
        hz, movie = float(hz), Path(path)
        found = probe(movie)
        n, w, h, fps = found.frames, found.width, found.height, found.fps
        stim = Entry(movie.stem, "", "", movie.name, movie, "", "", fps, n, n / fps, w, h, None, {})
        stats = play(screen, StimulusSet(movie.parent, "", True, {stim.id: stim}, {}), stim, hz, True, "native")
        times = np.concatenate([[0.0], np.cumsum(stats.intervals)])
        ours = _row(list(times), stats.frames_shown, n, fps, hz)
        print(json.dumps({"movie": movie.name, "hz": hz, "player": "morphlab", **ours}), flush=True)

        mov = visual.MovieStim(screen.win, path, noAudio=True, size=(w, h), units="pix")
        mov.play()
        times, frames, slot, period = [], set(), 0, 1 / hz
        while True:
            finished = mov.isFinished
            if not finished:
                mov.draw()
            if times:  # the next refresh slot after now, as for morphlab's player
                slot = max(slot + 1, math.ceil((core.getTime() - times[0]) / period))
                wait_until(times[0] + slot * period)
            screen.win.flip()
            times.append(core.getTime())
            if finished:  # the blank after the movie
                break
            frames.add(max(0, round(mov.pts * fps)))
        mov.unload()
        peer = _row(times, len(frames), n, fps, hz)
        print(json.dumps({"movie": movie.name, "hz": hz, "player": "PsychoPy MovieStim", **peer}), flush=True)
    screen.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--stimuli", help="a built stimulus set: its first kata_* and loco_* movies are used")
    parser.add_argument("--size", default="640x480", help="size of the generated movies (default 640x480)")
    parser.add_argument("--rates", action="store_true", help="the 2 s gait movie at 60, 75, 100, 120 and 144 Hz")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(args.child)
        return 0
    tmp = Path(tempfile.mkdtemp(prefix="bench_playback_"))
    size = tuple(int(v) for v in args.size.split("x"))
    if args.rates:
        gait = _movie(tmp / "gait_2s.mp4", 2, size)
        cases = [f"{gait}@{hz:g}" for hz in RATES]
    elif args.stimuli:
        manifest = json.loads((Path(args.stimuli) / "manifest.json").read_text())
        cases = [
            f"{Path(args.stimuli) / next(s['file'] for s in manifest['stimuli'] if s['id'].startswith(p))}@{FPS:g}"
            for p in ("kata_", "loco_")
            if any(s["id"].startswith(p) for s in manifest["stimuli"])
        ]
    else:
        cases = [f"{_movie(tmp / 'kata_30s.mp4', 30, size)}@{FPS:g}", f"{_movie(tmp / 'gait_2s.mp4', 2, size)}@60"]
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
            [sys.executable, __file__, "--child", *cases], env=env, capture_output=True, text=True, check=False
        )
    finally:
        xvfb.terminate()
        xvfb.wait(10)
    rows = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    if not rows:
        print(out.stderr[-3000:], file=sys.stderr)
        return 1
    print(f"headless run (Xvfb, no vsync), load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print(
        f"{'movie':14s} {'refresh':>7s} {'player':20s} {'shown':>11s} {'missed':>6s} {'intended s':>10s} "
        f"{'actual s':>9s} {'error ms':>9s}"
    )
    for r in rows:
        print(
            f"{r['movie']:14s} {r['hz']:5.0f}Hz {r['player']:20s} {r['shown']:>5d}/{r['frames']:<5d} "
            f"{r['missed']:>6d} {r['intended']:10.3f} {r['actual']:9.3f} {(r['actual'] - r['intended']) * 1000:+9.1f}"
        )
    print(
        "missed: refreshes a flip came too late for (Xvfb has no vertical retrace, flips are paced by the clock; a "
        "flip is late when the shared CPUs are busy or software rendering (llvmpipe) of a frame outlasts a period)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
