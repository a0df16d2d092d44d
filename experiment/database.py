"""The session database (SQLite): participants, sessions, trials, events and the tidy `responses` table.

Every answer is written the moment it is given, in its own transaction, with WAL journaling and
``synchronous=FULL``: a crash or SIGKILL loses nothing that was committed, and the database stays
intact. All SQL is parameterised. `responses` has the tidy columns of analysis/README.md
(`morphlab.responses.sqlite_schema()`) plus the protocol's participant columns, ``session`` and
``answered_at``, so ``morphlab analyze`` reads the database directly. A rating changed on the same page
updates its row (one rating per participant, block, stimulus, repetition, part and scale) and every answer
ever given is appended to `answer_history` in the same transaction; a free report is updated as it is
typed, so not even half a report is lost. Practice answers go to
`practice_responses` (same columns) so they never enter an analysis. Each trial keeps the timing of its
movie's last showing (`timing.FrameStats.as_row()`: intended and actual duration, frames shown, held and
skipped, the flip intervals) and ``timing_flag``, the reason its timing is off or NULL; a database made
before a column existed (`ADDED_COLUMNS`: timing, repetition, the session's test mark, environment, sets
and origin) gains it when it is opened (NULL or the default for the rows it holds), and an answer key without
``repetition`` is rebuilt with it.

The browser session (`experiment.web`) writes the same tables. Its reports carry the page's ids, so that a POST
sent again changes nothing: an answer's ``answer_id`` (unique in `answer_history`; NULL for the lab's answers), a
showing's ``trials.showing_id``, a page load's ``web-run`` event (`begin_run`). A browser showing (`movie_shown`)
also stores the window (``window_px``), ``device_pixel_ratio`` and ``user_agent``; its ``frames_shown`` are the
frames the browser presented, ``dropped`` the frames it dropped, and ``flip_intervals`` the times from each
presented frame to the next.

The file is opened by its path (`morphlab.output.connect_sqlite`), and every statement runs inside
`output.sqlite_errors`: a folder, a text file, a truncated or corrupt database, a read-only file system or a
full disk is one InputError naming the file; a transaction that fails is rolled back, so every answer
committed before it stays, and the session can be resumed.
"""

from __future__ import annotations

import contextlib
import json
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from morphlab.errors import InputError
from morphlab.output import connect_sqlite, sqlite_errors
from morphlab.responses import ANSWER_KEY, COLUMNS, REQUIRED, TABLE, read_version, sqlite_schema, write_version

SCHEMA_VERSION = "2"
PRACTICE_TABLE = "practice_responses"
HISTORY_TABLE = "answer_history"
EXTRA_COLUMNS = ("session", "answered_at")
# columns added after the first databases were made: added (NULL, or the default) to a database that lacks them
ADDED_COLUMNS = {
    "trials": {
        "intended_s": "REAL", "held": "INTEGER", "skipped": "INTEGER", "timing_flag": "TEXT",
        "repetition": "INTEGER NOT NULL DEFAULT 1",
        # a browser session's showing (experiment.web): the window (CSS pixels "WxH"), its device pixel ratio, the
        # browser, and the page's id of the showing (a retried report of it changes nothing)
        "window_px": "TEXT", "device_pixel_ratio": "REAL", "user_agent": "TEXT", "showing_id": "TEXT",
    },
    "sessions": {
        "test": "INTEGER NOT NULL DEFAULT 0",  # 1: a --test session (its answers marked test = yes)
        "environment": "TEXT",  # JSON: screen, refresh, pixels per degree, OS, versions (experiment/environment.py)
        "stimuli": "TEXT",  # JSON list of the session's sets: {"folder", "content_hash"}; NULL: stimuli_dir alone
        "origin": "TEXT",  # JSON {"db", "session"} of a session merged from another database; NULL where begun here
    },
}  # fmt: skip
RESPONSE_DEFAULTS = {"repetition": "DEFAULT 1"}  # for the rows of a database made before the column

