"""`morphlab session merge`: the session databases of several lab computers as one database.

Every session of the inputs is copied with its participant, trials, events, answers (rated and practice) and
answer history. Sessions are numbered 1..N anew, in the order the databases are given and then by their number
there, so the same inputs always give the same numbers; every table's ``session`` column follows. Each session
keeps in ``origin`` (JSON) the database it came from (absolute path) and its number there; a session that already
has an origin (a merged database merged again) keeps that one. Events and history rows get new ids, in the same
order. The responses tables get the union of the inputs' participant columns; a column a database lacks (an
older schema) is NULL or its default there.

Refused, as one InputError naming the files: a database given twice, one that is not a session database (or is
truncated or corrupt), sessions of different studies (protocol names), sessions of one study whose protocol file
or stimulus set (``protocol_sha256``, ``manifest_hash``) differ, and a participant id found in two databases
unless it is the same session (same ``started``, protocol and trial order: a database copied to a second
computer and resumed there), of which the copy with more completed trials (then: more answer history rows, then:
the first given) is kept, and the log says so (the log's lines come once the merge succeeded: a refusal is one
line).

The inputs are opened read-only (`morphlab.output.connect_sqlite`), each read in one transaction (a consistent
snapshot even while a session writes to it). The merged database is built in memory (`merged`, which
``session export`` uses too) and written atomically (`merge`): a killed merge leaves no file under the output's
name. The file written is in WAL mode, as a database that ``session run`` made: ``--resume`` continues its
unfinished sessions. The output must be a new database file (``.db``, ``.sqlite``, ``.sqlite3``), never an input;
``force`` replaces an existing one (and its journal, which would otherwise be applied to the new file), unless a
session is running on it.
"""

from __future__ import annotations

import contextlib
import glob
import json
import os
import sqlite3
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from morphlab.errors import InputError
from morphlab.experiment.database import (
    EXTRA_COLUMNS,
    HISTORY_TABLE,
    PRACTICE_TABLE,
    RESPONSE_DEFAULTS,
    SCHEMA_VERSION,
    create_schema,
    response_columns,
)
from morphlab.output import Lock, atomic_open, check_output_file, connect_sqlite, os_errors, sqlite_errors
from morphlab.responses import SQLITE_SUFFIXES, TABLE, read_version

# copied in this order (participants and sessions first: the others refer to them)
TABLES = ("participants", "sessions", "trials", "events", TABLE, PRACTICE_TABLE, HISTORY_TABLE)
NEEDED = {  # the tables and columns every input must have (schema 1 on)
    "sessions": ("session", "participant", "protocol_name", "protocol_sha256", "manifest_hash", "started",
                 "trial_order"),
    "participants": ("participant",),
    "trials": ("session", "seq", "done"),
    TABLE: ("session",),
}  # fmt: skip
NEW_IDS = ("events", HISTORY_TABLE)  # their id (INTEGER PRIMARY KEY) is numbered anew
RESPONSE_TABLES = (TABLE, PRACTICE_TABLE)
JOURNALS = ("-wal", "-journal", "-shm")  # beside a database: replacing it must not leave its old journal
WAL = b"\x02\x02"  # bytes 18-19 of the database header: file format versions of a WAL database


@dataclass
class _Input:
    """One input database, open read-only inside its read transaction."""

    path: Path
    con: sqlite3.Connection
    columns: dict[str, list[tuple[str, str]]]  # table -> [(column, declared type)], the known tables it has
    sessions: list[dict]  # its sessions rows, by session number
    done: dict[int, int]  # session -> completed trials
    history: dict[int, int]  # session -> answer history rows
    kept: dict[int, int] = field(default_factory=dict)  # its session number -> the merged one
    answers: int = 0  # response rows copied


