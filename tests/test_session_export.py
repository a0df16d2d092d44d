"""`morphlab session export` (codebook, sessions, events, answer history, one wide file for the study, first and
last answer times, timestamps to the second, several databases) and `morphlab session status`.

Real databases come from real simulated sessions (`session run --simulate` in a PsychoPy window under Xvfb) of the
demo protocol with three movies shown twice and a scale on the end of the movie: two on "lab computer A", a
--test session on "lab computer B". Edge cases (an answer changed three times, a schema-1
database, flagged trials, hostile ids) are written through SessionDB itself (tests/test_export_safety.make_db).
"""

from __future__ import annotations

import csv
import json
import re
import signal
import sqlite3
import subprocess
import sys
import time
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pytest

from morphlab.analysis import responses as rsp
from morphlab.analysis.simulate import simulate_study
from morphlab.cli import main
from morphlab.experiment.database import HISTORY_TABLE, SessionDB
from morphlab.experiment.export import CODEBOOK, STUDY_WIDE, WIDE_FILE, WIDE_INDEX, stamp
from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.timing import FrameStats
from morphlab.output import from_spreadsheet, is_complete
from morphlab.responses import ANSWER_KEY, COLUMNS
from tests.session_harness import REPO, session_command, xdisplay  # noqa: F401  (a fixture)
from tests.stimset import PAPER_IDS, make_set
from tests.test_export_safety import FIELDS, _one_line, _tree, make_db

pytestmark = pytest.mark.slow  # real sessions run and exported (not in the quick lane)

