"""`morphlab session export-web`: the browser session as a static study folder for JATOS.

The folder is one JATOS study component (copy it into the study's assets folder, or import the ``.jzip``):

- ``index.html``: the page of ``session serve`` (``static/index.html``) that loads ``jatos.js`` (JATOS serves it
  beside every component; loaded by relative URL, as every file here) and ``static/session-jatos.js`` before the
  shared page code ``static/session.js``;
- ``lib/``: jsPsych 8 and its plugins, copied from the npm folder `scripts/setup.sh` installs (``.web/``; the
  versions package.json pins, checked), source-map comments removed: nothing points to another host;
- ``movies/ID.mp4``: the movies of the sets, each checked against its manifest's sha256 as it is copied;
- ``study.json``: the study plan (`plan`): the page's settings as ``session serve`` gives them, the screens'
  texts, the movies, and the trial lists of the participants.

Trial orders are the lab session's, computed here by `trials.plan_trials`: the page cannot draw them (random
orders come from numpy's generator). A participant's list is the lab's (`trials.assign_list`: a stable hash of the
id), so the plan holds either the lists of the participants the study is exported for (``--participants N``:
ids issued here, printed, of the protocol's id pattern; ``--participant-ids FILE``: one id a line), keyed by the
SHA-256 of each id so that the public plan lists no ids, and the page takes only those ids; or, without
participants and for fixed or Latin orders only, every list, and the page takes any id of the protocol's pattern
and picks its list by the lab's rule itself (Prolific's ids, not known in advance). The id comes from the link's
query parameter the protocol's ``[web] participant_param`` names (JATOS hands the study link's query to the page as
``jatos.urlQueryParameters``) or, without it, from the participant form, as in ``session serve``. Reopening the
link in the same browser resumes where it stopped (the browser keeps what was done), and a completed participant
cannot start again there; a session begun again elsewhere is refused by ``session import-jatos``.

The page shows the same protocol, screens, practice, breaks, scales, free reports, movie timing and completion
page (then ``[web] completion_url``) as ``session serve``; each report is one JSON record appended to the
component's result data by ``jatos.appendResultData`` before the next page shows (`RECORD`; the fields of the
server's API requests), and the study run ends with ``jatos.endStudyAjax``. The page needs JATOS over https (or
localhost: it hashes ids with the browser's crypto.subtle). ``session import-jatos`` (`jatos_results`) stores
the records in the session database as ``session serve`` stores its requests.

The folder is written under a temporary name beside it (``.NAME.export-web.part``, held by a lock) and renamed
when complete: a killed export leaves nothing under the final name (the next one clears what it left), and an
existing folder is never written into. ``--jzip FILE`` also writes JATOS's import archive (the folder under its
JATOS ``dirName`` and the study description ``.jas``, format version 3 of JATOS's "JATOS Study Archive" page).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import tempfile
import uuid
import zipfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from morphlab.errors import InputError
from morphlab.experiment import participant as pt
from morphlab.experiment.session import screen_text, screens
from morphlab.experiment.trials import PlannedTrial, assign_list, list_count, plan_trials
from morphlab.experiment.web.study import Study
from morphlab.experiment.web.vendor import check_vendor, npm_folder
from morphlab.output import Lock, atomic_open, check_output_file, os_errors, writable, write_bytes, write_text

PLAN = "study.json"
PLAN_FORMAT = "morphlab.jatos-study/1"
RECORD = "morphlab.jatos-result/1"  # the ``morphlab`` field of every record the page appends
STATIC = ("session.js", "session-jatos.js", "session.css")
HERE = Path(__file__).resolve().parent
MAX_PARTICIPANTS = 100_000
MAX_LISTS = 10_000  # lists a plan holds for the page to choose by the id's hash
ISSUED = ("J", "W", "P", "JW", "")  # prefixes of issued ids (then a zero-padded number), the first the pattern takes
SCREENS = ("break", "practice", "practice_end", "resume", "instructions", "end")
MOVIE_SUFFIXES = (".mp4", ".m4v", ".mov", ".webm")  # stored in the archive as they are (compressed already)
_PAGE_ANCHOR = '<script src="static/session.js" defer></script>'


@dataclass(frozen=True)
class Exported:
    """What `export_web` wrote: the folder, the ids issued (``--participants``), the ``.jzip`` (or None)."""

    folder: Path
    issued: list[str]
    jzip: Path | None


def issue_ids(protocol, count: int) -> list[str]:
    """`count` ids of the protocol's pattern: a prefix of `ISSUED` and a zero-padded number from 1, the first
    prefix and width that give every one of them.

    Raises
    ------
    InputError
        For a count outside 1..MAX_PARTICIPANTS, or a pattern no such ids match (give a file of ids instead).
    """
    if not 1 <= count <= MAX_PARTICIPANTS:
        raise InputError("--participants", None, f"expected 1 to {MAX_PARTICIPANTS} participants, found {count}")
    for prefix in ISSUED:
        for width in range(max(2, len(str(count))), 9):
            ids = [f"{prefix}{k:0{width}d}" for k in range(1, count + 1)]
            if all(re.fullmatch(protocol.id_pattern, i) for i in ids):
                return ids
    raise InputError(
        "--participants",
        None,
        f"cannot issue {count} ids of the protocol's pattern {protocol.id_pattern!r} (tried a letter and a number); "
        "give the ids in a file, one a line, with --participant-ids",
    )


def read_ids(protocol, path: str | Path) -> list[str]:
    """The participant ids of a text file: one a line (blank lines skipped), each of the protocol's pattern, none
    twice.

    Raises
    ------
    InputError
        For a missing or unreadable file, a folder, text that is not UTF-8, no ids, a bad or repeated id (its line).
    """
    path = Path(path)
    if path.is_dir():
        raise InputError("--participant-ids", None, f"expected a text file of ids, found the folder {str(path)!r}")
    if not path.is_file():
        raise InputError("--participant-ids", None, f"file not found: {str(path)!r}")
    with os_errors(path, "read"):
        raw = path.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(path, None, "expected participant ids as UTF-8 text, one a line") from None
    ids: dict[str, int] = {}
    for line, value in enumerate(text.splitlines(), 1):
        if not value.strip():
            continue
        try:
            who = pt.check_id(protocol, value, str(path))
        except InputError as exc:
            raise InputError(path, line, exc.detail) from None
        if who in ids:
            raise InputError(path, line, f"the id {who!r} is on line {ids[who]} already: each participant once")
        ids[who] = line
    if not ids:
        raise InputError(path, None, "expected participant ids, one a line, found none")
    if len(ids) > MAX_PARTICIPANTS:
        raise InputError(path, None, f"expected at most {MAX_PARTICIPANTS} ids, found {len(ids)}")
    return list(ids)


def id_digest(participant: str) -> str:
    """The key of a participant's list in the plan: the SHA-256 of the id (UTF-8) in hex, as the page computes it."""
    return hashlib.sha256(participant.encode()).hexdigest()


