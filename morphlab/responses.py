"""The responses contract: the tidy record of answers that the session writes and the analysis reads.

One row per answer, with the columns of `COLUMNS` (specified for users in analysis/README.md): the session's
database holds them in its table `TABLE` (`sqlite_schema`), `session export` and `analysis.responses` write them
as CSV, and ``morphlab analyze`` reads either (`morphlab.analysis.responses.read_responses` checks every cell
against `COLUMNS`). An answer is one per `ANSWER_KEY`; a rating is an integer 1..`SCALE_POINTS`; a free report
has the scale `FREE_REPORT`, no value, and its text.

The record's format is `FORMAT` (``morphlab.responses/1``, `morphlab.versions`). An SQLite file carries it in its
``meta`` table under `FORMAT_KEY` (`write_version`); `read_version` reads it back, and refuses a major version this
morphlab does not read. A CSV file carries no version: it is read as version 1 (the format of analysis/README.md),
and so is a database made before the version was stored.

This module imports nothing but the standard library and morphlab's errors and versions: the session (lab and
browser), the analysis and the study-file schema all import it, and none of them imports another for it.
"""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass
from pathlib import Path

from morphlab import versions
from morphlab.versions import Version

NAME = "morphlab.responses"
VERSION = Version(1, 0)
MAJORS = (1,)  # the major versions a reader reads
FORMAT = versions.tag(NAME, VERSION)
META_TABLE = "meta"  # key/value table of an SQLite file (the session database's, shared with its schema version)
FORMAT_KEY = "responses_format"  # the key of FORMAT in META_TABLE

FREE_REPORT = "free_report"  # the scale of free-text rows (value empty, text holds the report)
SCALE_POINTS = 5  # ratings are integers 1..SCALE_POINTS
TABLE = "responses"  # SQLite table name
SQLITE_SUFFIXES = (".db", ".sqlite", ".sqlite3")  # a responses file with one of these is SQLite, else CSV
MAX_TRIAL = 1_000_000  # no session shows more movies; bounds keep typed columns within int64
MAX_AGE = 150


@dataclass(frozen=True)
class Column:
    """One column of the record: its name, kind, whether every file has it, and its meaning."""

    name: str
    kind: str  # "str" (non-empty text), "text" (may be empty), "int", "rating", "seconds", "flag"
    required: bool
    doc: str
    low: int = 0  # smallest allowed value of an "int" column
    high: int = 2**53  # largest allowed value of an "int" column (default: the largest exact in a float)


COLUMNS: tuple[Column, ...] = (
    Column("participant", "str", True, "participant id"),
    Column("group", "str", True, "observer group, e.g. naive / expert (constant per participant)"),
    Column("block", "str", True, "set of movies, e.g. kata / locomotion"),
    Column("trial", "int", True, "presentation position in the session, 1-based", low=1, high=MAX_TRIAL),
    Column("stimulus", "str", True, "stimulus id (as in the stimulus manifest)"),
    Column("method", "str", True, "animation method of the stimulus, or 'prototype' (constant per stimulus)"),
    Column("part", "str", True, "part of the movie rated: whole, beginning or end"),
    Column("scale", "str", True, f"rating scale, e.g. naturalness, skill, speed; '{FREE_REPORT}' for free text"),
    Column("value", "rating", True, f"integer rating 1..{SCALE_POINTS}; empty for free reports"),
    Column("rt_s", "seconds", True, "response time in seconds from the rating prompt; empty if not measured"),
    Column("text", "text", True, "free-report text; empty for ratings"),
    Column("age", "int", False, "participant age in years (constant per participant)", high=MAX_AGE),
    Column("sex", "str", False, "participant sex as reported (constant per participant)"),
    Column("martial_arts", "flag", False, "participant has >= 1 year of martial-arts training: yes / no"),
    Column("simulated", "flag", False, "yes on every row of simulated observers (the report labels them)"),
    Column("test", "flag", False, "yes on every row of a session run with --test (analyze leaves them out)"),
    Column(
        "repetition",
        "int",
        False,
        "showing of the movie to the participant, 1-based (protocol repeats)",
        low=1,
        high=MAX_TRIAL,
    ),
)
REQUIRED = tuple(c.name for c in COLUMNS if c.required)
PARTICIPANT_FIELDS = ("group", "age", "sex", "martial_arts", "simulated", "test")  # constant per participant
STIMULUS_FIELDS = ("method",)  # constant per (block, stimulus)
ANSWER_KEY = ("participant", "block", "stimulus", "repetition", "part", "scale")  # one rating per key
FLAGS = ("yes", "no")

_SQL_TYPES = {"int": "INTEGER", "rating": "INTEGER", "seconds": "REAL"}


def sqlite_schema(columns: list[str] | tuple[str, ...] = REQUIRED) -> str:
    """CREATE TABLE statement for the responses table with these columns (names quoted: 'group' is SQL); a column
    that is not one of `COLUMNS` is TEXT."""
    kinds = {c.name: c.kind for c in COLUMNS}
    cols = [f'"{c}" {_SQL_TYPES.get(kinds.get(c, "str"), "TEXT")}' for c in columns]
    return f"CREATE TABLE IF NOT EXISTS {TABLE} ({', '.join(cols)})"


def write_version(con: sqlite3.Connection) -> None:
    """Record `FORMAT` in the database's ``meta`` table (created if missing), in the caller's transaction."""
    con.execute(f"CREATE TABLE IF NOT EXISTS {META_TABLE} (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
    con.execute(f"INSERT OR REPLACE INTO {META_TABLE} VALUES (?, ?)", (FORMAT_KEY, FORMAT))


def read_version(con: sqlite3.Connection, source: str | Path) -> Version:
    """The record's format version in an open SQLite file: what `write_version` stored, or 1.0 for a file without
    it (made before the version was stored, or by another tool).

    Raises
    ------
    InputError
        Naming the file and ``meta.responses_format``: a value that is no version of this format, or a major version
        other than `MAJORS` (the version found and the versions read).
    """
    tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    if META_TABLE not in tables:
        return Version(1, 0)
    columns = {r[1] for r in con.execute(f"PRAGMA table_info({META_TABLE})")}
    if not {"key", "value"} <= columns:  # another tool's table of that name
        return Version(1, 0)
    row = con.execute(f"SELECT value FROM {META_TABLE} WHERE key = ?", (FORMAT_KEY,)).fetchone()
    if row is None:
        return Version(1, 0)
    return versions.check(row[0], name=NAME, majors=MAJORS, source=source, where=f"{META_TABLE}.{FORMAT_KEY}")


__all__ = [
    "ANSWER_KEY",
    "COLUMNS",
    "FLAGS",
    "FORMAT",
    "FORMAT_KEY",
    "FREE_REPORT",
    "MAJORS",
    "MAX_AGE",
    "MAX_TRIAL",
    "META_TABLE",
    "NAME",
    "PARTICIPANT_FIELDS",
    "REQUIRED",
    "SCALE_POINTS",
    "SQLITE_SUFFIXES",
    "STIMULUS_FIELDS",
    "TABLE",
    "VERSION",
    "Column",
    "sqlite_schema",
    "read_version",
    "write_version",
]
