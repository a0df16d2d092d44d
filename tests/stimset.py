"""A tiny stimulus set for session tests: H.264 movies written with imageio-ffmpeg and a manifest.json written
by the contract's own `morphlab.manifest.document` / `dumps` (format morphlab.stimulus-set/1, the set hash over
every movie's sha256 and renderer), so tests do not depend on the renderer."""

from __future__ import annotations

import hashlib
from datetime import UTC, datetime
from pathlib import Path

import imageio_ffmpeg
import numpy as np

from morphlab import manifest

METHODS = ("hstmm-constant", "hstmm-constant-notw", "hstmm-continuous", "hstmm-continuous-notw", "pca")
PAPER_IDS = (
    [(f"kata_{m}", "kata", m) for m in METHODS]
    + [("kata_beginner", "kata", "prototype"), ("kata_master", "kata", "prototype")]
    + [("loco_walk", "locomotion", "prototype"), ("loco_limp", "locomotion", "prototype")]
    + [(f"loco_{m}", "locomotion", m) for m in METHODS]
)
RENDERER = "test fixture (imageio-ffmpeg)"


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


def entry(sid: str, block: str, method: str, movie: Path, folder: Path, frames: int, size, fps: float) -> dict:
    """The manifest entry of one movie of the set, as the build writes it."""
    digest = manifest.sha256_file(movie)
    return {
        "id": sid,
        "block": block,
        "method": method,
        "file": movie.relative_to(folder).as_posix(),
        "sha256": digest,
        "content_hash": hashlib.sha256(f"{sid}:{digest}".encode()).hexdigest(),
        "fps": fps,
        "frames": frames,
        "duration_s": frames / fps,
        "width": size[0],
        "height": size[1],
        "renderer": RENDERER,
        "schedule": {"kind": "test"},
        "sources": [],
        "render": {},
        "metrics": {},
    }


def write_manifest(folder: Path, entries: list[dict]) -> None:
    """manifest.json of the set, its set hash computed by the contract."""
    doc = manifest.document(
        created=datetime.now(UTC).isoformat(),
        protocol="test fixture",
        protocol_sha256=hashlib.sha256(b"test fixture").hexdigest(),
        software={"morphlab": "tests"},
        entries=entries,
        complete=True,
    )
    (folder / manifest.MANIFEST).write_text(manifest.dumps(doc), encoding="utf-8")


def make_set(folder: Path, ids=PAPER_IDS, frames: int = 18, size=(64, 48), fps: float = 60) -> Path:
    """Write movies and manifest.json into folder; returns the folder."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "movies").mkdir(exist_ok=True)
    entries = []
    for i, (sid, block, method) in enumerate(ids):
        movie = folder / "movies" / f"{sid}.mp4"
        write_movie(movie, frames, size, fps, seed=i)
        entries.append(entry(sid, block, method, movie, folder, frames, size, fps))
    write_manifest(folder, entries)
    return folder
