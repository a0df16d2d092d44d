"""`morphlab session export`: session databases as tidy CSV, one wide CSV for the study, the sessions, their events
and answer history, and a codebook.

Files of the export folder:

- responses.csv, practice_responses.csv: the tidy answers, one row per answer (the last one given), with
  ``first_rt_s``, ``first_answered_at`` and ``n_answers`` (how often it was given) from the answer history and
  the ``timing_flag`` of the answer's showing; `morphlab analyze` reads them back (its plan can leave flagged
  showings out of them).
- answer_history.csv: every answer ever given (a changed rating, a free report at every keystroke).
- trials.csv: every showing and its movie's timing; sessions.csv: one row per session (state, marks, protocol,
  stimulus sets, the environment flattened into columns, origin); events.csv: the sessions' audit trail.
- wide.csv: one row per participant, one column per rated stimulus x scale (x part, x repetition where the
  protocol repeats its movies), in the protocol's order: scale by scale, within a scale the block's movies, within
  a movie its showings; participant fields first (the layout of SPSS and JASP for repeated measures).
- wide/<participant>.csv (one row per rated showing, each scale's value, last and first response time) and
  wide/index.csv (which file is whose).
- codebook.csv: every column of every file with its type, unit, levels and meaning.

CSV is written by Python's csv module: UTF-8, a header line, CRLF line ends and RFC 4180 quoting (a field
with a comma, quote or line break is quoted, quotes doubled), so free reports come back exactly as typed.
PsychoPy's ExperimentHandler CSV is not used (it leaves quotes unescaped). Timestamps are written in ISO 8601 UTC
rounded to the second (2026-12-23T14:05:07Z); the database keeps microseconds, durations (``rt_s``) stay as measured.

The tidy files are data: verbatim. The wide files and the codebook are for spreadsheets: text cells that would
start a formula get a leading ``'`` (`morphlab.output.spreadsheet_safe`), and each session's file name is listed
in wide/index.csv (a participant id that is no plain file name, or that would share a file with another, is named
by its safe form plus a short hash of the id).

One database is opened read-only; several (lab computers) are merged first in memory, as ``session merge`` would
(`experiment.merge.merged`), whose refusals are the export's. Either is read in a few ordered queries grouped
here, so the export takes time linear in the number of sessions (the responses table has no index on
``session``). A database of an older morphlab (schema 1, without answer history) gives the same files, the history
columns empty.
"""

from __future__ import annotations

import csv
import functools
import glob
import hashlib
import itertools
import json
import re
import tomllib
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from morphlab.errors import InputError
from morphlab.experiment.database import HISTORY_TABLE, PRACTICE_TABLE
from morphlab.output import RunFolder, atomic_open, connect_sqlite, os_errors, spreadsheet_safe, sqlite_errors
from morphlab.responses import COLUMNS, FREE_REPORT, SCALE_POINTS, TABLE, read_version
from morphlab.schema.session import MAX_REPEATS, PARTS

KIND = "session-export"
TRIAL_COLUMNS = ("showings", "movie_start", "movie_end", "refresh_hz", "paced", "flips", "dropped", "on_time_share",
                 "duration_s")  # fmt: skip
TIMING_COLUMNS = ("intended_s", "held", "skipped", "timing_flag")  # added later: empty for an older database
FIRST_COLUMNS = ("first_rt_s", "first_answered_at", "n_answers")  # of each answer, from the answer history
HISTORY_COLUMNS = ("id", "session", "practice", "block", "stimulus", "repetition", "part", "scale", "value", "text",
                   "rt_s", "answered_at", "answer_id")  # fmt: skip
EVENT_COLUMNS = ("id", "session", "time", "seq", "kind", "detail")
WIDE_INDEX = "wide/index.csv"
WIDE_FILE = "wide/<participant>.csv"  # each participant's wide file, as the codebook names them
STUDY_WIDE = "wide.csv"
CODEBOOK = "codebook.csv"
RESPONSES, PRACTICE, HISTORY = f"{TABLE}.csv", f"{PRACTICE_TABLE}.csv", f"{HISTORY_TABLE}.csv"
TRIALS, SESSIONS, EVENTS = "trials.csv", "sessions.csv", "events.csv"
NEEDED = {  # the columns the export reads, checked before it writes
    TABLE: ("session", "trial", "participant", "block", "stimulus", "scale", "part", "value", "text", "rt_s"),
    "sessions": ("session", "participant", "protocol_text"),
    "trials": ("session", "seq", "trial", "practice", "block", "stimulus", "method", *TRIAL_COLUMNS),
}
OPTIONAL = {  # tables an older database may lack; where there, the columns read
    "participants": ("participant", "simulated"),
    "events": ("id", "session", "time"),
    HISTORY_TABLE: ("id", "session", "practice", "block", "stimulus", "repetition", "part", "scale", "rt_s",
                    "answered_at"),
}  # fmt: skip
SESSION_JSON = ("stimuli", "origin", "environment", "software")  # JSON columns of sessions, flattened into columns
NAME_LENGTH = 64  # characters of a participant id kept in its file name
STATES = ("running", "completed", "escaped", "stopped")
EVENT_KINDS = ("screen", "movie", "rating", "refresh", "environment", "warning", "timing", "escape", "error", "web-run")
ACTIVITY = ((TABLE, "answered_at"), (PRACTICE_TABLE, "answered_at"), (HISTORY_TABLE, "answered_at"), ("events", "time"))
STAMPS = {  # the timestamp columns of each file, rounded to the second
    RESPONSES: {"answered_at", "first_answered_at"},
    PRACTICE: {"answered_at", "first_answered_at"},
    HISTORY: {"answered_at"},
    TRIALS: {"movie_start", "movie_end", "rating_start", "done"},
    EVENTS: {"time"},
    SESSIONS: {"started", "ended", "last_activity"},
    WIDE_FILE: {"movie_start", "movie_end"},
}
UTC_SECOND = "ISO 8601 UTC, to the second"

