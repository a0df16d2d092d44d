"""What `morphlab analyze` leaves out (issue 19, items 1, 4, 7): several --data files analysed as one, test sessions
and simulated observers kept apart from real participants by default (--include restores them), the plan's
[exclude] table (participants, rules over columns, flagged movie showings), flagged showings always reported,
repeated showings averaged per movie with a test-retest table, and the free-report counts in the plan's level order.

Session databases are written as a lab computer writes them: SessionDB.create_session, a timing_flag per trial
through movie_done, every answer through answer(). Each exclusion is checked against an independent pandas filter
of the same data: the ANOVA tables must be equal."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from morphlab.analysis import responses as rsp
from morphlab.analysis.engine import anova
from morphlab.analysis.plan import ExcludeRule, ExcludeSpec, read_plan, run_plan
from morphlab.analysis.run import analyze
from morphlab.analysis.simulate import simulate_study
from morphlab.cli import main
from morphlab.errors import InputError
from morphlab.experiment.database import SessionDB
from morphlab.output import INDEX, LOCK
from morphlab.resources import protocol_file

pytestmark = pytest.mark.slow  # whole analyses run over many files (not in the quick lane)

METHODS = ["pca", "hstmm-continuous", "hstmm-constant", "hstmm-continuous-notw", "hstmm-constant-notw"]  # not sorted
GROUPS = ["naive", "expert"]
PLAN = f"""
[plan]
name = "exclusions"
[levels]
method = {METHODS!r}
group = {GROUPS!r}
[[anova]]
id = "nat"
title = "naturalness: method x group"
block = "kata"
scale = "naturalness"
within = ["method"]
between = ["group"]
[[anova]]
id = "nat_group"
title = "naturalness: group (the mean of each participant's movies)"
block = "kata"
scale = "naturalness"
between = ["group"]
[free_reports]
group = "group"
by = "method"
[free_reports.categories.odd]
label = "something odd"
en = ["odd", "strange"]
de = ["seltsam", "komisch", "*auffall"]
"""
FIELDS = ("group", "age", "sex", "martial_arts")
TABLES = ("anova", "cell_means", "free_reports_shares", "free_reports_by_level")


# --- data ---------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def real() -> pd.DataFrame:
    """Kata naturalness ratings and free reports of 19 participants, marked real (simulated = no)."""
    d = simulate_study(seed=5).responses
    d = d[(d["block"] == "kata") & d["scale"].isin(["naturalness", "free_report"])].reset_index(drop=True)
    return d.assign(simulated="no")


def _plan(tmp: Path, extra: str = "", name: str = "plan.toml") -> Path:
    path = tmp / name
    path.write_text(PLAN + extra, encoding="utf-8")
    return path


def _stimulus(sid: str, method: str) -> SimpleNamespace:
    return SimpleNamespace(id=sid, method=method, path=Path(f"{sid}.mp4"), sha256="0" * 64, content_hash="1" * 64)


def session_db(path: Path, frame: pd.DataFrame, flags: dict | None = None, test: tuple = ()) -> Path:
    """A lab computer's session database holding `frame`: one session per participant, one trial per showing
    (timing_flag from `flags`, keyed by participant, stimulus and repetition; a flagged practice showing besides),
    every row written by SessionDB.answer; participants in `test` ran a --test session."""
    flags = flags or {}
    frame = frame if "repetition" in frame.columns else frame.assign(repetition=1)
    db = SessionDB(path, FIELDS)
    try:
        for i, (who, rows) in enumerate(frame.groupby("participant", sort=False)):
            first = rows.iloc[0]
            showings = rows.drop_duplicates(["stimulus", "repetition"]).sort_values("trial")
            practice = SimpleNamespace(seq=1, trial=None, practice=True, block="kata",
                                       stimulus=_stimulus("kata_pca", "pca"), repetition=1)  # fmt: skip
            trials = [practice] + [
                SimpleNamespace(seq=k + 2, trial=int(s.trial), practice=False, block=s.block,
                                stimulus=_stimulus(s.stimulus, s.method), repetition=int(s.repetition))
                for k, s in enumerate(showings.itertuples())
            ]  # fmt: skip
            session = {"protocol_name": "demo", "protocol_file": "p.toml", "protocol_sha256": "3" * 64,
                       "protocol_text": "", "stimuli_dir": "set", "manifest_hash": "2" * 64, "order_mode": "fixed",
                       "block_order": "fixed", "seed": 7, "order_index": i, "trial_order": "[]", "software": "{}",
                       "test": int(who in test)}  # fmt: skip
            info = {f: str(first[f]) for f in FIELDS}
            sid = db.create_session(who, info, first["simulated"] == "yes", session, trials)
            db.movie_done(sid, 1, {"timing_flag": "practice movie late"})  # never listed: practice
            for t in trials[1:]:
                db.movie_done(sid, t.seq, {"timing_flag": flags.get((who, t.stimulus.id, t.repetition))})
            for r in rows.itertuples():
                base = {**info, "age": int(r.age), "participant": who, "block": r.block, "trial": int(r.trial),
                        "stimulus": r.stimulus, "method": r.method, "repetition": int(r.repetition),
                        "simulated": r.simulated, "test": "yes" if who in test else "no", "session": sid,
                        "practice": False}  # fmt: skip
                value = None if np.isnan(r.value) else int(r.value)
                db.answer(base, r.part, r.scale, value, float(r.rt_s), r.text or None)
    finally:
        db.close()
    return path


def _analyze(*args) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(["analyze", *map(str, args)])
        except SystemExit as exc:  # argparse
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


def _ok(*args) -> tuple[Path, str]:
    """A successful run: its folder (after --out) and its stderr."""
    rc, _, err = _analyze(*args)
    assert rc == 0, err
    return Path(args[list(args).index("--out") + 1]), err


def _refused(args, *says: str) -> str:
    """A refused run: exit 2, one line on stderr holding every piece of `says`."""
    rc, _, err = _analyze(*args)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("morphlab analyze: "), (rc, err)
    assert all(s in lines[0] for s in says), (says, lines[0])
    return lines[0]


def _tables(out: Path) -> dict[str, pd.DataFrame]:
    return {name: pd.read_csv(out / f"{name}.csv") for name in TABLES}


def _same_tables(a: Path, b: Path) -> None:
    for name, table in _tables(a).items():
        pd.testing.assert_frame_equal(table, pd.read_csv(b / f"{name}.csv"), obj=name)


def _by_hand(frame: pd.DataFrame, tmp: Path, name: str) -> Path:
    """The expected result: a plan without [exclude] run on rows removed by hand (written as CSV, read back)."""
    data = rsp.write_responses(frame, tmp / f"{name}.csv")
    out, _ = _ok(_plan(tmp, name=f"{name}.toml"), "--data", data, "--out", tmp / f"{name}_res")
    return out


@pytest.fixture(scope="module")
def everyone(real, tmp_path_factory) -> Path:
    """The run on every real participant, nothing left out."""
    return _by_hand(real, tmp_path_factory.mktemp("everyone"), "all")


def _showing(frame: pd.DataFrame, pairs) -> np.ndarray:
    """Rows of the given (participant, stimulus) showings."""
    return np.array([(p, s) in set(pairs) for p, s in zip(frame["participant"], frame["stimulus"], strict=True)])


# --- the plan's rules ---------------------------------------------------------------------------------------------
RULES = """
[exclude]
participants = ["SIM03", "NOBODY"]
[[exclude.rules]]
column = "rt_s"
below = 2.0
[[exclude.rules]]
column = "age"
above = 30
level = "participant"
reason = "older than the sample planned"
[[exclude.rules]]
column = "note"
equals = ["pilot"]
level = "participant"
"""


def test_plan_rules_equal_removing_the_rows_by_hand(real, tmp_path):
    data = real.assign(note=np.where(real["participant"] == "SIM11", "pilot", ""))
    path = rsp.write_responses(data, tmp_path / "r.csv")
    out, err = _ok(_plan(tmp_path, RULES), "--data", path, "--out", tmp_path / "res")
    # the same steps, in the documented order, by an independent pandas filter
    hand, counts = data, []
    for drop in (
        lambda d: d["participant"] == "SIM03",
        lambda d: d["rt_s"] < 2.0,
        lambda d: d["participant"].isin(d.loc[d["age"] > 30, "participant"]),
        lambda d: d["participant"].isin(d.loc[d["note"] == "pilot", "participant"]),
    ):
        gone = drop(hand)
        counts.append((int(gone.sum()), hand.loc[gone, "participant"].nunique()))
        hand = hand[~gone]
    assert all(rows > 0 for rows, _ in counts) and counts[2][1] == 2  # SIM04 (33) and SIM07 (31)
    _same_tables(out, _by_hand(hand, tmp_path, "hand"))
    table = pd.read_csv(out / "exclusions.csv")
    assert table["rule"].tolist() == ["exclude.participants", "exclude.rules[0]", "exclude.rules[1]",
                                      "exclude.rules[2]"]  # fmt: skip
    assert list(zip(table["n_rows"], table["n_participants"], strict=True)) == counts
    lines = [line for line in err.splitlines() if "left out" in line and "exclude" in line]
    assert len(lines) == 4 and f"left out {counts[1][0]} row(s) of {counts[1][1]} participant(s)" in lines[1]
    assert "exclude.rules[1]: a row with age above 30 (older than the sample planned) (the whole participant)" in err
    assert "names NOBODY: not in the data" in err
    text = (out / "tables.txt").read_text(encoding="utf-8")
    assert "Left out before the analyses" in text and all(line.split(": ", 1)[1] in text for line in lines)
    assert "exclude.rules[2]: a row with note equals &#x27;pilot&#x27;" in (out / "report.html").read_text("utf-8")


# --- flagged showings ---------------------------------------------------------------------------------------------
FLAGS = {
    ("SIM02", "kata_pca", 1): "duration 1.880 s, intended 1.120 s (+760 ms)",
    ("SIM07", "kata_hstmm-constant", 1): "47 frames dropped",
    ("TEST1", "kata_pca", 1): "duration 1.300 s, intended 1.120 s",
}


@pytest.fixture(scope="module")
def lab(real, tmp_path_factory) -> dict:
    """A session database of the 19 participants and one --test session (TEST1), with flagged showings."""
    tmp = tmp_path_factory.mktemp("lab")
    tester = real[real["participant"] == "SIM01"].assign(participant="TEST1")
    db = session_db(tmp / "lab.db", pd.concat([real, tester], ignore_index=True), FLAGS, test=("TEST1",))
    return {"db": db, "csv": rsp.write_responses(real, tmp / "real.csv")}


def test_flagged_showings_are_listed_whether_or_not_the_plan_leaves_them_out(lab, real, everyone, tmp_path):
    plain, err = _ok(_plan(tmp_path), "--data", lab["db"], "--out", tmp_path / "plain")
    line = next(e for e in err.splitlines() if "flagged timing" in e)
    assert line == (
        "morphlab analyze: 3 movie showing(s) with flagged timing: SIM02 kata_pca: duration 1.880 s, intended "
        "1.120 s (+760 ms); SIM07 kata_hstmm-constant: 47 frames dropped; TEST1 kata_pca: duration 1.300 s, "
        "intended 1.120 s (answers: 2 analysed, 1 participant left out (test))"
    )
    flagged = pd.read_csv(plain / "flagged_trials.csv", keep_default_na=False)
    expected = [(p, s, r, f) for (p, s, r), f in FLAGS.items()]
    assert list(zip(flagged["participant"], flagged["stimulus"], flagged["repetition"], flagged["flag"],
                    strict=True)) == expected  # fmt: skip
    assert flagged["answers"].tolist() == ["analysed", "analysed", "participant left out (test)"]
    trials = [int(real.loc[_showing(real, [(p if p != "TEST1" else "SIM01", s)]), "trial"].iloc[0])
              for p, s, _ in FLAGS]  # fmt: skip
    assert set(flagged["file"]) == {"lab.db"} and flagged["trial"].tolist() == trials
    assert "practice" not in flagged["flag"].str.cat()
    page = (plain / "report.html").read_text(encoding="utf-8")
    assert "id='flagged-trials'" in page and "47 frames dropped" in page
    _same_tables(plain, everyone)  # analysed as they are; TEST1 left out (a test)

    left, err = _ok(_plan(tmp_path, "[exclude]\nflagged_trials = true\n", "flag.toml"), "--data", lab["db"],
                    "--out", tmp_path / "left")  # fmt: skip
    pairs = [(p, s) for p, s, _ in FLAGS]
    _same_tables(left, _by_hand(real[~_showing(real, pairs)], tmp_path, "unflagged"))
    row = pd.read_csv(left / "exclusions.csv").set_index("rule").loc["exclude.flagged_trials"]
    assert (row["n_rows"], row["n_participants"]) == (int(_showing(real, pairs).sum()), 2) == (4, 2)
    assert "the answers of 2 movie showing(s) whose timing was flagged" in err
    assert pd.read_csv(left / "flagged_trials.csv")["answers"].tolist()[:2] == ["left out", "left out"]

    back, err = _ok(_plan(tmp_path, "[exclude]\nflagged_trials = true\n", "flag.toml"), "--data", lab["db"],
                    "--include", "flagged", "--out", tmp_path / "back")  # fmt: skip
    _same_tables(back, plain)
    assert "2 analysed (--include flagged)" in err


def test_flagged_trials_from_a_timing_flag_column_and_refused_without_timing(real, tmp_path):
    data = real.assign(timing_flag=np.where(_showing(real, [("SIM05", "kata_pca")]), "late by 3 frames", ""))
    path = rsp.write_responses(data, tmp_path / "timed.csv")
    flag = _plan(tmp_path, "[exclude]\nflagged_trials = true\n", "flag.toml")
    out, err = _ok(flag, "--data", path, "--out", tmp_path / "res")
    _same_tables(out, _by_hand(real[~_showing(real, [("SIM05", "kata_pca")])], tmp_path, "hand"))
    assert "1 movie showing(s) with flagged timing: SIM05 kata_pca: late by 3 frames (answers: 1 left out)" in err
    plain = rsp.write_responses(real, tmp_path / "plain.csv")
    _refused([flag, "--data", plain, "--out", tmp_path / "x"], f"{plain}: the plan flag.toml leaves out",
             "exclude.flagged_trials = true", "this file has neither")  # fmt: skip
    assert _analyze(flag, "--data", plain, "--include", "flagged", "--out", tmp_path / "y")[0] == 0
    # a database of responses alone (no trials table) has no timing either; a session database made before
    # morphlab recorded movie timing (trials without timing_flag) neither
    bare = rsp.write_responses(real, tmp_path / "bare.db")
    _refused([flag, "--data", bare, "--out", tmp_path / "x"], f"{bare}: the plan flag.toml", "has neither")
    old = tmp_path / "old.db"
    old.write_bytes(bare.read_bytes())
    with contextlib.closing(sqlite3.connect(old)) as con:
        con.executescript("CREATE TABLE sessions (session INTEGER PRIMARY KEY, participant TEXT);"
                          "CREATE TABLE trials (session INTEGER, seq INTEGER, trial INTEGER, practice INTEGER,"
                          " block TEXT, stimulus TEXT);")  # fmt: skip
    _refused([flag, "--data", old, "--out", tmp_path / "x"], f"{old}: the plan flag.toml", "has neither")
    assert _analyze(_plan(tmp_path), "--data", old, "--out", tmp_path / "z")[0] == 0


# --- test sessions and simulated observers -------------------------------------------------------------------------
def test_test_sessions_are_left_out_by_default_and_included_on_request(real, lab, everyone, tmp_path):
    data = real.assign(test=np.where(real["participant"].isin(["SIM01", "SIM12"]), "yes", "no"))
    path = rsp.write_responses(data, tmp_path / "r.csv")
    out, err = _ok(_plan(tmp_path), "--data", path, "--out", tmp_path / "res")
    gone = data["test"] == "yes"
    _same_tables(out, _by_hand(real[~gone.to_numpy()], tmp_path, "hand"))
    assert (
        f"morphlab analyze: left out 2 participant(s) (SIM01, SIM12; {int(gone.sum())} rows): participants of "
        "'session run --test' sessions (tests of the setup); --include test analyses them"
    ) in err
    assert "17 participants (naive 7, expert 10)" in (out / "tables.txt").read_text(encoding="utf-8")
    back, err = _ok(_plan(tmp_path), "--data", path, "--include", "test", "--out", tmp_path / "back")
    _same_tables(back, everyone)
    assert "analysed on request (--include test): 2 participant(s) of --test sessions" in err
    # a session database marks a --test session's answers test = yes: TEST1 is left out, and analysed on request
    with_test, _ = _ok(_plan(tmp_path), "--data", lab["db"], "--include", "test", "--out", tmp_path / "db")
    tester = real[real["participant"] == "SIM01"].assign(participant="TEST1")
    _same_tables(with_test, _by_hand(pd.concat([real, tester], ignore_index=True), tmp_path, "with_test"))


def test_simulated_observers_beside_real_ones_are_left_out_and_said(real, everyone, tmp_path):
    sim = real["participant"].isin(["SIM16", "SIM17", "SIM18", "SIM19"]).to_numpy()
    data = real.assign(simulated=np.where(sim, "yes", "no"))
    path = rsp.write_responses(data, tmp_path / "mixed.csv")
    out, err = _ok(_plan(tmp_path), "--data", path, "--out", tmp_path / "res")
    _same_tables(out, _by_hand(real[~sim], tmp_path, "hand"))
    said = (
        f"left out 4 participant(s) (SIM16, SIM17, SIM18, SIM19; {int(sim.sum())} rows): simulated observers, "
        "beside 15 real participant(s); --include simulated analyses them"
    )
    assert f"morphlab analyze: {said}" in err
    text = (out / "tables.txt").read_text(encoding="utf-8")
    assert not text.startswith("SIMULATED") and said in text and "15 participants" in text
    assert pd.read_csv(out / "exclusions.csv")["rule"].tolist() == ["simulated"]

    both, err = _ok(_plan(tmp_path), "--data", path, "--include", "simulated", "--out", tmp_path / "both")
    _same_tables(both, everyone)
    text = (both / "tables.txt").read_text(encoding="utf-8")
    assert text.startswith("SIMULATED DATA MIXED WITH REAL: 4 of the 19 participants analysed are simulated")
    assert "SIMULATED DATA MIXED WITH REAL" in (both / "report.html").read_text(encoding="utf-8")

    alone = rsp.write_responses(real.assign(simulated="yes"), tmp_path / "sim.csv")
    sim_out, err = _ok(_plan(tmp_path), "--data", alone, "--out", tmp_path / "sim")
    _same_tables(sim_out, both)
    text = (sim_out / "tables.txt").read_text(encoding="utf-8")
    assert text.startswith("SIMULATED DATA: these responses come from simulated observers") and "left out" not in err
    assert not (sim_out / "exclusions.csv").exists()


def test_nothing_left_to_analyse_is_one_line(real, tmp_path):
    path = rsp.write_responses(real.assign(test="yes"), tmp_path / "tests.csv")
    _refused([_plan(tmp_path), "--data", path, "--out", tmp_path / "res"], f"{path}: no rows left to analyse",
             "left out 19 participant(s)", "--include test analyses them")  # fmt: skip
    assert not (tmp_path / "res").exists()


# --- several files ------------------------------------------------------------------------------------------------
def test_several_data_files_equal_one_concatenated_file(real, lab, tmp_path):
    first = real["participant"] <= "SIM09"
    a = rsp.write_responses(real[first], tmp_path / "lab A.csv")
    b = session_db(tmp_path / "labB.db", real[~first])
    c = rsp.write_responses(real[~first].assign(repetition=1), tmp_path / "labC.db")  # a repetition column
    one, _ = _ok(_plan(tmp_path), "--data", lab["csv"], "--out", tmp_path / "one")
    for second in (b, c):
        two, _ = _ok(_plan(tmp_path), "--data", a, "--data", second, "--out", tmp_path / f"two_{second.stem}")
        _same_tables(one, two)
        text = (two / "tables.txt").read_text(encoding="utf-8")
        assert f"data: lab A.csv; {second.name}\n" in text and "19 participants" in text
        assert f"data lab A.csv; {second.name};" in (two / "report.html").read_text(encoding="utf-8")
    api = analyze(_plan(tmp_path), [a, b], tmp_path / "api").parent  # the Python API takes a list of files
    _same_tables(one, api)


def test_a_participant_in_two_files_is_refused(real, tmp_path):
    a = rsp.write_responses(real[real["participant"] <= "SIM10"], tmp_path / "a.csv")
    b = session_db(tmp_path / "b.db", real[real["participant"] >= "SIM10"].query("stimulus == 'kata_pca'"))
    _refused([_plan(tmp_path), "--data", a, "--data", b, "--out", tmp_path / "res"],
             f"{b}, participant 'SIM10': also in {a} (another --data file)")  # fmt: skip
    _refused([_plan(tmp_path), "--data", a, "--data", a, "--out", tmp_path / "res"], f"'{a}' is given twice")
    link = tmp_path / "link.csv"
    link.symlink_to(a)
    _refused([_plan(tmp_path), "--data", a, "--data", link, "--out", tmp_path / "res"],
             f"'{link}' is given twice (also as '{a}')")  # fmt: skip
    assert not (tmp_path / "res").exists()


# --- bad plan fields ----------------------------------------------------------------------------------------------
BAD_FIELDS = [
    ('participant = ["P1"]', "exclude.participant", "unknown field (did you mean 'participants'?)"),
    ('participants = "P1"', "exclude.participants", "expected a list, found text 'P1'"),
    ('participants = [""]', "exclude.participants[0]", "expected a non-empty text, found ''"),
    ('participants = ["P1", "P1"]', "exclude.participants[1]", "expected distinct entries, found 'P1' twice"),
    ('flagged_trials = "yes"', "exclude.flagged_trials", "expected true or false, found text 'yes'"),
    ('rules = 1', "exclude.rules", "expected a list, found 1"),
    ("[exclude.rules]\ncolumn = 'rt_s'", "exclude.rules", "expected [[exclude.rules]] tables (double brackets"),
    ("[[exclude.rules]]\nbelow = 0.2", "exclude.rules[0].column", "missing required field (a non-empty text)"),
    ("[[exclude.rules]]\ncolum = 'rt_s'", "exclude.rules[0].colum", "unknown field (did you mean 'column'?)"),
    ("[[exclude.rules]]\ncolumn = 'rt_s'", "exclude.rules[0]", "expected a condition: below, above or equals"),
    ("[[exclude.rules]]\ncolumn = ''\nbelow = 1", "exclude.rules[0].column", "expected a non-empty text, found ''"),
    ("[[exclude.rules]]\ncolumn = 'rt_s'\nbelow = '0.2'", "exclude.rules[0].below",
     "expected a number, found text '0.2'"),
    ("[[exclude.rules]]\ncolumn = 'rt_s'\nbelow = true", "exclude.rules[0].below", "expected a number, found true"),
    ("[[exclude.rules]]\ncolumn = 'rt_s'\nbelow = nan", "exclude.rules[0].below", "expected a finite number"),
    ("[[exclude.rules]]\ncolumn = 'rt_s'\nabove = inf", "exclude.rules[0].above", "expected a finite number"),
    ("[[exclude.rules]]\ncolumn = 'rt_s'\nbelow = 30\nabove = 0.2", "exclude.rules[0].above",
     "expected above >= below (30), found 0.2: the rule would leave out every row"),
    ("[[exclude.rules]]\ncolumn = 'x'\nequals = []", "exclude.rules[0].equals",
     "expected at least one entry, found an empty list"),
    ("[[exclude.rules]]\ncolumn = 'x'\nequals = 'pilot'", "exclude.rules[0].equals",
     "expected a list, found text 'pilot'"),
    ("[[exclude.rules]]\ncolumn = 'x'\nequals = [true]", "exclude.rules[0].equals[0]",
     "expected a value (non-empty text or a number), found true"),
    ("[[exclude.rules]]\ncolumn = 'x'\nequals = ['']", "exclude.rules[0].equals[0]",
     "expected a value (non-empty text or a number), found text ''"),
    ("[[exclude.rules]]\ncolumn = 'x'\nequals = ['a', 'a']", "exclude.rules[0].equals[1]",
     "expected distinct entries, found 'a' twice"),
    ("[[exclude.rules]]\ncolumn = 'x'\nequals = ['a']\nbelow = 1", "exclude.rules[0].equals",
     "expected either equals or below / above, found both"),
    ("[[exclude.rules]]\ncolumn = 'rt_s'\nbelow = 1\nlevel = 'session'", "exclude.rules[0].level",
     "expected one of row, participant, found 'session'"),
    ("[[exclude.rules]]\ncolumn = 'rt_s'\nbelow = 1\nreason = 3", "exclude.rules[0].reason", "expected text, found 3"),
    ("[[exclude.rules]]\ncolumn = 'rt_s'\nbelow = 1\n[[exclude.rules]]\ncolumn = 'rt_s'\nbelow = 'x'",
     "exclude.rules[1].below", "expected a number, found text 'x'"),
]  # fmt: skip


@pytest.mark.parametrize("body, where, message", BAD_FIELDS)
def test_every_bad_exclude_field_is_refused_naming_it(body, where, message, real, tmp_path):
    table = body if body.startswith("[") else f"[exclude]\n{body}"
    plan = _plan(tmp_path, f"\n{table}\n")
    with pytest.raises(InputError) as err:
        read_plan(plan)
    assert err.value.source == str(plan) and err.value.where == where and message in err.value.detail
    data = rsp.write_responses(real, tmp_path / "r.csv")
    _refused([plan, "--data", data, "--out", tmp_path / "res"], f"{plan}, {where}: ", message)
    assert not (tmp_path / "res").exists()


def test_the_documented_example_reads(tmp_path):
    """The commented [exclude] example of the paper's plan is a valid table with the meaning its comments give."""
    text = protocol_file("paper_analysis.toml").read_text(encoding="utf-8")
    block = text.split("For example:\n#\n", 1)[1].split("\n\n", 1)[0]
    example = "\n".join(line.removeprefix("#").removeprefix(" ") for line in block.splitlines())
    assert read_plan(_plan(tmp_path, f"\n{example}\n")).exclude == ExcludeSpec(
        participants=("P03",),
        flagged_trials=True,
        rules=(
            ExcludeRule("rt_s", below=0.2, reason="answered before the scale could be read", where="exclude.rules[0]"),
            ExcludeRule("rt_s", above=30.0, level="participant", where="exclude.rules[1]"),
        ),
    )


