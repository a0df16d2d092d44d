"""`morphlab session export` and `morphlab analyze --data DB` on hostile databases and paths: every bad database is
one stderr line (exit 2) and changes nothing; the export never removes the database or the files beside it;
wide files are formula-safe, one per session, listed in wide/index.csv; the tidy files round-trip through analyze;
out-of-range cells and a database of two protocols are named. Session databases are made by SessionDB itself."""

from __future__ import annotations

import csv
import hashlib
import re
import sqlite3
from pathlib import Path
from types import SimpleNamespace

import pytest

from morphlab.analysis import responses as rsp
from morphlab.analysis.simulate import simulate_study
from morphlab.cli import main
from morphlab.experiment.database import PRACTICE_TABLE, SessionDB
from morphlab.experiment.export import wide_names
from morphlab.output import from_spreadsheet
from morphlab.resources import protocol_file

pytestmark = pytest.mark.slow  # writers run on hostile paths (not in the quick lane)

PROTOCOL = protocol_file("session_demo.toml")
FIELDS = ("group", "martial_arts", "martial_arts_years", "age", "sex", "vision")
STIMULI = (("loco_walk", "prototype"), ("loco_limp", "prototype"), ("loco_pca", "pca"))
SCALES = ("naturalness", "quality", "walk_limp")
INFO = {"group": "naive", "martial_arts": "no", "martial_arts_years": 0, "age": 30, "sex": "female", "vision": "normal"}


def _stimulus(sid: str, method: str) -> SimpleNamespace:
    return SimpleNamespace(id=sid, method=method, file=f"{sid}.mp4", path=Path(f"{sid}.mp4"), sha256="0" * 64,
                           content_hash="1" * 64)  # fmt: skip


def make_db(path: Path, participants, report=lambda p, k: f"report {k} of {p}", protocol=None) -> Path:
    """A session database with one session per participant: three movies rated and reported, one practice."""
    db = SessionDB(path, FIELDS)
    for i, p in enumerate(participants):
        name, text = protocol(i) if protocol else ("demo", PROTOCOL.read_text(encoding="utf-8"))
        session = {
            "protocol_name": name,
            "protocol_file": str(PROTOCOL),
            "protocol_sha256": hashlib.sha256(text.encode()).hexdigest(),
            "protocol_text": text,
            "stimuli_dir": "set",
            "manifest_hash": "2" * 64,
            "order_mode": "fixed",
            "block_order": "fixed",
            "seed": 7,
            "order_index": i,
            "trial_order": "[]",
            "software": "{}",
        }
        practice = _stimulus(*STIMULI[0])
        trials = [
            SimpleNamespace(seq=1, trial=None, practice=True, block="locomotion", stimulus=practice, repetition=1)
        ]
        trials += [
            SimpleNamespace(
                seq=k + 2, trial=k + 1, practice=False, block="locomotion", stimulus=_stimulus(*s), repetition=1
            )
            for k, s in enumerate(STIMULI)
        ]
        sid = db.create_session(p, INFO, False, session, trials)
        for t in trials:
            base = {"participant": p, **INFO, "block": t.block, "trial": t.trial, "stimulus": t.stimulus.id,
                    "method": t.stimulus.method, "simulated": "no", "session": sid, "practice": t.practice}  # fmt: skip
            for j, scale in enumerate(SCALES):
                db.answer(base, "whole", scale, (i + j + t.seq) % 5 + 1, 0.5 + j, None)
            db.answer(base, "whole", "free_report", None, None, report(p, t.seq))
    db.close()
    return path


def _run(*args) -> int:
    return main([str(a) for a in args])


