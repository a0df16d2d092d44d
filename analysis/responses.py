"""Reading and writing the responses record for analysis: CSV or SQLite in, a checked and typed DataFrame out.

The record itself (its columns, keys, scale and format version) is the contract of `morphlab.responses`, which the
session writes; this module reads it the way the analysis needs it: `read_responses` (every bad cell reported as an
InputError naming the CSV line or SQLite rowid, the column, what was expected and what was found; an SQLite file of
a format version this morphlab does not read refused), `write_responses`, the rating and free-report rows, and
what a session database adds (`protocol_note`, `timing_flags`).
"""

from __future__ import annotations

import contextlib
import sqlite3
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd

from morphlab.analysis.csvfile import check_input, numbers, read_cells, stripped
from morphlab.errors import InputError
from morphlab.output import connect_sqlite, sqlite_errors, write_bytes, write_text
from morphlab.responses import (
    ANSWER_KEY,
    COLUMNS,
    FLAGS,
    FREE_REPORT,
    PARTICIPANT_FIELDS,
    REQUIRED,
    SCALE_POINTS,
    SQLITE_SUFFIXES,
    STIMULUS_FIELDS,
    TABLE,
    read_version,
    sqlite_schema,
    write_version,
)


def read_responses(path: str | Path) -> pd.DataFrame:
    """Read and check tidy responses from a CSV file or an SQLite database (table 'responses').

    Parameters
    ----------
    path : str or Path
        .csv (UTF-8; the leniency of csvfile.py), or .db / .sqlite / .sqlite3.

    Returns
    -------
    DataFrame
        Typed responses (see `check_responses`); every bad cell is an InputError naming the line or row, and so
        is an SQLite file of a format version this morphlab does not read (`morphlab.responses.read_version`).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from morphlab.analysis.simulate import simulate_study
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = write_responses(simulate_study(seed=1).responses, pathlib.Path(tmp) / "r.csv")
    ...     data = read_responses(path)
    >>> len(data), data["participant"].nunique()
    (1197, 19)
    """
    path = Path(path)
    if path.suffix.lower() in SQLITE_SUFFIXES:
        check_input(path, "response database")
        raw, where = _read_sqlite(path)
        return check_responses(raw, path, where)
    cells = read_cells(path, "response file", REQUIRED)
    return check_responses(cells.frame, path, cells.where, decimal=cells.decimal)


def write_responses(frame: pd.DataFrame, path: str | Path) -> Path:
    """Write tidy responses as CSV or (by suffix .db / .sqlite / .sqlite3) SQLite, atomically.

    Parameters
    ----------
    frame : DataFrame
        Tidy responses; the format's columns first, in its order, then any others.
    path : str or Path
        The file; text is written verbatim (this is data: no spreadsheet escaping), so that
        `read_responses` gives it back exactly. An SQLite file carries the format version
        (`morphlab.responses.write_version`).

    Returns
    -------
    Path
        The path written.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from morphlab.analysis.simulate import simulate_study
    >>> data = simulate_study(seed=1).responses
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     back = read_responses(write_responses(data, pathlib.Path(tmp) / "r.db"))
    >>> back["text"].equals(data["text"]), len(back)
    (True, 1197)
    """
    path = Path(path)
    known = [c.name for c in COLUMNS if c.name in frame.columns]
    frame = frame[known + [c for c in frame.columns if c not in known]]
    if path.suffix.lower() in SQLITE_SUFFIXES:
        with contextlib.closing(sqlite3.connect(":memory:")) as con:  # built in memory, written atomically
            write_version(con)
            con.execute(sqlite_schema(list(frame.columns)))
            cols = ", ".join(f'"{c}"' for c in frame.columns)
            marks = ", ".join("?" * frame.shape[1])
            rows = frame.astype(object).where(frame.notna(), None).itertuples(index=False, name=None)
            con.executemany(f"INSERT INTO {TABLE} ({cols}) VALUES ({marks})", rows)
            con.commit()
            write_bytes(path, con.serialize())
    else:
        write_text(path, frame.to_csv(index=False, float_format="%.10g"))
    return path


