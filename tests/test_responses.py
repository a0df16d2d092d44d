"""Tidy response format: CSV and SQLite round trips, every bad cell named by line, column, expected, found, and the
format version an SQLite file carries (morphlab.responses)."""

import re
import sqlite3
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from morphlab.analysis import responses as rsp
from morphlab.analysis.simulate import simulate_study
from morphlab.cli import main
from morphlab.errors import InputError
from morphlab.experiment.database import SessionDB
from morphlab.resources import protocol_file
from morphlab.responses import COLUMNS, FORMAT, FORMAT_KEY, FREE_REPORT, META_TABLE, TABLE, VERSION, read_version

README = Path(__file__).resolve().parents[1] / "analysis" / "README.md"


@pytest.fixture(scope="module")
def study():
    return simulate_study(seed=3)


def _csv(tmp_path, text: str) -> Path:
    path = tmp_path / "r.csv"
    path.write_text(text, encoding="utf-8")
    return path


HEADER = "participant,group,block,trial,stimulus,method,part,scale,value,rt_s,text\n"
GOOD = (
    "P1,naive,kata,1,kata_pca,pca,whole,naturalness,4,2.5,\n"
    'P1,naive,kata,1,kata_pca,pca,whole,free_report,,12.0,"feet slide,\nbadly"\n'
    "P1,naive,kata,1,kata_pca,pca,beginning,skill,2,1.5,\n"
)


def test_csv_and_sqlite_round_trip_give_the_same_typed_table(study, tmp_path):
    csv_path = rsp.write_responses(study.responses, tmp_path / "r.csv")
    db_path = rsp.write_responses(study.responses, tmp_path / "r.db")
    a, b = rsp.read_responses(csv_path), rsp.read_responses(db_path)
    pd.testing.assert_frame_equal(a, b)
    assert list(a.columns) == list(study.responses.columns)
    np.testing.assert_array_equal(a["value"].to_numpy(), study.responses["value"].to_numpy(float))
    assert (a["text"] == study.responses["text"]).all()
    assert a["trial"].dtype == "Int64" and a["rt_s"].dtype == float
    assert rsp.is_simulated(a)
    with sqlite3.connect(db_path) as con:  # the table a lab session writes: same columns
        cols = [r[1] for r in con.execute(f"PRAGMA table_info({TABLE})")]
    con.close()
    assert cols == list(study.responses.columns)


def test_quoted_newlines_do_not_shift_line_numbers(tmp_path):
    path = _csv(tmp_path, HEADER + GOOD + "P1,naive,kata,2,kata_x,x,whole,naturalness,4.5,1,\n")
    with pytest.raises(InputError) as err:
        rsp.read_responses(path)
    # header = line 1, three good rows take lines 2-5 (one quoted newline), the bad row is line 6
    assert err.value.where == "line 6, column 'value'"
    assert "expected an integer rating 1..5, found '4.5'" in str(err.value)


@pytest.mark.parametrize(
    "column, bad, expected",
    [
        ("value", "7", "an integer rating 1..5, found '7'"),
        ("value", "0", "an integer rating 1..5, found '0'"),
        ("value", "6", "an integer rating 1..5, found '6'"),
        ("value", "4,0", "an integer rating 1..5, found '4,0'"),  # decimal comma only in ';' files
        ("value", "good", "an integer rating 1..5, found 'good'"),
        ("value", "", "an integer rating 1..5, found ''"),
        ("trial", "0", "a whole number >= 1, found '0'"),
        ("rt_s", "-1", "a response time in seconds >= 0, or empty, found '-1'"),
        ("rt_s", "fast", "found 'fast'"),
        ("participant", "", "a non-empty value, found ''"),
        ("text", "hello", "empty text on a rating row"),
    ],
)
def test_bad_cell_names_line_column_expected_and_found(tmp_path, column, bad, expected):
    rows = pd.read_csv(_csv(tmp_path, HEADER + GOOD), dtype=str, keep_default_na=False)
    rows.loc[2, column] = bad  # third data row: CSV line 5 (after a 2-line row)
    rows.to_csv(tmp_path / "bad.csv", index=False)
    with pytest.raises(InputError) as err:
        rsp.read_responses(tmp_path / "bad.csv")
    assert err.value.where == f"line 5, column '{column}'"
    assert expected in str(err.value)


def test_value_on_a_free_report_row_is_rejected(tmp_path):
    path = _csv(tmp_path, HEADER + GOOD.replace("free_report,,", "free_report,3,"))
    with pytest.raises(InputError, match=r"line 3, column 'value'.*empty value on a free_report row"):
        rsp.read_responses(path)