# The meaning of every column the export writes that is not a tidy response column (those are described by
# morphlab.responses.COLUMNS): (type, unit, description). The trials' timing columns are described here once.
DOCS: dict[str, tuple[str, str, str]] = {
    "session": ("integer", "", "session number (one per participant; sessions.csv)"),
    "answered_at": ("timestamp", UTC_SECOND, "when the answer was given (its last change)"),
    "first_rt_s": ("number", "s", "response time of the first answer to this scale, from the rating page's onset"),
    "first_answered_at": ("timestamp", UTC_SECOND, "when the first answer to this scale was given"),
    "n_answers": ("integer", "", "times this answer was given or changed (a free report: every keystroke)"),
    "seq": ("integer", "", "position of the showing in the session, practice included, 1-based"),
    "practice": ("integer", "", "1: a practice showing (its answers in practice_responses.csv), 0: a rated one"),
    "file": ("text", "", "movie file, relative to its stimulus set"),
    "sha256": ("text", "", "SHA-256 of the movie file shown"),
    "content_hash": ("text", "", "content hash of the stimulus (its manifest entry)"),
    "manifest_hash": ("text", "", "hash of the session's stimulus sets (every movie's sha256 and renderer)"),
    "showings": ("integer", "", "times the movie was started (above 1: interrupted and shown again)"),
    "movie_start": ("timestamp", UTC_SECOND, "the movie's last showing began"),
    "movie_end": ("timestamp", UTC_SECOND, "the movie's last showing ended"),
    "rating_start": ("timestamp", UTC_SECOND, "the rating page was first shown"),
    "done": ("timestamp", UTC_SECOND, "the participant left the rating page; empty: not done"),
    "refresh_hz": ("number", "Hz", "refresh rate the frames were timed against (measured; the protocol's if paced)"),
    "paced": ("integer", "", "1: flips paced by the session's clock (no vsync, e.g. Xvfb); 0: locked to the display"),
    "movie_fps": ("number", "frames/s", "the movie's frame rate"),
    "movie_frames": ("integer", "frames", "frames of the movie"),
    "frames_shown": ("integer", "frames", "distinct movie frames put on the screen"),
    "flips": ("integer", "", "screen flips of the showing"),
    "dropped": ("integer", "refreshes", "refresh periods missed by late flips"),
    "on_time_share": ("number", "", "share (0..1) of flips that came one refresh period after the one before"),
    "duration_s": ("number", "s", "the showing's actual duration, from the first frame's flip to the blank's"),
    "flip_intervals": ("json", "s", "JSON list of the seconds between consecutive flips"),
    "intended_s": ("number", "s", "the movie's own duration: frames / frame rate"),
    "held": ("integer", "frames", "movie frames held on the screen for more refreshes than planned"),
    "skipped": ("integer", "frames", "movie frames never shown (skipped to keep the duration)"),
    "timing_flag": ("text", "", "why the showing's timing is off (beyond the protocol's limits); empty: on time"),
    "window_px": ("text", "px", "a browser showing's window, CSS pixels WxH; empty: a lab session's"),
    "device_pixel_ratio": ("number", "", "a browser showing's device pixel ratio"),
    "user_agent": ("text", "", "a browser showing's browser (its user agent)"),
    "showing_id": ("text", "", "a browser showing's id from its page (a report sent again changes nothing)"),
    "answer_id": ("text", "", "a browser answer's id from its page (sent again, stored once); empty: a lab's"),
    "status": ("text", "", "running (or crashed: resumable), completed, escaped (ended by the participant), stopped"),
    "started": ("timestamp", UTC_SECOND, "the session was begun"),
    "ended": ("timestamp", UTC_SECOND, "the session's last run ended; empty: never ended (running or crashed)"),
    "last_activity": ("timestamp", UTC_SECOND, "the latest event, answer or end of the session"),
    "runs": ("integer", "", "runs of the session (1 + resumes)"),
    "trials": ("integer", "", "showings planned, practice included"),
    "trials_done": ("integer", "", "showings done (rating page left), practice included"),
    "flagged_trials": ("integer", "", "showings whose timing is flagged (timing_flag in trials.csv)"),
    "list": ("integer", "", "the protocol's list (order row) the session used"),
    "order_mode": ("text", "", "order of the movies within a block: fixed, random or latin"),
    "block_order": ("text", "", "order of the blocks: fixed or latin"),
    "seed": ("integer", "", "the protocol's seed of random orders"),
    "protocol_name": ("text", "", "the protocol's [session] name (the study)"),
    "protocol_file": ("text", "", "the protocol file the session was begun with"),
    "protocol_sha256": ("text", "", "SHA-256 of the protocol file"),
    "stimuli_dir": ("text", "", "folder of the session's (first) stimulus set"),
    "time": ("timestamp", UTC_SECOND, "when the event happened"),
    "kind": ("text", "", "what happened: a screen shown, a movie or rating page begun, a warning, an escape, ..."),
    "detail": ("text", "", "the event's detail: the screen's name, the stimulus, a message, JSON"),
}
OVERRIDES: dict[tuple[str, str], tuple[str, str, str]] = {  # columns whose meaning differs in one file
    (EVENTS, "id"): ("integer", "", "event number, in the order of the events"),
    (EVENTS, "seq"): ("integer", "", "the showing (seq in trials.csv) the event belongs to; empty: none"),
    (HISTORY, "id"): ("integer", "", "answer number, in the order the answers were given"),
    (HISTORY, "rt_s"): ("number", "s", "response time of this answer, from the rating page's onset"),
    (HISTORY, "text"): ("text", "", "free-report text as it stood after this keystroke; empty for ratings"),
    (SESSIONS, "test"): ("text", "", "yes: a --test session (a test of the setup, left out by analyze)"),
    (SESSIONS, "simulated"): ("text", "", "yes: a simulated observer answered"),
    (WIDE_INDEX, "file"): ("text", "", "the participant's wide file in this folder"),
    (CODEBOOK, "file"): ("text", "", f"file of the export ({WIDE_FILE}: each participant's file)"),
    (CODEBOOK, "column"): ("text", "", "column of the file"),
    (CODEBOOK, "type"): ("text", "", "integer, number, text, timestamp or json"),
    (CODEBOOK, "unit"): ("text", "", "unit of the values"),
    (CODEBOOK, "levels"): ("text", "", "the values allowed or found (a range, or a list separated by '; ')"),
    (CODEBOOK, "description"): ("text", "", "what the column holds"),
}
ENVIRONMENT_DOCS = {  # the keys of sessions.environment (experiment/environment.py)
    "screen_px": "the physical display's resolution in pixels (width, height)",
    "window_px": "the window's size in pixels (width, height)",
    "fullscreen": "1: a full-screen window",
    "refresh_hz": "refresh rate the session counted frames against",
    "paced": "1: flips paced by the clock (no vsync)",
    "geometry": "display geometry (screen width, viewing distance, resolution, Monitor Center profile); empty: none",
    "pixels_per_degree": "pixels per degree of visual angle; empty: no geometry",
    "movie_width_deg": "the movies' width in degrees of visual angle (the protocol's)",
    "movie_width_px": "the movies' width in degrees as drawn, in pixels",
    "text_height_deg": "the texts' letter height in degrees of visual angle (the protocol's)",
    "text_height_px": "the texts' letter height in degrees as drawn, in pixels",
    "os": "operating system",
    "host": "computer name",
    "python": "Python version",
    "psychopy": "PsychoPy version",
    "morphlab": "morphlab version",
    "protocol_sha256": "SHA-256 of the protocol run",
}
UNITS = {"pixels_per_degree": "px/deg", "_s": "s", "_hz": "Hz", "_px": "px", "_cm": "cm", "_deg": "deg", "_ms": "ms"}