@pytest.mark.parametrize(
    "rule, where, message",
    [
        ("column = 'rt'\nbelow = 1", "exclude.rules[0].column",
         "expected a column of the data (participant, group, block, trial, stimulus, method, part, scale, value, "
         "rt_s, text, age, sex, martial_arts, simulated), found 'rt'"),
        ("column = 'sex'\nbelow = 1", "exclude.rules[0].below",
         "expected a column of numbers for below, found 'f' in column 'sex' (participant SIM01, trial"),
        ("column = 'value'\nequals = [5, 'high']", "exclude.rules[0].equals",
         "expected numbers: column 'value' holds numbers, found 'high'"),
    ],
)  # fmt: skip
def test_a_rule_the_data_cannot_meet_is_refused_naming_it(rule, where, message, real, tmp_path):
    plan = _plan(tmp_path, f"\n[[exclude.rules]]\n{rule}\n")
    data = rsp.write_responses(real, tmp_path / "r.csv")
    _refused([plan, "--data", data, "--out", tmp_path / "res"], f"{plan}, {where}: {message}")
    with pytest.raises(InputError) as err:
        run_plan(read_plan(plan), real, "r.csv")
    assert err.value.where == where


def test_equals_on_numbers_and_text(real, tmp_path):
    """equals compares numbers as numbers (value 5 is 5.0) and text as written."""
    plan = read_plan(_plan(tmp_path, "\n[[exclude.rules]]\ncolumn = 'value'\nequals = [5, '1']\n"))
    res = run_plan(plan, real, "r.csv")
    hit = real["value"].isin([5.0, 1.0])
    assert res.selection.excluded[0].rows == int(hit.sum()) > 0
    pd.testing.assert_frame_equal(
        res.anovas[0].result.table, run_plan(read_plan(_plan(tmp_path)), real[~hit], "r.csv").anovas[0].result.table
    )