def test_many_bad_rows_are_counted_in_one_message(tmp_path):
    body = "".join(f"P1,naive,kata,{i},s{i},m,whole,naturalness,9,1,\n" for i in range(1, 9))
    with pytest.raises(InputError, match=r"line 2, column 'value'.*7 more row\(s\) like this: line 3, line 4"):
        rsp.read_responses(_csv(tmp_path, HEADER + body))


def test_participant_with_two_groups(tmp_path):
    path = _csv(tmp_path, HEADER + GOOD + "P1,expert,kata,2,kata_x,x,whole,naturalness,3,1,\n")
    with pytest.raises(InputError) as err:
        rsp.read_responses(path)
    assert err.value.where == "line 6, column 'group'"
    assert "one group per participant ('P1'): line 2 has 'naive', found 'expert'" in str(err.value)


def test_stimulus_with_two_methods(tmp_path):
    path = _csv(tmp_path, HEADER + GOOD + "P2,naive,kata,1,kata_pca,hstmm-constant,whole,naturalness,3,1,\n")
    with pytest.raises(InputError, match=r"line 6, column 'method'.*one method per block \+ stimulus"):
        rsp.read_responses(path)


def test_duplicate_answer_names_both_lines(tmp_path):
    path = _csv(tmp_path, HEADER + GOOD + "P1,naive,kata,1,kata_pca,pca,whole,naturalness,2,1,\n")
    with pytest.raises(
        InputError,
        match=r"line 6, columns participant.*P1/kata/kata_pca/whole/naturalness again "
        r"\(first at line 2\)",
    ):
        rsp.read_responses(path)


def test_missing_column_lists_expected_and_found(tmp_path):
    path = _csv(tmp_path, "participant,group,block\nP1,naive,kata\n")
    with pytest.raises(InputError) as err:
        rsp.read_responses(path)
    assert err.value.where == "header"
    assert "missing column(s) trial, stimulus, method, part, scale, value, rt_s, text" in str(err.value)


def test_ragged_row_and_bad_martial_arts_flag(tmp_path):
    with pytest.raises(InputError, match=r"line 3: expected 11 fields \(as in the header\), found 3"):
        rsp.read_responses(_csv(tmp_path, HEADER + "P1,naive,kata,1,s,m,whole,naturalness,3,1,\nP2,naive,kata\n"))
    text = HEADER.replace("\n", ",martial_arts\n") + "P1,naive,kata,1,s,m,whole,naturalness,3,1,,maybe\n"
    with pytest.raises(InputError, match=r"line 2, column 'martial_arts': expected yes or no, found 'maybe'"):
        rsp.read_responses(_csv(tmp_path, text))


def test_sqlite_errors_name_the_rowid(study, tmp_path):
    bad = study.responses.copy()
    bad.loc[4, "value"] = 6.0
    db = rsp.write_responses(bad, tmp_path / "r.db")
    with pytest.raises(InputError) as err:
        rsp.read_responses(db)
    assert err.value.where == "row 5, column 'value'"  # rowids count from 1
    with sqlite3.connect(tmp_path / "other.db") as con:
        con.execute("CREATE TABLE answers (x)")
    con.close()
    with pytest.raises(InputError, match="expected a table 'responses', found tables: answers"):
        rsp.read_responses(tmp_path / "other.db")


def test_readme_documents_every_column():
    spec = README.read_text(encoding="utf-8")
    documented = set(re.findall(r"^\| `(\w+)` \|", spec, flags=re.M))
    assert documented == {c.name for c in COLUMNS}


# --- files as spreadsheets write them ------------------------------------------------------


def _read_text(tmp_path, text: str, encoding: str = "utf-8", name: str = "r.csv") -> pd.DataFrame:
    path = tmp_path / name
    path.write_bytes(text.encode(encoding))
    return rsp.read_responses(path)


def test_german_excel_semicolon_file_with_bom_and_decimal_commas(tmp_path):
    plain = _read_text(tmp_path, HEADER + GOOD)
    german = (
        HEADER.replace(",", ";") + "P1;naive;kata;1;kata_pca;pca;whole;naturalness;4;2,5;\n"
        'P1;naive;kata;1;kata_pca;pca;whole;free_report;;12,0;"feet slide,\nbadly"\n'
        "P1;naive;kata;1;kata_pca;pca;beginning;skill;2;1,5;\n"
    )
    pd.testing.assert_frame_equal(_read_text(tmp_path, "\ufeff" + german, name="de.csv"), plain)