_TABLES = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS participants (
    participant TEXT PRIMARY KEY, info TEXT NOT NULL, simulated TEXT NOT NULL, created TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS sessions (
    session INTEGER PRIMARY KEY, participant TEXT NOT NULL UNIQUE REFERENCES participants(participant),
    protocol_name TEXT NOT NULL, protocol_file TEXT NOT NULL, protocol_sha256 TEXT NOT NULL,
    protocol_text TEXT NOT NULL, stimuli_dir TEXT NOT NULL, manifest_hash TEXT NOT NULL,
    order_mode TEXT NOT NULL, block_order TEXT NOT NULL, seed INTEGER NOT NULL, order_index INTEGER NOT NULL,
    trial_order TEXT NOT NULL, status TEXT NOT NULL, started TEXT NOT NULL, ended TEXT, runs INTEGER NOT NULL,
    software TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS trials (
    session INTEGER NOT NULL REFERENCES sessions(session), seq INTEGER NOT NULL, trial INTEGER,
    practice INTEGER NOT NULL, block TEXT NOT NULL, stimulus TEXT NOT NULL, method TEXT NOT NULL,
    file TEXT NOT NULL, sha256 TEXT NOT NULL, content_hash TEXT NOT NULL, manifest_hash TEXT NOT NULL,
    showings INTEGER NOT NULL DEFAULT 0, movie_start TEXT, movie_end TEXT, rating_start TEXT, done TEXT,
    refresh_hz REAL, paced INTEGER, movie_fps REAL, movie_frames INTEGER, frames_shown INTEGER, flips INTEGER,
    dropped INTEGER, on_time_share REAL, duration_s REAL, flip_intervals TEXT,
    PRIMARY KEY (session, seq));
CREATE TABLE IF NOT EXISTS events (
    id INTEGER PRIMARY KEY, session INTEGER NOT NULL, time TEXT NOT NULL, seq INTEGER, kind TEXT NOT NULL,
    detail TEXT NOT NULL DEFAULT '');
CREATE TABLE IF NOT EXISTS answer_history (
    id INTEGER PRIMARY KEY, session INTEGER NOT NULL, practice INTEGER NOT NULL, block TEXT NOT NULL,
    stimulus TEXT NOT NULL, repetition INTEGER NOT NULL, part TEXT NOT NULL, scale TEXT NOT NULL, value INTEGER,
    text TEXT, rt_s REAL, answered_at TEXT NOT NULL, answer_id TEXT);
"""


def now() -> str:
    """UTC time as ISO 8601 with microseconds (the database's timestamps)."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


@dataclass(frozen=True)
class TrialRow:
    """What the session needs of a stored trial to show or resume it."""

    seq: int
    trial: int | None
    practice: bool
    block: str
    stimulus: str
    method: str
    sha256: str
    content_hash: str
    movie_end: str | None
    done: str | None
    repetition: int = 1  # the movie's showing to the participant (protocol repeats)


def response_columns(participant_columns: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The responses tables' columns: the tidy format's, the protocol's other participant columns, then
    `EXTRA_COLUMNS`."""
    known = [c.name for c in COLUMNS]
    extra = [c for c in participant_columns if c not in known]
    return tuple(dict.fromkeys([*REQUIRED, *known[len(REQUIRED) :], *extra, *EXTRA_COLUMNS]))


def create_schema(con: sqlite3.Connection, columns: tuple[str, ...]) -> None:
    """Create the session database's tables on `con`, or bring an older database's up to date: added columns, an
    answer key with ``repetition``, the schema version."""
    con.executescript(_TABLES)
    write_version(con)
    con.execute("INSERT OR IGNORE INTO meta VALUES ('schema', ?)", (SCHEMA_VERSION,))
    for table, added in ADDED_COLUMNS.items():
        have = {r[1] for r in con.execute(f"PRAGMA table_info({table})")}
        for col, kind in added.items():
            if col not in have:
                con.execute(f"ALTER TABLE {table} ADD COLUMN {col} {kind}")
    for table in (TABLE, PRACTICE_TABLE):
        con.execute(sqlite_schema(columns).replace(f"EXISTS {TABLE} ", f"EXISTS {table} ", 1))
        have = {r[1] for r in con.execute(f"PRAGMA table_info({table})")}
        for col in columns:
            if col not in have:  # a protocol with more participant fields, or an older database
                con.execute(f'ALTER TABLE {table} ADD COLUMN "{col}" {RESPONSE_DEFAULTS.get(col, "")}')
        indexed = [r[2] for r in con.execute(f"PRAGMA index_info({table}_answer)")]
        if indexed and indexed != list(ANSWER_KEY):  # an older key (without repetition)
            con.execute(f"DROP INDEX {table}_answer")
        key = ", ".join(f'"{c}"' for c in ANSWER_KEY)
        con.execute(f"CREATE UNIQUE INDEX IF NOT EXISTS {table}_answer ON {table} ({key})")
    if "answer_id" not in {r[1] for r in con.execute(f"PRAGMA table_info({HISTORY_TABLE})")}:
        con.execute(f"ALTER TABLE {HISTORY_TABLE} ADD COLUMN answer_id TEXT")  # a history older than the browser's
    # the browser's id of an answer (NULL for the lab's): unique, so that a retried POST is stored once
    con.execute(f"CREATE UNIQUE INDEX IF NOT EXISTS {HISTORY_TABLE}_id ON {HISTORY_TABLE} (answer_id)")
    con.execute("UPDATE meta SET value = ? WHERE key = 'schema'", (SCHEMA_VERSION,))


class SessionDB:
    """One open session database (created on first use).

    Parameters
    ----------
    path : str or Path
        The SQLite file; its folder must exist.
    participant_columns : sequence of str
        The protocol's participant columns (``group``, ``age``, ...) that every response row carries.
    """

    def __init__(self, path: str | Path, participant_columns: tuple[str, ...] = ()):
        self.path = Path(path)
        self.con = connect_sqlite(self.path, "--db", create=True)
        self.columns = response_columns(participant_columns)
        try:
            with sqlite_errors(self.path):
                self.con.execute("PRAGMA journal_mode=WAL")
                self.con.execute("PRAGMA synchronous=FULL")
                self.con.execute("PRAGMA foreign_keys=ON")
            with self._tx() as con:
                read_version(con, self.path)  # a newer format's database is refused before anything changes
                create_schema(con, self.columns)
        except BaseException:
            self.con.close()
            raise

    @contextlib.contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        """One transaction: committed at the end of the block, rolled back on an error, which comes out as one
        InputError naming the database."""
        with sqlite_errors(self.path), self.con:
            yield self.con

    def _rows(self, sql: str, params: tuple = ()) -> list[tuple]:
        with sqlite_errors(self.path):
            return self.con.execute(sql, params).fetchall()

    def close(self) -> None:
        self.con.close()

    # --- participants and sessions ------------------------------------------------------------------------
    def session_of(self, participant: str) -> dict | None:
        """The stored session of a participant id, or None."""
        self.con.row_factory = sqlite3.Row
        try:
            rows = self._rows("SELECT * FROM sessions WHERE participant = ?", (participant,))
        finally:
            self.con.row_factory = None
        return dict(rows[0]) if rows else None

    def protocol_names(self) -> list[str]:
        """The protocol names of the sessions stored (one study: one name)."""
        return [r[0] for r in self._rows("SELECT DISTINCT protocol_name FROM sessions ORDER BY session")]

    def participant_info(self, participant: str) -> dict[str, str]:
        return json.loads(self._rows("SELECT info FROM participants WHERE participant = ?", (participant,))[0][0])

    def is_simulated(self, participant: str) -> bool:
        return self._rows("SELECT simulated FROM participants WHERE participant = ?", (participant,))[0][0] == "yes"

    def create_session(self, participant: str, info: dict[str, str], simulated: bool, session: dict, trials) -> int:
        """Store the participant, the session and its whole trial list in one transaction; the session id.

        Raises
        ------
        InputError
            When the participant already has a session (another process created it since it was looked up).
        """
        rows = [
            (t.seq, t.trial, int(t.practice), t.block, t.stimulus.id, t.stimulus.method, str(t.stimulus.path),
             t.stimulus.sha256, t.stimulus.content_hash, session["manifest_hash"], t.repetition)
            for t in trials
        ]  # fmt: skip
        with sqlite_errors(self.path):
            try:
                with self.con as con:
                    con.execute(
                        "INSERT INTO participants VALUES (?, ?, ?, ?)",
                        (participant, json.dumps(info, ensure_ascii=False), "yes" if simulated else "no", now()),
                    )
                    cur = con.execute(
                        f"INSERT INTO sessions ({', '.join(session)}, participant, status, started, runs) "
                        f"VALUES ({', '.join('?' * len(session))}, ?, 'running', ?, 1)",
                        (*session.values(), participant, now()),
                    )
                    sid = cur.lastrowid
                    con.executemany(
                        "INSERT INTO trials (session, seq, trial, practice, block, stimulus, method, file, sha256, "
                        "content_hash, manifest_hash, repetition) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                        [(sid, *r) for r in rows],
                    )
            except sqlite3.IntegrityError as exc:
                if "participants.participant" not in str(exc):
                    raise
                raise InputError(
                    "--participant",
                    None,
                    f"participant {participant!r} already has a session in {str(self.path)!r} (another session "
                    "process created it just now); choose a new id, or continue that session with --resume",
                ) from None
        return sid

    def resume_session(self, session: int) -> None:
        with self._tx() as con:
            con.execute("UPDATE sessions SET runs = runs + 1, status = 'running' WHERE session = ?", (session,))

    def end_session(self, session: int, status: str) -> None:
        with self._tx() as con:
            con.execute("UPDATE sessions SET status = ?, ended = ? WHERE session = ?", (status, now(), session))

    def set_environment(self, session: int, environment: dict) -> None:
        """Store the environment of the session's latest run (`experiment.environment.describe`); each run's is
        also kept as an ``environment`` event."""
        text = json.dumps(environment, sort_keys=True)
        with self._tx() as con:
            con.execute("UPDATE sessions SET environment = ? WHERE session = ?", (text, session))
            con.execute(
                "INSERT INTO events (session, time, kind, detail) VALUES (?, ?, 'environment', ?)",
                (session, now(), text),
            )

    def event(self, session: int, kind: str, detail: str = "", seq: int | None = None) -> None:
        """Log what the participant was shown or did (screens, escape, warnings): the session's audit trail."""
        with self._tx() as con:
            con.execute(
                "INSERT INTO events (session, time, seq, kind, detail) VALUES (?, ?, ?, ?, ?)",
                (session, now(), seq, kind, detail),
            )

    # --- trials --------------------------------------------------------------------------------------------
    def trials(self, session: int) -> list[TrialRow]:
        rows = self._rows(
            "SELECT seq, trial, practice, block, stimulus, method, sha256, content_hash, movie_end, done, repetition "
            "FROM trials WHERE session = ? ORDER BY seq",
            (session,),
        )
        return [TrialRow(r[0], r[1], bool(r[2]), *r[3:]) for r in rows]

    def movie_started(self, session: int, seq: int) -> None:
        with self._tx() as con:
            con.execute(
                "UPDATE trials SET showings = showings + 1, movie_start = ? WHERE session = ? AND seq = ?",
                (now(), session, seq),
            )

    def movie_done(self, session: int, seq: int, stats: dict) -> None:
        """Record the end of the movie, its frame statistics (`timing.FrameStats.as_row()`) and ``timing_flag``."""
        sets = ", ".join(f"{k} = ?" for k in stats)
        with self._tx() as con:
            con.execute(
                f"UPDATE trials SET movie_end = ?, {sets} WHERE session = ? AND seq = ?",
                (now(), *stats.values(), session, seq),
            )

    def movie_shown(self, session: int, seq: int, showing_id: str, started: str, stats: dict) -> bool:
        """A browser session's showing of the trial's movie, reported after it ended, in one transaction: the
        showing counted, its start and end, its frame statistics and ``timing_flag`` (`movie_done`'s columns and the
        browser's), the rating page's start, a ``movie`` event. Whether it was stored: the showing id of the trial's
        last showing sent again changes nothing."""
        sets = ", ".join(f"{k} = ?" for k in stats)
        with self._tx() as con:
            last = con.execute("SELECT showing_id FROM trials WHERE session = ? AND seq = ?", (session, seq)).fetchone()
            if last is not None and last[0] == showing_id:
                return False
            at = now()
            con.execute(
                f"UPDATE trials SET showings = showings + 1, movie_start = ?, movie_end = ?, showing_id = ?, "
                f"rating_start = COALESCE(rating_start, ?), {sets} WHERE session = ? AND seq = ?",
                (started, at, showing_id, at, *stats.values(), session, seq),
            )
            con.execute(
                "INSERT INTO events (session, time, seq, kind, detail) "
                "SELECT ?, ?, ?, 'movie', stimulus FROM trials WHERE session = ? AND seq = ?",
                (session, at, seq, session, seq),
            )
        return True

    def showing_of(self, session: int, seq: int) -> str | None:
        """The browser's id of the trial's last showing (`movie_shown`), or None."""
        rows = self._rows("SELECT showing_id FROM trials WHERE session = ? AND seq = ?", (session, seq))
        return rows[0][0] if rows else None

    def begin_run(self, session: int, run_id: str, environment: dict) -> bool:
        """A browser session's page load (a run: ``web-run`` event with the page's run id), its environment stored
        as `set_environment` does, the session running again; runs counted from the second page load on (the first
        is the run `create_session` counted). Whether it was stored: a run id sent again changes nothing."""
        text = json.dumps(environment, sort_keys=True)
        with self._tx() as con:
            runs = [r[0] for r in con.execute(
                "SELECT detail FROM events WHERE session = ? AND kind = 'web-run'", (session,)
            )]  # fmt: skip
            if run_id in runs:
                return False
            at = now()
            con.execute(
                "UPDATE sessions SET runs = runs + ?, status = 'running', environment = ? WHERE session = ?",
                (1 if runs else 0, text, session),
            )
            con.executemany(
                "INSERT INTO events (session, time, kind, detail) VALUES (?, ?, ?, ?)",
                [(session, at, "web-run", run_id), (session, at, "environment", text)],
            )
        return True

    def timing(self, session: int) -> list[tuple]:
        """The movie timing of the session's shown trials: (seq, stimulus, intended_s, duration_s, timing_flag)."""
        return self._rows(
            "SELECT seq, stimulus, intended_s, duration_s, timing_flag FROM trials "
            "WHERE session = ? AND movie_end IS NOT NULL AND intended_s IS NOT NULL ORDER BY seq",
            (session,),
        )

    def rating_shown(self, session: int, seq: int) -> None:
        with self._tx() as con:
            con.execute(
                "UPDATE trials SET rating_start = COALESCE(rating_start, ?) WHERE session = ? AND seq = ?",
                (now(), session, seq),
            )

    def trial_done(self, session: int, seq: int) -> None:
        with self._tx() as con:
            con.execute("UPDATE trials SET done = ? WHERE session = ? AND seq = ?", (now(), session, seq))

    # --- answers -------------------------------------------------------------------------------------------
    def answer(
        self,
        base: dict[str, Any],
        part: str,
        scale: str,
        value: int | None,
        rt_s: float | None,
        text: str | None,
        answer_id: str | None = None,
    ) -> bool:
        """Insert or update one answer (a rating, or the free report typed so far) and append it to the answer
        history, in one transaction: the responses table holds the last answer, the history every one. Whether it
        was stored: an `answer_id` (the browser's) already in the history is the same answer sent again, and
        nothing changes.

        base: the row's participant, participant columns, block, trial, stimulus, repetition, method, session and
        ``practice`` (True sends it to the practice table).
        """
        row = {"repetition": 1, **{k: v for k, v in base.items() if k != "practice"}}
        row.update(part=part, scale=scale, value=value, rt_s=rt_s, text=text, answered_at=now())
        table = PRACTICE_TABLE if base["practice"] else TABLE
        cols = ", ".join(f'"{c}"' for c in row)
        key = ", ".join(f'"{c}"' for c in ANSWER_KEY)
        updates = ", ".join(f'"{c}" = excluded."{c}"' for c in ("trial", "value", "rt_s", "text", "answered_at"))
        history = ("session", "block", "stimulus", "repetition", "part", "scale", "value", "text", "rt_s")
        with self._tx() as con:
            if answer_id is not None and self.answer_session(answer_id) is not None:
                return False
            con.execute(
                f"INSERT INTO {table} ({cols}) VALUES ({', '.join('?' * len(row))}) "
                f"ON CONFLICT ({key}) DO UPDATE SET {updates}",
                tuple(row.values()),
            )
            con.execute(
                f"INSERT INTO {HISTORY_TABLE} (practice, answered_at, answer_id, {', '.join(history)}) "
                f"VALUES (?, ?, ?, {', '.join('?' * len(history))})",
                (int(bool(base["practice"])), row["answered_at"], answer_id, *(row[c] for c in history)),
            )
        return True

    def answer_session(self, answer_id: str) -> int | None:
        """The session of the answer the browser sent with this id, or None when none was stored."""
        rows = self._rows(f"SELECT session FROM {HISTORY_TABLE} WHERE answer_id = ?", (answer_id,))
        return rows[0][0] if rows else None

    def answers(self, session: int, trial: TrialRow) -> dict[tuple[str, str], tuple]:
        """The stored answers of one showing: (scale, part) -> (value, text)."""
        table = PRACTICE_TABLE if trial.practice else TABLE
        rows = self._rows(
            f"SELECT scale, part, value, text FROM {table} "
            "WHERE session = ? AND block = ? AND stimulus = ? AND repetition = ?",
            (session, trial.block, trial.stimulus, trial.repetition),
        )
        return {(r[0], r[1]): (r[2], r[3]) for r in rows}