def is_simulated(frame: pd.DataFrame) -> bool:
    """True when any row is marked as coming from simulated observers."""
    return "simulated" in frame.columns and bool((frame["simulated"] == "yes").any())


def ratings(frame: pd.DataFrame) -> pd.DataFrame:
    """The rating rows (every scale but free reports)."""
    return frame[frame["scale"] != FREE_REPORT]


def free_reports(frame: pd.DataFrame) -> pd.DataFrame:
    """The free-report rows."""
    return frame[frame["scale"] == FREE_REPORT]


# --- reading -------------------------------------------------------------------------------


@contextlib.contextmanager
def _database(path: Path) -> Iterator[sqlite3.Connection]:
    """A response database opened read-only by its path (``%41`` or ``#`` in it are plain characters); SQLite
    errors inside the block as one InputError naming the file."""
    con = connect_sqlite(path, "--data", readonly=True)
    try:
        with sqlite_errors(path):
            yield con
    finally:
        con.close()


def _read_sqlite(path: Path) -> tuple[pd.DataFrame, np.ndarray]:
    with _database(path) as con:
        read_version(con, path)  # a major version this morphlab does not read is refused before any row
        tables = [r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")]
        if TABLE not in tables:
            raise InputError(path, None, f"expected a table '{TABLE}', found tables: {', '.join(tables) or 'none'}")
        cur = con.execute(f"SELECT rowid AS _rowid_, * FROM {TABLE}")
        frame = pd.DataFrame(cur.fetchall(), columns=[d[0] for d in cur.description], dtype=object)
    where = np.array([f"row {r}" for r in frame.pop("_rowid_")], dtype=object)
    optional = [c for c in frame.columns if c not in REQUIRED]
    frame = frame.drop(columns=[c for c in optional if frame[c].isna().all()])  # NULL column = absent
    # SQLite gives typed values; validate strings like the CSV path so both behave the same (whole floats
    # as integers where exact, so that 4.0 reads as 4 and 1e300 stays short in a message).
    text = frame.map(
        lambda v: (
            ""
            if v is None or (isinstance(v, float) and np.isnan(v))
            else (str(int(v)) if isinstance(v, float) and v.is_integer() and abs(v) < 2**53 else str(v))
        )
    )
    return text, where


def protocol_note(path: str | Path) -> str | None:
    """For a session database whose sessions ran under more than one protocol (analysed together), a note
    naming each protocol and its number of sessions; None otherwise (one protocol, no sessions table, CSV)."""
    path = Path(path)
    if path.suffix.lower() not in SQLITE_SUFFIXES:
        return None
    with _database(path) as con:
        columns = {r[1] for r in con.execute("PRAGMA table_info(sessions)")}
        if not {"protocol_name", "protocol_sha256"} <= columns:
            return None
        found = con.execute(
            "SELECT protocol_name, protocol_sha256, COUNT(*) FROM sessions GROUP BY 1, 2 ORDER BY 3 DESC, 1, 2"
        ).fetchall()
    if len(found) < 2:
        return None
    shown = "; ".join(f"{name!r} (sha256 {str(sha)[:12]}): {n} session(s)" for name, sha, n in found)
    return f"{path}: its sessions ran under {len(found)} different protocols, analysed together: {shown}"


TIMING_FLAGS = ("participant", "block", "stimulus", "repetition", "trial", "flag")  # columns of `timing_flags`


def timing_flags(path: str | Path) -> pd.DataFrame | None:
    """The rated movie showings of a session database whose timing was flagged (``trials.timing_flag`` set: the
    movie's duration or dropped frames were off), in session order; None for a database without movie timing
    (no trials and sessions tables, or trials made before timing_flag). Practice showings are not listed: their
    answers never enter an analysis.

    Returns
    -------
    DataFrame or None
        Columns `TIMING_FLAGS`: participant, block, stimulus, repetition (1 in a database made before repeated
        showings), trial, flag (the reason, as the session recorded it).
    """
    with _database(Path(path)) as con:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {"trials", "sessions"} <= tables:
            return None
        have = {r[1] for r in con.execute("PRAGMA table_info(trials)")}
        if "timing_flag" not in have:
            return None
        needed = {
            "trials": ("session", "practice", "block", "stimulus", "trial"),
            "sessions": ("session", "participant"),
        }
        for table, columns in needed.items():
            found = have if table == "trials" else {r[1] for r in con.execute("PRAGMA table_info(sessions)")}
            missing = [c for c in columns if c not in found]
            if missing:
                raise InputError(path, f"table {table}", f"expected the column(s) {', '.join(missing)}")
        repetition = "t.repetition" if "repetition" in have else "1"
        rows = con.execute(
            f"SELECT s.participant, t.block, t.stimulus, CAST(COALESCE({repetition}, 1) AS INTEGER), "
            "CAST(t.trial AS INTEGER), t.timing_flag "
            "FROM trials t JOIN sessions s ON s.session = t.session "
            "WHERE t.practice = 0 AND t.timing_flag IS NOT NULL AND TRIM(t.timing_flag) != '' "
            "ORDER BY t.session, t.seq"
        ).fetchall()
    frame = pd.DataFrame(rows, columns=list(TIMING_FLAGS), dtype=object)
    for col in ("participant", "block", "stimulus", "flag"):
        frame[col] = frame[col].astype(str)
    frame["repetition"] = frame["repetition"].astype("int64")
    frame["trial"] = pd.array(list(frame["trial"]), dtype="Int64")
    return frame


# --- validation ----------------------------------------------------------------------------


def check_responses(
    raw: pd.DataFrame, source: str | Path, where: np.ndarray | None = None, decimal: str = "."
) -> pd.DataFrame:
    """Check tidy responses (cells as strings or typed) and return them typed.

    Parameters
    ----------
    raw : DataFrame
        The responses, one row per answer.
    source : str or Path
        Names the data in messages.
    where : ndarray of str, optional
        Names row i for messages ("line 7"); default: CSV line numbers (header = line 1).
    decimal : str
        Decimal separator of number cells ("," for German semicolon CSV files).

    Returns
    -------
    DataFrame
        str columns as str (surrounding spaces removed, but free-report text kept as written), trial/age as
        Int64, value and rt_s as float (NaN when empty).

    Examples
    --------
    >>> import pandas as pd
    >>> row = dict(participant="P1", group="naive", block="kata", trial="1", stimulus="kata_pca", method="pca",
    ...            part="whole", scale="naturalness", value="4", rt_s="", text="")
    >>> check_responses(pd.DataFrame([row]), "example")["value"].tolist()
    [4.0]
    >>> check_responses(pd.DataFrame([row | {"value": "7"}]), "example")
    Traceback (most recent call last):
    ...
    morphlab.errors.InputError: example, line 2, column 'value': expected an integer rating 1..5, found '7'
    """
    where = np.array([f"line {i + 2}" for i in range(len(raw))], dtype=object) if where is None else where
    missing = [c for c in REQUIRED if c not in raw.columns]
    if missing:
        raise InputError(
            source,
            "header",
            f"missing column(s) {', '.join(missing)}; expected at least "
            f"{', '.join(REQUIRED)}; found {', '.join(map(str, raw.columns))}" + _header_hint(raw, missing),
        )
    if raw.empty:
        raise InputError(source, None, "no response rows after the header")
    raw = raw.reset_index(drop=True).astype(object)
    text = raw.where(raw.notna(), "").astype(str)
    cells = stripped(text)
    out = cells.copy()
    is_free = cells["scale"] == FREE_REPORT
    for col in COLUMNS:
        if col.name not in cells.columns:
            continue
        s = cells[col.name]
        if col.kind == "str":
            _fail_where(source, where, (s == "") & col.required, col.name, "a non-empty value", s)
        elif col.kind == "int":
            num = numbers(s, decimal)
            empty = (s == "") & (not col.required)
            _fail_where(
                source,
                where,
                ~((num % 1 == 0) & (num >= col.low)) & ~empty,
                col.name,
                f"a whole number >= {col.low}",
                s,
            )
            _fail_where(source, where, (num > col.high) & ~empty, col.name, f"a whole number <= {col.high:,}", s)
            out[col.name] = num.astype("Int64")
        elif col.kind == "rating":
            num = numbers(s, decimal)
            good = (num % 1 == 0) & (num >= 1) & (num <= SCALE_POINTS)
            _fail_where(source, where, ~is_free & ~good, col.name, f"an integer rating 1..{SCALE_POINTS}", s)
            _fail_where(
                source,
                where,
                is_free & (s != ""),
                col.name,
                f"an empty value on a {FREE_REPORT} row (the report goes in 'text')",
                s,
            )
            out[col.name] = num
        elif col.kind == "seconds":
            num = numbers(s, decimal)
            _fail_where(
                source,
                where,
                (s != "") & ~(np.isfinite(num) & (num >= 0)),
                col.name,
                "a response time in seconds >= 0, or empty",
                s,
            )
            out[col.name] = num
        elif col.kind == "flag":
            _fail_where(
                source,
                where,
                ~s.isin(FLAGS) & ~((s == "") & (col.name in ("simulated", "test"))),
                col.name,
                " or ".join(FLAGS),
                s,
            )
        elif col.kind == "text":
            _fail_where(
                source,
                where,
                ~is_free & (s != ""),
                col.name,
                f"empty text on a rating row (text belongs to {FREE_REPORT} rows)",
                s,
            )
            out[col.name] = text[col.name]
    _check_constant(source, where, cells, "participant", [c for c in PARTICIPANT_FIELDS if c in cells.columns])
    _check_constant(source, where, cells, ["block", "stimulus"], list(STIMULUS_FIELDS))
    _check_duplicates(source, where, cells[~is_free])
    return out


def _header_hint(raw: pd.DataFrame, missing: list[str]) -> str:
    """Columns named with other capitals or spaces (the names are case-sensitive)."""
    found = {str(c).strip().casefold(): str(c) for c in raw.columns}
    near = [f"{found[m.casefold()]!r} for {m!r}" for m in missing if m.casefold() in found]
    return f" (column names are case-sensitive: found {', '.join(near)})" if near else ""


def _fail_where(source, where, bad: pd.Series, column: str, expected: str, found: pd.Series) -> None:
    """Raise for the first bad row, naming how many more rows share the problem."""
    hit = np.asarray(bad, dtype=bool)
    if not hit.any():
        return
    idx = np.flatnonzero(hit)
    first = idx[0]
    more = ""
    if len(idx) > 1:
        shown = ", ".join(str(w) for w in where[idx[1:6]])
        more = f" ({len(idx) - 1} more row(s) like this: {shown}{', ...' if len(idx) > 6 else ''})"
    raise InputError(
        source, f"{where[first]}, column '{column}'", f"expected {expected}, found {found.iloc[first]!r}{more}"
    )


def _check_constant(source, where, cells: pd.DataFrame, key, fields: list[str]) -> None:
    """Each field must take one value per key (e.g. one group per participant)."""
    key = [key] if isinstance(key, str) else key
    groups = [cells[k] for k in key]
    first_pos = pd.Series(cells.index, index=cells.index).groupby(groups).transform("first")
    for f in fields:
        first_value = cells[f].groupby(groups).transform("first")
        bad = np.flatnonzero((cells[f] != first_value).to_numpy())
        if len(bad):
            j = bad[0]
            label = "/".join(cells.loc[j, key])
            raise InputError(
                source,
                f"{where[j]}, column '{f}'",
                f"expected one {f} per {' + '.join(key)} ({label!r}): {where[first_pos[j]]} "
                f"has {first_value[j]!r}, found {cells.loc[j, f]!r}",
            )


def _check_duplicates(source, where, cells: pd.DataFrame) -> None:
    """One rating per answer key (without a repetition column: one showing each); cells keeps the positional
    index of the full table."""
    key = [c for c in ANSWER_KEY if c in cells.columns]
    dup = cells.duplicated(key, keep=False)
    if dup.any():
        first = cells.loc[dup, key].iloc[0]
        same = cells.index[(cells[key] == first).all(axis=1)]
        raise InputError(
            source,
            f"{where[same[1]]}, columns {', '.join(key)}",
            f"expected one rating per {', '.join(key[:-1])} and {key[-1]}; found "
            f"{'/'.join(first.astype(str))} again (first at {where[same[0]]})",
        )