def test_excel_trailing_empty_columns_blank_rows_and_padded_numbers_are_accepted(tmp_path):
    plain = _read_text(tmp_path, HEADER + GOOD)
    excel = (
        HEADER.replace("\n", ",,\r\n")
        + "P1,naive,kata,1,kata_pca,pca,whole,naturalness, 4.0 ,2.5,,,\r\n"
        + ",,,,,,,,,,,,\r\n"
        + 'P1,naive,kata,1,kata_pca,pca,whole,free_report,,12.0,"feet slide,\nbadly",,\r\n'
        + "P1,naive,kata,1,kata_pca,pca,beginning,skill,2.0,1.5,,,\r\n,,,,,,,,,,,,\r\n"
    )
    pd.testing.assert_frame_equal(_read_text(tmp_path, excel, name="excel.csv"), plain)
    with pytest.raises(
        InputError,
        match=r"line 3: expected 11 fields \(as in the header\), found 13: 'x' lies "
        r"beyond the last named column",
    ):
        _read_text(
            tmp_path,
            HEADER.replace("\n", ",,\n") + "P1,naive,kata,1,s,m,whole,naturalness,3,1,,,\n"
            "P1,naive,kata,2,t,m,whole,naturalness,3,1,,,x\n",
            name="x.csv",
        )


@pytest.mark.parametrize(
    "text, where, message",
    [
        (
            GOOD,
            1,
            "expected a header line with the columns participant, group, block, trial, stimulus, method, part, "
            "scale, value, rt_s, text; the first line names none of them (10 field(s)): is this a response file, "
            "and does it start with its header line?",
        ),
        (
            HEADER.replace("participant", "Participant") + GOOD,
            "header",
            "column names are case-sensitive: found 'Participant' for 'participant'",
        ),
        (HEADER.replace("rt_s", "value") + GOOD, 1, "duplicate column names in the header: value"),
        ("\n" + HEADER + GOOD, 1, "expected a header line naming the columns, found an empty line"),
    ],
)
def test_bad_header(tmp_path, text, where, message):
    with pytest.raises(InputError) as err:
        _read_text(tmp_path, text)
    assert err.value.where == where and message in err.value.detail


def test_unclosed_quote_and_empty_file(tmp_path):
    # an open quote must not swallow the following rows into one participant's text
    text = HEADER + 'P1,naive,kata,1,s,m,whole,free_report,,1,"feet slide\nP2,naive,kata,1,s,m,whole,naturalness,3,1,\n'
    with pytest.raises(InputError, match=r"r.csv, line 2: not valid CSV: unexpected end of data \(a quote opened"):
        _read_text(tmp_path, text)
    with pytest.raises(InputError, match=r"r.csv: empty file; expected a header line"):
        _read_text(tmp_path, "\ufeff\n")


def test_non_utf8_file_names_the_line_and_the_fix(tmp_path):
    text = HEADER + GOOD.replace("feet slide", "Füße rutschen")
    with pytest.raises(InputError) as err:
        _read_text(tmp_path, text, encoding="cp1252")
    assert err.value.where == 3 and "expected UTF-8 text, found byte 0xfc" in err.value.detail
    assert "save the file as 'CSV UTF-8'" in err.value.detail


def test_free_report_text_survives_csv_and_sqlite_exactly(study, tmp_path):
    texts = ['  Füße "rutschen", und\r\nder Arm; geht durch!  ', "ß, é, 日本, 'quoted'", "line1\nline2\n", ""]
    frame = study.responses.copy()
    free = np.flatnonzero((frame["scale"] == FREE_REPORT).to_numpy())[: len(texts)]
    frame.loc[free, "text"] = texts
    for suffix in (".csv", ".db"):
        back = rsp.read_responses(rsp.write_responses(frame, tmp_path / f"r{suffix}"))
        assert back.loc[free, "text"].tolist() == texts, suffix
        assert (back["text"] == frame["text"]).all(), suffix


def test_file_that_is_not_an_sqlite_database(tmp_path):
    path = tmp_path / "r.db"
    path.write_text(HEADER + GOOD, encoding="utf-8")
    with pytest.raises(InputError, match=r"r.db: not a readable SQLite database"):
        rsp.read_responses(path)


# --- the format version --------------------------------------------------------------------------


def _meta(db, value) -> None:
    with sqlite3.connect(db) as con:
        con.execute(f"UPDATE {META_TABLE} SET value = ? WHERE key = ?", (value, FORMAT_KEY))
    con.close()


def _version(db):
    with sqlite3.connect(db) as con:
        return read_version(con, db)


def test_an_sqlite_file_carries_the_format_version(study, tmp_path):
    db = rsp.write_responses(study.responses.head(30), tmp_path / "r.db")
    with sqlite3.connect(db) as con:
        rows = con.execute(f"SELECT key, value FROM {META_TABLE}").fetchall()
    con.close()
    assert rows == [(FORMAT_KEY, FORMAT)] and FORMAT == "morphlab.responses/1"
    assert _version(db) == VERSION
    _meta(db, "morphlab.responses/1.7")  # a later minor version adds only what this reader may ignore
    pd.testing.assert_frame_equal(rsp.read_responses(db), rsp.read_responses(rsp.write_responses(
        study.responses.head(30), tmp_path / "same.db")))  # fmt: skip