IDS = ("loco_walk", "loco_limp", "loco_pca")
END_SCALE = """
[[blocks.scales]]
scale = "naturalness"
part = "end"
question = "How natural was the end of the movement?"
low = "very unnatural"
high = "very natural"

[blocks.free_report]"""
STAMP = re.compile(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ")
TIME_COLUMNS = {"answered_at", "first_answered_at", "time", "started", "ended", "last_activity", "movie_start",
                "movie_end", "rating_start", "done"}  # fmt: skip
TIDY = ("responses.csv", "practice_responses.csv", "answer_history.csv", "trials.csv", "sessions.csv", "events.csv")


def _run(*args) -> int:
    return main([str(a) for a in args])


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _header(path: Path) -> list[str]:
    with open(path, newline="", encoding="utf-8") as fh:
        return next(csv.reader(fh))


def _query(db: Path, sql: str, params: tuple = ()) -> list[tuple]:
    con = sqlite3.connect(db)
    try:
        return con.execute(sql, params).fetchall()
    finally:
        con.close()


def _book(out: Path) -> dict[tuple[str, str], dict[str, str]]:
    return {(from_spreadsheet(r["file"]), from_spreadsheet(r["column"])): r for r in _rows(out / CODEBOOK)}


def check_codebook(out: Path) -> dict[tuple[str, str], dict[str, str]]:
    """Every column of every file of the export is in the codebook, and nothing else; each with a type."""
    wide = [from_spreadsheet(r["file"]) for r in _rows(out / WIDE_INDEX)]
    files = {p.relative_to(out).as_posix() for p in out.rglob("*.csv")}
    assert files == {*TIDY, STUDY_WIDE, WIDE_INDEX, CODEBOOK, *wide}
    found = set()
    for name in files:
        key = WIDE_FILE if name in wide else name
        found |= {(key, from_spreadsheet(c)) for c in _header(out / name)}
    book = _book(out)
    assert set(book) == found
    assert len(book) == len(_rows(out / CODEBOOK))  # no column twice
    assert all(r["type"] in ("integer", "number", "text", "timestamp", "json") for r in book.values())
    assert all(r["description"] for r in book.values())
    return book


def check_stamps(out: Path) -> None:
    """Every timestamp cell of every file is ISO 8601 UTC to the second, or empty."""
    for path in out.rglob("*.csv"):
        for row in _rows(path):
            for c in TIME_COLUMNS & row.keys():
                assert row[c] == "" or STAMP.fullmatch(row[c]), (path, c, row[c])


# --- the real sessions ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def labs(tmp_path_factory, xdisplay):  # noqa: F811
    """Two lab computers' databases from real simulated sessions: A holds SIM01 and SIM02, B the --test session
    T01."""
    root = tmp_path_factory.mktemp("labs")
    stimuli = make_set(root / "set", ids=[t for t in PAPER_IDS if t[0] in IDS], frames=6)
    text = (REPO / "protocols" / "session_demo.toml").read_text(encoding="utf-8")
    text = re.sub(r"stimuli = \[[^\]]*\]", f"stimuli = {json.dumps(list(IDS))}", text)
    text = text.replace("seed = 7\n", "seed = 7\nrepeats = 2\n").replace("\n[blocks.free_report]", END_SCALE)
    protocol = root / "protocol.toml"
    protocol.write_text(text, encoding="utf-8")
    dbs = {"A": root / "lab A.db", "B": root / "lab B.db"}
    runs = (("A", "SIM01", ()), ("A", "SIM02", ()), ("B", "T01", ("--test",)))
    procs = []  # at once: each session has its own lock, SQLite takes the answers of both on A
    for lab, participant, extra in runs:
        cmd = session_command(protocol, stimuli, dbs[lab], participant, "--simulate", *extra)
        procs.append(subprocess.Popen(cmd, env=xdisplay, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
    for proc in procs:
        out, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0 and "completed, 7 of 7 trials done" in out, out
    return {**dbs, "protocol": protocol}


def _tidy(db: Path, table: str = "responses") -> dict[tuple, dict]:
    """A responses table by answer key (participant, block, stimulus, repetition, part, scale)."""
    con = sqlite3.connect(db)
    con.row_factory = sqlite3.Row
    try:
        rows = [dict(r) for r in con.execute(f"SELECT * FROM {table}")]
    finally:
        con.close()
    return {tuple(r[c] for c in ANSWER_KEY): r for r in rows}


def _history(db: Path) -> dict[tuple, tuple]:
    """Per answer key (session, practice, block, stimulus, repetition, part, scale): (first rt_s, first time, n),
    computed in Python from the whole history."""
    found: dict[tuple, list] = {}
    key = ("session", "practice", "block", "stimulus", "repetition", "part", "scale", "rt_s", "answered_at")
    for *k, rt, at in _query(db, f"SELECT {', '.join(key)} FROM {HISTORY_TABLE} ORDER BY id"):
        found.setdefault(tuple(k), []).append((rt, at))
    return {k: (v[0][0], v[0][1], len(v)) for k, v in found.items()}


def test_export_of_real_sessions(labs, tmp_path, capsys):
    """One lab computer's database: responses.csv reads back as the database's responses, with the first answer's
    time and the number of answers from the history; wide.csv holds every tidy rating in the protocol's order;
    sessions, events and history complete; timestamps to the second; the codebook covers every column."""
    db, out = labs["A"], tmp_path / "out"
    before = _tree(db.parent)
    assert _run("session", "export", db, "--out", out) == 0
    assert capsys.readouterr().err == ""
    assert _tree(db.parent) == before
    check_stamps(out)
    book = check_codebook(out)

    back = rsp.read_responses(out / "responses.csv")
    stored = rsp.read_responses(db)
    key = list(ANSWER_KEY)
    columns = [c for c in stored.columns if c != "answered_at"]
    assert len(back) == len(stored) == 2 * (3 * 2) * (4 + 1)  # participants x showings x (scales + report)
    a = back.sort_values(key).reset_index(drop=True)
    b = stored.sort_values(key).reset_index(drop=True)
    assert a[columns].astype(str).equals(b[columns].astype(str))
    assert list(a["answered_at"]) == [stamp(v) for v in b["answered_at"]]
    history = _history(db)
    for name, practice in (("responses", 0), ("practice_responses", 1)):
        tidy = _tidy(db, name)
        rows = _rows(out / f"{name}.csv")
        assert len(rows) == len(tidy) > 0
        for r in rows:
            k = (int(r["session"]), practice, r["block"], r["stimulus"], int(r["repetition"]), r["part"], r["scale"])
            first_rt, first_at, n = history[k]
            assert r["first_rt_s"] == ("" if first_rt is None else repr(first_rt)) and r["n_answers"] == str(n)
            assert r["first_answered_at"] == stamp(first_at)
            last = tidy[(r["participant"], *k[2:])]
            assert r["answered_at"] == stamp(last["answered_at"]) >= r["first_answered_at"]
    tidy = _tidy(db)

    # wide.csv: one row per participant, one column per scale x stimulus x showing, in the protocol's order
    protocol = read_protocol(labs["protocol"])
    block = protocol.blocks[0]
    names = [f"{s.scale if s.part == 'whole' else f'{s.scale}_{s.part}'}_{sid}_r{r}"
             for s in block.scales for sid in block.stimuli for r in (1, 2)]  # fmt: skip
    fields = [f.column for f in protocol.fields]
    wide = _rows(out / STUDY_WIDE)
    assert _header(out / STUDY_WIDE) == ["participant", "session", *fields, "simulated", "test", "status", *names]
    order = [p for (p,) in _query(db, "SELECT participant FROM sessions ORDER BY session")]  # the sessions ran at once
    assert sorted(order) == ["SIM01", "SIM02"] and [w["participant"] for w in wide] == order
    for w in wide:
        assert w["status"] == "completed" and w["simulated"] == "yes" and w["test"] == "no"
        for s in block.scales:
            for sid in block.stimuli:
                for r in (1, 2):
                    name = f"{s.scale if s.part == 'whole' else f'{s.scale}_{s.part}'}_{sid}_r{r}"
                    assert w[name] == str(tidy[(w["participant"], block.id, sid, r, s.part, s.scale)]["value"])
                    assert book[STUDY_WIDE, name]["levels"].startswith("1..5 (1 = ")
        info = json.loads(_query(db, "SELECT info FROM participants WHERE participant = ?", (w["participant"],))[0][0])
        assert all(w[f.column] == str(info[f.name]) for f in protocol.fields)
    assert book[STUDY_WIDE, "naturalness_end_loco_pca_r2"]["description"].endswith(
        '"How natural was the end of the movement?", of stimulus loco_pca (block locomotion), showing 2'
    )

    # each participant's wide file: one row per showing, the last and first response time of each scale
    for participant in ("SIM01", "SIM02"):
        rows = _rows(out / "wide" / f"{participant}.csv")
        assert sorted((r["stimulus"], r["repetition"]) for r in rows) == sorted(
            (s, str(k)) for s in IDS for k in (1, 2)
        )
        for r in rows:
            for s in block.scales:
                label = s.scale if s.part == "whole" else f"{s.scale}_{s.part}"
                got = tidy[(participant, block.id, r["stimulus"], int(r["repetition"]), s.part, s.scale)]
                assert r[label] == str(got["value"]) and r[f"{label}_rt_s"] == repr(got["rt_s"])
                k = (int(got["session"]), 0, block.id, r["stimulus"], int(r["repetition"]), s.part, s.scale)
                assert r[f"{label}_first_rt_s"] == repr(history[k][0])

    # sessions, events and the answer history
    sessions = _rows(out / "sessions.csv")
    assert [
        (s["participant"], s["status"], s["simulated"], s["test"], s["trials"], s["trials_done"]) for s in sessions
    ] == [(p, "completed", "yes", "no", "7", "7") for p in order]
    for s in sessions:
        env = json.loads(_query(db, "SELECT environment FROM sessions WHERE session = ?", (int(s["session"]),))[0][0])
        assert s["environment_window_px_1"] == str(env["window_px"][0]) and s["environment_psychopy"] == env["psychopy"]
        assert float(s["environment_refresh_hz"]) == env["refresh_hz"] and s["environment_paced"] == str(
            int(env["paced"])
        )
        stored = json.loads(_query(db, "SELECT stimuli FROM sessions WHERE session = ?", (int(s["session"]),))[0][0])
        assert s["stimuli_1_content_hash"] == stored[0]["content_hash"]
        assert s["last_activity"] >= s["ended"] >= s["started"]
    assert book["sessions.csv", "environment_refresh_hz"]["unit"] == "Hz"
    events = _rows(out / "events.csv")
    assert [int(e["id"]) for e in events] == [r[0] for r in _query(db, "SELECT id FROM events ORDER BY session, id")]
    assert {e["kind"] for e in events} >= {"screen", "movie", "rating", "environment"}
    history_rows = _rows(out / "answer_history.csv")
    assert len(history_rows) == _query(db, f"SELECT COUNT(*) FROM {HISTORY_TABLE}")[0][0] > 0
    assert [r["answered_at"] for r in history_rows] == [
        stamp(t) for (t,) in _query(db, f"SELECT answered_at FROM {HISTORY_TABLE} ORDER BY session, id")
    ]


def test_codebook_names_each_column_from_its_source(labs, tmp_path):
    """The response columns described by morphlab.responses.COLUMNS, the participant fields by the stored protocol
    (labels and choices), the ratings of wide.csv by their questions and end labels, units and types."""
    out = tmp_path / "out"
    assert _run("session", "export", labs["A"], "--out", out) == 0
    book = check_codebook(out)
    assert [k for k, r in book.items() if "does not describe" in r["description"]] == []  # every column known
    protocol = read_protocol(labs["protocol"])
    for c in COLUMNS:
        for name in ("responses.csv", "practice_responses.csv"):
            assert book[name, c.name]["description"].startswith(c.doc), (name, c.name)
    for f in protocol.fields:
        for name in ("responses.csv", WIDE_FILE, STUDY_WIDE):
            row = book[name, f.column]
            assert f'"{f.label}"' in row["description"]
            assert row["levels"] == ("; ".join(f.choices) if f.kind == "choice" else f"{f.low}..{f.high}")
            assert row["type"] == ("integer" if f.kind == "int" else "text")
    scale = protocol.blocks[0].scales[0]
    row = book[STUDY_WIDE, f"{scale.scale}_loco_limp_r1"]
    assert row["levels"] == f"1..5 (1 = {scale.low}, 5 = {scale.high})" and scale.question in row["description"]
    assert (book["trials.csv", "duration_s"]["unit"], book["trials.csv", "duration_s"]["type"]) == ("s", "number")
    assert book["responses.csv", "answered_at"]["type"] == "timestamp"
    assert book["sessions.csv", "status"]["levels"] == "running; completed; escaped; stopped"
    assert book["responses.csv", "repetition"]["levels"] == "1..2"


def test_export_of_two_lab_computers(labs, tmp_path, capsys):
    """Two databases are merged as by 'session merge': sessions numbered anew with their origin, every answer of
    both, the --test session marked; one wide file for the study."""
    out = tmp_path / "out"
    before = _tree(labs["A"].parent)
    assert _run("session", "export", labs["A"], labs["B"], "--out", out) == 0
    assert _tree(labs["A"].parent) == before
    check_stamps(out)
    check_codebook(out)
    sessions = _rows(out / "sessions.csv")
    got = [
        (s["session"], s["participant"], s["test"], Path(s["origin_db"]).name, s["origin_session"]) for s in sessions
    ]
    a = _query(labs["A"], "SELECT session, participant FROM sessions ORDER BY session")
    expected = [(str(k), p, "no", "lab A.db", str(n)) for k, (n, p) in enumerate(a, 1)]
    assert got == [*expected, ("3", "T01", "yes", "lab B.db", "1")]
    wide = [(w["session"], w["participant"], w["test"]) for w in _rows(out / STUDY_WIDE)]
    assert wide == [g[:3] for g in got]
    key = ["participant", "block", "stimulus", "repetition", "part", "scale", "value", "text", "rt_s", "test"]
    merged = rsp.read_responses(out / "responses.csv")
    both = [rsp.read_responses(labs[lab]) for lab in ("A", "B")]
    assert sorted(map(str, merged[key].itertuples(index=False))) == sorted(
        str(t) for frame in both for t in frame[key].itertuples(index=False)
    )
    history = sum(_query(labs[lab], f"SELECT COUNT(*) FROM {HISTORY_TABLE}")[0][0] for lab in ("A", "B"))
    assert len(_rows(out / "answer_history.csv")) == history
    assert all(int(r["n_answers"]) >= 1 and r["first_answered_at"] for r in _rows(out / "responses.csv"))
    events = sum(_query(labs[lab], "SELECT COUNT(*) FROM events")[0][0] for lab in ("A", "B"))
    assert len(_rows(out / "events.csv")) == events


@pytest.mark.parametrize("case", ["same participant", "other study", "given twice"])
def test_several_databases_refused_as_merge_refuses_them(case, tmp_path, capsys):
    from tests.test_export_safety import PROTOCOL

    a = make_db(tmp_path / "a.db", ["P01"])
    if case == "same participant":  # another session of P01, begun on another computer
        b = make_db(tmp_path / "b.db", ["P01"])
    elif case == "other study":
        b = make_db(tmp_path / "b.db", ["P02"], protocol=lambda i: ("another study", PROTOCOL.read_text()))
    else:
        b = a
    before = _tree(tmp_path)
    assert _run("session", "export", a, b, "--out", tmp_path / "out") == 2
    _one_line(capsys, {"same participant": "'P01'", "other study": "another study", "given twice": "given twice"}[case])
    assert _tree(tmp_path) == before


def _bad(kind: str, path: Path, good: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    data = good.read_bytes()
    if kind == "text":
        path.write_text("participant,group\nP01,naive\n", encoding="utf-8")
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif kind == "corrupt":  # every page after the schema page overwritten
        path.write_bytes(data[:4096] + bytes(range(256)) * ((len(data) - 4096) // 256))
    elif kind == "folder":
        path.mkdir()
    elif kind == "not a session database":
        rsp.write_responses(simulate_study(seed=1).responses.head(20), path)
    elif kind == "schema 1":
        _schema_1(path)
    return path  # "missing": not there


def _schema_1(path: Path, participants=("P01", "P02")) -> Path:
    """A database as morphlab made it before schema 2: no answer history, no test or repetition columns."""
    make_db(path, list(participants))
    con = sqlite3.connect(path)
    script = ["DROP TABLE answer_history"]
    for table in ("responses", "practice_responses"):
        key = "participant, block, stimulus, part, scale"  # the answer key before repetition
        script += [f"DROP INDEX {table}_answer", f"ALTER TABLE {table} DROP COLUMN repetition"]
        script += [f"ALTER TABLE {table} DROP COLUMN test", f"CREATE UNIQUE INDEX {table}_answer ON {table} ({key})"]
    script += ["ALTER TABLE trials DROP COLUMN repetition"]
    script += [f"ALTER TABLE sessions DROP COLUMN {c}" for c in ("test", "environment", "stimuli", "origin")]
    script += ["UPDATE meta SET value = '1' WHERE key = 'schema'"]
    con.executescript(";\n".join(script))
    con.close()
    return path


ODD = ["lab '; DROP TABLE sessions;--.db", "%41 lab ü.db", "lab b.db"]


@pytest.mark.parametrize(
    "kind", ["text", "empty", "truncated", "corrupt", "folder", "missing", "not a session database"]
)
def test_export_of_several_databases_with_a_bad_one(kind, tmp_path, capsys):
    """Odd names (quotes, SQL, %41, spaces, unicode) are plain file names; a bad database among several is one line
    naming it, and nothing is written."""
    (tmp_path / "in").mkdir()
    good = make_db(tmp_path / "in" / ODD[0], ["P01"])
    other = make_db(tmp_path / "in" / ODD[1], ["P02"])
    bad = _bad(kind, tmp_path / "in" / ODD[2], good)
    before = _tree(tmp_path)
    assert _run("session", "export", good, other, bad, "--out", tmp_path / "out") == 2
    _one_line(capsys, ODD[2])
    assert _tree(tmp_path) == before
    assert _run("session", "export", good, other, "--out", tmp_path / "out") == 0
    assert [r["participant"] for r in _rows(tmp_path / "out" / "sessions.csv")] == ["P01", "P02"]
    assert [Path(r["origin_db"]).name for r in _rows(tmp_path / "out" / "sessions.csv")] == ODD[:2]


# --- answer history ---------------------------------------------------------------------------------------------

TIMES = ("2026-12-23T14:05:06.700000+00:00", "2026-12-23T14:05:08.100000+00:00", "2026-12-23T14:05:09.499999+00:00")


def test_an_answer_changed_three_times(tmp_path, capsys):
    """Three answers to one scale through SessionDB.answer: the history holds three rows, responses.csv the last
    value and time with the first's time and rt, n_answers 3; the wide files the last value, rt_s the last answer's,
    first_rt_s the first's; times rounded to the second."""
    from tests.test_export_safety import INFO

    db = make_db(tmp_path / "s.db", ["P01", "P02"])
    where = "session = 1 AND stimulus = 'loco_limp' AND scale = 'naturalness'"
    con = sqlite3.connect(db)
    with con:
        con.execute(f"DELETE FROM responses WHERE {where}")
        con.execute(f"DELETE FROM {HISTORY_TABLE} WHERE {where} AND practice = 0")
    con.close()
    store = SessionDB(db, FIELDS)
    base = {"participant": "P01", **INFO, "block": "locomotion", "trial": 2, "stimulus": "loco_limp",
            "method": "prototype", "simulated": "no", "session": 1, "practice": False}  # fmt: skip
    for value, rt in ((2, 1.25), (5, 2.5), (1, 4.75)):
        store.answer(base, "whole", "naturalness", value, rt, None)
    store.close()
    ids = [r[0] for r in _query(db, f"SELECT id FROM {HISTORY_TABLE} WHERE {where} ORDER BY id")]
    assert len(ids) == 3
    con = sqlite3.connect(db)
    with con:  # known times, to check the rounding
        con.executemany(f"UPDATE {HISTORY_TABLE} SET answered_at = ? WHERE id = ?", zip(TIMES, ids, strict=True))
        con.execute(f"UPDATE responses SET answered_at = ? WHERE {where}", (TIMES[-1],))
    con.close()
    out = tmp_path / "out"
    assert _run("session", "export", db, "--out", out) == 0
    check_codebook(out)
    [row] = [r for r in _rows(out / "responses.csv") if (r["participant"], r["stimulus"], r["scale"]) ==
             ("P01", "loco_limp", "naturalness")]  # fmt: skip
    assert (row["value"], row["rt_s"], row["answered_at"]) == ("1", "4.75", "2026-12-23T14:05:09Z")
    assert (row["first_rt_s"], row["first_answered_at"], row["n_answers"]) == ("1.25", "2026-12-23T14:05:07Z", "3")
    others = [r for r in _rows(out / "responses.csv") if r is not row and r["scale"] != "free_report"]
    assert {r["n_answers"] for r in _rows(out / "responses.csv") if r["stimulus"] != "loco_limp"} == {"1"}
    assert all(r["first_rt_s"] == r["rt_s"] for r in others if r["n_answers"] == "1")
    history = [r for r in _rows(out / "answer_history.csv") if r["id"] in map(str, ids)]
    assert [(h["participant"], h["value"], h["rt_s"], h["answered_at"]) for h in history] == [
        ("P01", "2", "1.25", "2026-12-23T14:05:07Z"), ("P01", "5", "2.5", "2026-12-23T14:05:08Z"),
        ("P01", "1", "4.75", "2026-12-23T14:05:09Z"),
    ]  # fmt: skip
    [wide] = [w for w in _rows(out / "wide" / "P01.csv") if w["stimulus"] == "loco_limp"]
    assert (wide["naturalness"], wide["naturalness_rt_s"], wide["naturalness_first_rt_s"]) == ("1", "4.75", "1.25")
    assert _rows(out / STUDY_WIDE)[0]["naturalness_loco_limp"] == "1"


def test_schema_1_database(tmp_path, capsys):
    """A database of schema 1 (no answer history): the same files, the first-answer columns empty, one log line;
    its responses read back as they are. Merged with a schema-2 one, its rows alone lack the first answers."""
    old = _schema_1(tmp_path / "old.db")
    out = tmp_path / "out"
    assert _run("session", "export", old, "--out", out) == 0
    _one_line(capsys, HISTORY_TABLE, "schema 1", "are empty")
    check_codebook(out)
    check_stamps(out)
    rows = _rows(out / "responses.csv")
    assert len(rows) == 2 * 3 * 4 and all(r["first_rt_s"] == r["first_answered_at"] == r["n_answers"] == ""
                                          for r in rows)  # fmt: skip
    assert "repetition" not in rows[0] and _rows(out / "answer_history.csv") == []
    assert len(rsp.read_responses(out / "responses.csv")) == len(rsp.read_responses(old))
    wide = _rows(out / "wide" / "P01.csv")
    assert all(w["naturalness_first_rt_s"] == "" and w["naturalness_rt_s"] == "0.5" for w in wide)
    assert all(w["repetition"] == "1" for w in wide)
    tidy = {(r["participant"], r["stimulus"]): r["value"] for r in rows if r["scale"] == "naturalness"}
    for w in _rows(out / STUDY_WIDE):
        for stimulus in ("loco_walk", "loco_limp", "loco_pca"):
            assert w[f"naturalness_{stimulus}"] == tidy[w["participant"], stimulus]
    assert [s["test"] for s in _rows(out / "sessions.csv")] == ["no", "no"]

    new = make_db(tmp_path / "new.db", ["P03"])
    assert _run("session", "export", old, new, "--out", tmp_path / "both", "--force") == 0
    rows = _rows(tmp_path / "both" / "responses.csv")
    assert {r["participant"] for r in rows if r["n_answers"] == ""} == {"P01", "P02"}
    assert {r["participant"] for r in rows if r["n_answers"] == "1"} == {"P03"}


def test_a_study_of_two_protocol_versions(tmp_path):
    """Sessions of one study under two protocol texts, the second with another participant field: wide.csv has the
    union of the fields, the codebook its label and choices."""
    from tests.test_export_safety import PROTOCOL

    text = PROTOCOL.read_text(encoding="utf-8")
    revised = text + '\n[[participant.fields]]\nname = "hand"\nlabel = "Handedness"\nkind = "choice"\n' \
                     'choices = ["left", "right"]\n'  # fmt: skip
    db = make_db(tmp_path / "s.db", ["P01", "P02"], protocol=lambda i: ("demo", text if i == 0 else revised))
    out = tmp_path / "out"
    assert _run("session", "export", db, "--out", out) == 0
    book = check_codebook(out)
    assert _header(out / STUDY_WIDE)[2 : 2 + len(FIELDS) + 1] == [*FIELDS, "hand"]
    assert (
        book[STUDY_WIDE, "hand"]["levels"] == "left; right"
        and '"Handedness"' in book[STUDY_WIDE, "hand"]["description"]
    )
    assert "hand" in _header(out / "wide" / "P02.csv") and "hand" not in _header(out / "wide" / "P01.csv")


# --- timestamps -------------------------------------------------------------------------------------------------


def test_timestamps_round_to_the_second_in_utc():
    rng = np.random.default_rng(19)
    zones = (UTC, timezone(timedelta(hours=5, minutes=30)), timezone(-timedelta(hours=8)))
    for seconds in rng.uniform(0, 4e9, 3000):
        t = datetime(1990, 1, 1, tzinfo=UTC) + timedelta(seconds=float(seconds))
        up = t.microsecond >= 500_000
        whole = t.replace(microsecond=0) + timedelta(seconds=int(up))
        expected = whole.strftime("%Y-%m-%dT%H:%M:%SZ")
        for zone in zones:
            assert stamp(t.astimezone(zone).isoformat(timespec="microseconds")) == expected
            assert stamp(t.astimezone(zone).isoformat()) == expected
        assert stamp(t.replace(tzinfo=None).isoformat()) == expected  # no zone: UTC, as the database writes
    assert stamp("2026-12-31T23:59:59.500000+00:00") == "2027-01-01T00:00:00Z"
    assert stamp("2026-12-31T23:59:59.499999+00:00") == "2026-12-31T23:59:59Z"
    assert stamp("2026-03-29T01:30:00.000000+02:00") == "2026-03-28T23:30:00Z"
    for other in ("", "soon", "2026-13-01T00:00:00.000000+00:00", "9999-12-31T23:59:59.900000+00:00", 17, None, 0.5):
        assert stamp(other) == other


# --- session status ---------------------------------------------------------------------------------------------


def _expected_status(db: Path) -> list[dict[str, str]]:
    """What status must say of each session, computed from the tables by hand."""
    found = []
    sessions = _query(db, "SELECT session, participant, status, runs, test, started, ended FROM sessions ORDER BY 1")
    for sid, participant, status, runs, test, started, ended in sessions:
        trials = _query(db, "SELECT COUNT(*), COUNT(done), COUNT(timing_flag) FROM trials WHERE session = ?", (sid,))
        times = [t for (t,) in _query(db, "SELECT time FROM events WHERE session = ?", (sid,))]
        times += [t for (t,) in _query(db, f"SELECT answered_at FROM {HISTORY_TABLE} WHERE session = ?", (sid,))]
        for table in ("responses", "practice_responses"):
            times += [t for (t,) in _query(db, f"SELECT answered_at FROM {table} WHERE session = ?", (str(sid),))]
        simulated = _query(db, "SELECT simulated FROM participants WHERE participant = ?", (participant,))[0][0]
        found.append({
            "participant": participant, "session": str(sid), "status": status, "runs": str(runs),
            "trials_done": str(trials[0][1]), "trials": str(trials[0][0]), "test": "yes" if test else "no",
            "simulated": simulated, "flagged": str(trials[0][2]), "started": stamp(started),
            "last_activity": stamp(max([started, *([ended] if ended else []), *times])),
        })  # fmt: skip
    return found


def test_status_of_real_sessions(labs, capsys):
    assert _run("session", "status", labs["A"], labs["B"]) == 0
    text = capsys.readouterr().out
    expected = {lab: _expected_status(labs[lab]) for lab in ("A", "B")}
    blocks = text.split("\n\n")
    assert len(blocks) == 2
    for lab, block in zip(("A", "B"), blocks, strict=True):
        lines = [line for line in block.splitlines() if not line.strip().startswith("flagged:")]
        want = expected[lab]
        flagged = sum(int(s["flagged"]) for s in want)
        assert lines[0] == (f"{labs[lab]}: {len(want)} session(s) of '{read_protocol(labs['protocol']).name}': "
                            f"{len(want)} completed; {flagged} flagged trial(s)")  # fmt: skip
        assert re.split(r"\s{2,}", lines[1].strip()) == ["participant", "session", "state", "runs", "trials", "marks",
                                                        "flagged", "started", "last activity"]  # fmt: skip
        for line, s in zip(lines[2:], want, strict=True):
            marks = " ".join(m for m, on in (("test", s["test"] == "yes"), ("simulated", True)) if on)
            assert re.split(r"\s{2,}", line.strip()) == [
                s["participant"], s["session"], s["status"], s["runs"], f"{s['trials_done']}/{s['trials']}", marks,
                s["flagged"], s["started"], s["last_activity"],
            ]  # fmt: skip
        assert block.count("flagged: seq ") == flagged
    assert _run("session", "status", labs["A"], labs["B"], "--csv") == 0
    rows = list(csv.DictReader(capsys.readouterr().out.splitlines()))
    assert [{k: v for k, v in r.items() if k not in ("db", "flagged_trials")} for r in rows] == [
        {k: v for k, v in s.items()} for lab in ("A", "B") for s in expected[lab]
    ]
    assert [r["db"] for r in rows] == [str(labs["A"])] * 2 + [str(labs["B"])]


def _flag(db: Path, session: int, seq: int, frames_shown: int) -> str:
    """Store a showing whose timing is off (frames skipped, duration short) as the session would."""
    stats = FrameStats(60.0, True, 60.0, 18, frames_shown, np.full(frames_shown, 1 / 60))
    flag = stats.flag(None, 1)
    store = SessionDB(db, FIELDS)
    store.movie_done(session, seq, {**stats.as_row(), "timing_flag": flag})
    store.close()
    return flag


def test_status_and_export_report_flagged_trials(tmp_path, capsys):
    db = make_db(tmp_path / "s.db", ["P01", "P02"])
    flags = {(1, 3): _flag(db, 1, 3, 12), (1, 1): _flag(db, 1, 1, 15), (2, 4): _flag(db, 2, 4, 9)}
    assert all(flags.values())
    assert _run("session", "status", db) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0].endswith("2 running; 3 flagged trial(s)")
    stimulus = {1: "loco_walk", 3: "loco_limp", 4: "loco_pca"}
    for (_, seq), flag in flags.items():
        assert f"      flagged: seq {seq} {stimulus[seq]}: {flag}\n" in text
    p01 = text.index("  P01 ")
    assert text.index("flagged: seq 1 ") > p01 and text.index("flagged: seq 3 ") < text.index("  P02 ")
    assert _run("session", "status", db, "--csv") == 0
    rows = list(csv.DictReader(capsys.readouterr().out.splitlines()))
    assert [(r["flagged"], r["flagged_trials"]) for r in rows] == [
        ("2", f"seq 1 loco_walk: {flags[1, 1]} | seq 3 loco_limp: {flags[1, 3]}"),
        ("1", f"seq 4 loco_pca: {flags[2, 4]}"),
    ]
    out = tmp_path / "out"
    assert _run("session", "export", db, "--out", out) == 0
    assert [s["flagged_trials"] for s in _rows(out / "sessions.csv")] == ["2", "1"]
    trials = {(int(t["session"]), int(t["seq"])): t["timing_flag"] for t in _rows(out / "trials.csv")}
    assert {k: v for k, v in trials.items() if v} == flags
    wide = {w["stimulus"]: w for w in _rows(out / "wide" / "P01.csv")}
    assert wide["loco_limp"]["timing_flag"] == flags[1, 3] and wide["loco_limp"]["skipped"] == "6"
    assert wide["loco_walk"]["timing_flag"] == ""  # the practice showing is not a wide row
    # each answer carries its showing's flag: seq 1 is P01's practice showing, seqs 3 and 4 are rated
    want = {
        "responses.csv": {("1", "loco_limp"): flags[1, 3], ("2", "loco_pca"): flags[2, 4]},
        "practice_responses.csv": {("1", "loco_walk"): flags[1, 1]},
    }
    for name, flagged in want.items():
        got = {(r["session"], r["stimulus"]): r["timing_flag"] for r in _rows(out / name) if r["timing_flag"]}
        assert got == flagged, name


@pytest.mark.parametrize(
    "kind", ["text", "empty", "truncated", "corrupt", "folder", "missing", "not a session database", "schema 1"]
)
def test_status_of_a_bad_database_is_one_line(kind, tmp_path, capsys):
    """Beside a good database (odd name): one stderr line naming the bad one, nothing printed, nothing written."""
    (tmp_path / "in").mkdir()
    good = make_db(tmp_path / "in" / ODD[0], ["P01"])
    bad = _bad(kind, tmp_path / "in" / ODD[1], good)
    before = _tree(tmp_path)
    assert _run("session", "status", good, bad) == 2
    err = _one_line(capsys, ODD[1])
    assert capsys.readouterr().out == ""
    if kind == "schema 1":
        assert "schema 1, expected schema 2" in err
    assert _tree(tmp_path) == before


def test_status_with_odd_ids_and_an_empty_database(tmp_path, capsys):
    """Ids with a formula, a terminal escape, a line break, unicode: the table shows them escaped on one line each,
    the CSV gives them back exactly (formula-safe); a database without sessions says so."""
    ids = ["P01", "=cmd|' /C calc'!A0", "a\x1b[31mred\nline", "ü ñ 漢"]
    db = make_db(tmp_path / ODD[1], ids)
    empty = tmp_path / "empty.db"
    SessionDB(empty).close()
    assert _run("session", "status", db, empty) == 0
    text = capsys.readouterr().out
    assert "\x1b" not in text and "a\\x1b[31mred\\nline" in text and "ü ñ 漢" in text
    assert text.splitlines()[-1] == f"{empty}: no sessions"
    assert len(text.splitlines()) == 1 + 1 + len(ids) + 1 + 1  # header, columns, sessions, blank, the empty one
    assert _run("session", "status", db, "--csv") == 0
    rows = list(csv.DictReader(capsys.readouterr().out.splitlines(keepends=True)))
    assert [from_spreadsheet(r["participant"]) for r in rows] == ids and rows[1]["participant"].startswith("'=")


def _big(path: Path, sessions: int, first: int = 1) -> Path:
    """A database of many sessions: one made by SessionDB (make_db), its session copied under new numbers and ids."""
    path.parent.mkdir(exist_ok=True)
    make_db(path, [f"P{first:05d}"])
    con = sqlite3.connect(path)
    with con:
        for table in ("participants", "sessions", "trials", "events", "responses", "practice_responses", HISTORY_TABLE):
            cols = [r[1] for r in con.execute(f"PRAGMA table_info({table})")]
            rows = con.execute(f"SELECT * FROM {table}").fetchall()
            copies = []
            for k in range(first + 1, first + sessions):
                for row in rows:
                    new = dict(zip(cols, row, strict=True))
                    new.update({c: v for c, v in (("session", k), ("participant", f"P{k:05d}"), ("id", None))
                                if c in new})  # fmt: skip
                    copies.append(tuple(new.values()))
            marks = ", ".join("?" * len(cols))
            con.executemany(f"INSERT INTO {table} ({', '.join(f'{c!r}' for c in cols)}) VALUES ({marks})", copies)
    con.close()
    return path


def _only_reader_files(before: dict[str, bytes], after: dict[str, bytes]) -> None:
    """Nothing written: every file as it was; the only new files SQLite's own of a reader that was killed (the
    shared-memory index and an empty WAL beside a database), which the next reader uses or removes."""
    assert {k: v for k, v in after.items() if k in before} == before
    new = {k: v for k, v in after.items() if k not in before}
    assert all(k.endswith(("-shm", "-wal")) and k[:-4] in before and v == b"" for k, v in new.items()), sorted(new)


def test_status_killed_writes_nothing(tmp_path):
    """SIGKILL while it reads and while it prints 3,000 sessions into a pipe nobody reads: no file appears or
    changes (but SQLite's reader files), and a rerun prints what a clean run does."""
    db = _big(tmp_path / "lab" / "big.db", 3000)
    work = tmp_path / "work"
    work.mkdir()
    cmd = [sys.executable, "-m", "morphlab.cli", "session", "status", str(db)]
    start = time.monotonic()
    clean = subprocess.run(cmd, cwd=work, capture_output=True, timeout=120)
    took = time.monotonic() - start
    assert clean.returncode == 0 and clean.stdout.count(b"\n") == 3000 + 2, clean.stderr
    before = _tree(tmp_path)
    for moment in ("reading", "printing"):
        proc = subprocess.Popen(cmd, cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        if moment == "printing":
            assert proc.stdout.read(64) == clean.stdout[:64]  # it prints; the rest does not fit into the pipe
        else:
            time.sleep(0.6 * took)
        assert proc.poll() is None, f"{moment}: status ended before the kill"
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(30) == -signal.SIGKILL
        proc.stdout.close()
        proc.stderr.close()
        _only_reader_files(before, _tree(tmp_path))
        again = subprocess.run(cmd, cwd=work, capture_output=True, timeout=120)
        assert again.returncode == 0 and again.stdout == clean.stdout, again.stderr
        assert _tree(tmp_path) == before


def test_export_of_several_databases_killed(tmp_path):
    """SIGKILL of an export of two databases when its first temporary file appears, when the first wide file
    appears, and when half the wide files exist (an observed moment: a warm rerun is faster than the clean run, so
    a fraction of its time can come too late): no file under a final name is incomplete (each is the clean run's),
    the run folder's index does not say complete, the inputs are as they were, and a rerun into the folder gives
    the clean run's files."""
    a = _big(tmp_path / "in" / "lab a.db", 250)
    b = _big(tmp_path / "in" / "lab b.db", 250, first=251)
    cmd = [sys.executable, "-m", "morphlab.cli", "session", "export", str(a), str(b), "--out"]
    start = time.monotonic()
    clean = subprocess.run([*cmd, str(tmp_path / "ref")], capture_output=True, text=True, timeout=300)
    took = time.monotonic() - start
    assert clean.returncode == 0, clean.stderr
    reference = {p.relative_to(tmp_path / "ref").as_posix(): p.read_bytes() for p in (tmp_path / "ref").rglob("*.csv")}
    assert len(reference) == len(TIDY) + 500 + 3
    inputs = _tree(tmp_path / "in")
    report = []
    moments = {"first .part": ("*.part", 1), "first wide file": ("wide/P*.csv", 1),
               "half the wide files": ("wide/P*.csv", 250)}  # fmt: skip
    for i, (moment, (pattern, count)) in enumerate(moments.items()):
        out = tmp_path / f"out{i}"
        proc = subprocess.Popen([*cmd, str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + max(4 * took, 60)
        while len(list(out.glob(pattern))) < count and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.002)
        assert proc.poll() is None, f"{moment}: the export ended before the kill ({proc.returncode})"
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(30) == -signal.SIGKILL
        proc.stderr.close()
        final = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*.csv")}
        report.append(f"{moment}: {len(final)} of {len(reference)} files")
        for name, data in final.items():
            assert data == reference[name], f"killed at {moment}: {name} is not complete"
        assert not is_complete(out)
        _only_reader_files(inputs, _tree(tmp_path / "in"))
        again = subprocess.run([*cmd, str(out)], capture_output=True, text=True, timeout=300)
        assert again.returncode == 0, again.stderr
        assert {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*.csv")} == reference
        assert is_complete(out) and not list(out.rglob("*.part"))
    print("\nSIGKILL of export A B at: " + "; ".join(report))