@pytest.mark.parametrize("value, found", [("tset", "'tset'"), ("test,", "''"), ("test,flagged,simulatd", "'simulatd'")])
def test_include_takes_a_comma_list(value, found, lab, tmp_path):
    _refused([_plan(tmp_path), "--data", lab["csv"], "--include", value, "--out", tmp_path / "res"],
             f"argument --include: expected a comma list of test, simulated, flagged, found {found}")  # fmt: skip
    with pytest.raises(InputError, match="--include: expected test, simulated, flagged"):
        analyze(_plan(tmp_path), lab["csv"], tmp_path / "api", include=["tests"])
    assert not (tmp_path / "res").exists() and not (tmp_path / "api").exists()


def test_include_lists_add_up(real, everyone, tmp_path):
    """--include given twice analyses what both name: here every participant, as if nothing were marked."""
    marked = real.assign(
        test=np.where(real["participant"] == "SIM01", "yes", "no"),
        simulated=np.where(real["participant"] >= "SIM18", "yes", "no"),
        timing_flag=np.where(_showing(real, [("SIM05", "kata_pca")]), "late", ""),
    )
    path = rsp.write_responses(marked, tmp_path / "marked.csv")
    plan = _plan(tmp_path, "[exclude]\nflagged_trials = true\n", "flag.toml")
    out, err = _ok(plan, "--data", path, "--include", "test,flagged", "--include", "simulated", "--out", tmp_path / "o")
    _same_tables(out, everyone)
    assert "left out" not in err and "(--include test)" in err and "(--include simulated)" in err


