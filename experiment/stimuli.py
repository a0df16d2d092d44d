"""The movies of one session, from one or more built stimulus sets (``session run --stimuli A --stimuli B``).

Each set is read through its own manifest (`morphlab.manifest.read_set`), so each is checked by its own hashes;
ids must be unique across the sets, and every movie must be of a format a session shows
(`morphlab.manifest.SESSION_FORMATS`: a set of PNG frames is refused before anything is planned or shown). The
session's hash is the set's ``content_hash`` for one set (as sessions stored before several sets were possible)
and, for several, the SHA-256 of their content hashes sorted: the order in which the sets are named does not
matter, a changed movie in any of them does.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from morphlab import manifest
from morphlab.errors import InputError
from morphlab.manifest import MANIFEST, Entry, StimulusSet


@dataclass(frozen=True)
class SessionStimuli:
    sets: tuple[StimulusSet, ...]
    stimuli: dict[str, Entry]  # every set's entries by id
    content_hash: str

    @property
    def manifests(self) -> str:
        """The sets' manifest files, for messages."""
        return ", ".join(str(s.folder / MANIFEST) for s in self.sets)

    def set_of(self, stimulus: str) -> StimulusSet:
        return next(s for s in self.sets if stimulus in s.stimuli)

    def record(self) -> str:
        """The sets as stored with a session (JSON list of folder and content hash)."""
        return json.dumps([{"folder": str(s.folder), "content_hash": s.content_hash} for s in self.sets])


def of_sets(sets: list[StimulusSet] | tuple[StimulusSet, ...] | StimulusSet) -> SessionStimuli:
    """The session's stimuli of these sets.

    Raises
    ------
    InputError
        For a set given twice, an id found in two sets (naming both manifests), or a movie a session cannot show
        (a folder of PNG frames; naming the manifest and the stimulus).
    """
    sets = (sets,) if isinstance(sets, StimulusSet) else tuple(sets)
    stimuli: dict[str, Entry] = {}
    owner: dict[str, StimulusSet] = {}
    for i, sset in enumerate(sets):
        twin = next((s for s in sets[:i] if s.content_hash == sset.content_hash), None)
        if twin is not None:
            raise InputError(
                "--stimuli", None, f"{str(sset.folder)!r} is the same set as {str(twin.folder)!r}: name each set once"
            )
        for sid, entry in sset.stimuli.items():
            fmt = manifest.movie_format(entry.path)
            found = f" ({entry.file!r}, a folder of PNG frames)" if fmt == "png" else ""
            manifest.check_session_format(fmt, sset.folder / MANIFEST, f"stimulus {sid}", found)
            if sid in stimuli:
                raise InputError(
                    sset.folder / MANIFEST,
                    f"stimulus {sid}",
                    f"the id {sid!r} is also in {owner[sid].folder / MANIFEST}: the sets of one session need "
                    "distinct ids",
                )
            stimuli[sid], owner[sid] = entry, sset
    if len(sets) == 1:
        content_hash = sets[0].content_hash
    else:
        content_hash = hashlib.sha256("\n".join(sorted(s.content_hash for s in sets)).encode()).hexdigest()
    return SessionStimuli(sets, stimuli, content_hash)


def open_stimuli(folders: list[str | Path] | str | Path, *, verify: bool = True) -> SessionStimuli:
    """Read and check each set folder (`manifest.read_set`), then combine them (`of_sets`)."""
    folders = [folders] if isinstance(folders, (str, Path)) else list(folders)
    return of_sets([manifest.read_set(f, verify=verify) for f in folders])
