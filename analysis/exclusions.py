"""What `morphlab analyze` reads and what it leaves out before the analyses.

Reading (`read_data`): every response file given (CSV or session database, `responses.read_responses`) is read
and checked on its own, then the files are analysed together. A participant found in two files is refused
(different participants per lab computer is the normal case; one session on two computers is merged with
``morphlab session merge`` first), and so is a file given twice. Each file's flagged movie showings are read:
a session database's trials table (``trials.timing_flag``: the movie's duration or dropped frames were off), or
the ``timing_flag`` column of a response file that has one; a file with neither has no movie timing.

Leaving out (`leave_out`), in this order, each step counting what it leaves out of what the steps before kept:

1. participants of ``session run --test`` sessions (``test = yes``), unless ``include`` has ``"test"``;
2. simulated observers (``simulated = yes``) when the data also hold real participants, unless ``include`` has
   ``"simulated"``; data of simulated observers alone are analysed (under the report's SIMULATED banner);
3. the plan's ``exclude.participants``;
4. the plan's ``[[exclude.rules]]`` in the order written: level ``"row"`` leaves out the rows whose column lies
   below ``below`` or above ``above`` (empty cells never match) or equals one of ``equals``; level
   ``"participant"`` leaves out every row of a participant with such a row;
5. with ``exclude.flagged_trials = true`` (and unless ``include`` has ``"flagged"``), every answer of a movie
   showing whose timing was flagged: its ratings and its free report, since both are about the movie as it was
   shown. This needs movie timing in every file (an InputError names a file without it).

Flagged showings are always listed, with what became of their answers, whether or not the plan leaves them out.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from morphlab.analysis import responses as rsp
from morphlab.errors import InputError
from morphlab.responses import SQLITE_SUFFIXES

if TYPE_CHECKING:
    from morphlab.analysis.plan import ExcludeRule, Plan

INCLUDE = ("test", "simulated", "flagged")  # what `--include` may name
SHOWING = ("participant", "block", "stimulus", "repetition")  # one showing of a movie to a participant
FLAGGED_COLUMNS = ("file", *rsp.TIMING_FLAGS)
SHOWN_IDS = 5  # participants / showings named in one line before "..."


@dataclass(frozen=True)
class Data:
    """Response data of one or more files, read and checked, with their flagged movie showings."""

    frame: pd.DataFrame  # every file's rows, one after the other
    files: tuple[str, ...]
    flagged: pd.DataFrame  # FLAGGED_COLUMNS: one row per flagged rated showing
    untimed: tuple[str, ...] = ()  # the files without movie timing
    notes: tuple[str, ...] = ()  # per database: sessions of several protocols analysed together

    @property
    def source(self) -> str:
        """The data as messages name them: the file, or the files joined by " + "."""
        return " + ".join(self.files)


@dataclass(frozen=True)
class Excluded:
    """What one step of `leave_out` left out."""

    rule: str  # "test", "simulated", "exclude.participants", "exclude.rules[0]", "exclude.flagged_trials"
    what: str  # why, in words
    level: str  # "participant", "row" or "showing"
    participants: tuple[str, ...]  # whose rows were left out
    rows: int

    def line(self) -> str:
        """One line, e.g. "left out 2 participant(s) (T01, T02; 120 rows): ..."."""
        who = _ids(self.participants)
        if self.level == "participant":
            return f"left out {len(self.participants)} participant(s) ({who}; {self.rows} rows): {self.what}"
        return f"left out {self.rows} row(s) of {len(self.participants)} participant(s) ({who}): {self.what}"

    def row(self) -> dict:
        """The line as a table row (exclusions.csv)."""
        return dict(
            rule=self.rule,
            level=self.level,
            reason=self.what,
            n_participants=len(self.participants),
            n_rows=self.rows,
            participants="; ".join(self.participants),
        )


@dataclass(frozen=True)
class Selection:
    """What `leave_out` did: the steps that left something out, the flagged showings and the notes."""

    files: tuple[str, ...]
    excluded: tuple[Excluded, ...]
    flagged: pd.DataFrame  # FLAGGED_COLUMNS + "answers": what became of the showing's answers
    notes: tuple[str, ...] = ()  # what was included on request, ids named by the plan but absent

    def flagged_line(self) -> str | None:
        """One line naming the flagged showings and what became of their answers; None without any."""
        f = self.flagged
        if f.empty:
            return None
        showing = f["repetition"].max() > 1
        items = [
            f"{r.participant} {r.stimulus}{f' (showing {r.repetition})' if showing else ''}: {r.flag}"
            for r in f.head(SHOWN_IDS).itertuples()
        ]
        more = f"; and {len(f) - SHOWN_IDS} more" if len(f) > SHOWN_IDS else ""
        fates = ", ".join(f"{n} {fate}" for fate, n in Counter(f["answers"]).items())
        return f"{len(f)} movie showing(s) with flagged timing: {'; '.join(items)}{more} (answers: {fates})"

    def lines(self) -> list[str]:
        """Every line for stderr and the report: the steps, the flagged showings, the notes."""
        flagged = self.flagged_line()
        return [e.line() for e in self.excluded] + ([flagged] if flagged else []) + list(self.notes)


def check_include(include: Iterable[str]) -> frozenset[str]:
    """The names of `include` (each of INCLUDE), InputError naming one that is not."""
    if isinstance(include, str):
        include = [include]
    names = frozenset(include)
    bad = sorted(n for n in names if n not in INCLUDE)
    if bad:
        raise InputError("--include", None, f"expected {', '.join(INCLUDE)} (a comma list), found {bad[0]!r}")
    return names


def read_data(paths: str | Path | Iterable[str | Path]) -> Data:
    """Read response files (CSV or session databases) to be analysed together (see the module doc).

    Parameters
    ----------
    paths : str, Path or iterable of them
        The files, as given to ``--data``.

    Returns
    -------
    Data
        The rows of every file, the files, their flagged showings, the files without movie timing, and a note
        per database whose sessions ran under several protocols.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from morphlab.analysis.simulate import simulate_study
    >>> data = simulate_study(seed=1).responses
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     a = rsp.write_responses(data[data["participant"] <= "SIM09"], pathlib.Path(tmp) / "labA.csv")
    ...     b = rsp.write_responses(data[data["participant"] > "SIM09"], pathlib.Path(tmp) / "labB.db")
    ...     both = read_data([a, b])
    >>> len(both.frame) == len(data), both.frame["participant"].nunique(), [Path(f).name for f in both.files]
    (True, 19, ['labA.csv', 'labB.db'])
    """
    paths = [Path(p) for p in ([paths] if isinstance(paths, (str, Path)) else paths)]
    if not paths:
        raise InputError("--data", None, "expected at least one response file, found none")
    same: dict[tuple, Path] = {}
    for path in paths:
        key = _identity(path)
        if key in same:
            raise InputError("--data", None, f"{str(path)!r} is given twice (also as {str(same[key])!r})")
        same[key] = path
    frames, flagged, untimed, notes = [], [], [], []
    owner: dict[str, Path] = {}
    for path in paths:
        frame = rsp.read_responses(path)
        ids = frame["participant"].astype(str)
        twice = [p for p in dict.fromkeys(ids) if p in owner]
        if twice:
            raise InputError(
                path,
                f"participant {twice[0]!r}",
                f"also in {owner[twice[0]]} (another --data file){_more(twice)}: a participant's answers must "
                "come from one file; a session continued on another computer is merged first (morphlab session "
                "merge), a copy of a file is given once",
            )
        owner.update(dict.fromkeys(ids, path))
        timing = rsp.timing_flags(path) if path.suffix.lower() in SQLITE_SUFFIXES else None
        if timing is None:
            timing = _flag_column(frame)
        if timing is None:
            untimed.append(str(path))
        else:
            flagged.append(timing.assign(file=str(path)))
        if note := rsp.protocol_note(path):
            notes.append(note)
        frames.append(frame)
    frame = _one_showing(pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0])
    return Data(frame, tuple(map(str, paths)), _flag_table(flagged), tuple(untimed), tuple(notes))


def as_data(frame: pd.DataFrame, source: str | Path) -> Data:
    """Checked responses of one source as `Data`: flagged showings from its timing_flag column, if any."""
    timing = _flag_column(frame)
    flagged = [] if timing is None else [timing.assign(file=str(source))]
    return Data(_one_showing(frame), (str(source),), _flag_table(flagged), () if timing is not None else (str(source),))


def _one_showing(frame: pd.DataFrame) -> pd.DataFrame:
    """An empty repetition cell (a file without the column, analysed with one that has it) is the first showing."""
    if "repetition" in frame.columns and frame["repetition"].isna().any():
        frame = frame.assign(repetition=frame["repetition"].fillna(1).astype("Int64"))
    return frame


def leave_out(plan: Plan, data: Data, include: Iterable[str] = ()) -> tuple[pd.DataFrame, Selection]:
    """The rows to analyse and what was left out, in the module doc's order.

    Parameters
    ----------
    plan : Plan
        Its ``exclude`` spec (from the plan's [exclude] table).
    data : Data
        From `read_data` or `as_data`.
    include : iterable of str
        Of INCLUDE: "test" and "simulated" analyse those participants, "flagged" the answers of flagged showings
        that the plan would leave out.

    Returns
    -------
    DataFrame, Selection
        The rows kept, and what each step left out (with the flagged showings and notes).
    """
    include = check_include(include)
    spec = plan.exclude
    name = Path(plan.source).name
    frame = data.frame
    _check_rules(plan, frame)
    leave_flagged = spec.flagged_trials and "flagged" not in include
    if leave_flagged and data.untimed:
        raise InputError(
            data.untimed[0],
            None,
            f"the plan {name} leaves out the answers of flagged movie showings (exclude.flagged_trials = true), "
            "which needs each showing's movie timing: a session database (its trials table) or a timing_flag "
            "column; this file has neither (set flagged_trials = false, or analyse the session database)",
        )
    excluded: list[Excluded] = []
    notes: list[str] = []
    gone: dict[str, str] = {}  # participant -> the step that left them out

    def drop(mask, rule: str, what: str, level: str) -> None:
        nonlocal frame
        mask = np.asarray(mask, dtype=bool)
        if mask.any():
            who = tuple(dict.fromkeys(frame.loc[mask, "participant"].astype(str)))
            excluded.append(Excluded(rule, what, level, who, int(mask.sum())))
            if level == "participant":
                gone.update(dict.fromkeys(who, rule))
            frame = frame[~mask]

    test = _yes(frame, "test")
    if "test" not in include:
        drop(test, "test", "participants of 'session run --test' sessions (tests of the setup); --include test "
             "analyses them", "participant")  # fmt: skip
    elif test.any():
        notes.append(f"analysed on request (--include test): {_count(frame, test)} participant(s) of --test sessions")
    simulated = _yes(frame, "simulated")
    if simulated.any() and not simulated.all():
        real = _count(frame, ~simulated)
        if "simulated" not in include:
            drop(
                simulated,
                "simulated",
                f"simulated observers, beside {real} real participant(s); --include simulated analyses them",
                "participant",
            )
        else:
            notes.append(
                f"analysed on request (--include simulated): {_count(frame, simulated)} simulated observer(s) "
                f"together with {real} real participant(s)"
            )
    if spec.participants:
        drop(frame["participant"].isin(spec.participants), "exclude.participants",
             f"named in exclude.participants of the plan {name}", "participant")  # fmt: skip
        absent = [p for p in spec.participants if p not in set(data.frame["participant"])]
        if absent:
            notes.append(f"exclude.participants of the plan {name} names {', '.join(absent)}: not in the data")
    for rule in spec.rules:
        hit = _matches(rule, frame)
        if rule.level == "participant":
            hit = frame["participant"].isin(frame.loc[hit, "participant"]).to_numpy()
            drop(hit, rule.where, f"{rule.where}: a row with {rule.describe()} (the whole participant)", "participant")
        else:
            drop(hit, rule.where, f"{rule.where}: {rule.describe()}", "row")
    flagged = data.flagged.copy()
    keys = list(zip(*(flagged[c] for c in SHOWING), strict=True))
    shown = _showings(frame)
    in_flagged = shown.isin(keys)
    answers = Counter(shown[in_flagged])  # showing -> its answer rows still in the data
    if leave_flagged:
        drop(in_flagged, "exclude.flagged_trials",
             f"the answers of {len(answers)} movie showing(s) whose timing was flagged (exclude.flagged_trials); "
             "--include flagged analyses them", "showing")  # fmt: skip
    kept = "analysed (--include flagged)" if spec.flagged_trials else "analysed"
    flagged["answers"] = [
        f"participant left out ({gone[key[0]]})"
        if key[0] in gone
        else ("left out" if leave_flagged else kept)
        if answers[key]
        else "no answers"
        for key in keys
    ]
    selection = Selection(data.files, tuple(excluded), flagged.reset_index(drop=True), tuple(notes))
    if frame.empty:
        raise InputError(data.source, None, "no rows left to analyse: " + "; ".join(e.line() for e in excluded))
    return frame, selection


# --- helpers -------------------------------------------------------------------------------


def _identity(path: Path) -> tuple:
    """The file a path names (two names of one file are one), or the path itself when it is no file."""
    try:
        st = os.stat(path)
        return ("file", st.st_dev, st.st_ino)
    except OSError:
        return ("path", str(path))


def _more(ids: list[str]) -> str:
    return f" (and {len(ids) - 1} more participant(s) found in both: {_ids(ids[1:])})" if len(ids) > 1 else ""


def _ids(ids) -> str:
    ids = list(ids)
    return ", ".join(ids[:SHOWN_IDS]) + (", ..." if len(ids) > SHOWN_IDS else "")


def _yes(frame: pd.DataFrame, column: str) -> np.ndarray:
    """Rows whose flag column is yes (none without the column; an empty cell is no)."""
    if column not in frame.columns:
        return np.zeros(len(frame), dtype=bool)
    return (frame[column] == "yes").fillna(False).to_numpy(dtype=bool)


def _count(frame: pd.DataFrame, mask: np.ndarray) -> int:
    return frame.loc[mask, "participant"].nunique()


def _showings(frame: pd.DataFrame) -> pd.MultiIndex:
    """Each row's showing (participant, block, stimulus, repetition: 1 without the column)."""
    reps = frame["repetition"].fillna(1) if "repetition" in frame.columns else pd.Series(1, index=frame.index)
    return pd.MultiIndex.from_arrays(
        [frame[c].astype(str).to_numpy() for c in SHOWING[:3]] + [reps.astype("int64").to_numpy()], names=SHOWING
    )


def _flag_column(frame: pd.DataFrame) -> pd.DataFrame | None:
    """The flagged showings of a response file with a timing_flag column (None without one)."""
    if "timing_flag" not in frame.columns:
        return None
    flag = frame["timing_flag"].fillna("").astype(str).str.strip()
    rows = frame[(flag != "").to_numpy()]
    table = pd.DataFrame(
        {
            **{c: rows[c].astype(str) for c in SHOWING[:3]},
            "repetition": rows["repetition"].fillna(1).astype("int64") if "repetition" in rows.columns else 1,
            "trial": rows["trial"].astype("Int64"),
            "flag": flag[rows.index],
        },
        index=rows.index,
    )
    return table.drop_duplicates(list(SHOWING)).reset_index(drop=True)


def _flag_table(parts: list[pd.DataFrame]) -> pd.DataFrame:
    if not parts:
        return pd.DataFrame({c: pd.Series(dtype="int64" if c == "repetition" else object) for c in FLAGGED_COLUMNS})
    table = pd.concat(parts, ignore_index=True)[list(FLAGGED_COLUMNS)]
    return table.astype({"repetition": "int64", "trial": "Int64"})


def _numbers(frame: pd.DataFrame, rule: ExcludeRule, plan: Plan | None) -> np.ndarray:
    """A rule's column as floats (NaN where empty); InputError naming the rule (and plan) when a cell is no number."""
    col = frame[rule.column]
    if pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col):
        return col.astype("Float64").to_numpy(dtype=float, na_value=np.nan)
    text = col.fillna("").astype(str).str.strip()
    num = pd.to_numeric(text.where(text != ""), errors="coerce").astype(float)
    bad = np.flatnonzero(((text != "") & num.isna()).to_numpy())
    if len(bad):
        first = frame.iloc[bad[0]]
        field = "below" if rule.below is not None else "above"
        raise InputError(
            plan.source if plan else "plan",
            f"{rule.where}.{field}",
            f"expected a column of numbers for {field}, found {text.iloc[bad[0]]!r} in column {rule.column!r} "
            f"(participant {first['participant']}, trial {first['trial']}) and {len(bad) - 1} more such cell(s)",
        )
    return num.to_numpy()


