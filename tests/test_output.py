"""morphlab.output: atomic writes, output checks before the work, run folders that never mix, spreadsheet-safe text."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from morphlab.errors import InputError
from morphlab.output import (
    INDEX,
    LOCK,
    Lock,
    RunFolder,
    atomic_open,
    check_output_file,
    connect_sqlite,
    from_spreadsheet,
    inside,
    is_complete,
    os_errors,
    spreadsheet_safe,
    sqlite_errors,
    write_text,
)


def test_atomic_write_keeps_the_old_file_when_the_writer_fails(tmp_path):
    target = tmp_path / "a.csv"
    target.write_text("old\n")
    with pytest.raises(RuntimeError), atomic_open(target) as fh:
        fh.write("half of the new")
        raise RuntimeError("killed")
    assert target.read_text() == "old\n"
    assert os.listdir(tmp_path) == ["a.csv"]  # no temporary file left behind
    write_text(target, "new\n")
    assert target.read_text() == "new\n" and os.listdir(tmp_path) == ["a.csv"]


def test_output_file_checks_name_the_option_and_the_problem(tmp_path):
    prototype = tmp_path / "a.bvh"
    prototype.write_text("x")
    (tmp_path / "folder.bvh").mkdir()
    cases = {
        "": "empty",
        str(tmp_path / "folder.bvh"): "found the folder",
        str(prototype / "out.bvh"): "found a file at",
        str(tmp_path / "missing" / "out.bvh"): "found nothing at",
        str(tmp_path / "out.txt"): "expected a .bvh file",
        str(tmp_path / "." / "a.bvh"): "is the input",
    }
    for path, words in cases.items():
        with pytest.raises(InputError, match=words) as info:
            check_output_file(path, "--out", [prototype], (".bvh",))
        assert str(info.value).startswith("--out: ")
    with pytest.raises(InputError, match="empty"):
        check_output_file(None)
    os.link(prototype, tmp_path / "hard.bvh")  # the same file under another name
    os.symlink(prototype, tmp_path / "soft.bvh")
    for alias in ("hard.bvh", "soft.bvh"):
        with pytest.raises(InputError, match="is the input"):
            check_output_file(tmp_path / alias, "--out", [prototype], (".bvh",))
    assert check_output_file(tmp_path / "new.bvh", "--out", [prototype], (".bvh",)) == tmp_path / "new.bvh"


def test_read_only_outputs_are_refused_even_for_root(tmp_path):
    kept = tmp_path / "kept.bvh"
    kept.write_text("x")
    kept.chmod(0o444)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        with pytest.raises(InputError, match="read-only"):
            check_output_file(kept)
        with pytest.raises(InputError, match="read-only"):
            check_output_file(locked / "new.bvh")
        with pytest.raises(InputError, match="writable folder"):
            RunFolder(locked, "validate")
    finally:
        locked.chmod(0o755)


def test_inside_confines_paths(tmp_path):
    assert inside(tmp_path, "a/b.bvh", "morph.out") == (tmp_path / "a" / "b.bvh").resolve()
    for bad in ("../x.bvh", "/etc/passwd", "a/../../x"):
        with pytest.raises(InputError, match="expected a path inside"):
            inside(tmp_path, bad, "morph.out", "p.toml")


def test_run_folder_replaces_its_own_files_and_refuses_foreign_ones(tmp_path):
    out = tmp_path / "run"
    with RunFolder(out, "validate") as run:
        run.write_text("a.csv", "1")
        run.write_text("sub/b.csv", "2")
        assert not is_complete(out)
    assert is_complete(out)
    index = json.loads((out / INDEX).read_text())
    assert index["kind"] == "validate" and index["files"] == ["a.csv", "sub/b.csv"]
    with RunFolder(out, "validate") as run:  # a second run of the same kind: the earlier files go
        run.write_text("c.csv", "3")
    assert sorted(p.name for p in out.rglob("*") if p.is_file()) == [INDEX, "c.csv"]
    (out / "notes.txt").write_text("the lab's own notes")
    with pytest.raises(InputError, match="notes.txt.*--force"):
        RunFolder(out, "validate")
    with pytest.raises(InputError, match="'validate' run, not 'demo'"):
        RunFolder(out, "demo")
    assert (out / "notes.txt").exists() and (out / "c.csv").exists()  # a refusal changes nothing
    with RunFolder(out, "demo", force=True) as run:
        run.write_text("d.csv", "4")
    assert sorted(p.name for p in out.rglob("*") if p.is_file()) == [INDEX, "d.csv"]
    (tmp_path / "file").write_text("x")
    for bad, words in (
        (tmp_path / "file", "found the file"),
        ("", "empty"),
        (tmp_path / "file" / "x", "cannot create"),
    ):
        with pytest.raises(InputError, match=words):
            RunFolder(bad, "validate")


def test_a_run_that_fails_before_writing_leaves_the_earlier_results(tmp_path):
    with RunFolder(tmp_path, "validate") as run:
        run.write_text("validation.csv", "earlier")
    with pytest.raises(ValueError), RunFolder(tmp_path, "validate"):
        raise ValueError("bad input found after the folder was checked")
    assert (tmp_path / "validation.csv").read_text() == "earlier" and is_complete(tmp_path)
    with pytest.raises(ValueError), RunFolder(tmp_path, "validate") as run:
        run.write_text("validation.csv", "half")
        raise ValueError("killed midway")
    assert not is_complete(tmp_path)  # a half-finished run never passes for a finished one


def test_inputs_in_the_folder_are_never_removed(tmp_path):
    motion = tmp_path / "walk.bvh"
    motion.write_text("x")
    with pytest.raises(InputError, match="walk.bvh' lies in the output folder"):
        RunFolder(tmp_path, "validate", force=True, inputs=[motion])
    assert motion.read_text() == "x"


def test_adopted_nested_runs_are_replaced_with_the_outer_one(tmp_path):
    with RunFolder(tmp_path, "demo") as run:
        run.write_text("validation.csv", "1")
        with RunFolder(tmp_path / "analysis", "analyze") as inner:
            inner.write_text("report.html", "r")
        assert "analysis/report.html" in run.adopt("analysis")
    with RunFolder(tmp_path, "demo") as run:  # the analysis folder of the earlier demo is the demo's own
        run.write_text("validation.csv", "2")
    assert not (tmp_path / "analysis").exists()


@settings(max_examples=300, deadline=None)
@given(st.text())
def test_spreadsheet_safe_never_starts_a_formula_and_round_trips(text):
    safe = spreadsheet_safe(text)
    assert not safe.startswith(("=", "+", "-", "@", "\t", "\r", "\n"))
    assert from_spreadsheet(safe) == text
    assert spreadsheet_safe(1.5) == 1.5 and spreadsheet_safe("walk") == "walk"


def test_temporary_files_of_a_killed_run_belong_to_it(tmp_path):
    # SIGKILL inside atomic_open leaves ".name.XXXX.part"; the next run of the same kind takes it as its own
    out = tmp_path / "run"
    with RunFolder(out, "analyze") as run:
        run.write_text("figures/a.png", "x")
    (out / "figures" / ".a.png.k3x_9q2z.part").write_text("half")
    (out / f".{INDEX}.abcd1234.part").write_text("{")
    with RunFolder(out, "analyze") as run:
        run.write_text("b.csv", "y")
    assert sorted(p.name for p in out.rglob("*") if p.is_file()) == sorted([INDEX, "b.csv"])
    (out / ".stray.csv.zz.part").write_text("half")  # not a file this run wrote: foreign
    with pytest.raises(InputError, match="other files"):
        RunFolder(out, "analyze")
    first = tmp_path / "first"  # a first run killed while it wrote its first index: no index, only its temp file
    first.mkdir()
    (first / f".{INDEX}.zz.part").write_text("{")
    with RunFolder(first, "analyze") as run:
        run.write_text("a.csv", "x")
    assert sorted(p.name for p in first.iterdir()) == [INDEX, "a.csv"]


def test_a_second_run_into_a_folder_in_use_is_refused_and_the_lock_goes_with_the_run(tmp_path):
    out = tmp_path / "run"
    with RunFolder(out, "validate") as run:
        run.write_text("a.csv", "1")
        with pytest.raises(InputError, match="another morphlab run is writing into"):
            RunFolder(out, "validate")
        assert (out / LOCK).exists()
    assert not (out / LOCK).exists()  # released and removed with the run
    with RunFolder(out, "validate") as run:  # free again
        run.write_text("b.csv", "2")


def test_a_lock_left_by_a_killed_process_is_taken_over(tmp_path):
    lock = tmp_path / "x.lock"
    code = (
        "from morphlab.output import Lock; import os; "
        + f"held = Lock({str(lock)!r}); held.acquire(); os.kill(os.getpid(), 9)"
    )
    subprocess.run([sys.executable, "-c", code])
    assert lock.exists()  # the killed holder left its file
    held = Lock(lock)
    assert held.acquire() and not Lock(lock).acquire()
    held.release()
    assert not lock.exists() and Lock(lock).acquire()


def test_outputs_never_replace_inputs_the_folder_or_its_index(tmp_path):
    out = tmp_path / "run"
    protocol = tmp_path / "p.toml"
    protocol.write_text("x")
    with RunFolder(out, "build", inputs=[protocol]) as run:
        for name in ("x/..", ".", INDEX, LOCK, "../escape.csv", "../p.toml"):
            with pytest.raises(InputError):
                run.path(name)
    source = out / "in.bvh"
    source.write_text("x")
    with pytest.raises(InputError, match="would be removed"):
        RunFolder(out, "build", force=True, inputs=[source])  # --force would delete the input
    with pytest.raises(InputError, match="would be removed"):
        RunFolder(tmp_path, "build", force=True, inputs=[out])  # a folder of inputs too
    assert source.read_text() == "x"


def test_keep_registers_an_earlier_file_without_removing_it(tmp_path):
    out = tmp_path / "run"
    with RunFolder(out, "build") as run:
        run.write_text("kept.mp4", "movie")
        run.write_text("old.mp4", "stale")
    with RunFolder(out, "build") as run:
        run.keep("kept.mp4")
        run.write_text("new.mp4", "fresh")
        with pytest.raises(ValueError):
            run.keep("old.mp4")  # too late: the run has begun writing
    assert sorted(p.name for p in out.iterdir()) == [INDEX, "kept.mp4", "new.mp4"]
    assert json.loads((out / INDEX).read_text())["files"] == ["kept.mp4", "new.mp4"]


@pytest.mark.parametrize("name", ["s%41.db", "study#1.db", "a?mode=ro.db", "file:x.db"])
def test_databases_are_opened_by_their_path_never_as_a_uri(tmp_path, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    for decoy in ("sA.db", "study", "a", "x.db"):
        sqlite3.connect(decoy).execute("CREATE TABLE decoy (x)").connection.commit()
    sqlite3.connect(str(tmp_path / name)).execute("CREATE TABLE real (x)").connection.commit()
    con = connect_sqlite(name, readonly=True)
    assert [r[0] for r in con.execute("SELECT name FROM sqlite_master")] == ["real"]
    with pytest.raises(sqlite3.OperationalError, match="readonly"):
        con.execute("CREATE TABLE t (x)")


def test_files_that_are_no_database_are_one_error_naming_them(tmp_path):
    text = tmp_path / "notes.db"
    text.write_text("not a database, but long enough to be read as one " * 20)
    good = tmp_path / "good.db"
    con = sqlite3.connect(good)
    con.executescript("CREATE TABLE t (x); " + "INSERT INTO t VALUES (randomblob(4000));" * 20)
    con.close()
    truncated = tmp_path / "cut.db"
    truncated.write_bytes(good.read_bytes()[:5000])
    for path, found in [(text, "not a readable SQLite database"), (tmp_path, "found the folder"),
                        (tmp_path / "none.db", "database not found")]:  # fmt: skip
        with pytest.raises(InputError, match=found) as err:
            connect_sqlite(path)
        assert str(path) in str(err.value)
    with pytest.raises(InputError, match="cut.db.*not a readable SQLite database"):  # fails at the first read
        with sqlite_errors(truncated):
            connect_sqlite(truncated).execute("SELECT count(*) FROM t").fetchone()
    assert connect_sqlite(tmp_path / "new.db", create=True) is not None


def test_os_errors_name_the_file_and_say_what_happened(tmp_path):
    with pytest.raises(InputError, match=r"out\.mp4: cannot write: no space left on the device"):
        with os_errors(tmp_path / "out.mp4"):
            with open("/dev/full", "w") as fh:
                fh.write("x")
                fh.flush()


def test_a_registered_folder_owns_its_files_and_its_temporary_twin(tmp_path):
    out = tmp_path / "run"
    with RunFolder(out, "build") as run:
        frames = run.path("movie")  # a movie of PNG frames: a folder
        frames.mkdir()
        (frames / "frame_0.png").write_text("0")
    (out / ".movie.x.part").mkdir()  # the temporary folder of a later run that was killed
    (out / ".movie.x.part" / "frame_0.png").write_text("half")
    (out / "sheet.png").write_text("made by another command")
    with pytest.raises(InputError, match="sheet.png"):
        RunFolder(out, "build")
    with RunFolder(out, "build", owns=("sheet.png",)) as run:  # the kind owns it wherever it came from
        run.keep("movie")
        run.write_text("b.csv", "b")
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == [
        INDEX, "b.csv", "movie/frame_0.png"
    ]  # fmt: skip
    with RunFolder(out, "other-kind", force=True, owns=("x",)) as run:
        run.write_text("c.csv", "c")
    assert sorted(p.name for p in out.rglob("*") if p.is_file()) == [INDEX, "c.csv"]


def test_every_command_lets_go_of_its_folder_however_it_ends(tmp_path):
    from morphlab.cli import main
    from morphlab.stimuli import builtin_prototypes, write_bvh
    from morphlab.stimuli.core.ops import trim

    walk = tmp_path / "walk.bvh"
    write_bvh(trim(builtin_prototypes()["walk"], 0, 60), walk)
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nnonsense\n")
    out = tmp_path / "checks"
    assert main(["stimuli", "validate", str(bad), "--out", str(out)]) == 2  # fails inside the claimed folder
    assert not (out / LOCK).exists()
    assert main(["stimuli", "validate", str(walk), "--out", str(out)]) == 0  # the same process, the same folder
    assert not (out / LOCK).exists() and is_complete(out)
    dropped = RunFolder(tmp_path / "dropped", "x")  # never entered: the lock goes with the object
    del dropped
    RunFolder(tmp_path / "dropped", "x").close()