# --- repeated showings --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def repeated(real) -> pd.DataFrame:
    """Every movie shown twice (the second ratings shifted by a seeded draw), SIM05's kata_pca a third time."""
    rng = np.random.default_rng(9)
    second = real.assign(repetition=2, trial=real["trial"] + 5)
    rated = second["scale"] != "free_report"
    second.loc[rated, "value"] = np.clip(second.loc[rated, "value"] + rng.integers(-1, 2, int(rated.sum())), 1, 5)
    third = second[(second["participant"] == "SIM05") & (second["stimulus"] == "kata_pca")]
    third = third.assign(repetition=3, trial=11, value=np.where(third["scale"] == "free_report", np.nan, 1.0))
    return pd.concat([real.assign(repetition=1), second, third], ignore_index=True)


def test_repeated_showings_are_averaged_per_movie_and_tested_for_retest(repeated, tmp_path):
    db = session_db(tmp_path / "rep.db", repeated)
    out, _ = _ok(_plan(tmp_path), "--data", db, "--out", tmp_path / "res")
    rated = repeated[repeated["scale"] == "naturalness"]
    # each participant x cell: the mean over its movies of the mean over each movie's showings
    per_movie = rated.groupby(["participant", "group", "method", "stimulus"])["value"].mean()
    cells = per_movie.groupby(["participant", "group", "method"]).mean().reset_index()
    by_group = per_movie.groupby(["participant", "group"]).mean().reset_index()
    flat = rated.groupby(["participant", "group"])["value"].mean()
    assert not np.allclose(by_group["value"], flat.to_numpy())  # SIM05's third showing would weigh in
    res = run_plan(read_plan(_plan(tmp_path)), rsp.read_responses(db), db)
    got = res.anovas[1].cells.set_index("participant")["value"]
    np.testing.assert_allclose(got.loc[by_group["participant"]].to_numpy(), by_group["value"].to_numpy())
    table = pd.read_csv(out / "anova.csv")
    for analysis, frame, within in (("nat", cells, ["method"]), ("nat_group", by_group, [])):
        expected = anova(frame, dv="value", within=within, between=["group"], subject="participant").table
        got = table[table["analysis"] == analysis].drop(columns="analysis").reset_index(drop=True)
        pd.testing.assert_frame_equal(got, expected, check_dtype=False, obj=analysis)
    retest = pd.read_csv(out / "test_retest.csv")
    pairs = rated.pivot_table(index=["participant", "stimulus", "part"], columns="repetition", values="value")
    both = pairs[[1, 2]].dropna()
    row = retest.set_index(["repetition_a", "repetition_b"]).loc[(1, 2)]
    assert (row["block"], row["scale"], row["n"]) == ("kata", "naturalness", 95)
    assert row["pearson_r"] == pytest.approx(stats.pearsonr(both[1], both[2])[0], abs=1e-12)
    assert row["spearman_rho"] == pytest.approx(stats.spearmanr(both[1], both[2])[0], abs=1e-12)
    assert row["identical"] == pytest.approx(float(np.mean(both[1] == both[2])))
    assert retest.set_index(["repetition_a", "repetition_b"]).loc[(1, 3), "n"] == 1  # one pair: no r
    assert np.isnan(retest.set_index(["repetition_a", "repetition_b"]).loc[(1, 3), "pearson_r"])
    text = (out / "tables.txt").read_text(encoding="utf-8")
    assert "Each movie was shown up to 3 times to a participant (column repetition)" in text
    assert "averaged over its showings, then over the movies of a design cell" in text
    assert f"kata naturalness, showing 1 vs 2: n = 95, r = {row['pearson_r']:.2f}" in text
    assert "id='repetitions'" in (out / "report.html").read_text(encoding="utf-8")


