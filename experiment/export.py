"""`morphlab session export`: the database as tidy CSV (one row per answer) and one wide CSV per session.

CSV is written by Python's csv module: UTF-8, a header line, CRLF line ends and RFC 4180 quoting (a field
with a comma, quote or line break is quoted, quotes doubled), so free reports come back exactly as typed.
PsychoPy's ExperimentHandler CSV is not used (it leaves quotes unescaped).

The tidy files (responses.csv, practice_responses.csv, trials.csv) are data that `morphlab analyze` reads
back: verbatim. The wide files are for spreadsheets: text cells that would start a formula get a leading
``'`` (`morphlab.output.spreadsheet_safe`), and each session's file name is listed in wide/index.csv (a
participant id that is no plain file name, or that would share a file with another, is named by its safe
form plus a short hash of the id).

The database is opened read-only and read in a few ordered queries grouped here, so the export takes time
linear in the number of sessions (the responses table has no index on ``session``).
"""

from __future__ import annotations

import csv
import glob
import hashlib
import itertools
import tomllib
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from morphlab.analysis.responses import FREE_REPORT, TABLE
from morphlab.errors import InputError
from morphlab.experiment.database import PRACTICE_TABLE
from morphlab.output import RunFolder, atomic_open, connect_sqlite, os_errors, spreadsheet_safe, sqlite_errors

KIND = "session-export"
TRIAL_COLUMNS = ("showings", "movie_start", "movie_end", "refresh_hz", "paced", "flips", "dropped", "on_time_share",
                 "duration_s")  # fmt: skip
TIMING_COLUMNS = ("intended_s", "held", "skipped", "timing_flag")  # added later: empty for an older database
WIDE_INDEX = "wide/index.csv"
WIDE_COLUMNS = ("participant", "block", "stimulus", "scale", "part", "value", "text", "rt_s")
NEEDED = {  # the columns the export reads, checked before it writes
    TABLE: ("session", "trial", *WIDE_COLUMNS),
    "sessions": ("session", "participant", "protocol_text"),
    "trials": ("session", "seq", "trial", "practice", "block", "stimulus", "method", *TRIAL_COLUMNS),
}
NAME_LENGTH = 64  # characters of a participant id kept in its file name


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _safe_cell(value) -> str:
    return _cell(spreadsheet_safe(value))  # text only: numbers (a negative one too) stay numbers


def _write(path: Path, header: list[str], rows: Iterable, safe: bool = False) -> None:
    """One CSV file of the run; ``safe``: text cells made spreadsheet-safe (the wide files), else verbatim (data)."""
    cell = _safe_cell if safe else _cell
    with os_errors(path), atomic_open(path, newline="") as fh:
        out = csv.writer(fh, lineterminator="\r\n")
        out.writerow([cell(h) for h in header])
        out.writerows([cell(v) for v in row] for row in rows)


def _inputs(db: Path) -> list[Path]:
    """The database and every file beside it named after it (its -wal and -shm, session locks): never removed."""
    beside = [*db.parent.glob(f"{glob.escape(db.name)}*"), *db.parent.glob(f".{glob.escape(db.name)}*")]
    return [db, Path(f"{db}-wal"), Path(f"{db}-shm"), *beside]


def export(
    db_path: str | Path, out: str | Path, force: bool = False, log: Callable[[str], None] | None = None
) -> list[Path]:
    """Write responses.csv, practice_responses.csv, trials.csv, wide/<participant>.csv and wide/index.csv.

    Parameters
    ----------
    db_path : str or Path
        A session database (opened read-only).
    out : str or Path
        Output folder (a new one, or one of an earlier export; ``force`` replaces other files, never the
        database or the files beside it).
    log : callable, optional
        Called with a line about what the database lacks (an older database without practice answers).

    Returns
    -------
    list of Path
        The files written.
    """
    paths = [db_path] if isinstance(db_path, (str, Path)) else list(db_path)
    if len(paths) != 1:
        raise InputError("DB", None, f"expected one session database, found {len(paths)}; merge them first")
    db_path = Path(paths[0])
    con = connect_sqlite(db_path, "DB", readonly=True)
    try:
        with sqlite_errors(db_path):
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if not {TABLE, "sessions", "trials"} <= tables:
                raise InputError(db_path, None, "not a session database (expected tables responses, sessions, trials)")
            for table, needed in NEEDED.items():
                have = {r[1] for r in con.execute(f"PRAGMA table_info({table})")}
                missing = [c for c in needed if c not in have]
                if missing:
                    raise InputError(db_path, f"table {table}", f"expected the column(s) {', '.join(missing)}")
            with RunFolder(out, KIND, force=force, inputs=_inputs(db_path)) as folder:
                return _export(con, db_path, folder, PRACTICE_TABLE in tables, log)
    finally:
        con.close()