def _trials(study: Study, trials: list[PlannedTrial]) -> list[dict]:
    """One list of the plan: each showing as ``session serve``'s next step gives it, with the screens before it
    at the run's start (``first``), after the showing before it (``before``; ``due``: with a break due) and after it."""
    protocol = study.protocol
    rated = sum(not t.practice for t in trials)
    out = []
    for i, row in enumerate(trials):
        before, after = (trials[i - 1] if i else None), (trials[i + 1] if i + 1 < len(trials) else None)
        first, post = screens(protocol, None, row, after, False)
        pre = screens(protocol, before, row, after, False)[0] if before else first
        due = screens(protocol, before, row, after, True)[0] if before else first
        progress = (
            None
            if row.practice or not protocol.texts.progress
            else protocol.texts.progress.format(k=row.trial, n=rated)
        )
        out.append({
            "seq": row.seq, "trial": row.trial, "practice": row.practice, "block": row.block,
            "repetition": row.repetition, "stimulus": row.stimulus.id, "progress": progress,
            "first": first, "before": pre, "due": due, "after": post,
        })  # fmt: skip
    return out


def plan(study: Study, participants: list[str] | None) -> dict:
    """The study plan the page reads (``study.json``): settings, screens, movies, the participants' lists (keyed by
    `id_digest`), or every list when `participants` is None.

    Raises
    ------
    InputError
        Without participants for random orders, or for more lists than `MAX_LISTS`.
    """
    protocol, stimuli = study.protocol, study.stimuli
    if participants is None:
        if protocol.order == "random":
            raise InputError(
                "--participants",
                None,
                f"{str(protocol.path)!r} orders the movies at random, drawn for each participant's id by the lab's "
                "generator: give the participants (--participants N, or --participant-ids FILE)",
            )
        count = list_count(protocol)
        if count > MAX_LISTS:
            raise InputError(
                "--participants",
                None,
                f"the protocol's orders have {count} lists, more than a page holds ({MAX_LISTS}): give the "
                "participants (--participants N, or --participant-ids FILE)",
            )
        lists: Iterable[int] = range(count)
        keyed = None
    else:
        keyed = {id_digest(p): assign_list(protocol, p) for p in participants}
        lists = sorted(set(keyed.values()))
    web = protocol.web
    return {
        "format": PLAN_FORMAT,
        "record": RECORD,
        "protocol_sha256": protocol.sha256,
        "set_hash": stimuli.content_hash,
        "config": study.config(),
        "screens": {
            **{name: screen_text(protocol, name) for name in SCREENS},
            "intro": {b.id: screen_text(protocol, "intro", b.id) for b in protocol.blocks},
        },
        "already_completed": web.already_completed,
        "completion": {"code": web.completion_code, "line": web.completion_line(), "url": web.completion_url},
        "breaks": {"every_trials": protocol.break_every_trials, "every_minutes": protocol.break_every_minutes},
        "movies": {
            m.entry.id: {
                "movie": f"movies/{m.name}",
                "type": m.type,
                "fps": m.entry.fps,
                "frames": m.entry.frames,
                "width": m.entry.width,
                "height": m.entry.height,
                "sha256": m.entry.sha256,
            }
            for m in study.movies.values()
        },  # fmt: skip
        "lists": {str(i): _trials(study, plan_trials(protocol, stimuli, i)) for i in lists},
        "participants": keyed,
        "list_count": list_count(protocol),
        "id_pattern": protocol.id_pattern,
    }


