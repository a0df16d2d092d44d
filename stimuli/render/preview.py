"""Contact sheets: a few labelled frames of every stimulus of a built set, one row each, as one PNG."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from morphlab.errors import InputError
from morphlab.output import write_bytes

THUMB_WIDTH = 240
LABEL_HEIGHT = 18


def _frames(path: Path, wanted: list[int]) -> list[np.ndarray]:
    """The frames at the given indices of an mp4 (decoded in order) or a PNG folder."""
    import imageio.v3 as iio

    if path.is_dir():
        files = sorted(path.glob("frame_*.png"))
        return [iio.imread(files[k]) for k in wanted]
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = reader.__next__()
    w, h = meta["size"]
    out, want = {}, set(wanted)
    for k, data in enumerate(reader):
        if k in want:
            out[k] = np.frombuffer(data, np.uint8).reshape(h, w, 3)
        if len(out) == len(want):
            reader.close()
            break
    return [out[k] for k in wanted if k in out]


def contact_sheet(folder: str | Path, out: str | Path | None = None, per_stimulus: int = 5) -> Path:
    """Write a contact sheet of the set in ``folder`` (its manifest.json) to ``out`` (default
    <folder>/contact_sheet.png): ``per_stimulus`` evenly spaced frames per stimulus, labelled with the
    stimulus id and each frame's time."""
    from PIL import Image, ImageDraw

    folder = Path(folder)
    try:
        manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(folder, None, "expected a built stimulus set (manifest.json), found none") from None
    except ValueError as exc:
        raise InputError(folder / "manifest.json", None, f"not valid JSON: {exc}") from None
    stimuli = manifest.get("stimuli", [])
    if not stimuli:
        raise InputError(folder / "manifest.json", "stimuli", "expected at least one stimulus, found none")
    rows = []
    for e in stimuli:
        n = int(e["frames"])
        wanted = sorted({int(round(x)) for x in np.linspace(0, n - 1, per_stimulus)})
        frames = _frames(folder / e["file"], wanted)
        scale = THUMB_WIDTH / frames[0].shape[1]
        size = (THUMB_WIDTH, max(1, int(round(frames[0].shape[0] * scale))))
        row = Image.new("RGB", (size[0] * per_stimulus, size[1] + LABEL_HEIGHT), "white")
        draw = ImageDraw.Draw(row)
        draw.text((4, 3), f"{e['id']}  ({e['method']}, {e['duration_s']:.2f} s, {e['width']}x{e['height']})", "black")
        for i, (k, f) in enumerate(zip(wanted, frames, strict=False)):
            thumb = Image.fromarray(f).resize(size, Image.Resampling.LANCZOS)
            row.paste(thumb, (i * size[0], LABEL_HEIGHT))
            ImageDraw.Draw(row).text((i * size[0] + 4, LABEL_HEIGHT + 3), f"{k / e['fps']:.2f} s", "white")
        rows.append(row)
    sheet = Image.new("RGB", (max(r.width for r in rows), sum(r.height for r in rows)), "white")
    y = 0
    for r in rows:
        sheet.paste(r, (0, y))
        y += r.height
    target = Path(out) if out is not None else folder / "contact_sheet.png"
    buf = io.BytesIO()
    sheet.save(buf, format="PNG")
    return write_bytes(target, buf.getvalue())
