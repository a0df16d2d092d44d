"""The stimulus-set contract: ``manifest.json`` as `morphlab stimuli build` writes it and every reader checks it.

A set folder holds movies (H.264 mp4 files, the one format of `SESSION_FORMATS`; a set of folders of PNG frames
is read, e.g. for a contact sheet, but no session shows it) and ``manifest.json`` (format `FORMAT`,
``morphlab.stimulus-set/1``): the set's ``content_hash``, the protocol it was built from, software versions,
``complete``, and one entry per stimulus (id, block, method, file, sha256, content_hash, fps, frames, duration_s,
width, height, renderer, and what the build adds: schedule, sources, render, metrics, ...).

The format is versioned (`morphlab.versions`): ``read_set`` reads every minor version of the majors in `MAJORS`
and refuses another major, naming manifest.json, the version found and the versions it reads; `is_set` knows a set
of any version (a newer set is refused by name, not mistaken for a foreign folder). The set's ``content_hash``
covers every entry's content hash (its inputs), file, movie sha256 and renderer, so a changed movie is a changed
set even when its entry was edited to match. ``read_set`` checks the document, every field's type and range, that
every file lies inside the folder, and (``verify``) every movie against its entry: sha256, size, frame count and
rate as ffmpeg reads them. ``check_movie`` re-checks one movie's sha256 just before it is shown (the size and frame
count were checked for that very content when the set was read). Errors are InputErrors naming manifest.json and
the field (``stimuli[3].sha256``).

`sha256_file` is the project's one file hash (movies, protocols, prototypes, downloaded datasets).

This module imports neither numpy nor the renderer: a build's main process and the session both use it.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import subprocess
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any, TypedDict

from morphlab import versions
from morphlab.errors import InputError
from morphlab.versions import Version

NAME = "morphlab.stimulus-set"
VERSION = Version(1, 0)  # what the build writes
MAJORS = (1,)  # the major versions `read_set` reads
FORMAT = versions.tag(NAME, VERSION)  # "morphlab.stimulus-set/1": also an input of every content hash
SESSION_FORMATS = ("mp4",)  # the movie formats a session (lab or browser) shows; a set of PNG frames is read, not shown
MANIFEST = "manifest.json"
SHEET = "contact_sheet.png"  # the contact sheet `stimuli build --sheet` and `stimuli preview` write into a set
RESERVED = {MANIFEST, SHEET}  # names in a set folder that are never a movie
MAX_SIDE = 8192  # pixels: a larger movie is no stimulus (and would not fit a texture)
MAX_FRAMES = 10_000_000
FPS_RANGE = (1.0, 1000.0)
_HEX = re.compile(r"[0-9a-f]{64}")
ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")  # a stimulus id (always matched whole: fullmatch)


def sha256_file(path: str | Path) -> str:
    """The SHA-256 of a file's bytes as 64 lowercase hex digits, read in blocks (OSError as open raises it)."""
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def folder_digest(folder: Path) -> str:
    """SHA-256 of a PNG movie: over its frames' names and SHA-256s, in order."""
    h = hashlib.sha256()
    for p in sorted(folder.iterdir()):
        h.update(f"{p.name} {sha256_file(p)}\n".encode())
    return h.hexdigest()


def movie_digest(path: Path) -> str | None:
    """The SHA-256 of a movie (an mp4 file or a PNG folder), None when there is none."""
    if path.is_file():
        return sha256_file(path)
    if path.is_dir():
        return folder_digest(path)
    return None


def movie_format(path: Path) -> str:
    """The format of a movie: ``"png"`` for a folder of PNG frames, else ``"mp4"``."""
    return "png" if path.is_dir() else "mp4"


def check_session_format(fmt: str, source: str | Path, where: str | None, found: str = "") -> None:
    """Refuse a movie format no session can show (`SESSION_FORMATS`); ``found`` says more of the movie (its file).

    Raises
    ------
    InputError
        Naming ``source`` and ``where``, the formats a session shows and what to build instead.
    """
    if fmt in SESSION_FORMATS:
        return
    raise InputError(
        source,
        where,
        f"expected {' or '.join(SESSION_FORMATS)} movies, the format a session (lab or browser) shows, found "
        f'{fmt!r}{found}: build the set with [render] format = "mp4" (PNG frames of one motion: '
        "morphlab stimuli render --out FOLDER)",
    )


@dataclass(frozen=True)
class Probe:
    """A movie as the decoder sees it."""

    width: int
    height: int
    fps: float | None  # None for PNG frames (no rate of their own)
    frames: int