def page(html: str) -> str:
    """The JATOS component's page: the served page with jatos.js and the JATOS backend before the page code."""
    if _PAGE_ANCHOR not in html:
        raise RuntimeError(f"static/index.html lacks {_PAGE_ANCHOR}")
    scripts = '<script src="jatos.js"></script>\n<script src="static/session-jatos.js"></script>\n'
    return html.replace(_PAGE_ANCHOR, scripts + _PAGE_ANCHOR)


def dir_name(folder: Path) -> str:
    """The study's JATOS assets folder name: the folder's name in letters, digits, - and _."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", folder.name).strip("_") or "morphlab_study"


def study_description(protocol, name: str) -> dict:
    """The ``.jas`` study description (version 3): one component (index.html, reloadable: a reload resumes), one
    batch open to JATOS's worker types. UUIDs derive from the protocol's name and the folder name, so that the
    archive of a later export updates the same JATOS study."""
    base = f"morphlab:{protocol.name}:{name}"
    ident = lambda part: str(uuid.uuid5(uuid.NAMESPACE_URL, f"{base}:{part}"))  # noqa: E731
    return {
        "version": "3",
        "data": {
            "uuid": ident("study"),
            "title": protocol.name,
            "description": "A morphlab rating session (morphlab session export-web); results: morphlab session "
            "import-jatos",
            "groupStudy": False,
            "linearStudy": False,
            "allowPreview": False,
            "dirName": name,
            "comments": "",
            "jsonData": None,
            "endRedirectUrl": "",
            "studyEntryMsg": None,
            "componentList": [
                {
                    "uuid": ident("component"),
                    "title": "Rating session",
                    "htmlFilePath": "index.html",
                    "reloadable": True,
                    "active": True,
                    "comments": "",
                    "jsonData": None,
                }
            ],
            "batchList": [
                {
                    "uuid": ident("batch"),
                    "title": "Default",
                    "active": True,
                    "maxActiveMembers": None,
                    "maxTotalMembers": None,
                    "maxTotalWorkers": None,
                    "allowedWorkerTypes": [
                        "PersonalSingle",
                        "PersonalMultiple",
                        "GeneralSingle",
                        "GeneralMultiple",
                        "Jatos",
                    ],
                    "comments": None,
                    "jsonData": None,
                }
            ],
        },  # fmt: skip
    }


def check_new_folder(out: str | Path | None, where: str = "--out") -> Path:
    """The path of a folder to make: given, not there yet (a folder is never written into), in a writable folder.

    Raises
    ------
    InputError
        Naming `where` and what is wrong.
    """
    if out is None or str(out).strip() == "":
        raise InputError(where, None, "expected an output folder, found an empty path")
    out = Path(out)
    if out.exists() or out.is_symlink():
        kind = "folder" if out.is_dir() else "file"
        raise InputError(where, None, f"the {kind} {str(out)!r} exists and is never written into; choose a new name")
    if not out.parent.is_dir():
        raise InputError(where, None, f"expected an existing folder for {str(out)!r}, found nothing at "
                         f"{str(out.parent)!r}")  # fmt: skip
    if not writable(out.parent):
        raise InputError(where, None, f"expected a writable folder, {str(out.parent)!r} cannot be written (read-only)")
    return out


@contextlib.contextmanager
def staged_folder(out: str | Path, where: str = "--out") -> Iterator[Path]:
    """A new folder `out` (`check_new_folder`), written under a temporary name beside it and renamed to `out` when
    the block ends without an error (else removed). One export at a time per name (a lock file beside it); what a
    killed export left is removed first.

    Raises
    ------
    InputError
        When `out` is no new folder's path, another export writes it, or writing fails.
    """
    out = check_new_folder(out, where)
    parent = out.parent
    lock = Lock(parent / f".{out.name}.export-web.lock")
    with os_errors(lock.path, "lock the folder"):
        if not lock.acquire():
            raise InputError(where, None, f"another export is writing {str(out)!r}; wait until it ends")
    part = parent / f".{out.name}.export-web.part"
    try:
        with os_errors(part, "write"):
            if part.exists():
                shutil.rmtree(part)  # what a killed export left
            part.mkdir()
        yield part
        with os_errors(out, "write"):
            if out.exists():
                raise InputError(where, None, f"{str(out)!r} was made while the export ran; choose a new name")
            _sync_folder(part)
            os.rename(part, out)
            _sync_folder(parent)
    except BaseException:
        shutil.rmtree(part, ignore_errors=True)
        raise
    finally:
        lock.release()


def _sync_folder(folder: Path) -> None:
    """fsync a folder and its subfolders (their entries on disk before the rename that publishes them)."""
    for path in (folder, *(p for p in folder.rglob("*") if p.is_dir())):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def export_web(
    protocol: str | Path,
    stimuli,
    out: str | Path,
    *,
    participants: int | None = None,
    participant_ids: str | Path | None = None,
    jzip: str | Path | None = None,
    npm: str | Path | None = None,
    log: Callable[[str], None] = lambda line: None,
) -> Exported:
    """Write the JATOS study folder of a protocol and its sets (see the module docstring).

    Parameters
    ----------
    protocol, stimuli
        As for ``session serve``: the protocol TOML, the set folder(s).
    out : str or Path
        The study folder to make (must not exist).
    participants, participant_ids
        How many ids to issue, or a file of ids (one a line); neither: every list (fixed or Latin orders only).
    jzip : str or Path, optional
        Also write JATOS's import archive there (``.jzip``).
    npm : str or Path, optional
        The npm folder holding jsPsych (default: ``MORPHLAB_JSPSYCH`` or the checkout's ``.web``).

    Raises
    ------
    InputError
        For a bad protocol, set, id or id file, jsPsych not installed (saying how to install it), an existing or
        unwritable `out`, a bad `jzip` path, a movie that changed since its manifest was written.
    """
    if participants is not None and participant_ids is not None:
        raise InputError("--participants", None, "expected --participants N or --participant-ids FILE, not both")
    check_new_folder(out)
    vendor = check_vendor(npm_folder(npm))  # jsPsych's files, as the served page has them
    archive = check_output_file(jzip, "--jzip", suffixes=(".jzip",)) if jzip is not None else None
    with tempfile.TemporaryDirectory(prefix="morphlab-export-web-") as scratch:
        study = Study(protocol, stimuli, Path(scratch) / "check.db")  # the served session's checks and settings
        try:
            p = study.protocol
            issued: list[str] = []  # the ids made up here (--participants): none for an id file or every list
            ids: list[str] | None
            if participants is not None:
                ids = issued = issue_ids(p, participants)
            elif participant_ids is not None:
                ids = read_ids(p, participant_ids)
            else:
                ids = None
            doc = plan(study, ids)
            with staged_folder(out) as folder:
                write_text(folder / "index.html", page((HERE / "static" / "index.html").read_text(encoding="utf-8")))
                write_text(folder / PLAN, json.dumps(doc, ensure_ascii=False, separators=(",", ":")) + "\n")
                (folder / "static").mkdir()
                for name in STATIC:
                    write_bytes(folder / "static" / name, (HERE / "static" / name).read_bytes())
                (folder / "lib").mkdir()
                for name, data in vendor.items():
                    write_bytes(folder / "lib" / name, data)
                (folder / "movies").mkdir()
                for movie in study.movies.values():
                    write_bytes(folder / "movies" / movie.name, _movie_bytes(movie.entry))
                if archive is not None:
                    _write_jzip(archive, folder, p, dir_name(Path(out)))
        finally:
            study.close()
    n = len(ids) if ids is not None else 0
    whom = f"{n} participants" if ids is not None else f"any id of the pattern ({doc['list_count']} lists)"
    log(f"{len(study.movies)} movies, {whom}, to {out}" + (f" and {archive}" if archive else ""))
    return Exported(Path(out), issued, archive)


def _movie_bytes(entry) -> bytes:
    """The movie's bytes, checked against its manifest entry's sha256 (a file changed since the set was opened)."""
    with os_errors(entry.path, "read"):
        data = entry.path.read_bytes()
    found = hashlib.sha256(data).hexdigest()
    if found != entry.sha256:
        raise InputError(
            entry.path,
            None,
            f"movie {entry.id} changed since its manifest was written: sha256 {found}, the manifest says "
            f"{entry.sha256}; rebuild the set",
        )
    return data


def _write_jzip(path: Path, folder: Path, protocol, name: str) -> None:
    """JATOS's study archive of the staged folder: its files under `name`/ and the study description name.jas."""
    with os_errors(path, "write"), atomic_open(path, "wb") as fh, zipfile.ZipFile(fh, "w") as zf:
        description = json.dumps(study_description(protocol, name), ensure_ascii=False, indent=1)
        zf.writestr(f"{name}.jas", description, compress_type=zipfile.ZIP_DEFLATED)
        for file in sorted(p for p in folder.rglob("*") if p.is_file()):
            kind = zipfile.ZIP_STORED if file.suffix.lower() in MOVIE_SUFFIXES else zipfile.ZIP_DEFLATED
            zf.write(file, f"{name}/{file.relative_to(folder).as_posix()}", compress_type=kind)