def test_without_repetitions_there_is_no_retest_table(lab, tmp_path):
    out, _ = _ok(_plan(tmp_path), "--data", lab["csv"], "--out", tmp_path / "res")
    assert not (out / "test_retest.csv").exists()
    assert "Repeated showings" not in (out / "tables.txt").read_text(encoding="utf-8")


# --- level order --------------------------------------------------------------------------------------------------
def test_free_report_tables_follow_the_plans_level_order(real, tmp_path):
    backwards = real.sort_values(["group", "method"], ascending=[True, False]).reset_index(drop=True)  # expert first
    assert backwards["group"].iloc[0] == "expert"
    path = rsp.write_responses(backwards, tmp_path / "r.csv")
    out, _ = _ok(_plan(tmp_path), "--data", path, "--out", tmp_path / "res")
    by_level = pd.read_csv(out / "free_reports_by_level.csv")
    assert list(zip(by_level["method"], by_level["group"], strict=True)) == [(m, g) for m in METHODS for g in GROUPS]
    assert pd.read_csv(out / "free_reports_shares.csv")["group"].drop_duplicates().tolist() == GROUPS
    # the counts are the data's, whatever their order
    reports = real[real["scale"] == "free_report"]
    sizes = reports.groupby(["method", "group"]).size()
    assert by_level.set_index(["method", "group"])["n_reports"].to_dict() == sizes.to_dict()