def probe(path: Path) -> Probe:
    """Size, rate and frame count of an mp4 (ffmpeg reads its packets; no decoding) or a PNG folder (the frames'
    headers). InputError naming the file when it is not a movie ffmpeg can read."""
    if path.is_dir():
        return _probe_png(path)
    try:
        import imageio_ffmpeg
    except ModuleNotFoundError:  # a base install has no ffmpeg
        raise InputError(path, None, "checking a movie needs ffmpeg from imageio-ffmpeg, not installed here; "
                         "morphlab's render, session and web extras bring it: pip install 'morphlab[session]'"
                         ) from None  # fmt: skip

    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostdin", "-i", str(path)]
    cmd += ["-map", "0:v:0", "-c", "copy", "-f", "null", "-"]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, errors="replace", timeout=600)
    except subprocess.TimeoutExpired:
        raise InputError(path, None, "not a movie ffmpeg can read (no answer within 10 minutes)") from None
    log = done.stderr
    stream = re.search(r"Stream #\S+.*?: Video: (\w+).*?, (\d+)x(\d+)[ ,\[]", log)
    counted = re.findall(r"frame=\s*(\d+)", log)
    rate = re.search(r"Video: .*?, ([\d.]+) fps", log)
    if done.returncode != 0 or stream is None or not counted:
        last = (log.strip().splitlines() or ["no output"])[-1]
        raise InputError(path, None, f"not a movie ffmpeg can read ({last})")
    fps = float(rate.group(1)) if rate else None
    return Probe(int(stream.group(2)), int(stream.group(3)), fps, int(counted[-1]))