def _quote(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


def _affinity(declared: str) -> str:
    """The type of a column added to the merged database: the SQLite affinity of the input's declared type (the
    declaration itself is not copied into SQL)."""
    kind = declared.upper()
    if "INT" in kind:
        return "INTEGER"
    if any(k in kind for k in ("CHAR", "CLOB", "TEXT")):
        return "TEXT"
    if kind == "" or "BLOB" in kind:
        return ""
    if any(k in kind for k in ("REAL", "FLOA", "DOUB")):
        return "REAL"
    return "NUMERIC"


def _same_path(a: Path, b: Path) -> bool:
    with contextlib.suppress(OSError):
        if a.exists() and b.exists() and os.path.samefile(a, b):
            return True
    return a.resolve() == b.resolve()


def _open(path: Path, notes: list[str]) -> _Input:
    """Open one input read-only and read what the checks need, in a read transaction that stays open; what it
    lacks goes to ``notes``."""
    con = connect_sqlite(path, "DB", readonly=True)
    try:
        with sqlite_errors(path):
            con.execute("BEGIN")  # one snapshot for the checks and the copy
            check = con.execute("PRAGMA quick_check(1)").fetchone()[0]
            if check != "ok":
                found = " ".join(str(check).split())  # SQLite's report spans lines: one line here
                raise InputError(path, None, f"not a readable SQLite database (corrupt): {found}")
            read_version(con, path)
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            missing = [t for t in NEEDED if t not in tables]
            if missing:
                raise InputError(
                    path, None, f"not a session database: expected the tables {', '.join(NEEDED)}, "
                    f"found no {', '.join(missing)}"
                )  # fmt: skip
            columns = {t: [(r[1], r[2]) for r in con.execute(f"PRAGMA table_info({t})")] for t in TABLES if t in tables}
            for table, needed in NEEDED.items():
                have = {c for c, _ in columns[table]}
                lacking = [c for c in needed if c not in have]
                if lacking:
                    raise InputError(path, f"table {table}", f"expected the column(s) {', '.join(lacking)}")
            if "meta" in tables:
                schema = con.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()
                if schema is not None and str(schema[0]).isdigit() and int(schema[0]) > int(SCHEMA_VERSION):
                    raise InputError(
                        path, None, f"made by a newer morphlab (schema {schema[0]}, this one reads up to "
                        f"{SCHEMA_VERSION}); merge with that version"
                    )  # fmt: skip
            for table in (PRACTICE_TABLE, HISTORY_TABLE):
                if table not in tables:
                    notes.append(f"{path}: no table {table} (an older session database): none of its rows to merge")
            con.row_factory = sqlite3.Row
            sessions = [dict(r) for r in con.execute("SELECT * FROM sessions ORDER BY session")]
            con.row_factory = None
            done = dict(con.execute("SELECT session, COUNT(done) FROM trials GROUP BY session").fetchall())
            history = {}
            if HISTORY_TABLE in tables:
                history = dict(con.execute(f"SELECT session, COUNT(*) FROM {HISTORY_TABLE} GROUP BY session"))
    except BaseException:
        con.close()
        raise
    return _Input(path, con, columns, sessions, done, history)


def _describe(inp: _Input, s: dict) -> str:
    return f"{str(inp.path)!r} (session {s['session']})"


def _check_study(inputs: list[_Input]) -> None:
    """Every session of one study, run with one protocol file and one stimulus set: InputError naming the first
    session that differs from the first session of all and that one."""
    first = next(((inp, s) for inp in inputs for s in inp.sessions), None)
    if first is None:
        return
    ref_inp, ref = first
    for inp in inputs:
        for s in inp.sessions:
            if s["protocol_name"] != ref["protocol_name"]:
                raise InputError(
                    inp.path,
                    f"session {s['session']}",
                    f"holds a session of the study {s['protocol_name']!r}, {_describe(ref_inp, ref)} one of "
                    f"{ref['protocol_name']!r}: a merged database holds one study",
                )
            for column, what in (("protocol_sha256", "protocol file"), ("manifest_hash", "stimulus set")):
                if s[column] != ref[column]:
                    raise InputError(
                        inp.path,
                        f"session {s['session']}",
                        f"the {what} ({column} {str(s[column])[:16]}...) differs from that of "
                        f"{_describe(ref_inp, ref)} ({str(ref[column])[:16]}...) in the study "
                        f"{ref['protocol_name']!r}: only sessions run with the same {what} can be merged",
                    )


def _same_session(a: dict, b: dict) -> bool:
    """One session in two databases: a copy resumed on another computer."""
    return all(a[c] == b[c] for c in ("participant", "started", "protocol_sha256", "trial_order"))


def _choose(inputs: list[_Input], notes: list[str]) -> None:
    """Which copy of each participant's session is merged (``_Input.kept``, numbered 1..N in input order); a
    session found twice goes to ``notes``."""
    chosen: dict[str, tuple[_Input, dict]] = {}
    for inp in inputs:
        for s in inp.sessions:
            p = s["participant"]
            if p not in chosen:
                chosen[p] = (inp, s)
                continue
            other, t = chosen[p]
            if not _same_session(s, t):
                raise InputError(
                    inp.path,
                    f"session {s['session']}",
                    f"participant {p!r} also has a session in {_describe(other, t)}, begun {t['started']}, not "
                    f"the same session (this one begun {s['started']}): a participant id must be unique across "
                    "the lab computers; leave one database out or rename the participant there",
                )

            def fullness(i: _Input, r: dict) -> tuple[int, int]:
                return i.done.get(r["session"], 0), i.history.get(r["session"], 0)

            keep = (inp, s) if fullness(inp, s) > fullness(other, t) else (other, t)
            chosen[p] = keep
            a, b = (f"{_describe(i, r)}: {fullness(i, r)[0]} trials done, {fullness(i, r)[1]} answers in the "
                    "history" for i, r in ((other, t), (inp, s)))  # fmt: skip
            notes.append(f"participant {p!r}: the same session is in {a} and in {b}; kept the copy of "
                         f"{_describe(*keep)}")  # fmt: skip
    kept = {(id(i), r["session"]) for i, r in chosen.values()}
    number = 0
    for inp in inputs:
        for s in inp.sessions:
            if (id(inp), s["session"]) in kept:
                number += 1
                inp.kept[s["session"]] = number


def _new_database(participant_columns: tuple[str, ...]) -> sqlite3.Connection:
    """An empty in-memory database with the schema of a session database (with these participant columns)."""
    con = sqlite3.connect(":memory:")
    with con:
        create_schema(con, response_columns(participant_columns))
    return con


def _session_number(value) -> int | None:
    with contextlib.suppress(TypeError, ValueError):
        return int(value)  # the responses tables store it as text
    return None


def _copy(out: sqlite3.Connection, inp: _Input, table: str) -> None:
    """Insert the rows of ``table`` of the sessions kept from ``inp``, their session numbers the merged ones."""
    columns = [c for c, _ in inp.columns[table] if not (table in NEW_IDS and c == "id")]
    at = columns.index("session") if "session" in columns else None
    selected = ", ".join(_quote(c) for c in columns)
    if table == "participants":  # those of the sessions kept
        numbers = ", ".join(str(int(n)) for n in inp.kept)
        sql = (f"SELECT rowid, {selected} FROM participants WHERE participant IN "
               f"(SELECT participant FROM sessions WHERE session IN ({numbers})) ORDER BY rowid")  # fmt: skip
    else:
        order = "CAST(session AS INTEGER), rowid" if at is not None else "rowid"
        sql = f"SELECT rowid, {selected} FROM {table} ORDER BY {order}"
    add_origin = table == "sessions" and "origin" not in columns
    names = [*columns, "origin"] if add_origin else columns
    values = ["?"] * len(names)
    if table in RESPONSE_TABLES:  # a column of a later schema: the value SessionDB gives the rows of an older one
        lacking = [c for c in RESPONSE_DEFAULTS if c not in columns]
        names, values = [*names, *lacking], [*values, *(RESPONSE_DEFAULTS[c].removeprefix("DEFAULT ") for c in lacking)]
    insert = f"INSERT INTO {table} ({', '.join(_quote(c) for c in names)}) VALUES ({', '.join(values)})"
    stored = {s["session"] for s in inp.sessions}

    def rows() -> Iterable[tuple]:
        for rowid, *row in inp.con.execute(sql):
            if at is not None:
                old = _session_number(row[at])
                if old not in stored:
                    raise InputError(
                        inp.path, f"table {table}, row {rowid}", f"expected a session of the sessions table, found "
                        f"session {row[at]!r}"
                    )  # fmt: skip
                if old not in inp.kept:
                    continue  # a copy of a session kept from another database
                row[at] = inp.kept[old]
                if table == TABLE:
                    inp.answers += 1
            if table == "sessions":
                origin = json.dumps({"db": str(inp.path.absolute()), "session": old})
                if add_origin:
                    row.append(origin)
                elif row[columns.index("origin")] is None:
                    row[columns.index("origin")] = origin
            yield tuple(row)

    out.executemany(insert, rows())


def _merged(dbs, log) -> tuple[sqlite3.Connection, list[_Input]]:
    paths = [Path(p) for p in ([dbs] if isinstance(dbs, (str, Path)) else dbs)]
    if not paths:
        raise InputError("DB", None, "expected at least one session database, found none")
    for i, path in enumerate(paths):
        for earlier in paths[:i]:
            if _same_path(path, earlier):
                raise InputError(
                    path, None, f"given twice (also as {str(earlier)!r}): each database is merged once"
                )  # fmt: skip
    notes: list[str] = []  # logged once the merge succeeded: a refusal is one line
    with contextlib.ExitStack() as stack:
        inputs = []
        for path in paths:
            inp = _open(path, notes)
            stack.callback(inp.con.close)
            inputs.append(inp)
        _check_study(inputs)
        _choose(inputs, notes)
        # the participant columns of every input (SessionDB puts the format's own columns first)
        found = [c for inp in inputs for t in RESPONSE_TABLES for c, _ in inp.columns.get(t, [])]
        named = (c for c in found if c not in EXTRA_COLUMNS and '"' not in c)  # others: added below, quoted
        out = _new_database(tuple(dict.fromkeys(named)))
        try:
            for table in TABLES:  # the union of the inputs' columns (one of a newer morphlab is kept too)
                have = {r[1] for r in out.execute(f"PRAGMA table_info({table})")}
                for inp in inputs:
                    for column, declared in inp.columns.get(table, []):
                        if column not in have:
                            out.execute(f"ALTER TABLE {table} ADD COLUMN {_quote(column)} {_affinity(declared)}")
                            have.add(column)
            with out:
                for inp in inputs:
                    with sqlite_errors(inp.path):
                        for table in TABLES:
                            if table in inp.columns:
                                _copy(out, inp, table)
        except BaseException:
            out.close()
            raise
    for line in notes if log else ():
        log(line)
    return out, inputs


def merged(dbs: Iterable[str | Path] | str | Path, log: Callable[[str], None] | None = None) -> sqlite3.Connection:
    """Every session of the session databases ``dbs`` in one new in-memory database (the schema SessionDB makes).

    Parameters
    ----------
    dbs : sequence of str or Path
        Session databases (read only); their sessions are numbered 1..N in this order, then by their number.
    log : callable, optional
        Called with a line for each participant whose session was found in two databases (which copy was kept)
        and each database that lacks a table of a later schema.

    Returns
    -------
    sqlite3.Connection
        The merged database, in memory; the caller closes it.

    Raises
    ------
    InputError
        For a database given twice, one that is not a readable session database, sessions of two studies or of
        one study with another protocol file or stimulus set, and a participant id with two different sessions.
    """
    return _merged(dbs, log)[0]


def _check_out(out: str | Path, inputs: list[Path], force: bool) -> Path:
    """The output path, checked before the work starts: a database file name in a writable folder, none of the
    inputs (nor the journal of one), not there yet unless ``force``, and never a database a session is running on."""
    target = check_output_file(out, "--out", inputs, SQLITE_SUFFIXES)  # (the suffix rules out an input's journal)
    there = [p for p in (target, *(Path(f"{target}{s}") for s in JOURNALS)) if p.exists()]
    if there and not force:
        raise InputError(
            "--out", None, f"{str(there[0])!r} exists; choose another file, or pass --force to replace the database"
        )  # fmt: skip
    for path in target.parent.glob(f"{glob.escape(target.name)}.session-*.lock"):
        lock = Lock(path)
        with os_errors(path, "check the session lock"):
            free = lock.acquire()
        lock.release()
        if not free:
            raise InputError(
                "--out", None, f"a session is running on {str(target)!r} ({str(path)!r} is held): it cannot be "
                "replaced; wait until it ends or choose another file"
            )  # fmt: skip
    return target


def merge(
    dbs: Iterable[str | Path], out: str | Path, force: bool = False, log: Callable[[str], None] | None = None
) -> str:
    """Write the session databases ``dbs`` merged (`merged`) into the new database ``out``, atomically.

    Parameters
    ----------
    dbs : sequence of str or Path
        Session databases (read only).
    out : str or Path
        The merged database (.db, .sqlite or .sqlite3): a new file, or with ``force`` an existing one to replace;
        never one of the inputs.
    force : bool
        Replace an existing ``out`` (and the journal files beside it).
    log : callable, optional
        As for `merged`.

    Returns
    -------
    str
        One line: the sessions, participants and answers merged, in all and from each input.

    Raises
    ------
    InputError
        As `merged`; and before anything is read, for an ``out`` that is an input, a folder, no database file name,
        in a folder that cannot be written, already there (without ``force``) or a database a session is running on.
    """
    paths = [Path(p) for p in ([dbs] if isinstance(dbs, (str, Path)) else dbs)]
    target = _check_out(out, paths, force)
    con, inputs = _merged(paths, log)
    try:
        with sqlite_errors(target):
            sessions, participants, answers = con.execute(
                f"SELECT (SELECT COUNT(*) FROM sessions), (SELECT COUNT(*) FROM participants), "
                f"(SELECT COUNT(*) FROM {TABLE})"
            ).fetchone()
            image = memoryview(con.serialize())
    finally:
        con.close()
    with os_errors(target), atomic_open(target, "wb") as fh:
        fh.write(image[:18])  # the rollback-journal image of memory, marked as a WAL database like those run makes
        fh.write(WAL)
        fh.write(image[20:])
        for suffix in JOURNALS:  # an old database's journal (with --force) must not be applied to the new one
            Path(f"{target}{suffix}").unlink(missing_ok=True)
    each = "; ".join(
        f"{inp.path}: {len(inp.kept)} of {len(inp.sessions)} sessions, {inp.answers} answers" for inp in inputs
    )
    return (
        f"{target}: {sessions} sessions, {participants} participants, {answers} answers from {len(inputs)} "
        f"databases ({each})"
    )
