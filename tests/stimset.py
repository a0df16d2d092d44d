"""A tiny stimulus set for session tests: H.264 movies written with imageio-ffmpeg and a manifest.json
following the contract of `morphlab stimuli build` (format morphlab.stimulus-set/1), so tests do not
depend on the renderer."""

from __future__ import annotations

import hashlib
import json
from datetime import UTC, datetime
from pathlib import Path

import imageio_ffmpeg
import numpy as np

METHODS = ("hstmm-constant", "hstmm-constant-notw", "hstmm-continuous", "hstmm-continuous-notw", "pca")
PAPER_IDS = (
    [(f"kata_{m}", "kata", m) for m in METHODS]
    + [("kata_beginner", "kata", "prototype"), ("kata_master", "kata", "prototype")]
    + [("loco_walk", "locomotion", "prototype"), ("loco_limp", "locomotion", "prototype")]
    + [(f"loco_{m}", "locomotion", m) for m in METHODS]
)


def write_movie(path: Path, frames: int, size=(64, 48), fps: float = 60, seed: int = 0) -> None:
    """A moving bar: every frame differs, so dropped or repeated frames would be visible."""
    w, h = size
    writer = imageio_ffmpeg.write_frames(
        str(path),
        (w, h),
        fps=fps,
        codec="libx264",
        pix_fmt_out="yuv420p",
        macro_block_size=8,
        output_params=["-preset", "ultrafast", "-crf", "23"],
    )
    writer.send(None)
    for i in range(frames):
        img = np.full((h, w, 3), 40 + 20 * (seed % 5), np.uint8)
        img[:, (i * 3) % w] = 255
        writer.send(img)
    writer.close()


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def make_set(folder: Path, ids=PAPER_IDS, frames: int = 18, size=(64, 48), fps: float = 60) -> Path:
    """Write movies and manifest.json into folder; returns the folder."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "movies").mkdir(exist_ok=True)
    stimuli = []
    for i, (sid, block, method) in enumerate(ids):
        movie = folder / "movies" / f"{sid}.mp4"
        write_movie(movie, frames, size, fps, seed=i)
        digest = sha256(movie)
        stimuli.append(
            {
                "id": sid,
                "block": block,
                "method": method,
                "file": f"movies/{sid}.mp4",
                "sha256": digest,
                "content_hash": hashlib.sha256(f"{sid}:{digest}".encode()).hexdigest(),
                "fps": fps,
                "frames": frames,
                "duration_s": frames / fps,
                "width": size[0],
                "height": size[1],
                "schedule": {"kind": "test"},
                "sources": [],
                "render": {},
                "metrics": {},
            }
        )
    whole = hashlib.sha256("".join(s["content_hash"] for s in stimuli).encode()).hexdigest()
    manifest = {
        "format": "morphlab.stimulus-set/1",
        "content_hash": whole,
        "created": datetime.now(UTC).isoformat(),
        "protocol": "test fixture",
        "software": {"morphlab": "tests"},
        "stimuli": stimuli,
    }
    (folder / "manifest.json").write_text(json.dumps(manifest, indent=1), encoding="utf-8")
    return folder