@dataclass(frozen=True)
class ProtocolField:
    """A participant field as the session's stored protocol defines it."""

    column: str
    label: str
    kind: str
    choices: tuple[str, ...]
    low: int
    high: int

    @property
    def levels(self) -> str:
        if self.kind == "choice":
            return "; ".join(self.choices)
        return f"{self.low}..{self.high}" if self.kind == "int" else ""


@dataclass(frozen=True)
class ScaleText:
    question: str
    low: str
    high: str


@dataclass
class Layout:
    """What the wide files and the codebook take from one stored protocol."""

    fields: list[ProtocolField]
    answers: list[tuple[str, str]]  # (scale, part) of the per-participant wide file, the free report last
    rated: list[tuple[str, str, int, str, str]]  # (block, stimulus, repetition, scale, part) of wide.csv, in order
    scales: dict[tuple[str, str, str], ScaleText]  # (block, scale, part) -> question and end labels
    repeats: int
    practice: list[str]  # the practice movies' ids


@dataclass
class Codebook:
    """The codebook's rows, collected while the files are written: each file's header, and the columns whose
    meaning only the export knows (wide.csv's ratings, flattened JSON, participant fields)."""

    layouts: list[Layout]
    headers: dict[str, list[str]] = field(default_factory=dict)
    special: dict[tuple[str, str], tuple[str, str, str, str]] = field(default_factory=dict)

    def add(self, file: str, header: Iterable[str]) -> None:
        have = self.headers.setdefault(file, [])
        have.extend(c for c in header if c not in have)


SECOND = timedelta(seconds=1)


def stamp(value):
    """A timestamp as the export writes it: ISO 8601 UTC rounded to the second (``2026-12-23T14:05:07Z``); a
    time without a zone is UTC (the database's); anything that is no ISO 8601 time is returned unchanged.

    >>> stamp("2026-12-23T14:05:07.500001+00:00"), stamp("2026-12-31T23:59:59.6+00:00"), stamp("soon")
    ('2026-12-23T14:05:08Z', '2027-01-01T00:00:00Z', 'soon')
    """
    if not isinstance(value, str):
        return value
    if len(value) == 32 and value[19] == "." and value.endswith("+00:00") and value[20:26].isdigit():
        found = _second(value[:19], value[20] >= "5")  # the database's own form: its second, rounded
        if found is not None:
            return found
    try:
        t = datetime.fromisoformat(value)
        if t.tzinfo is not None:
            t = t.astimezone(UTC)
        return _second(t.replace(microsecond=0, tzinfo=None).isoformat(), t.microsecond >= 500_000) or value
    except (ValueError, OverflowError):
        return value


@functools.lru_cache(maxsize=4096)
def _second(second: str, up: bool) -> str | None:
    """``YYYY-MM-DDTHH:MM:SS`` (UTC) as `stamp` writes it, one second later if ``up``; None if it is no time (or
    the second after the last one). Answers given within one second share it: an export parses each second once."""
    try:
        t = datetime.fromisoformat(second) + (SECOND if up else timedelta(0))
    except (ValueError, OverflowError):
        return None
    return f"{t.year:04d}-{t.month:02d}-{t.day:02d}T{t.hour:02d}:{t.minute:02d}:{t.second:02d}Z"


def _stamped(rows: Iterable, at: list[int]) -> Iterator[list]:
    for row in rows:
        row = list(row)
        for i in at:
            row[i] = stamp(row[i])
        yield row


def _write(path: Path, header: list[str], rows: Iterable, safe: bool = False, stamps: Iterable[str] = ()) -> None:
    """One CSV file of the run; ``safe``: text cells made spreadsheet-safe (the wide files), else verbatim (data);
    the columns named in ``stamps`` rounded to the second. The csv module writes None as an empty cell and a float
    as its repr (every digit)."""
    stamps = set(stamps)
    at = [i for i, h in enumerate(header) if h in stamps]
    if at:
        rows = _stamped(rows, at)
    if safe:  # text only: numbers (a negative one too) stay numbers
        header, rows = [spreadsheet_safe(h) for h in header], ([spreadsheet_safe(v) for v in row] for row in rows)
    with os_errors(path), atomic_open(path, newline="") as fh:
        out = csv.writer(fh, lineterminator="\r\n")
        out.writerow(header)
        out.writerows(rows)


