"""A built stimulus set as the session sees it: manifest.json plus movies, every file checked by its sha256.

The session knows nothing of how the movies were made; it reads the manifest contract of
`morphlab stimuli build` (format ``morphlab.stimulus-set/1``) and ignores keys it does not use.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from morphlab.errors import InputError

FORMAT = "morphlab.stimulus-set/1"
MANIFEST = "manifest.json"


@dataclass(frozen=True)
class Stimulus:
    id: str
    block: str
    method: str
    file: Path  # absolute path of the movie
    sha256: str
    content_hash: str
    fps: float
    frames: int
    duration_s: float
    width: int
    height: int


@dataclass(frozen=True)
class StimulusSet:
    folder: Path
    content_hash: str  # the manifest's hash over the whole set
    stimuli: dict[str, Stimulus]


_KEYS = {
    "id": str,
    "block": str,
    "method": str,
    "file": str,
    "sha256": str,
    "content_hash": str,
    "fps": (int, float),
    "frames": int,
    "duration_s": (int, float),
    "width": int,
    "height": int,
}


def file_sha256(path: Path) -> str:
    """Hex sha256 of a file, read in chunks."""
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def load_stimulus_set(folder: str | Path) -> StimulusSet:
    """Read a stimulus set folder and verify every movie against the manifest.

    Parameters
    ----------
    folder : str or Path
        The set folder (holds manifest.json).

    Returns
    -------
    StimulusSet

    Raises
    ------
    InputError
        Naming manifest.json and the field (``stimuli[3].sha256``) for a missing manifest, a bad field,
        a missing movie or a movie whose sha256 differs from the manifest's.
    """
    folder = Path(folder)
    path = folder / MANIFEST
    if not folder.is_dir():
        raise InputError(folder, None, "stimulus set folder not found")
    if not path.is_file():
        raise InputError(path, None, "no manifest.json: not a built stimulus set (morphlab stimuli build writes one)")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(path, None, f"not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else doc
        raise InputError(path, "format", f"expected {FORMAT!r}, found {found!r}")
    if not isinstance(doc.get("content_hash"), str) or not doc["content_hash"]:
        raise InputError(path, "content_hash", f"expected the set's hash, found {doc.get('content_hash')!r}")
    items = doc.get("stimuli")
    if not isinstance(items, list) or not items:
        raise InputError(path, "stimuli", f"expected a non-empty list of stimuli, found {items!r}")
    stimuli: dict[str, Stimulus] = {}
    for i, item in enumerate(items):
        stim = _stimulus(path, f"stimuli[{i}]", item, folder)
        if stim.id in stimuli:
            raise InputError(path, f"stimuli[{i}].id", f"stimulus {stim.id!r} appears twice")
        stimuli[stim.id] = stim
    return StimulusSet(folder.resolve(), doc["content_hash"], stimuli)


def _stimulus(path: Path, where: str, item, folder: Path) -> Stimulus:
    if not isinstance(item, dict):
        raise InputError(path, where, f"expected an object, found {item!r}")
    for key, kind in _KEYS.items():
        value = item.get(key)
        if not isinstance(value, kind) or isinstance(value, bool) or value in ("", 0):
            raise InputError(path, f"{where}.{key}", f"expected a {_name(kind)}, found {value!r}")
    movie = (folder / item["file"]).resolve()
    if not movie.is_relative_to(folder.resolve()):
        raise InputError(path, f"{where}.file", f"expected a path inside the set folder, found {item['file']!r}")
    if not movie.is_file():
        raise InputError(path, f"{where}.file", f"movie {item['file']!r} not found in {str(folder)!r}")
    actual = file_sha256(movie)
    if actual != item["sha256"]:
        raise InputError(
            path,
            f"{where}.sha256",
            f"movie {item['file']!r} has sha256 {actual[:12]}..., the manifest says {item['sha256'][:12]}... "
            "(the file changed after the set was built)",
        )
    return Stimulus(
        id=item["id"],
        block=item["block"],
        method=item["method"],
        file=movie,
        sha256=item["sha256"],
        content_hash=item["content_hash"],
        fps=float(item["fps"]),
        frames=item["frames"],
        duration_s=float(item["duration_s"]),
        width=item["width"],
        height=item["height"],
    )


def _name(kind) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    return " or ".join("non-empty text" if k is str else f"non-zero {k.__name__}" for k in kinds)