# --- hostile inputs -----------------------------------------------------------------------------------------------
ODD_IDS = ["'; DROP TABLE responses; --", "%41", "P 01", "Jürgen_ü", "李"]


def _second_file(kind: str, tmp: Path, real: pd.DataFrame) -> tuple[Path, str]:
    """A second --data file of some bad kind, and what the message says."""
    path = tmp / {"folder": "b.db", "text": "b.db", "truncated": "b.db", "empty": "b.csv", "missing": "no.db",
                  "trials": "b.db", "header": "b.csv"}[kind]  # fmt: skip
    good = session_db(tmp / "good.db", real[real["participant"] > "SIM09"])
    if kind == "folder":
        path.mkdir()
    elif kind == "text":
        path.write_text("participant,block\nP1,kata\n", encoding="utf-8")
    elif kind == "truncated":
        path.write_bytes(good.read_bytes()[:4096])
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "trials":  # a trials table without the stimulus column
        path.write_bytes(good.read_bytes())
        with contextlib.closing(sqlite3.connect(path)) as con:
            con.execute("ALTER TABLE trials DROP COLUMN stimulus")
            con.commit()
    elif kind == "header":
        path.write_text("who,what\n1,2\n", encoding="utf-8")
    says = {"folder": "expected a response database, found a folder", "text": "not a readable SQLite database",
            "truncated": "SQLite", "empty": "empty file", "missing": "not found",
            "trials": "table trials: expected the column(s) stimulus",
            "header": "expected a header line"}[kind]  # fmt: skip
    return path, says


