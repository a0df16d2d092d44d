"""`morphlab session status`: the participants of session databases, their sessions' state and flagged trials.

Per database a header line (its sessions, their states, the flagged trials), then one line per session:
participant, session number, state (running, completed, escaped, stopped), runs, trials done of all (practice
included), marks (test, simulated), the number of trials whose movie timing is flagged, when it began and its last
activity (the latest event, answer or end), and below it each flagged trial (seq, stimulus, why). ``--csv`` gives
one row per session instead (formula-safe text cells), for a spreadsheet.

Every database is opened read-only and read whole before anything is printed: a folder, a text file, a truncated
or corrupt database, one that is no session database, or one of an older morphlab (schema 1) is one InputError
naming it. Nothing is written anywhere; killed at any moment, the command leaves every file as it was.
"""

from __future__ import annotations

import csv as csvlib
import io
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path

from morphlab.errors import InputError
from morphlab.experiment.database import SCHEMA_VERSION
from morphlab.experiment.export import STATES, check_database, read_sessions, stamp
from morphlab.output import connect_sqlite, spreadsheet_safe, sqlite_errors

CSV_COLUMNS = ("db", "participant", "session", "status", "runs", "trials_done", "trials", "test", "simulated",
               "flagged", "flagged_trials", "started", "last_activity")  # fmt: skip
TABLE_COLUMNS = ("participant", "session", "state", "runs", "trials", "marks", "flagged", "started", "last activity")
RIGHT = {"session", "runs", "trials", "flagged"}  # numbers: aligned right


def status(dbs: str | Path | Iterable[str | Path], csv: bool = False) -> str:
    """The status of the sessions of one or several databases, as text (a table, or CSV with ``csv``).

    Parameters
    ----------
    dbs : str or Path, or a list of them
        Session databases (opened read-only).
    csv : bool
        One CSV row per session (with a ``db`` column) instead of a table per database.

    Returns
    -------
    str
        The text to print.

    Raises
    ------
    InputError
        For the first database that cannot be read: not found, a folder, not SQLite, truncated or corrupt, not a
        session database, or a session database of an older schema.
    """
    paths = [Path(dbs)] if isinstance(dbs, (str, Path)) else [Path(p) for p in dbs]
    if not paths:
        raise InputError("DB", None, "expected at least one session database, found none")
    found = [(p, _read(p)) for p in paths]
    return _csv(found) if csv else "\n".join(_table(p, sessions) for p, sessions in found)


def _read(path: Path) -> list[dict]:
    """The sessions of one database (`export.read_sessions`), checked to be a session database of this schema."""
    con = connect_sqlite(path, "DB", readonly=True)
    try:
        with sqlite_errors(path):
            tables = check_database(con, path)
            row = con.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone() if "meta" in tables else None
            schema = "1" if row is None else str(row[0])
            if schema != SCHEMA_VERSION:
                raise InputError(
                    path,
                    None,
                    f"a session database of schema {schema}, expected schema {SCHEMA_VERSION} (written by "
                    f"{'an older' if schema < SCHEMA_VERSION else 'a newer'} morphlab): 'morphlab session export' "
                    "reads it; any 'morphlab session run' with this --db upgrades it",
                )
            return read_sessions(con, tables)
    finally:
        con.close()


def _marks(s: dict) -> list[str]:
    return [m for m, on in (("test", bool(s["test"])), ("simulated", s["simulated"] == "yes")) if on]


def _flags(s: dict) -> list[str]:
    return [f"seq {seq} {stimulus}: {why}" for seq, stimulus, why in s["flagged"]]


def _shown(value) -> str:
    """A cell of the table: control characters (a line break, a terminal escape) written as escapes."""
    text = "" if value is None else str(value)
    return "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in text)


def _table(path: Path, sessions: list[dict]) -> str:
    """A database's header line, its sessions' lines and each flagged trial below its session."""
    if not sessions:
        return f"{_shown(path)}: no sessions\n"
    states = Counter(str(s["status"]) for s in sessions)
    order = sorted(states, key=lambda k: (STATES.index(k) if k in STATES else len(STATES), k))
    counts = ", ".join(f"{states[k]} {k}" for k in order)
    studies = ", ".join(repr(n) for n in dict.fromkeys(s["protocol_name"] for s in sessions))
    flagged = sum(len(s["flagged"]) for s in sessions)
    head = f"{_shown(path)}: {len(sessions)} session(s) of {_shown(studies)}: {counts}; {flagged} flagged trial(s)"
    rows = [
        [s["participant"], s["session"], s["status"], s["runs"], f"{s['trials_done']}/{s['trials']}",
         " ".join(_marks(s)), len(s["flagged"]), stamp(s["started"]), stamp(s["last_activity"])]
        for s in sessions
    ]  # fmt: skip
    table: list[Sequence[object]] = [TABLE_COLUMNS, *rows]  # the header, then the sessions
    cells = [[_shown(v) for v in r] for r in table]
    width = [max(len(r[i]) for r in cells) for i in range(len(TABLE_COLUMNS))]
    lines = [head]
    for k, r in enumerate(cells):
        line = "  ".join(
            c.rjust(w) if TABLE_COLUMNS[i] in RIGHT else c.ljust(w)
            for i, (c, w) in enumerate(zip(r, width, strict=True))
        )
        lines.append(f"  {line.rstrip()}")
        if k:
            lines += [f"      flagged: {_shown(f)}" for f in _flags(sessions[k - 1])]
    return "\n".join(lines) + "\n"


def _csv(found: list[tuple[Path, list[dict]]]) -> str:
    out = io.StringIO()
    writer = csvlib.writer(out, lineterminator="\r\n")
    writer.writerow(CSV_COLUMNS)
    for path, sessions in found:
        for s in sessions:
            row = [str(path), s["participant"], s["session"], s["status"], s["runs"], s["trials_done"], s["trials"],
                   "yes" if s["test"] else "no", s["simulated"], len(s["flagged"]), " | ".join(_flags(s)),
                   stamp(s["started"]), stamp(s["last_activity"])]  # fmt: skip
            writer.writerow(["" if v is None else spreadsheet_safe(v) for v in row])
    return out.getvalue()