def _export(con, db_path: Path, folder: RunFolder, practice: bool, log) -> list[Path]:
    sessions = con.execute("SELECT session, participant, protocol_text FROM sessions ORDER BY session").fetchall()
    layouts: dict[str, tuple] = {}  # by protocol text: sessions of one protocol share it
    for sid, _, text in sessions:  # checked before anything is written
        if text not in layouts:
            layouts[text] = _layout(db_path, sid, text)
    names = wide_names([s[1] for s in sessions])
    wide = [f"wide/{names[participant]}.csv" for _, participant, _ in sessions]
    files = [f"{TABLE}.csv", f"{PRACTICE_TABLE}.csv", "trials.csv", *wide, WIDE_INDEX]
    path = dict(zip(files, folder.paths(files), strict=True))  # registered at once: one write of the run's index
    for table in (TABLE, PRACTICE_TABLE) if practice else (TABLE,):
        cur = con.execute(f"SELECT * FROM {table} ORDER BY CAST(session AS INTEGER), trial, rowid")
        _write(path[f"{table}.csv"], [d[0] for d in cur.description], cur)
    if not practice:  # a database of an older morphlab: the same files, an empty practice table
        header = [d[0] for d in con.execute(f"SELECT * FROM {TABLE} LIMIT 0").description]
        _write(path[f"{PRACTICE_TABLE}.csv"], header, [])
        if log:
            log(f"{db_path}: no table {PRACTICE_TABLE} (an older session database): {path[files[1]]} has no rows")
    cur = con.execute("SELECT * FROM trials ORDER BY session, seq")
    _write(path["trials.csv"], [d[0] for d in cur.description], cur)

    cur = con.execute(
        f"SELECT s.session, r.* FROM {TABLE} r JOIN sessions s ON r.session = s.session ORDER BY s.session, r.rowid"
    )
    columns = [d[0] for d in cur.description][1:]
    answers = _per_session(cur, [s[0] for s in sessions])
    have = {r[1] for r in con.execute("PRAGMA table_info(trials)")}
    timing = [f"t.{c}" if c in have else f"NULL AS {c}" for c in TIMING_COLUMNS]
    trials = _per_session(
        con.execute(
            f"SELECT s.session, t.trial, t.block, t.stimulus, t.method, "
            f"{', '.join([*(f't.{c}' for c in TRIAL_COLUMNS), *timing])} "
            "FROM trials t JOIN sessions s ON t.session = s.session WHERE t.practice = 0 ORDER BY s.session, t.trial"
        ),
        [s[0] for s in sessions],
    )
    for (_, participant, text), name, rows, shown in zip(sessions, wide, answers, trials, strict=True):
        _wide(path[name], participant, layouts[text], columns, rows, shown)
    index = [(participant, sid, name) for (sid, participant, _), name in zip(sessions, wide, strict=True)]
    _write(path[WIDE_INDEX], ["participant", "session", "file"], index, safe=True)
    return list(path.values())


def _per_session(rows: Iterable[tuple], sessions: list[int]) -> Iterator[list[tuple]]:
    """For each of ``sessions`` (ascending) its rows (without the session), from rows ordered by session (first
    column): one pass over both."""
    groups = itertools.groupby(rows, key=lambda r: r[0])
    group = next(groups, None)
    for sid in sessions:
        if group is not None and group[0] == sid:
            yield [r[1:] for r in group[1]]
            group = next(groups, None)
        else:
            yield []


def _layout(db_path: Path, sid: int, text: str) -> tuple[list[str], list[tuple[str, str]]]:
    """The wide file's participant columns and (scale, part) answers, from the session's stored protocol."""
    try:
        protocol = tomllib.loads(text)
        fields = [f.get("column", f["name"]) for f in protocol.get("participant", {}).get("fields", [])]
        answers = [(s["scale"], s.get("part", "whole")) for b in protocol["blocks"] for s in b["scales"]]
    except (tomllib.TOMLDecodeError, KeyError, TypeError, AttributeError) as exc:
        raise InputError(
            db_path, f"sessions row {sid}, column 'protocol_text'", f"expected a session protocol, found: {exc!r}"
        ) from None
    return fields, list(dict.fromkeys(answers)) + [(FREE_REPORT, "whole")]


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


def _wide(path: Path, participant: str, layout, columns, rows, trials) -> None:
    """One row per rated movie: participant fields, the trial, each scale's value and rt, the report, timing."""
    fields, answers = layout
    labels = [scale if part == "whole" else f"{scale}_{part}" for scale, part in answers]
    header = ["participant", *fields, "simulated", "trial", "block", "stimulus", "method"]
    header += [c for n in labels for c in (n, f"{n}_rt_s")] + [*TRIAL_COLUMNS, *TIMING_COLUMNS]
    at = {c: i for i, c in enumerate(columns)}
    person_at = [at.get(c) for c in ["participant", *fields, "simulated"]]
    if rows:
        person = [None if i is None else rows[0][i] for i in person_at]
    else:
        person = [participant] + [None] * (len(fields) + 1)
    got: dict[tuple, dict] = {}
    _, b, s, sc, pa, v, t, rt = (at[c] for c in WIDE_COLUMNS)
    for r in rows:
        got.setdefault((r[b], r[s]), {})[r[sc], r[pa]] = (r[t] if r[sc] == FREE_REPORT else r[v], r[rt])
    out = []
    for trial, block, stimulus, method, *timing in trials:
        mine = got.get((block, stimulus), {})
        cells = [c for key in answers for c in mine.get(key, (None, None))]
        out.append([*person, trial, block, stimulus, method, *cells, *timing])
    _write(path, header, out, safe=True)