def _inputs(db: Path) -> list[Path]:
    """The database and every file beside it named after it (its -wal and -shm, session locks): never removed."""
    beside = [*db.parent.glob(f"{glob.escape(db.name)}*"), *db.parent.glob(f".{glob.escape(db.name)}*")]
    return list(dict.fromkeys([db, Path(f"{db}-wal"), Path(f"{db}-shm"), *beside]))


def columns(con, table: str) -> list[str]:
    """The columns of a table, in order (none: no such table)."""
    return [r[1] for r in con.execute(f"PRAGMA table_info({table})")]


def check_database(con, source: str | Path) -> set[str]:
    """The tables of a session database, checked to hold the tables and columns the export and ``session status``
    read (InputError naming the database, the table and the columns otherwise)."""
    tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    if not {TABLE, "sessions", "trials"} <= tables:
        raise InputError(source, None, "not a session database (expected tables responses, sessions, trials)")
    read_version(con, source)  # a newer format's database is refused, not misread
    for table, needed in [*NEEDED.items(), *((t, c) for t, c in OPTIONAL.items() if t in tables)]:
        have = set(columns(con, table))
        missing = [c for c in needed if c not in have]
        if missing:
            raise InputError(source, f"table {table}", f"expected the column(s) {', '.join(missing)}")
    return tables


def _open(paths: list[Path], log) -> tuple:
    """The study's connection and its name in messages: one database read-only, several merged in memory."""
    if len(paths) == 1:
        return connect_sqlite(paths[0], "DB", readonly=True), paths[0]
    from morphlab.experiment.merge import merged

    return merged(paths, log), "the databases " + ", ".join(map(str, paths))


def export(
    db_path: str | Path | Iterable[str | Path],
    out: str | Path,
    force: bool = False,
    log: Callable[[str], None] | None = None,
) -> list[Path]:
    """Write the export (see the module docstring) of one or several session databases into a folder.

    Parameters
    ----------
    db_path : str or Path, or a list of them
        Session databases (opened read-only); several are merged in memory as by ``session merge`` (one study:
        a participant on two of them, or another study, is refused).
    out : str or Path
        Output folder (a new one, or one of an earlier export; ``force`` replaces other files, never a
        database or the files beside it).
    log : callable, optional
        Called with a line about what a database lacks (an older database without practice answers or answer
        history) and about the merge.

    Returns
    -------
    list of Path
        The files written.
    """
    paths = [Path(db_path)] if isinstance(db_path, (str, Path)) else [Path(p) for p in db_path]
    if not paths:
        raise InputError("DB", None, "expected at least one session database, found none")
    con, source = _open(paths, log)
    try:
        with sqlite_errors(source):
            tables = check_database(con, source)
            inputs = [f for p in paths for f in _inputs(p)]
            with RunFolder(out, KIND, force=force, inputs=inputs) as folder:
                return _export(con, source, folder, tables, log or (lambda line: None))
    finally:
        con.close()


def _export(con, source, folder: RunFolder, tables: set[str], log) -> list[Path]:
    sessions = read_sessions(con, tables)
    layouts: dict[str, Layout] = {}  # by protocol text: sessions of one protocol share it
    for s in sessions:  # checked before anything is written
        if s["protocol_text"] not in layouts:
            layouts[s["protocol_text"]] = _layout(source, s, s["protocol_text"])
    book = Codebook(list(layouts.values()))
    names = wide_names([s["participant"] for s in sessions])
    wide = [f"wide/{names[s['participant']]}.csv" for s in sessions]
    files = [RESPONSES, PRACTICE, HISTORY, TRIALS, SESSIONS, EVENTS, STUDY_WIDE, *wide, WIDE_INDEX, CODEBOOK]
    path = dict(zip(files, folder.paths(files), strict=True))  # registered at once: one write of the run's index

    history = HISTORY_TABLE in tables
    if not history:
        log(f"{source}: no table {HISTORY_TABLE} (a session database of schema 1): {', '.join(FIRST_COLUMNS)} are "
            f"empty and {path[HISTORY]} has no rows")  # fmt: skip
    for table, name, practice in ((TABLE, RESPONSES, 0), (PRACTICE_TABLE, PRACTICE, 1)):
        if table in tables:
            header, rows = _answers(con, table, practice, history)
            _write(path[name], header, (r[1:] for r in rows), stamps=STAMPS[name])
        else:  # a database of an older morphlab: the same files, an empty practice table
            header, _ = _answers(con, TABLE, 0, False)
            _write(path[name], header, [])
            log(f"{source}: no table {table} (an older session database): {path[name]} has no rows")
        book.add(name, header)
    book.add(HISTORY, _plain(con, HISTORY_TABLE, tables, HISTORY_COLUMNS, path[HISTORY]))
    cur = con.execute("SELECT * FROM trials ORDER BY session, seq")
    book.add(TRIALS, [d[0] for d in cur.description])
    _write(path[TRIALS], book.headers[TRIALS], cur, stamps=STAMPS[TRIALS])
    _sessions_file(path[SESSIONS], sessions, book)
    book.add(EVENTS, _plain(con, "events", tables, EVENT_COLUMNS, path[EVENTS]))

    header, answers = _answers(con, TABLE, 0, history)
    at = {c: i for i, c in enumerate(header)}
    have = set(columns(con, "trials"))
    repetition = "COALESCE(t.repetition, 1)" if "repetition" in have else "1"
    timing = [f"t.{c}" if c in have else f"NULL AS {c}" for c in TIMING_COLUMNS]
    trials = con.execute(
        f"SELECT CAST(t.session AS INTEGER), t.trial, t.block, t.stimulus, t.method, {repetition}, "
        f"{', '.join([*(f't.{c}' for c in TRIAL_COLUMNS), *timing])} "
        "FROM trials t WHERE t.practice = 0 ORDER BY CAST(t.session AS INTEGER), t.trial"
    )
    ids = [s["session"] for s in sessions]
    study = _StudyWide(book, layouts)
    for s, name, rated, shown in zip(
        sessions, wide, _per_session(answers, ids), _per_session(trials, ids), strict=True
    ):
        layout = layouts[s["protocol_text"]]
        person = _person(s, layout, at, rated)
        _wide(path[name], layout, at, person, rated, shown, book)
        study.add(s, person, at, rated)
    study.write(path[STUDY_WIDE])
    index = [(s["participant"], s["session"], name) for s, name in zip(sessions, wide, strict=True)]
    book.add(WIDE_INDEX, ["participant", "session", "file"])
    _write(path[WIDE_INDEX], book.headers[WIDE_INDEX], index, safe=True)
    _codebook(path[CODEBOOK], book)
    return list(path.values())