@pytest.mark.parametrize(
    "value, message",
    [
        (
            "morphlab.responses/2.1",
            "expected format version 1.x of morphlab.responses (the versions this morphlab reads), found version 2.1 "
            "('morphlab.responses/2.1'), written by a newer morphlab: update morphlab to read it",
        ),
        ("2", "expected 'morphlab.responses/1', found '2'"),
        ("morphlab.stimulus-set/1", "expected 'morphlab.responses/1', found 'morphlab.stimulus-set/1'"),
        ("'; DROP TABLE responses; --", "expected 'morphlab.responses/1', found \"'; DROP TABLE responses; --\""),
    ],
    ids=["newer major", "no tag", "another format", "sql as the value"],
)
def test_a_database_of_another_format_version_is_refused_naming_the_file_and_versions(
    study, tmp_path, capsys, value, message
):
    db = rsp.write_responses(study.responses, tmp_path / "lab data %41.db")
    _meta(db, value)
    with pytest.raises(InputError) as err:
        rsp.read_responses(db)
    assert str(err.value) == f"{db}, {META_TABLE}.{FORMAT_KEY}: {message}"
    out = tmp_path / "res"
    rc = main(["analyze", str(protocol_file("paper_analysis.toml")), "--data", str(db), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and err.strip() == f"morphlab analyze: {db}, {META_TABLE}.{FORMAT_KEY}: {message}"
    assert not out.exists()  # refused before anything was written
    with sqlite3.connect(db) as con:  # and the table is still there
        assert con.execute(f"SELECT COUNT(*) FROM {TABLE}").fetchone()[0] == len(study.responses)
    con.close()


def test_files_without_a_version_are_read_as_version_1(study, tmp_path):
    """CSV files, databases made before the version was stored, another tool's meta table, a session database."""
    frame = study.responses.head(40)
    stamped = rsp.read_responses(rsp.write_responses(frame, tmp_path / "r.db"))
    pd.testing.assert_frame_equal(rsp.read_responses(rsp.write_responses(frame, tmp_path / "r.csv")), stamped)
    for case in ("no meta table", "no key", "another tool's meta"):
        db = rsp.write_responses(frame, tmp_path / f"{case}.db")
        with sqlite3.connect(db) as con:
            con.execute(f"DROP TABLE {META_TABLE}")
            if case == "no key":
                con.execute(f"CREATE TABLE {META_TABLE} (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
                con.execute(f"INSERT INTO {META_TABLE} VALUES ('schema', '2')")
            if case == "another tool's meta":
                con.execute(f"CREATE TABLE {META_TABLE} (name TEXT, content BLOB)")
        con.close()
        assert _version(db) == VERSION, case
        pd.testing.assert_frame_equal(rsp.read_responses(db), stamped)
    session = SessionDB(tmp_path / "sessions.db")  # the session's database carries the format
    try:
        assert read_version(session.con, session.path) == VERSION
        stored = session.con.execute(f"SELECT value FROM {META_TABLE} WHERE key = ?", (FORMAT_KEY,)).fetchone()
        assert stored == (FORMAT,)
    finally:
        session.close()
    with sqlite3.connect(session.path) as con:  # a newer major version is refused on resume, and left as it is
        con.execute(f"UPDATE {META_TABLE} SET value = 'morphlab.responses/2.0' WHERE key = ?", (FORMAT_KEY,))
    con.close()
    with pytest.raises(InputError, match="found version 2.0"):
        SessionDB(session.path)
    with sqlite3.connect(session.path) as con:
        row = con.execute(f"SELECT value FROM {META_TABLE} WHERE key = ?", (FORMAT_KEY,)).fetchone()
        assert row == ("morphlab.responses/2.0",)
    con.close()


@pytest.mark.parametrize("command", [["session", "export", "{db}", "--out", "{out}"], ["session", "status", "{db}"]])
def test_session_commands_refuse_a_newer_database(tmp_path, capsys, command):
    """export and status read a session database only in a format they know (exit 2, one line, nothing written)."""
    SessionDB(tmp_path / "s.db").close()
    with sqlite3.connect(tmp_path / "s.db") as con:
        con.execute(f"UPDATE {META_TABLE} SET value = 'morphlab.responses/3.1' WHERE key = ?", (FORMAT_KEY,))
    con.close()
    args = [a.format(db=tmp_path / "s.db", out=tmp_path / "out") for a in command]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "found version 3.1" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()