def _probe_png(folder: Path) -> Probe:
    frames = sorted(folder.glob("frame_*.png"))
    if not frames:
        raise InputError(folder, None, "expected PNG frames frame_00000.png ..., found none")
    sizes = set()
    for f in (frames[0], frames[-1]):
        head = f.read_bytes()[:24]
        if head[:8] != b"\x89PNG\r\n\x1a\n":
            raise InputError(f, None, "not a PNG file")
        sizes.add((int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")))
    if len(sizes) != 1:
        raise InputError(folder, None, f"expected frames of one size, found {sorted(sizes)}")
    ((w, h),) = sizes
    return Probe(w, h, None, len(frames))


class FileDigest(TypedDict):
    """An input file as an entry's ``sources`` and ``segmentations`` list it."""

    path: str
    sha256: str


class MotionSummary(TypedDict):
    """The morphed motion an entry's movie shows (its ``motion``)."""

    name: str
    frames: int
    fps: float
    duration_s: float


class StimulusEntry(TypedDict):
    """One stimulus as the build writes it into ``stimuli``: the fields `read_set` checks (id .. height, renderer)
    and what the build adds. A reader gets `Entry`, whose ``data`` is the entry as the file holds it (a set of
    another minor version may add other fields)."""

    id: str
    block: str
    method: str
    file: str  # relative to the set folder (check_file_name)
    sha256: str  # of the movie (movie_digest)
    content_hash: str  # of the stimulus' inputs
    fps: float
    frames: int
    duration_s: float  # frames / fps
    width: int
    height: int
    schedule: dict[str, Any]  # the protocol's schedule table as written
    sources: list[FileDigest]
    segmentations: list[FileDigest]
    render: dict[str, Any]  # the render settings, with the camera as placed
    renderer: str  # the OpenGL renderer that drew the movie
    metrics: dict[str, Any]  # the validation metrics (NaN and infinities as null)
    motion: MotionSummary


def set_hash(entries: Sequence[Mapping[str, object]]) -> str:
    """The set's content hash: SHA-256 over every entry's id, content hash, file, movie sha256 and renderer."""
    keys = ("id", "content_hash", "file", "sha256", "renderer")
    doc = [[e.get(k) for k in keys] for e in entries]
    return hashlib.sha256(json.dumps(doc, separators=(",", ":")).encode()).hexdigest()


def document(*, created: str, protocol: str, protocol_sha256: str, software: dict[str, Any],
             entries: list[StimulusEntry], complete: bool) -> dict[str, Any]:  # fmt: skip
    """The manifest document of a set (what the build writes)."""
    return {
        "format": FORMAT,
        "content_hash": set_hash(entries),
        "created": created,
        "protocol": protocol,
        "protocol_sha256": protocol_sha256,
        "software": software,
        "complete": complete,
        "stimuli": entries,
    }


def dumps(doc: dict[str, Any]) -> str:
    """The manifest as the file holds it."""
    return json.dumps(doc, indent=1, allow_nan=False) + "\n"


def check_file_name(name: object, source: str | Path, where: str) -> str:
    """A movie's place in the set folder: a relative POSIX path below the folder, no '..', not a reserved name,
    no hidden part (temporary files are hidden). Returns it normalised (no '.' parts)."""
    if not isinstance(name, str) or not name.strip():
        raise InputError(source, where, f"expected a relative file path such as 'movies/a.mp4', found {name!r}")
    p = PurePosixPath(name)
    parts = [x for x in p.parts if x != "."]
    bad = (
        p.is_absolute()
        or "\\" in name
        or "\x00" in name
        or not parts
        or any(x == ".." or x.startswith(".") for x in parts)
        or (len(parts) == 1 and parts[0] in RESERVED)
    )
    if bad:
        raise InputError(
            source,
            where,
            f"expected a relative path inside the set folder (no '..', no hidden or absolute path, not "
            f"{' or '.join(sorted(RESERVED))}), found {name!r}",
        )
    return "/".join(parts)


@dataclass(frozen=True)
class Entry:
    """One stimulus of a built set, its checked fields; ``data`` is the whole entry as written."""

    id: str
    block: str
    method: str
    file: str  # relative to the set folder
    path: Path  # the movie's absolute path
    sha256: str
    content_hash: str
    fps: float
    frames: int
    duration_s: float
    width: int
    height: int
    renderer: str | None
    data: dict[str, Any]


@dataclass(frozen=True)
class StimulusSet:
    """A built set: its folder, the set's content hash, whether the build finished, the entries by id."""

    folder: Path
    content_hash: str
    complete: bool
    stimuli: dict[str, Entry]
    doc: dict[str, Any]


def _text(value: object) -> bool:
    return isinstance(value, str) and value.strip() != ""


def _int_in(lo: int, hi: int) -> Callable[[object], bool]:
    return lambda v: isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi


def _number_in(lo: float, hi: float) -> Callable[[object], bool]:
    return lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and lo <= v <= hi


_FIELDS: dict[str, tuple[Callable[[object], bool], str]] = {  # a checked field: its test and what it expects
    "id": (lambda v: isinstance(v, str) and ID.fullmatch(v) is not None, "an id of letters, digits and _ . + -"),
    "block": (_text, "non-empty text"),
    "method": (_text, "non-empty text"),
    "sha256": (lambda v: isinstance(v, str) and _HEX.fullmatch(v) is not None, "a SHA-256 in hex"),
    "content_hash": (lambda v: isinstance(v, str) and _HEX.fullmatch(v) is not None, "a SHA-256 in hex"),
    "fps": (_number_in(*FPS_RANGE), f"a frame rate from {FPS_RANGE[0]:g} to {FPS_RANGE[1]:g} Hz"),
    "frames": (_int_in(1, MAX_FRAMES), f"a frame count from 1 to {MAX_FRAMES:,}"),
    "duration_s": (_number_in(0, MAX_FRAMES), "a duration in s"),
    "width": (_int_in(2, MAX_SIDE), f"a width from 2 to {MAX_SIDE} pixels"),
    "height": (_int_in(2, MAX_SIDE), f"a height from 2 to {MAX_SIDE} pixels"),
}


def read_set(folder: str | Path, *, verify: bool = True, complete: bool = True) -> StimulusSet:
    """Read and check a set folder's manifest; ``verify``: every movie against its entry (sha256, size, frame
    count, rate); ``complete``: refuse a set whose build has not finished.

    Raises
    ------
    InputError
        Naming manifest.json and the field, for anything that does not hold.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, None, "stimulus set folder not found" if not folder.exists() else "not a folder")
    path = folder / MANIFEST
    if not path.is_file():
        raise InputError(path, None, "no manifest.json: not a built stimulus set (morphlab stimuli build writes one)")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(path, None, f"not valid JSON ({exc})") from None
    except OSError as exc:
        raise InputError(path, None, f"cannot read: {exc.strerror}") from None
    found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
    versions.check(found, name=NAME, majors=MAJORS, source=path, where="format")
    items = doc.get("stimuli")
    if not isinstance(items, list) or not items:
        raise InputError(path, "stimuli", f"expected a non-empty list of stimuli, found {_short(items)}")
    if not isinstance(doc.get("complete"), bool):
        raise InputError(path, "complete", f"expected true or false, found {_short(doc.get('complete'))}")
    if complete and not doc["complete"]:
        raise InputError(path, "complete", "the build of this set has not finished; run morphlab stimuli build again")
    base = folder.resolve()
    stimuli: dict[str, Entry] = {}
    files: set[str] = set()
    for i, item in enumerate(items):
        entry = _entry(path, f"stimuli[{i}]", item, base)
        if entry.id in stimuli:
            raise InputError(path, f"stimuli[{i}].id", f"stimulus {entry.id!r} appears twice")
        if entry.file in files:
            raise InputError(path, f"stimuli[{i}].file", f"the file {entry.file!r} belongs to two stimuli")
        stimuli[entry.id], files = entry, files | {entry.file}
    expected = set_hash(items)
    if doc.get("content_hash") != expected:
        raise InputError(
            path,
            "content_hash",
            f"expected the hash of the set's entries, {expected[:16]}..., found {_short(doc.get('content_hash'))} "
            "(the manifest was edited after the build; build the set again)",
        )
    sset = StimulusSet(base, doc["content_hash"], doc["complete"], stimuli, doc)
    if verify:
        for i, entry in enumerate(stimuli.values()):
            check_movie(sset, entry, f"stimuli[{i}]", full=True)
    return sset


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _entry(path: Path, where: str, item: object, base: Path) -> Entry:
    if not isinstance(item, dict):
        raise InputError(path, where, f"expected an object, found {_short(item)}")
    for key, (ok, what) in _FIELDS.items():
        if not ok(item.get(key)):
            raise InputError(path, f"{where}.{key}", f"expected {what}, found {_short(item.get(key))}")
    name = check_file_name(item.get("file"), path, f"{where}.file")
    movie = (base / name).resolve()
    if not movie.is_relative_to(base):  # a symlink out of the set
        raise InputError(path, f"{where}.file", f"expected a movie inside the set folder, found {name!r} (a link out)")
    if abs(item["duration_s"] - item["frames"] / item["fps"]) > 1e-6 * max(1.0, item["duration_s"]):
        raise InputError(
            path,
            f"{where}.duration_s",
            f"expected frames / fps = {item['frames'] / item['fps']:.6g} s, found {item['duration_s']!r}",
        )
    renderer = item.get("renderer")
    if renderer is not None and not isinstance(renderer, str):
        raise InputError(path, f"{where}.renderer", f"expected text, found {_short(renderer)}")
    return Entry(
        item["id"], item["block"], item["method"], name, movie, item["sha256"], item["content_hash"],
        float(item["fps"]), item["frames"], float(item["duration_s"]), item["width"], item["height"], renderer, item,
    )  # fmt: skip


def check_movie(sset: StimulusSet, entry: Entry, where: str | None = None, *, full: bool = False) -> None:
    """Check that ``entry``'s movie is the one the manifest describes: present and of its sha256 (``full``: also
    its size, frame count and rate as ffmpeg reads them). Call it just before a movie is shown."""
    source = sset.folder / MANIFEST
    where = where or f"stimulus {entry.id}"
    actual = movie_digest(entry.path)
    if actual is None:
        raise InputError(source, f"{where}.file", f"movie {entry.file!r} not found in {str(sset.folder)!r}")
    if actual != entry.sha256:
        raise InputError(
            source,
            f"{where}.sha256",
            f"movie {entry.file!r} has sha256 {actual[:12]}..., the manifest says {entry.sha256[:12]}... "
            "(the file changed after the set was built)",
        )
    if not full:
        return
    found = probe(entry.path)
    for key, value in (("width", found.width), ("height", found.height), ("frames", found.frames)):
        if getattr(entry, key) != value:
            raise InputError(
                source,
                f"{where}.{key}",
                f"movie {entry.file!r} has {key} {value}, the manifest says {getattr(entry, key)}",
            )
    if found.fps is not None and abs(found.fps - entry.fps) > 1e-3 * entry.fps:
        raise InputError(
            source, f"{where}.fps", f"movie {entry.file!r} plays at {found.fps:g} fps, the manifest says {entry.fps:g}"
        )


def is_set(folder: str | Path) -> bool:
    """Whether ``folder`` holds a morphlab stimulus set's manifest, of any version (a web app's manifest.json is not
    one)."""
    try:
        doc = json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return False
    return isinstance(doc, dict) and isinstance(doc.get("format"), str) and doc["format"].startswith(NAME + "/")


__all__ = [
    "FORMAT",
    "ID",
    "MAJORS",
    "MANIFEST",
    "NAME",
    "RESERVED",
    "SESSION_FORMATS",
    "SHEET",
    "VERSION",
    "Entry",
    "FileDigest",
    "MotionSummary",
    "Probe",
    "StimulusEntry",
    "StimulusSet",
    "check_file_name",
    "check_movie",
    "check_session_format",
    "document",
    "dumps",
    "folder_digest",
    "is_set",
    "movie_digest",
    "movie_format",
    "probe",
    "read_set",
    "set_hash",
    "sha256_file",
]