def _answers(con, table: str, practice: int, history: bool) -> tuple[list[str], Iterator[tuple]]:
    """The header (the table's columns, FIRST_COLUMNS and timing_flag) and rows of a responses table, each row led
    by its session as an integer, ordered by session, trial and row: with each answer its first response time,
    first time and number of answers from the history (one grouped pass over it; NULL without a history) and the
    timing flag of its showing (trials.timing_flag)."""
    have = columns(con, table)
    header = [*have, *FIRST_COLUMNS, "timing_flag"]
    sid = "CAST(r.session AS INTEGER)"
    order = f"ORDER BY {sid}, r.trial, r.rowid"
    repetition = "COALESCE(r.repetition, 1)" if "repetition" in have else "1"
    trials = set(columns(con, "trials"))
    # the flag of the answer's showing, so that a plan can leave flagged showings out of the exported CSV too
    flag = "NULL" if "timing_flag" not in trials else (
        "(SELECT t.timing_flag FROM trials t WHERE t.session = r.session AND t.block = r.block AND t.stimulus = "
        f"r.stimulus AND {'COALESCE(t.repetition, 1)' if 'repetition' in trials else '1'} = {repetition} "
        f"AND t.practice = {int(practice)})"
    )  # fmt: skip
    if not history:
        return header, con.execute(f"SELECT {sid}, r.*, NULL, NULL, NULL, {flag} FROM {table} r {order}")
    key = ("block", "stimulus", "part", "scale")
    # one row per answer key: the bare columns rt_s and answered_at are those of the row with MIN(id) (SQLite)
    cur = con.execute(
        f"SELECT {sid}, r.*, h.rt_s, h.answered_at, h.n, {flag} FROM {table} r LEFT JOIN ("
        f"SELECT session, repetition, {', '.join(key)}, MIN(id), rt_s, answered_at, COUNT(*) AS n "
        f"FROM {HISTORY_TABLE} WHERE practice = ? GROUP BY session, repetition, {', '.join(key)}) h "
        f"ON h.session = {sid} AND h.repetition = {repetition} "
        f"AND {' AND '.join(f'h.{k} = r.{k}' for k in key)} {order}",
        (practice,),
    )
    return header, cur


def _plain(con, table: str, tables: set[str], known: tuple[str, ...], path: Path) -> list[str]:
    """A table with the participant of each row, by session and id (events, answer history); its header. A table
    the database lacks (an older one): the header of ``known``, no rows."""
    if table not in tables:
        header = ["participant", *known]
        _write(path, header, [])
        return header
    cur = con.execute(
        f"SELECT s.participant, x.* FROM {table} x LEFT JOIN sessions s ON s.session = x.session "
        "ORDER BY x.session, x.id"
    )
    header = [d[0] for d in cur.description]
    _write(path, header, cur, stamps=STAMPS[path.name])
    return header


def _per_session(rows: Iterable[tuple], sessions: list[int]) -> Iterator[list[tuple]]:
    """For each of ``sessions`` (ascending) its rows (without the session), from rows ordered by session (first
    column): one pass over both. Rows of a session not among them (the sessions table lacks it) are left out."""
    groups = itertools.groupby(rows, key=lambda r: r[0])
    group = next(groups, None)
    for sid in sessions:
        while group is not None and (group[0] is None or group[0] < sid):
            group = next(groups, None)
        if group is not None and group[0] == sid:
            yield [r[1:] for r in group[1]]
            group = next(groups, None)
        else:
            yield []


# --- sessions ---------------------------------------------------------------------------------------------------


def _latest(*times) -> str | None:
    """The latest of ISO 8601 times (text of one format sorts in time order); None where there is none."""
    return max((t for t in times if isinstance(t, str) and t), default=None)


def read_sessions(con, tables: set[str]) -> list[dict]:
    """Every session of a checked database (`check_database`), by session number: its stored columns (NULL where
    an older database lacks one), ``simulated`` (yes/no), ``trials``, ``trials_done``, ``flagged`` (a list of
    (seq, stimulus, timing_flag)) and ``last_activity`` (the latest event, answer or end)."""
    have = set(columns(con, "sessions"))
    wanted = ("session", "participant", "status", "started", "ended", "runs", "test", "order_index", "order_mode",
              "block_order", "seed", "protocol_name", "protocol_file", "protocol_sha256", "manifest_hash",
              "stimuli_dir", "protocol_text", *SESSION_JSON)  # fmt: skip
    simulated = "p.simulated" if "participants" in tables else "NULL"
    joined = "LEFT JOIN participants p ON p.participant = s.participant" if "participants" in tables else ""
    cur = con.execute(
        f"SELECT {', '.join(f's.{c}' if c in have else f'NULL AS {c}' for c in wanted)}, {simulated} "
        f"FROM sessions s {joined} ORDER BY s.session"
    )
    sessions = [dict(zip([*wanted, "simulated"], r, strict=True)) for r in cur]
    by_id = {s["session"]: s for s in sessions}
    for s in sessions:
        s.update(trials=0, trials_done=0, flagged=[], last_activity=_latest(s["started"], s["ended"]))
    flag = "timing_flag" if "timing_flag" in columns(con, "trials") else "NULL"
    for sid, seq, stimulus, done, why in con.execute(
        f"SELECT session, seq, stimulus, done, {flag} FROM trials ORDER BY session, seq"
    ):
        one = by_id.get(sid)
        if one is not None:
            one["trials"] += 1
            one["trials_done"] += done is not None
            if why is not None:
                one["flagged"].append((seq, stimulus, why))
    times = [
        f"SELECT CAST(session AS INTEGER) AS session, MAX({c}) AS t FROM {t} GROUP BY 1"
        for t, c in ACTIVITY
        if t in tables and c in columns(con, t)
    ]
    if times:
        for sid, t in con.execute(f"SELECT session, MAX(t) FROM ({' UNION ALL '.join(times)}) GROUP BY 1"):
            one = by_id.get(sid)
            if one is not None:
                one["last_activity"] = _latest(one["last_activity"], t)
    return sessions