def _tree(root: Path) -> dict[str, bytes]:
    """Every file's bytes, but SQLite's -shm (its shared-memory index, which every reader updates): the -shm file
    is there, the database and its -wal unchanged."""
    return {
        p.relative_to(root).as_posix(): b"" if p.name.endswith("-shm") else p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _one_line(capsys, *needles) -> str:
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for n in needles:
        assert str(n) in err, err
    return err


@pytest.fixture(scope="module")
def good_db(tmp_path_factory) -> Path:
    return make_db(tmp_path_factory.mktemp("db") / "study.db", ["P01", "P02"])


# --- export: bad databases ---------------------------------------------------------------------------------


def _bad_db(kind: str, tmp_path: Path, good_db: Path) -> Path:
    path = tmp_path / "in" / "bad.db"
    path.parent.mkdir()
    data = good_db.read_bytes()
    if kind == "text":
        path.write_text("participant,group\nP01,naive\n", encoding="utf-8")
    elif kind == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif kind == "corrupt":  # every page after the schema page overwritten
        path.write_bytes(data[:4096] + bytes(range(256)) * ((len(data) - 4096) // 256))
    elif kind == "folder":
        path.mkdir()
    elif kind == "no sessions":
        rsp.write_responses(simulate_study(seed=1).responses.head(20), path)
    return path  # "missing": not there


@pytest.mark.parametrize("kind", ["text", "truncated", "corrupt", "folder", "missing", "no sessions"])
def test_export_of_a_bad_database_is_one_line_and_writes_nothing(kind, tmp_path, good_db, capsys):
    db = _bad_db(kind, tmp_path, good_db)
    before = _tree(tmp_path)
    assert _run("session", "export", db, "--out", tmp_path / "out") == 2
    _one_line(capsys, db.name)
    assert _tree(tmp_path) == before
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_export_of_an_older_database_without_practice_table(tmp_path, good_db, capsys):
    db = tmp_path / "old.db"
    db.write_bytes(good_db.read_bytes())
    with sqlite3.connect(db) as con:
        con.execute(f"DROP TABLE {PRACTICE_TABLE}")
    con.close()
    assert _run("session", "export", db, "--out", tmp_path / "out") == 0
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and PRACTICE_TABLE in err and "has no rows" in err, err
    with open(tmp_path / "out" / f"{PRACTICE_TABLE}.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    with open(tmp_path / "out" / "responses.csv", newline="", encoding="utf-8") as fh:
        assert rows == [next(csv.reader(fh))]  # the responses' header, no rows
    assert len(rsp.read_responses(tmp_path / "out" / "responses.csv")) == 2 * 3 * 4


# --- export: never the database -----------------------------------------------------------------------------


@pytest.mark.parametrize("force", [False, True])
def test_export_into_the_databases_folder_is_refused(force, tmp_path, capsys):
    folder = tmp_path / "study"
    folder.mkdir()
    db = make_db(folder / "study.db", ["P01"])
    (folder / "study.db.session-1.lock").write_text("", encoding="utf-8")  # a running session's lock
    writer = sqlite3.connect(db)  # an open connection keeps the -wal and -shm files beside the database
    writer.execute("PRAGMA journal_mode=WAL")
    writer.execute("CREATE TABLE IF NOT EXISTS notes (x)")
    writer.commit()
    try:
        assert {"study.db-wal", "study.db-shm"} <= {p.name for p in folder.iterdir()}
        before = _tree(tmp_path)
        assert _run("session", "export", db, "--out", folder, *(["--force"] if force else [])) == 2
        _one_line(capsys, "--out", "choose another folder")
        assert _tree(tmp_path) == before
    finally:
        writer.close()


def test_force_replaces_other_files_but_a_database_beside_the_folder_stays(tmp_path, good_db, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine", encoding="utf-8")
    assert _run("session", "export", good_db, "--out", out) == 2
    _one_line(capsys, "notes.txt", "--force")
    assert _run("session", "export", good_db, "--out", out, "--force") == 0
    assert not (out / "notes.txt").exists() and (out / "responses.csv").is_file()


# --- export: wide files ---------------------------------------------------------------------------------------

HOSTILE = ["a/b", "a_b", "A_B", "index", "=cmd|' /C calc'!A0", "P01"]
FORMULAS = ['=HYPERLINK("http://x","y")', "+1+1", "-2", "@SUM(A1)", "plain, with comma"]


def test_wide_files_are_formula_safe_unique_and_listed(tmp_path):
    db = make_db(tmp_path / "s.db", HOSTILE, report=lambda p, k: FORMULAS[(HOSTILE.index(p) + k) % 5])
    out = tmp_path / "out"
    assert _run("session", "export", db, "--out", out) == 0
    with open(out / "wide" / "index.csv", newline="", encoding="utf-8") as fh:
        index = list(csv.DictReader(fh))
    assert [from_spreadsheet(r["participant"]) for r in index] == HOSTILE
    files = [r["file"] for r in index]
    assert len({f.casefold() for f in files}) == len(HOSTILE)  # distinct even where case is ignored
    assert sorted(p.relative_to(out).as_posix() for p in (out / "wide").iterdir()) == sorted([*files, "wide/index.csv"])
    assert "wide/P01.csv" in files and files[1].startswith("wide/a_b-")  # a plain id keeps its name, unless
    # another id would share it (A_B on a file system that ignores case)
    for r in index:
        raw = (out / r["file"]).read_text(encoding="utf-8")
        with open(out / r["file"], newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
        assert len(rows) == 3
        assert {from_spreadsheet(w["participant"]) for w in rows} == {from_spreadsheet(r["participant"])}
        for w in rows:
            cell = w["free_report"]
            assert not cell.startswith(("=", "+", "-", "@")), cell
            assert (
                from_spreadsheet(cell)
                == FORMULAS[(HOSTILE.index(from_spreadsheet(r["participant"])) + int(w["trial"]) + 1) % 5]
            )
            assert w["naturalness_rt_s"] == "0.5"
        assert "\r\n=" not in raw and ",=" not in raw and ",+" not in raw
    key = ["participant", "stimulus", "scale", "value", "text"]
    tidy = rsp.read_responses(out / "responses.csv")  # data: verbatim, read back by analyze
    assert sorted(map(str, tidy[key].itertuples(index=False))) == sorted(
        map(str, rsp.read_responses(db)[key].itertuples(index=False))
    )
    assert set(tidy.loc[tidy["scale"] == "free_report", "text"]) == set(FORMULAS)


def test_wide_names_never_collide():
    ids = ["a/b", "a_b", "a?b", "A_B", "a_B", "Index", "", "ü", "u", "x" * 300, "x" * 301]
    names = wide_names(ids)
    assert len({n.casefold() for n in names.values()} | {"index"}) == len(ids) + 1
    assert all(re.fullmatch(r"[A-Za-z0-9_-]{1,80}", n) for n in names.values())
    assert names["u"] == "u" and names["a/b"].startswith("a_b-")


def test_wide_rows_match_each_session_with_answers_interleaved(tmp_path):
    """The grouped reading gives each session its own answers: sessions answered in interleaved order, one
    session without answers, answers of a session id the sessions table does not hold."""
    db = make_db(tmp_path / "s.db", [f"P{i:02d}" for i in range(1, 13)])
    with sqlite3.connect(db) as con:
        rows = con.execute("SELECT rowid, * FROM responses").fetchall()
        cols = [d[0] for d in con.execute("SELECT * FROM responses").description]
        con.execute("DELETE FROM responses")
        marks = ", ".join("?" * len(cols))
        names = ", ".join(f'"{c}"' for c in cols)
        for r in sorted(rows, key=lambda r: (-r[0] % 7, r[0])):  # interleaved sessions
            con.execute(f"INSERT INTO responses ({names}) VALUES ({marks})", r[1:])
        con.execute("DELETE FROM responses WHERE session = 5")
        con.execute("UPDATE responses SET session = 99 WHERE session = 7 AND stimulus = 'loco_pca'")
    con.close()
    out = tmp_path / "out"
    assert _run("session", "export", db, "--out", out) == 0
    for i in range(1, 13):
        with open(out / "wide" / f"P{i:02d}.csv", newline="", encoding="utf-8") as fh:
            wide = list(csv.DictReader(fh))
        assert [w["stimulus"] for w in wide] == [s for s, _ in STIMULI]
        for k, w in enumerate(wide):
            expect = "" if i == 5 or (i == 7 and k == 2) else str((i - 1 + k + 2) % 5 + 1)
            assert w["naturalness"] == expect, (i, k)
            assert w["free_report"] == ("" if expect == "" else f"report {k + 2} of P{i:02d}")
        assert wide[0]["group"] == ("" if i == 5 else "naive") and wide[0]["participant"] == f"P{i:02d}"


# --- analyze --data DB ------------------------------------------------------------------------------------------


def _analyze(*args) -> int:
    return main(["analyze", str(protocol_file("paper_analysis.toml")), *map(str, args)])


@pytest.fixture(scope="module")
def study_db(tmp_path_factory) -> Path:
    return rsp.write_responses(simulate_study(seed=3).responses, tmp_path_factory.mktemp("study") / "r.db")


@pytest.mark.parametrize("name, decoy", [("uri/s%41.db", "uri/sA.db"), ("study#1.db", "study")])
def test_data_path_is_the_file_named_never_a_uri(name, decoy, tmp_path, study_db, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    Path(name).parent.mkdir(exist_ok=True)
    Path(name).write_bytes(study_db.read_bytes())
    Path(decoy).write_text("not a database", encoding="utf-8")
    before = _tree(tmp_path)
    assert _analyze("--data", name, "--out", "res") == 0, capsys.readouterr().err
    assert "sessions ran under" not in capsys.readouterr().err
    assert {k: v for k, v in _tree(tmp_path).items() if not k.startswith("res/")} == before
    Path(name).write_text("not a database either", encoding="utf-8")  # and its errors name it
    assert _analyze("--data", name, "--out", "res2") == 2
    _one_line(capsys, name, "not a readable SQLite database")


@pytest.mark.parametrize("kind", ["truncated", "corrupt"])
def test_analyze_of_a_broken_database_names_it(kind, tmp_path, study_db, capsys):
    data = study_db.read_bytes()
    db = tmp_path / "broken.db"
    db.write_bytes(data[: len(data) // 2] if kind == "truncated" else data[:4096] + b"\xff" * (len(data) - 4096))
    assert _analyze("--data", db, "--out", tmp_path / "res") == 2
    _one_line(capsys, db)
    assert not (tmp_path / "res").exists()


@pytest.mark.parametrize(
    "column, value, expected",
    [
        ("trial", 2**63 - 1, "a whole number <= 1,000,000"),
        ("trial", 1e300, "a whole number <= 1,000,000, found '1e+300'"),
        ("age", 2**63 - 1, "a whole number <= 150"),
        ("rt_s", float("inf"), "a response time in seconds >= 0, or empty, found 'inf'"),
        ("rt_s", -0.5, "a response time in seconds >= 0, or empty, found '-0.5'"),
    ],
)
@pytest.mark.parametrize("suffix", [".db", ".csv"])
def test_out_of_range_cells_name_the_row_and_column(column, value, expected, suffix, tmp_path, capsys):
    data = simulate_study(seed=1).responses
    data[column] = data[column].astype(object)
    data.loc[3, column] = value
    path = rsp.write_responses(data, tmp_path / f"r{suffix}")
    assert _analyze("--data", path, "--out", tmp_path / "res") == 2
    where = "row 4" if suffix == ".db" else "line 5"
    _one_line(capsys, f"{path}, {where}, column '{column}'", expected)


def test_nan_response_time_in_csv_is_refused(tmp_path, capsys):
    data = simulate_study(seed=1).responses.astype({"rt_s": object})
    data.loc[0, "rt_s"] = "nan"
    path = tmp_path / "r.csv"
    data.to_csv(path, index=False)
    assert _analyze("--data", path, "--out", tmp_path / "res") == 2
    _one_line(capsys, "line 2, column 'rt_s'", "found 'nan'")


def test_a_database_of_two_protocols_is_noted(tmp_path, capsys):
    db = rsp.write_responses(simulate_study(seed=4).responses, tmp_path / "two.db")
    participants = list(dict.fromkeys(rsp.read_responses(db)["participant"]))
    text = PROTOCOL.read_text(encoding="utf-8")
    store = SessionDB(db, FIELDS)  # the session tables beside the responses, as a lab's database has them
    for i, p in enumerate(participants):
        name, body = ("demo", text) if i < 12 else ("demo", text + "\n# revised\n")
        session = {"protocol_name": name, "protocol_file": "p.toml", "protocol_sha256":
                   hashlib.sha256(body.encode()).hexdigest(), "protocol_text": body, "stimuli_dir": "set",
                   "manifest_hash": "2" * 64, "order_mode": "fixed", "block_order": "fixed", "seed": 7,
                   "order_index": i, "trial_order": "[]", "software": "{}"}  # fmt: skip
        store.create_session(p, INFO, False, session, [])
    store.close()
    assert _analyze("--data", db, "--out", tmp_path / "res") == 0
    err = capsys.readouterr().err
    first = hashlib.sha256(text.encode()).hexdigest()[:12]
    line = next(e for e in err.splitlines() if "protocols" in e)
    assert "2 different protocols" in line and f"{first}): 12 session(s)" in line and "7 session(s)" in line, err
    notes = (tmp_path / "res" / "tables.txt").read_text(encoding="utf-8")
    assert "2 different protocols" in notes and f"{first}): 12 session(s)" in notes
