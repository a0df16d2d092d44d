"""`morphlab session merge`: the databases of several lab computers as one. Real session databases (simulated
observers in a PsychoPy window under Xvfb, and sessions begun by `session.prepare` and answered through SessionDB);
every row of every input is in the merged database exactly once, renumbered, with its origin; the numbers are
stable; a session copied to a second computer and resumed there is kept once (the fuller copy); conflicts and bad
inputs are one line each and write nothing; hostile paths work; a SIGKILL mid-write leaves nothing under the
output's name; the merged database resumes an unfinished session."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from types import SimpleNamespace

import pytest

from morphlab.analysis.responses import read_responses
from morphlab.cli import main
from morphlab.experiment.database import ADDED_COLUMNS
from morphlab.experiment.merge import TABLES, merged
from morphlab.experiment.session import lock_path, prepare
from morphlab.responses import FREE_REPORT
from tests.session_harness import REPO, display, session_command, xdisplay  # noqa: F401  (fixtures)
from tests.stimset import PAPER_IDS, make_set
from tests.test_faults_writers import fill, tmpfs  # noqa: F401  (a fixture)

pytestmark = pytest.mark.slow  # real sessions run and merged (not in the quick lane)

DEMO = REPO / "protocols" / "session_demo.toml"
LOCO = [t for t in PAPER_IDS if t[1] == "locomotion"]
SKIP = ("id", "session", "origin")  # renumbered (id: events and history), or set by the merge


# --- helpers -----------------------------------------------------------------------------------------------------
def _query(db: Path, sql: str, params: tuple = ()) -> list[tuple]:
    with contextlib.closing(sqlite3.connect(db)) as con:
        return con.execute(sql, params).fetchall()


def _table(db: Path, table: str) -> tuple[list[str], list[tuple]]:
    """The columns and rows (by rowid) of a table; no columns where the database lacks it."""
    with contextlib.closing(sqlite3.connect(db)) as con:
        if not con.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?", (table,)).fetchone():
            return [], []
        cur = con.execute(f"SELECT * FROM {table} ORDER BY rowid")
        return [d[0] for d in cur.description], cur.fetchall()


def _copy(src: Path, dst: Path) -> Path:
    """A database copied as a lab would move it to another computer (SQLite's backup: a consistent copy)."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    with contextlib.closing(sqlite3.connect(src)) as a, contextlib.closing(sqlite3.connect(dst)) as b:
        a.backup(b)
    return dst


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _merge(argv: list, capsys) -> tuple[int, str, str]:
    code = main(["session", "merge", *map(str, argv)])
    got = capsys.readouterr()
    return code, got.out, got.err


def _origins(db: Path) -> list[tuple[int, str, str, int]]:
    """(session, participant, origin db, origin session) of the merged database, by session."""
    rows = _query(db, "SELECT session, participant, origin FROM sessions ORDER BY session")
    return [(s, p, json.loads(o)["db"], json.loads(o)["session"]) for s, p, o in rows]


def _content(columns, row) -> tuple:
    return tuple((c, v) for c, v in zip(columns, row, strict=True) if c not in SKIP)


def _check_rows(out: Path, inputs: list[Path]) -> None:
    """Each table of ``out`` holds exactly the rows of the inputs' sessions it kept (found by their origin), each
    once, every column as in the input and the session number the merged one."""
    origin = {s: (db, old) for s, _, db, old in _origins(out)}
    number = {v: k for k, v in origin.items()}
    of_participant = dict(_query(out, "SELECT participant, session FROM sessions"))
    for table in TABLES:
        expected, found, columns = Counter(), Counter(), {}
        for db in inputs:
            key = str(db.absolute())
            cols, rows = _table(db, table)
            columns[key] = cols
            sessions = dict(_query(db, "SELECT participant, session FROM sessions"))
            for row in rows:
                r = dict(zip(cols, row, strict=True))
                old = int(r["session"]) if "session" in r else sessions.get(r["participant"])
                if (key, old) in number:
                    expected[number[key, old], _content(cols, row)] += 1
        cols, rows = _table(out, table)
        for row in rows:
            r = dict(zip(cols, row, strict=True))
            sid = int(r["session"]) if "session" in r else of_participant[r["participant"]]
            mine = columns[origin[sid][0]]
            found[sid, tuple((c, r[c]) for c in mine if c not in SKIP)] += 1
        assert found == expected, f"table {table}: {sum(found.values())} rows merged, {sum(expected.values())} expected"


def _answer(prep, upto: int, value: int = 3) -> None:
    """Answer the session's trials up to ``upto`` (1-based seq) as the session would: each scale, the report."""
    db, sid = prep.db, prep.session
    for row in db.trials(sid)[:upto]:
        base = {f.column: prep.info[f.name] or None for f in prep.protocol.fields}
        base.update(participant=prep.participant, block=row.block, trial=row.trial, stimulus=row.stimulus,
                    repetition=row.repetition, method=row.method, simulated="yes" if prep.simulated else "no",
                    test="no", session=sid, practice=row.practice)  # fmt: skip
        db.movie_started(sid, row.seq)
        for s in prep.protocol.block(row.block).scales:
            db.answer(base, s.part, s.scale, value, 1.25, None)
        db.answer(base, "whole", FREE_REPORT, None, 2.5, f"report {row.seq}: 'quoted', \"double\"")
        db.trial_done(sid, row.seq)


def _begun(protocol: Path, stimuli: Path, db: Path, participant: str, upto: int) -> None:
    """A simulated participant's session begun by prepare, answered up to trial ``upto``, then ended early."""
    prep = prepare(protocol, stimuli, db, participant, simulate=True)
    try:
        _answer(prep, upto)
        prep.db.end_session(prep.session, "escaped")
    finally:
        prep.close()


@pytest.fixture(scope="module")
def labs(xdisplay, tmp_path_factory):  # noqa: F811
    """Two lab computers' databases: labA holds SIM01 (a whole simulated session in a window) and SIM03 (escaped
    after three trials); labB holds SIM02 (a whole session). Tests copy them; these stay as they are."""
    root = tmp_path_factory.mktemp("labs")
    stimuli = make_set(root / "set", ids=LOCO, frames=6)
    a, b = root / "labA.db", root / "labB.db"
    procs = [
        subprocess.Popen(session_command(DEMO, stimuli, db, p, "--simulate"), env=xdisplay, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        for db, p in ((a, "SIM01"), (b, "SIM02"))
    ]  # fmt: skip
    for proc in procs:
        out, err = proc.communicate(timeout=240)
        assert proc.returncode == 0 and "completed, 8 of 8 trials done" in out, out + err
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DISPLAY", xdisplay["DISPLAY"])
        _begun(DEMO, stimuli, a, "SIM03", upto=3)
    return SimpleNamespace(root=root, stimuli=stimuli, a=a, b=b)


@pytest.fixture
def lab(labs, tmp_path):
    """Copies of the two databases for one test, and an empty output folder."""
    (tmp_path / "out").mkdir()
    return SimpleNamespace(
        stimuli=labs.stimuli, a=_copy(labs.a, tmp_path / "labA.db"), b=_copy(labs.b, tmp_path / "labB.db"),
        out=tmp_path / "out"
    )  # fmt: skip


# --- what the merged database holds ------------------------------------------------------------------------------
def test_every_row_of_every_input_once_renumbered_with_its_origin(lab, capsys):
    before = {db: _digest(db) for db in (lab.a, lab.b)}
    out = lab.out / "all.db"
    code, stdout, err = _merge([lab.a, lab.b, "--out", out], capsys)
    assert code == 0 and err == "", err
    assert stdout.strip().splitlines() == [
        f"{out}: 3 sessions, 3 participants, {2 * 28 + 2 * 4} answers from 2 databases "
        f"({lab.a}: 2 of 2 sessions, {28 + 2 * 4} answers; {lab.b}: 1 of 1 sessions, 28 answers)"
    ]
    assert _origins(out) == [(1, "SIM01", str(lab.a), 1), (2, "SIM03", str(lab.a), 2), (3, "SIM02", str(lab.b), 1)]
    _check_rows(out, [lab.a, lab.b])
    for table in TABLES:  # nothing left behind: every input row is in the merged table
        assert len(_table(out, table)[1]) == sum(len(_table(db, table)[1]) for db in (lab.a, lab.b)), table
    assert {db: _digest(db) for db in (lab.a, lab.b)} == before  # the inputs only read
    with contextlib.closing(sqlite3.connect(out)) as con:  # a WAL database like those run makes, intact
        assert con.execute("PRAGMA journal_mode").fetchone() == ("wal",)
        assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        assert con.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone() == ("2",)
    tidy = read_responses(out)  # what analyze reads: every participant, every answer
    assert sorted(tidy["participant"].unique()) == ["SIM01", "SIM02", "SIM03"]
    assert tidy.groupby("participant").size().to_dict() == {"SIM01": 28, "SIM02": 28, "SIM03": 2 * 4}
    assert set(tidy["simulated"]) == {"yes"}


def test_session_numbers_are_stable_and_follow_the_order_given(lab, capsys):
    runs = {}
    for name, dbs in (("first", [lab.a, lab.b]), ("again", [lab.a, lab.b]), ("reversed", [lab.b, lab.a])):
        runs[name] = lab.out / f"{name}.db"
        assert _merge([*dbs, "--out", runs[name]], capsys)[0] == 0
    with (
        contextlib.closing(sqlite3.connect(runs["first"])) as one,
        contextlib.closing(sqlite3.connect(runs["again"])) as two,
    ):
        assert list(one.iterdump()) == list(two.iterdump())  # the same inputs: the same database, row for row
    assert [o[1] for o in _origins(runs["reversed"])] == ["SIM02", "SIM01", "SIM03"]
    _check_rows(runs["reversed"], [lab.b, lab.a])
    con = merged([lab.a, lab.b])  # what export reads: the same database, in memory
    try:
        with contextlib.closing(sqlite3.connect(runs["first"])) as one:
            assert list(con.iterdump()) == list(one.iterdump())
    finally:
        con.close()


def test_a_merged_database_merged_again_keeps_the_origins(lab, capsys):
    first = lab.out / "first.db"
    assert _merge([lab.a, "--out", first], capsys)[0] == 0
    again = lab.out / "again.db"
    code, _, err = _merge([first, lab.b, "--out", again], capsys)
    assert code == 0, err
    assert _origins(again) == [(1, "SIM01", str(lab.a), 1), (2, "SIM03", str(lab.a), 2), (3, "SIM02", str(lab.b), 1)]
    # the first merge holds labA's sessions: given with labA itself, they are the same sessions, kept once
    code, _, err = _merge([first, lab.a, "--out", lab.out / "twice.db"], capsys)
    assert code == 0 and len(err.strip().splitlines()) == 2 and "kept the copy of" in err, err
    for table in TABLES:
        assert _table(lab.out / "twice.db", table) == _table(first, table), table


def test_the_same_session_resumed_on_a_second_computer_keeps_the_fuller_copy(lab, display, capsys):  # noqa: F811
    """labA copied to a second computer (labA2), SIM03 resumed there and two more trials done: merged with labA,
    labA2's SIM03 is kept and SIM01 (the same in both) once; a copy with as many trials done but an answer changed
    (one more history row) is kept over the original."""
    second = _copy(lab.a, lab.a.with_name("labA2.db"))
    prep = prepare(DEMO, lab.stimuli, second, "SIM03", resume=True, simulate=True)
    try:
        _answer(prep, 5, value=4)  # trials 1-3 answered again (changed), 4 and 5 new
    finally:
        prep.close()
    out = lab.out / "all.db"
    code, stdout, err = _merge([lab.a, second, lab.b, "--out", out], capsys)
    assert code == 0, err
    lines = err.strip().splitlines()
    assert len(lines) == 2 and all(line.startswith("morphlab session merge: participant ") for line in lines)
    assert "'SIM01'" in lines[0] and lines[0].endswith(f"kept the copy of {str(lab.a)!r} (session 1)")
    assert "'SIM03'" in lines[1] and "3 trials done" in lines[1] and "5 trials done" in lines[1]
    assert lines[1].endswith(f"kept the copy of {str(second)!r} (session 2)")
    assert _origins(out) == [(1, "SIM01", str(lab.a), 1), (2, "SIM03", str(second), 2), (3, "SIM02", str(lab.b), 1)]
    _check_rows(out, [lab.a, second, lab.b])
    values = _query(out, "SELECT DISTINCT value FROM responses WHERE participant = 'SIM03' AND value IS NOT NULL")
    assert values == [(4,)]  # labA2's answers, not labA's
    assert f"{second}: 1 of 2 sessions" in stdout and f"{lab.a}: 1 of 2 sessions" in stdout

    changed = _copy(lab.a, lab.a.with_name("labA3.db"))  # as many trials done, one answer changed
    prep = prepare(DEMO, lab.stimuli, changed, "SIM03", resume=True, simulate=True)
    try:
        _answer(prep, 1, value=5)
    finally:
        prep.close()
    code, _, err = _merge([lab.a, changed, "--out", lab.out / "tie.db"], capsys)
    assert code == 0 and f"kept the copy of {str(changed)!r} (session 2)" in err.strip().splitlines()[1], err
    assert _origins(lab.out / "tie.db")[1] == (2, "SIM03", str(changed), 2)


def test_an_older_database_merges_with_the_new_columns_empty(lab, capsys):
    """A database of schema 1 (no timing, test, environment, origin, repetition columns, no practice or history
    tables): its rows are merged, the columns it lacks NULL or their default, and the log says what it lacks."""
    old = lab.b
    with contextlib.closing(sqlite3.connect(old)) as con:
        for table, columns in ADDED_COLUMNS.items():
            for column in columns:
                con.execute(f"ALTER TABLE {table} DROP COLUMN {column}")
        con.execute("DROP INDEX responses_answer")
        for column in ("test", "repetition"):
            con.execute(f"ALTER TABLE responses DROP COLUMN {column}")
        con.execute("CREATE UNIQUE INDEX responses_answer ON responses (participant, block, stimulus, part, scale)")
        con.execute("DROP TABLE practice_responses")
        con.execute("DROP TABLE answer_history")
        con.execute("UPDATE meta SET value = '1' WHERE key = 'schema'")
        con.commit()
    out = lab.out / "all.db"
    code, _, err = _merge([lab.a, old, "--out", out], capsys)
    assert code == 0, err
    assert err.strip().splitlines() == [
        f"morphlab session merge: {old}: no table {t} (an older session database): none of its rows to merge"
        for t in ("practice_responses", "answer_history")
    ]
    _check_rows(out, [lab.a, old])
    assert _query(out, "SELECT test, environment, stimuli FROM sessions WHERE session = 3") == [(0, None, None)]
    assert set(_query(out, "SELECT repetition, intended_s, timing_flag FROM trials WHERE session = 3")) == {
        (1, None, None)
    }
    assert set(_query(out, "SELECT repetition, test FROM responses WHERE session = 3")) == {(1, None)}
    assert len(_query(out, "SELECT * FROM responses WHERE session = 3")) == 28
    assert read_responses(out)["participant"].nunique() == 3


# --- refusals ----------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def others(labs, xdisplay):  # noqa: F811
    """Databases that cannot be merged with labA: another SIM01, another study, another protocol file of the same
    study, another stimulus set."""
    root = labs.root / "others"
    root.mkdir()
    text = DEMO.read_text(encoding="utf-8")
    (root / "study.toml").write_text(text.replace('name = "', 'name = "pilot: ', 1), encoding="utf-8")
    (root / "edited.toml").write_text(text + "\n# the break text edited between sessions\n", encoding="utf-8")
    other_set = make_set(root / "set2", ids=LOCO, frames=5)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DISPLAY", xdisplay["DISPLAY"])
        _begun(DEMO, labs.stimuli, root / "participant.db", "SIM01", upto=1)
        _begun(root / "study.toml", labs.stimuli, root / "study.db", "SIM05", upto=1)
        _begun(root / "edited.toml", labs.stimuli, root / "protocol.db", "SIM06", upto=1)
        _begun(DEMO, other_set, root / "manifest.db", "SIM07", upto=1)
    return root


def _bad_input(kind: str, tmp: Path, lab) -> tuple[list, list[str]]:
    """(merge arguments, what the one stderr line names) for a bad input of ``kind``."""
    if kind == "text":
        bad = tmp / "answers.db"
        bad.write_text("participant,value\nSIM01,3\n")
        return [lab.a, bad], [str(bad), "not a readable SQLite database"]
    if kind == "folder":
        bad = tmp / "folder.db"
        bad.mkdir()
        return [lab.a, bad], [str(bad), "found the folder"]
    if kind == "truncated":
        bad = _copy(lab.b, tmp / "cut.db")
        data = bad.read_bytes()
        bad.write_bytes(data[: len(data) // 3])
        return [lab.a, bad], [str(bad)]
    if kind == "missing":
        return [lab.a, tmp / "nowhere.db"], [str(tmp / "nowhere.db"), "not found"]
    if kind == "not a session db":
        bad = tmp / "other.db"
        with contextlib.closing(sqlite3.connect(bad)) as con:
            con.execute("CREATE TABLE responses (participant TEXT)")
        return [lab.a, bad], [str(bad), "not a session database", "sessions"]
    if kind == "missing column":
        bad = _copy(lab.b, tmp / "nocol.db")
        with contextlib.closing(sqlite3.connect(bad)) as con:
            con.execute("ALTER TABLE trials DROP COLUMN done")
        return [lab.a, bad], [str(bad), "table trials", "done"]
    if kind == "twice":
        return [lab.a, lab.b, lab.a], [str(lab.a), "given twice"]
    if kind == "twice by another name":
        (tmp / "sub").mkdir()
        other = tmp / "sub" / ".." / lab.a.name
        return [lab.a, other], [str(other), str(lab.a), "given twice"]
    if kind == "twice by a hard link":
        link = tmp / "link.db"
        os.link(lab.a, link)
        return [lab.a, link], [str(link), str(lab.a), "given twice"]
    raise AssertionError(kind)


BAD_INPUTS = ["text", "folder", "truncated", "missing", "not a session db", "missing column", "twice",
              "twice by another name", "twice by a hard link"]  # fmt: skip
CONFLICTS = {
    "participant": ["'SIM01'", "also has a session in", "not the same session", "session 1"],
    "study": ["holds a session of the study 'pilot: ", "one study"],
    "protocol": ["protocol file (protocol_sha256", "session 1"],
    "manifest": ["stimulus set (manifest_hash", "session 1"],
}


def _refused(argv: list, says: list[str], folder: Path, capsys) -> None:
    """The merge exits 2 with one line on stderr saying all of ``says``, and writes or changes nothing in
    ``folder`` (which holds the inputs and the output's folder)."""
    before = {p: _digest(p) for p in folder.rglob("*") if p.is_file()}
    code, stdout, err = _merge(argv, capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err and stdout == "", err
    assert lines[0].startswith("morphlab session merge: ") and all(s in lines[0] for s in says), lines[0]
    assert {p: _digest(p) for p in folder.rglob("*") if p.is_file()} == before  # nothing written or changed


@pytest.mark.parametrize("kind", BAD_INPUTS)
def test_a_bad_input_is_one_line_naming_it_and_writes_nothing(kind, lab, tmp_path, capsys):
    dbs, says = _bad_input(kind, tmp_path, lab)
    _refused([*dbs, "--out", lab.out / "all.db"], says, tmp_path, capsys)
    assert not (lab.out / "all.db").exists()


@pytest.mark.parametrize("kind", CONFLICTS)
def test_a_conflict_is_one_line_naming_both_databases(kind, lab, others, tmp_path, capsys):
    other = others / f"{kind}.db"
    out = lab.out / "all.db"
    _refused([lab.a, lab.b, other, "--out", out], [str(other), str(lab.a), *CONFLICTS[kind]], tmp_path, capsys)
    assert not out.exists()


@pytest.mark.parametrize("force", [False, True])
def test_an_output_that_is_an_input_is_refused_even_with_force(force, lab, tmp_path, capsys):
    extra = ["--force"] if force else []
    wal = Path(f"{lab.b}-wal")  # an input's journal: no database name (and the merge leaves it absent)
    for out, says in ((lab.a, "is the input"), (wal, "expected a .db"), (lab.out, "found the folder")):
        _refused([lab.a, lab.b, "--out", out, *extra], ["--out", str(out), says], tmp_path, capsys)
        assert not wal.exists()
    _refused([lab.a, "--out", lab.out / "all.csv", *extra], ["--out", "expected a .db"], tmp_path, capsys)


def test_an_existing_output_needs_force_and_is_then_replaced_whole(lab, tmp_path, capsys):
    out = lab.out / "all.db"
    out.write_text("an earlier file the lab keeps\n")
    _refused([lab.a, lab.b, "--out", out], ["--out", str(out), "exists", "--force"], tmp_path, capsys)
    out.unlink()
    stale = Path(f"{out}-wal")  # an old database's journal: left beside it, it would be applied to the new one
    stale.write_bytes(b"\x37\x7f\x06\x82" + b"\0" * 60)
    _refused([lab.a, "--out", out], ["--out", str(stale), "exists"], tmp_path, capsys)
    out.write_text("an earlier file the lab keeps\n")
    code, _, err = _merge([lab.a, lab.b, "--out", out, "--force"], capsys)
    assert code == 0, err
    assert not stale.exists()
    _check_rows(out, [lab.a, lab.b])


def test_an_output_a_session_is_running_on_is_never_replaced(lab, display, capsys):  # noqa: F811
    out = lab.out / "all.db"
    assert _merge([lab.a, "--out", out], capsys)[0] == 0
    prep = prepare(DEMO, lab.stimuli, out, "SIM03", resume=True, simulate=True)  # holds the session's lock
    try:
        _refused([lab.a, lab.b, "--out", out, "--force"], ["--out", "a session is running on"], lab.out, capsys)
    finally:
        prep.close()
    assert _merge([lab.a, lab.b, "--out", out, "--force"], capsys)[0] == 0


# --- hostile paths and ids ---------------------------------------------------------------------------------------
def test_hostile_paths_and_participant_ids(lab, display, tmp_path, capsys):  # noqa: F811
    odd = tmp_path / "lab A %41 #1 ünï '; DROP TABLE sessions; --"
    odd.mkdir()
    protocol = odd / "proto %41 #.toml"  # a protocol taking any id
    text = DEMO.read_text(encoding="utf-8")
    protocol.write_text(text.replace('id_pattern = "^[A-Z]{1,3}[0-9]{2,4}$"', 'id_pattern = "^.+$"'), encoding="utf-8")
    dbs = [odd / "a %41 #.db", odd / "b'; DROP TABLE trials; --.db", odd / "Zoë ü.db"]
    ids = ["'; DROP TABLE sessions; --", "Zoë %41 #1", 'x" OR "1"="1']
    for db, participant in zip(dbs, ids, strict=True):
        _begun(protocol, lab.stimuli, db, participant, upto=2)
    out = odd / "merged %41 #'; DROP TABLE responses; --.db"
    code, stdout, err = _merge([*dbs, "--out", out], capsys)
    assert code == 0 and err == "", err
    assert f"{out}: 3 sessions" in stdout
    assert _origins(out) == [(i + 1, p, str(db), 1) for i, (db, p) in enumerate(zip(dbs, ids, strict=True))]
    _check_rows(out, dbs)
    assert sorted(read_responses(out)["participant"].unique()) == sorted(ids)


# --- SIGKILL, full disk ------------------------------------------------------------------------------------------
def _large(db: Path, stimuli: Path, participant: str, answers: int) -> None:
    """A session with many answers, each by SessionDB.answer (without fsync, to be quick to make)."""
    prep = prepare(DEMO, stimuli, db, participant, simulate=True)
    try:
        prep.db.con.execute("PRAGMA synchronous=OFF")
        base = {"participant": participant, "group": "naive", "block": "locomotion", "trial": 1, "method": "pca",
                "simulated": "yes", "session": prep.session, "practice": False}  # fmt: skip
        for i in range(answers):
            prep.db.answer({**base, "stimulus": f"s{i}"}, "whole", "naturalness", 1 + i % 5, 1.0, "x" * 700)
    finally:
        prep.close()


@pytest.fixture(scope="module")
def large(labs, xdisplay):  # noqa: F811
    db = labs.root / "large.db"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DISPLAY", xdisplay["DISPLAY"])
        _large(db, labs.stimuli, "BIG01", 40_000)
    return db


def _writing(folder: Path) -> bool:
    """Whether a temporary file of the merge holds some of its bytes."""
    for part in folder.glob(".all.db.*.part"):
        with contextlib.suppress(FileNotFoundError):
            if part.stat().st_size > 0:
                return True
    return False


def test_sigkill_mid_write_leaves_nothing_under_the_name_and_a_rerun_succeeds(lab, large, capsys):
    out = lab.out / "all.db"
    cmd = [sys.executable, "-m", "morphlab.cli", "session", "merge", str(lab.a), str(large), "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    while proc.poll() is None and not _writing(lab.out):
        time.sleep(0.002)
    assert proc.poll() is None, f"the merge ended before it was writing (make the input larger): {proc.stderr.read()}"
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait(30) == -signal.SIGKILL
    assert not out.exists() and [p.name for p in lab.out.iterdir() if not p.name.endswith(".part")] == []
    code, _, err = _merge([lab.a, large, "--out", out], capsys)
    assert code == 0, err
    assert _query(out, "SELECT COUNT(*) FROM responses WHERE participant = 'BIG01'") == [(40_000,)]
    assert _query(out, "PRAGMA integrity_check") == [("ok",)]


def test_a_full_disk_is_one_line_and_leaves_no_file(lab, large, tmpfs, capsys):  # noqa: F811
    disk = tmpfs(8 * 1024)  # the merged database (about 60 MB) cannot fit
    out = disk / "all.db"
    code, _, err = _merge([lab.a, large, "--out", out], capsys)
    assert code == 2 and err.strip().splitlines() == [
        f"morphlab session merge: {out}: cannot write: no space left on the device (the disk or the file-size "
        "limit is full)"
    ]
    assert list(disk.iterdir()) == []
    small = disk / "small.db"
    ballast = fill(disk)
    assert _merge([lab.a, "--out", small], capsys)[0] == 2 and list(disk.iterdir()) == [ballast]
    ballast.unlink()
    assert _merge([lab.a, "--out", small], capsys)[0] == 0
    _check_rows(small, [lab.a])


# --- resuming a merged database ----------------------------------------------------------------------------------
def test_an_escaped_session_resumes_in_the_merged_database(lab, xdisplay, capsys):  # noqa: F811
    out = lab.out / "all.db"
    assert _merge([lab.b, lab.a, "--out", out], capsys)[0] == 0
    assert _origins(out)[2] == (3, "SIM03", str(lab.a), 2)
    cmd = session_command(DEMO, lab.stimuli, out, "SIM03", "--simulate", "--resume")
    done = subprocess.run(cmd, env=xdisplay, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0 and "completed, 8 of 8 trials done" in done.stdout, done.stdout + done.stderr
    assert _query(out, "SELECT status, runs FROM sessions WHERE session = 3") == [("completed", 2)]
    assert not lock_path(out, 3).exists()
    tidy = read_responses(out)
    assert tidy.groupby("participant").size().to_dict() == {"SIM01": 28, "SIM02": 28, "SIM03": 28}
    assert set(tidy["session"].astype(int)) == {1, 2, 3}
    kept = _query(lab.a, "SELECT value, text FROM responses WHERE participant = 'SIM03' ORDER BY rowid")
    assert _query(out, "SELECT value, text FROM responses WHERE participant = 'SIM03' ORDER BY rowid")[: 2 * 4] == kept
    assert _query(lab.a, "SELECT status FROM sessions WHERE participant = 'SIM03'") == [("escaped",)]  # the input