def _flatten(prefix: str, value, out: dict) -> None:
    """JSON as columns: nested keys joined by _, list items numbered from 1; true/false as 1/0."""
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}_{k}", v, out)
    elif isinstance(value, list):
        for i, v in enumerate(value, 1):
            _flatten(f"{prefix}_{i}", v, out)
    else:
        out[prefix] = int(value) if isinstance(value, bool) else value


SESSION_COLUMNS = ("session", "participant", "status", "test", "simulated", "started", "ended", "last_activity",
                   "runs", "trials", "trials_done", "flagged_trials", "list", "order_mode", "block_order", "seed",
                   "protocol_name", "protocol_file", "protocol_sha256", "manifest_hash", "stimuli_dir")  # fmt: skip


def _sessions_file(path: Path, sessions: list[dict], book: Codebook) -> None:
    """sessions.csv: the stored columns, the counts, and the JSON columns flattened (each key a column)."""
    rows: list[dict[str, Any]] = []
    flat: dict[str, tuple[str, list[Any]]] = {}  # each flattened column: the JSON column it came from, its values
    for s in sessions:
        row = s | {"test": "yes" if s["test"] else "no", "list": s["order_index"], "flagged_trials": len(s["flagged"])}
        for name in SESSION_JSON:
            if s[name] is None:
                continue
            try:
                value = json.loads(s[name])
            except (TypeError, ValueError):
                value = s[name]  # not JSON (a database made otherwise): the text itself
            found: dict = {}
            _flatten(name, value, found)
            for c, v in found.items():
                flat.setdefault(c, (name, []))[1].append(v)
            row.update(found)
        rows.append(row)
    extra = sorted(flat, key=lambda c: SESSION_JSON.index(flat[c][0]))  # by JSON column, each first seen first
    header = [*SESSION_COLUMNS, *extra]
    _write(path, header, ([r.get(c) for c in header] for r in rows), stamps=STAMPS[SESSIONS])
    book.add(SESSIONS, header)
    for c in extra:
        source, values = flat[c]
        key = c[len(source) + 1 :]
        book.special[SESSIONS, c] = (_kind(values), _unit(key), "", _json_doc(source, key))


def _json_doc(source: str, key: str) -> str:
    """The meaning of a flattened key of a JSON column of sessions."""
    if not key:
        return f"the session's {source} as stored (not JSON)"
    if source == "environment":
        top = next((k for k in ENVIRONMENT_DOCS if key == k or key.startswith(f"{k}_")), None)
        if top is None:
            return f"environment of the session's latest run: {key}"
        rest = key[len(top) + 1 :]
        what = ENVIRONMENT_DOCS[top] + (f", item {rest}" if rest.isdigit() else f": {rest}" if rest else "")
        return f"environment of the session's latest run: {what}"
    return {
        "stimuli": "the session's stimulus sets, set " + key.replace("_", ": ", 1),
        "origin": f"where the session was begun (a session merged from another database): {key}",
        "software": f"software of the session's first run: {key}",
    }[source]


def _kind(values: list) -> str:
    """The codebook type of a flattened column's values."""
    found = [v for v in values if v is not None]
    if found and all(isinstance(v, int) for v in found):
        return "integer"
    if found and all(isinstance(v, (int, float)) for v in found):
        return "number"
    return "text"


def _unit(name: str) -> str:
    """The unit a column's name gives (``duration_s``, ``window_px_1``), or ""."""
    name = re.sub(r"_\d+$", "", name)
    return next((u for end, u in UNITS.items() if name.endswith(end)), "")


# --- the protocol's layout and the wide files ----------------------------------------------------------------