@pytest.mark.parametrize("kind", ["folder", "text", "truncated", "empty", "missing", "trials", "header"])
def test_a_bad_second_file_is_one_line_naming_it(kind, real, tmp_path):
    a = rsp.write_responses(real[real["participant"] <= "SIM09"], tmp_path / "a.csv")
    b, says = _second_file(kind, tmp_path, real)
    inputs = [p for p in (a, b) if p.is_file()]
    before = [hashlib.sha256(p.read_bytes()).hexdigest() for p in inputs]
    _refused([_plan(tmp_path), "--data", a, "--data", b, "--out", tmp_path / "res"], str(b), says)
    assert not (tmp_path / "res").exists()
    assert [hashlib.sha256(p.read_bytes()).hexdigest() for p in inputs] == before  # inputs never changed


def test_odd_ids_and_paths_across_files(real, tmp_path):
    ids = dict(zip(sorted(real["participant"].unique()), ODD_IDS + [f"R{i}" for i in range(14)], strict=False))
    odd = real.assign(participant=real["participant"].map(lambda p: ids.get(p, p)))
    first = odd["participant"].isin(ODD_IDS[:3])
    folder = tmp_path / "lab %41 ü '; x"
    folder.mkdir()
    a = rsp.write_responses(odd[first], folder / "a #1 %41.csv")
    b = session_db(folder / "b 'x'.db", odd[~first], {("Jürgen_ü", "kata_pca", 1): "late; 'quoted' %41"})
    digests = [hashlib.sha256(p.read_bytes()).hexdigest() for p in (a, b)]
    out, err = _ok(_plan(tmp_path), "--data", a, "--data", b, "--out", folder / "res ü")
    _same_tables(out, _by_hand(odd, tmp_path, "odd"))
    assert "Jürgen_ü kata_pca: late; 'quoted' %41 (answers: 1 analysed)" in err
    flagged = pd.read_csv(out / "flagged_trials.csv")
    assert flagged["participant"].tolist() == ["Jürgen_ü"] and flagged["file"].tolist() == ["b 'x'.db"]
    # an odd id in both files is named as it is
    c = rsp.write_responses(odd[odd["participant"] == "'; DROP TABLE responses; --"], folder / "c.csv")
    _refused([_plan(tmp_path), "--data", a, "--data", c, "--out", folder / "x"],
             f"{c}, participant \"'; DROP TABLE responses; --\": also in {a}")  # fmt: skip
    plan = _plan(tmp_path, '\n[exclude]\nparticipants = ["%41", "李"]\n', "odd.toml")
    _, err = _ok(plan, "--data", a, "--data", b, "--out", folder / "left")
    assert "left out 2 participant(s) (%41, 李; 20 rows): named in exclude.participants" in err
    assert [hashlib.sha256(p.read_bytes()).hexdigest() for p in (a, b)] == digests  # inputs never changed