def _check_rules(plan: Plan, frame: pd.DataFrame) -> None:
    """Every rule names a column of the data, numbers where it compares numbers (InputError naming the rule)."""
    for rule in plan.exclude.rules:
        if rule.column not in frame.columns:
            raise InputError(
                plan.source,
                f"{rule.where}.column",
                f"expected a column of the data ({', '.join(map(str, frame.columns))}), found {rule.column!r}",
            )
        _matches(rule, frame, plan)


def _matches(rule: ExcludeRule, frame: pd.DataFrame, plan: Plan | None = None) -> np.ndarray:
    """The rows a rule matches (plan: for messages; checked before by `_check_rules`)."""
    col = frame[rule.column]
    if not rule.equals:
        num = _numbers(frame, rule, plan)
        hit = np.zeros(len(frame), dtype=bool)
        with np.errstate(invalid="ignore"):
            if rule.below is not None:
                hit |= num < rule.below
            if rule.above is not None:
                hit |= num > rule.above
        return hit
    if pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col):
        words = [v for v in rule.equals if isinstance(v, str) and _number(v) is None]
        if words:
            raise InputError(
                plan.source if plan else "plan",
                f"{rule.where}.equals",
                f"expected numbers: column {rule.column!r} holds numbers, found {words[0]!r}",
            )
        targets = [float(v) for v in rule.equals]  # each string a number: checked above
        return np.isin(col.astype("Float64").to_numpy(dtype=float, na_value=np.nan), targets)
    text = col.fillna("").astype(str).str.strip()
    return text.isin([v if isinstance(v, str) else f"{v:g}" for v in rule.equals]).to_numpy(dtype=bool)


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None
