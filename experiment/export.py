"""`morphlab session export`: the database as tidy CSV (one row per answer) and one wide CSV per session.

CSV is written by Python's csv module: UTF-8, a header line, CRLF line ends and RFC 4180 quoting (a field
with a comma, quote or line break is quoted, quotes doubled), so free reports come back exactly as typed.
PsychoPy's ExperimentHandler CSV is not used (it leaves quotes unescaped).
"""

from __future__ import annotations

import csv
import sqlite3
import tomllib
from pathlib import Path

from morphlab.analysis.responses import FREE_REPORT, TABLE
from morphlab.errors import InputError
from morphlab.experiment.database import PRACTICE_TABLE
from morphlab.output import RunFolder

TRIAL_COLUMNS = ("showings", "movie_start", "movie_end", "refresh_hz", "paced", "flips", "dropped", "on_time_share")


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _write(folder: RunFolder, name: str, header: list[str], rows) -> Path:
    with folder.open(name, newline="") as fh:
        out = csv.writer(fh, lineterminator="\r\n")
        out.writerow(header)
        out.writerows([_cell(v) for v in row] for row in rows)
    return folder.folder / name


def export(db_path: str | Path, out: str | Path, force: bool = False) -> list[Path]:
    """Write responses.csv, practice_responses.csv, trials.csv and wide/<participant>.csv.

    Parameters
    ----------
    db_path : str or Path
        A session database.
    out : str or Path
        Output folder (a new one, or one of an earlier export; ``force`` replaces other files).

    Returns
    -------
    list of Path
        The files written.
    """
    db_path = Path(db_path)
    if not db_path.is_file():
        raise InputError(db_path, None, "session database not found")
    con = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True)
    try:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not {TABLE, "sessions", "trials"} <= tables:
            raise InputError(db_path, None, "not a session database (expected tables responses, sessions, trials)")
        written = []
        with RunFolder(out, "session-export", force=force) as folder:
            for table in (TABLE, PRACTICE_TABLE):
                cur = con.execute(f"SELECT * FROM {table} ORDER BY session, trial, rowid")
                written.append(_write(folder, f"{table}.csv", [d[0] for d in cur.description], cur.fetchall()))
            cur = con.execute("SELECT * FROM trials ORDER BY session, seq")
            written.append(_write(folder, "trials.csv", [d[0] for d in cur.description], cur.fetchall()))
            for sid, participant, text in con.execute("SELECT session, participant, protocol_text FROM sessions"):
                written.append(_wide(con, folder, sid, participant, tomllib.loads(text)))
        return written
    finally:
        con.close()


def _wide(con: sqlite3.Connection, folder: RunFolder, sid: int, participant: str, protocol: dict) -> Path:
    """One row per rated movie: participant fields, the trial, each scale's value and rt, the report, timing."""
    fields = [f.get("column", f["name"]) for f in protocol.get("participant", {}).get("fields", [])]
    answers = [(s["scale"], s.get("part", "whole")) for b in protocol["blocks"] for s in b["scales"]]
    answers = list(dict.fromkeys(answers)) + [(FREE_REPORT, "whole")]
    names = [scale if part == "whole" else f"{scale}_{part}" for scale, part in answers]
    header = ["participant", *fields, "simulated", "trial", "block", "stimulus", "method"]
    header += [c for n in names for c in (n, f"{n}_rt_s")] + list(TRIAL_COLUMNS)
    cols = ", ".join(f'"{c}"' for c in ["participant", *fields, "simulated"])
    first = con.execute(f"SELECT {cols} FROM {TABLE} WHERE session = ? LIMIT 1", (sid,)).fetchone()
    person = list(first) if first else [participant] + [None] * (len(fields) + 1)
    rows = []
    trials = con.execute(
        f"SELECT trial, block, stimulus, method, {', '.join(TRIAL_COLUMNS)} FROM trials "
        "WHERE session = ? AND practice = 0 ORDER BY trial",
        (sid,),
    ).fetchall()
    for trial, block, stimulus, method, *timing in trials:
        got = {
            (scale, part): (text if scale == FREE_REPORT else value, rt)
            for scale, part, value, text, rt in con.execute(
                f"SELECT scale, part, value, text, rt_s FROM {TABLE} WHERE session = ? AND block = ? AND stimulus = ?",
                (sid, block, stimulus),
            )
        }
        cells = [c for key in answers for c in got.get(key, (None, None))]
        rows.append([*person, trial, block, stimulus, method, *cells, *timing])
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in participant)
    return _write(folder, f"wide/{safe}.csv", header, rows)