def _texts(value, what: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise TypeError(f"{what}: expected a list of texts, found {value!r}")
    return value


def _layout(source, session: dict, text: str) -> Layout:
    """The wide files' layout and the codebook's participant fields and scales, from a session's stored protocol."""
    try:
        protocol = tomllib.loads(text)
        fields = []
        for f in protocol.get("participant", {}).get("fields", []):
            name = str(f["name"])
            fields.append(ProtocolField(str(f.get("column", name)), str(f.get("label", name)), str(f.get("kind", "")),
                                        tuple(_texts(f.get("choices", []), "choices")), int(f.get("min", 0)),
                                        int(f.get("max", 150))))  # fmt: skip
        repeats = protocol.get("session", {}).get("repeats", 1)
        if type(repeats) is not int or not 1 <= repeats <= MAX_REPEATS:
            raise ValueError(f"session.repeats: expected 1..{MAX_REPEATS}, found {repeats!r}")
        answers, rated, scales, practice = [], [], {}, []
        for b in protocol["blocks"]:
            block, stimuli = str(b["id"]), _texts(b["stimuli"], "stimuli")
            practice += _texts(b.get("practice", []), "practice")
            keys = [(str(s["scale"]), str(s.get("part", "whole"))) for s in b["scales"]]
            for s, key in zip(b["scales"], keys, strict=True):
                scales[(block, *key)] = ScaleText(str(s.get("question", "")), str(s.get("low", "")),
                                                  str(s.get("high", "")))  # fmt: skip
            answers += keys
            rated += [(block, sid, r, *key) for key in keys for sid in stimuli for r in range(1, repeats + 1)]
    except (tomllib.TOMLDecodeError, KeyError, TypeError, AttributeError, ValueError) as exc:
        where, sid = source, session["session"]
        try:  # a merged session: named by the database and session it came from
            origin = json.loads(session["origin"] or "null")
            where, sid = origin["db"], origin["session"]
        except (TypeError, ValueError, KeyError):
            pass
        raise InputError(
            where, f"sessions row {sid}, column 'protocol_text'", f"expected a session protocol, found: {exc!r}"
        ) from None
    return Layout(fields, list(dict.fromkeys(answers)) + [(FREE_REPORT, "whole")], rated, scales, repeats, practice)


def wide_names(participants: list[str]) -> dict[str, str]:
    """The wide file name (without .csv) of each participant id: the id itself where it is a plain file name
    (ASCII letters, digits, - and _), else its plain form plus a short hash of the id; two ids never share a
    name, not even on a file system that ignores case, and no id takes the index's name."""

    def name(participant: str, hashed: bool) -> str:
        plain = "".join(ch if ch.isascii() and (ch.isalnum() or ch in "-_") else "_" for ch in participant)
        plain = plain[:NAME_LENGTH]
        if not hashed and plain == participant != "":
            return plain
        return f"{plain}-{hashlib.sha256(participant.encode()).hexdigest()[:10]}"

    names = {p: name(p, False) for p in participants}
    taken = Counter(n.casefold() for n in [*names.values(), Path(WIDE_INDEX).stem])
    return {p: n if taken[n.casefold()] == 1 else name(p, True) for p, n in names.items()}


def _label(scale: str, part: str) -> str:
    return scale if part == "whole" else f"{scale}_{part}"


def _person(session: dict, layout: Layout, at: dict[str, int], rows: list[tuple]) -> dict[str, object]:
    """The participant's cells of the wide files: from the first answer (the id alone without answers)."""
    first = rows[0] if rows else None
    cells = {c: None if first is None or c not in at else first[at[c]]
             for c in ["participant", *(f.column for f in layout.fields), "simulated", "test"]}  # fmt: skip
    return cells if first is not None else cells | {"participant": session["participant"]}


def _key(r: tuple, at: dict[str, int]) -> tuple:
    """An answer's showing and scale: (block, stimulus, repetition, scale, part); repetition 1 where an older
    database has none."""
    rep = r[at["repetition"]] if "repetition" in at else None
    return r[at["block"]], r[at["stimulus"]], 1 if rep is None else rep, r[at["scale"]], r[at["part"]]


def _wide(path: Path, layout: Layout, at: dict[str, int], person: dict, rows, trials, book: Codebook) -> None:
    """One row per rated showing: participant fields, the trial, each scale's value and last and first response
    time, the report, the movie's timing."""
    fields = [f.column for f in layout.fields]
    header = ["participant", *fields, "simulated", "trial", "block", "stimulus", "method", "repetition"]
    for scale, part in layout.answers:
        n = _label(scale, part)
        header += [n] if scale == FREE_REPORT else [n, f"{n}_rt_s", f"{n}_first_rt_s"]
    header += [*TRIAL_COLUMNS, *TIMING_COLUMNS]
    v, t, rt, first = (at[c] for c in ("value", "text", "rt_s", "first_rt_s"))
    got: dict[tuple, dict] = {}
    for r in rows:
        block, stimulus, repetition, scale, part = _key(r, at)
        cells = (r[t],) if scale == FREE_REPORT else (r[v], r[rt], r[first])
        got.setdefault((block, stimulus, repetition), {})[scale, part] = cells
    empty = {key: (None,) if key[0] == FREE_REPORT else (None,) * 3 for key in layout.answers}
    lead = [person[c] for c in ["participant", *fields, "simulated"]]
    out = []
    for trial, block, stimulus, method, repetition, *timing in trials:
        mine = got.get((block, stimulus, repetition), {})
        answered = [c for key in layout.answers for c in mine.get(key, empty[key])]
        out.append([*lead, trial, block, stimulus, method, repetition, *answered, *timing])
    _write(path, header, out, safe=True, stamps=STAMPS[WIDE_FILE])
    book.add(WIDE_FILE, header)
    for scale, part in layout.answers:
        n, what = _label(scale, part), _scale_doc(book.layouts, scale, part)
        kind = "text" if scale == FREE_REPORT else "integer"
        book.special.setdefault((WIDE_FILE, n), (kind, "", _levels(book.layouts, scale, part), what))
        if scale != FREE_REPORT:
            for c, which in ((f"{n}_rt_s", "last"), (f"{n}_first_rt_s", "first")):
                doc = f"{what}: response time of the {which} answer, from the rating page's onset"
                book.special.setdefault((WIDE_FILE, c), ("number", "s", "", doc))


class _StudyWide:
    """wide.csv: one row per session, one column per rated stimulus x scale (x part, x repetition) of the study's
    protocols (their union, in the order of the first protocol that has each), named ``<scale>[_<part>]_<stimulus>``
    (and ``_r<repetition>`` where the movies are shown more than once)."""

    def __init__(self, book: Codebook, layouts: dict[str, Layout]):
        self.book = book
        self.rows: list[list[Any]] = []
        self.fields = list(dict.fromkeys(f.column for lay in layouts.values() for f in lay.fields))
        self.lead = ["participant", "session", *self.fields, "simulated", "test", "status"]
        keys = list(dict.fromkeys(k for lay in layouts.values() for k in lay.rated))
        several = max((lay.repeats for lay in layouts.values()), default=1) > 1
        taken = {c.casefold() for c in self.lead}
        self.at: dict[tuple, int] = {}
        names: list[str] = []
        for key in keys:  # names unique even where case is ignored (SPSS)
            block, stimulus, repetition, scale, part = key
            base = f"{_label(scale, part)}_{stimulus}" + (f"_r{repetition}" if several else "")
            name, k = base, 2
            while name.casefold() in taken:
                name, k = f"{base}_{k}", k + 1
            taken.add(name.casefold())
            self.at[key] = len(self.lead) + len(names)
            names.append(name)
            what = f"{_scale_doc(book.layouts, scale, part, block)}, of stimulus {stimulus} (block {block})"
            levels = _levels(book.layouts, scale, part, block)
            book.special[STUDY_WIDE, name] = (
                "integer",
                "",
                levels,
                what + (f", showing {repetition}" if several else ""),
            )
        self.header = [*self.lead, *names]

    def add(self, session: dict, person: dict, at: dict[str, int], rows: list[tuple]) -> None:
        row = [person.get(c) for c in self.lead] + [None] * (len(self.header) - len(self.lead))
        row[1], row[len(self.lead) - 1] = session["session"], session["status"]
        v = at["value"]
        for r in rows:
            i = self.at.get(_key(r, at))
            if i is not None:
                row[i] = r[v]
        self.rows.append(row)

    def write(self, path: Path) -> None:
        self.book.add(STUDY_WIDE, self.header)
        _write(path, self.header, self.rows, safe=True)


# --- the codebook -----------------------------------------------------------------------------------------------


def _scale_doc(layouts: list[Layout], scale: str, part: str, block: str | None = None) -> str:
    """A scale in words: the question(s) the protocols ask."""
    if scale == FREE_REPORT:
        return "free report: the text typed about the movie"
    asked = dict.fromkeys(t.question for lay in layouts for (b, s, p), t in lay.scales.items()
                          if (s, p) == (scale, part) and block in (None, b) and t.question)  # fmt: skip
    where = "" if part == "whole" else f" ({part} of the movie)"
    return f"rating on the scale {scale}{where}" + (f': "{" | ".join(asked)}"' if asked else "")


def _levels(layouts: list[Layout], scale: str, part: str, block: str | None = None) -> str:
    """A rating's values and the protocols' labels of its ends."""
    if scale == FREE_REPORT:
        return ""
    ends = dict.fromkeys((t.low, t.high) for lay in layouts for (b, s, p), t in lay.scales.items()
                         if (s, p) == (scale, part) and block in (None, b))  # fmt: skip
    named = " | ".join(f"1 = {low}, {SCALE_POINTS} = {high}" for low, high in ends)
    return f"1..{SCALE_POINTS}" + (f" ({named})" if named else "")


KNOWN = {c.name: c for c in COLUMNS}
ANSWER_FILES = (RESPONSES, PRACTICE, WIDE_FILE, STUDY_WIDE)  # the files with the participant fields


def _describe(file: str, column: str, book: Codebook) -> tuple[str, str, str, str]:
    """(type, unit, levels, description) of one column of one file."""
    if (file, column) in book.special:
        return book.special[file, column]
    fields = [f for lay in book.layouts for f in lay.fields if f.column == column]
    if fields and file in ANSWER_FILES:
        asked = " | ".join(dict.fromkeys(f.label for f in fields))
        known = KNOWN.get(column)
        doc = f'{known.doc}; asked as "{asked}"' if known else f'participant field: "{asked}"'
        kind = "integer" if fields[0].kind == "int" else "text"
        levels = " | ".join(dict.fromkeys(f.levels for f in fields))
        return kind, "years" if column == "age" else "", levels, doc
    if (file, column) in OVERRIDES:
        kind, unit, doc = OVERRIDES[file, column]
    elif column in KNOWN:
        c = KNOWN[column]
        kind = {"int": "integer", "rating": "integer", "seconds": "number"}.get(c.kind, "text")
        unit = "s" if c.kind == "seconds" else ""
        return kind, unit, _data_levels(column, book.layouts, file) or _kind_levels(c), c.doc
    elif column in DOCS:
        kind, unit, doc = DOCS[column]
    else:
        return "text", _unit(column), "", "a column of the database that this version of morphlab does not describe"
    return kind, unit, _data_levels(column, book.layouts, file), doc


def _kind_levels(c) -> str:
    if c.kind == "rating":
        return f"1..{SCALE_POINTS}"
    if c.kind == "flag":
        return "yes; no"
    return f"{c.low}..{c.high}" if c.kind == "int" else ""


def _data_levels(column: str, layouts: list[Layout], file: str) -> str:
    """The levels the protocols allow in a column (blocks, stimuli, scales, parts, repetitions), or fixed ones."""
    if column == "block":
        return "; ".join(dict.fromkeys(k[0] for lay in layouts for k in lay.rated))
    if column == "stimulus":
        rated = [k[1] for lay in layouts for k in lay.rated]
        practice = [] if file in (RESPONSES, WIDE_FILE) else [p for lay in layouts for p in lay.practice]
        return "; ".join(dict.fromkeys([*practice, *rated]))
    if column == "scale":
        return "; ".join(dict.fromkeys([*(k[3] for lay in layouts for k in lay.rated), FREE_REPORT]))
    if column == "part":
        return "; ".join(PARTS)
    if column == "repetition":
        return f"1..{max((lay.repeats for lay in layouts), default=1)}"
    if column in ("practice", "paced"):
        return "0; 1"
    if column in ("test", "simulated"):
        return "yes; no"
    if column == "status":
        return "; ".join(STATES)
    if column == "kind" and file == EVENTS:
        return "; ".join(EVENT_KINDS)
    return ""


def _codebook(path: Path, book: Codebook) -> None:
    """codebook.csv: one row per column of every file written (itself included)."""
    book.add(CODEBOOK, ["file", "column", "type", "unit", "levels", "description"])
    rows = [(f, c, *_describe(f, c, book)) for f, header in book.headers.items() for c in header]
    _write(path, book.headers[CODEBOOK], rows, safe=True)