# --- SIGKILL ------------------------------------------------------------------------------------------------------
def test_sigkill_of_a_run_over_several_files_leaves_nothing_half_written(real, lab, tmp_path):
    """Killed at moments over the run (a long power simulation keeps it busy), the folder holds only finished
    files of the run its index names, none truncated, and a rerun completes."""
    first = real["participant"] <= "SIM09"
    a = rsp.write_responses(real[first].assign(note="", timing_flag=""), tmp_path / "a.csv")
    b = session_db(tmp_path / "b.db", real[~first], {("SIM12", "kata_pca", 1): "late"})
    plan = _plan(tmp_path, RULES.replace('participants = ["SIM03", "NOBODY"]', "flagged_trials = true"))
    out = tmp_path / "res"
    argv = ["analyze", str(plan), "--data", str(a), "--data", str(b), "--out", str(out)]
    cmd = [sys.executable, "-m", "morphlab.cli", *argv, "--power", "3000"]
    start = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    duration = time.perf_counter() - start
    for share in (0.6, 0.9, 0.97):  # the last moments: the tables, figures and report being written
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(share * duration)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        index = json.loads((out / INDEX).read_text(encoding="utf-8"))
        present = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
        finished = [f for f in present if not f.endswith(".part") and f not in (INDEX, LOCK)]
        assert set(finished) <= set(index["files"]), "a file of no run the index names"
        assert all((out / f).stat().st_size > 0 for f in finished), "a truncated file"
        if index["complete"]:
            assert set(index["files"]) <= present
    assert main(argv) == 0 and json.loads((out / INDEX).read_text(encoding="utf-8"))["complete"]
    assert {"exclusions.csv", "flagged_trials.csv", "report.html"} <= {p.name for p in out.iterdir()}
