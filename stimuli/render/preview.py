"""Contact sheets: a few labelled frames of every stimulus of a built set, one row each, as one PNG."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from morphlab.errors import ArgumentError, InputError
from morphlab.extras import require
from morphlab.manifest import MANIFEST, SHEET, read_set
from morphlab.output import check_output_file, os_errors, write_bytes

THUMB_WIDTH = 240
LABEL_HEIGHT = 18
MAX_PER_STIMULUS = 50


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
    """Write a contact sheet of the set in ``folder`` to ``out`` (default <folder>/contact_sheet.png):
    ``per_stimulus`` (1 .. 50) evenly spaced frames per stimulus, labelled with the stimulus id and each frame's
    time. The set is read and every movie checked against its manifest entry first (morphlab.manifest.read_set:
    files inside the set, sha256, size, frames); ``out`` may be neither the manifest nor a movie of the set.

    Raises
    ------
    InputError
        A set that does not check, or an output that cannot be written; morphlab's render extra not installed
        (morphlab.extras.MissingExtra, naming it).
    """
    require("render", "a contact sheet")
    from PIL import Image, ImageDraw

    if isinstance(per_stimulus, bool) or not isinstance(per_stimulus, int) or not 1 <= per_stimulus <= MAX_PER_STIMULUS:
        raise ArgumentError(
            "contact_sheet", "per_stimulus", f"expected 1 .. {MAX_PER_STIMULUS}, found {per_stimulus!r}"
        )
    sset = read_set(folder, verify=True, complete=False)  # a partly built set: the movies built so far
    inputs = [sset.folder / MANIFEST, *(e.path for e in sset.stimuli.values())]
    target = check_output_file(sset.folder / SHEET if out is None else out, "--out", inputs, (".png",))
    rows = []
    for e in sset.stimuli.values():
        wanted = sorted({int(round(x)) for x in np.linspace(0, e.frames - 1, per_stimulus)})
        frames = _frames(e.path, wanted)
        if len(frames) != len(wanted):
            raise InputError(e.path, None, f"expected {e.frames} frames, decoded {len(frames)}")
        scale = THUMB_WIDTH / frames[0].shape[1]
        size = (THUMB_WIDTH, max(1, int(round(frames[0].shape[0] * scale))))
        row = Image.new("RGB", (size[0] * per_stimulus, size[1] + LABEL_HEIGHT), "white")
        draw = ImageDraw.Draw(row)
        draw.text((4, 3), f"{e.id}  ({e.method}, {e.duration_s:.2f} s, {e.width}x{e.height})", "black")
        for i, (k, f) in enumerate(zip(wanted, frames, strict=True)):
            thumb = Image.fromarray(f).resize(size, Image.Resampling.LANCZOS)
            row.paste(thumb, (i * size[0], LABEL_HEIGHT))
            ImageDraw.Draw(row).text((i * size[0] + 4, LABEL_HEIGHT + 3), f"{k / e.fps:.2f} s", "white")
        rows.append(row)
    sheet = Image.new("RGB", (max(r.width for r in rows), sum(r.height for r in rows)), "white")
    y = 0
    for r in rows:
        sheet.paste(r, (0, y))
        y += r.height
    buf = io.BytesIO()
    sheet.save(buf, format="PNG")
    with os_errors(target):
        return write_bytes(target, buf.getvalue())
