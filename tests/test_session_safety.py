"""The session records the movie it shows and loses nothing a participant entered: the manifest checked at open
and every movie again before and while it plays, a resume refused after any movie changed, one process per
session (a lock, taken over after SIGKILL), every SQLite failure one line naming the database, absurd display
values and a second study refused before any session row exists."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from morphlab import manifest
from morphlab.errors import InputError
from morphlab.experiment.database import SessionDB
from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.session import lock_path, prepare
from tests.session_harness import REPO, Events, display, session_command, xdisplay  # noqa: F401  (fixtures)
from tests.stimset import PAPER_IDS, make_set, write_movie

PAPER = REPO / "protocols" / "session_paper.toml"
DEMO = REPO / "protocols" / "session_demo.toml"
INFO = ["group=naive", "martial_arts=no", "martial_arts_years=0", "age=30", "sex=female", "vision=normal"]
LOCO = [t for t in PAPER_IDS if t[1] == "locomotion"]
NO_DISPLAY = {k: v for k, v in os.environ.items() if k != "DISPLAY"}

# sessions in PsychoPy windows (not in the quick lane); prepare() begins sessions only where a window can open
pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("display")]


@pytest.fixture(scope="module")
def paper_set(tmp_path_factory):
    return make_set(tmp_path_factory.mktemp("set"), frames=4)


def _run(*args, env=NO_DISPLAY) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "morphlab.cli", "session", "run", *map(str, args)]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)


def _one_line(done: subprocess.CompletedProcess, *says: str) -> str:
    """The command failed with exit 2 and one line on stderr saying all of ``says``."""
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert all(s in lines[0] for s in says), lines[0]
    assert "Traceback" not in done.stderr
    return lines[0]


def _query(db: Path, sql: str, params: tuple = ()) -> list[tuple]:
    con = sqlite3.connect(db)
    try:
        return con.execute(sql, params).fetchall()
    finally:
        con.close()


def _sessions(db: Path) -> list[tuple]:
    if not db.exists():
        return []
    return _query(db, "SELECT participant, status, protocol_name FROM sessions ORDER BY session")


def _edit_manifest(folder: Path, edit) -> None:
    """Change the manifest's entries and write it back with the set hash the contract computes."""
    path = folder / manifest.MANIFEST
    doc = json.loads(path.read_text())
    edit(doc["stimuli"])
    doc["content_hash"] = manifest.set_hash(doc["stimuli"])
    path.write_text(manifest.dumps(doc))


# --- the manifest, checked when the set is opened -----------------------------------------------------------
@pytest.mark.parametrize(
    ("key", "value", "says"),
    [
        ("width", 4, "stimuli[0].width: movie 'movies/kata_hstmm-constant.mp4' has width 64, the manifest says 4"),
        ("frames", 99999, "stimuli[0].frames: movie 'movies/kata_hstmm-constant.mp4' has frames 4, the manifest"),
        ("width", 100000, "stimuli[0].width: expected a width from 2 to 8192 pixels, found 100000"),
    ],
    ids=["width-4", "frames-99999", "width-100000"],
)
def test_manifest_metadata_unlike_the_movie_refused_at_open(tmp_path, key, value, says):
    folder = make_set(tmp_path / "set", frames=4)

    def edit(items):
        items[0][key] = value
        items[0]["duration_s"] = items[0]["frames"] / items[0]["fps"]

    _edit_manifest(folder, edit)
    db = tmp_path / "s.db"
    done = _run(PAPER, "--stimuli", folder, "--db", db, "--participant", "P01", *[f"--info={i}" for i in INFO])
    _one_line(done, str(folder / "manifest.json"), says)
    assert _sessions(db) == []


def test_resume_refuses_a_movie_replaced_with_its_manifest_entry_updated(tmp_path):
    folder = make_set(tmp_path / "set", frames=4)
    db = tmp_path / "s.db"
    prep = prepare(PAPER, folder, db, "P01", INFO)
    prep.close()
    entry = manifest.read_set(folder).stimuli["loco_limp"]
    recorded = _query(db, "SELECT sha256 FROM trials WHERE stimulus = 'loco_limp'")[0][0]
    assert recorded == entry.sha256 == manifest.sha256_file(entry.path)  # the row says what will be shown

    write_movie(entry.path, 4, seed=99)  # replaced during a break; the manifest's entry and set hash updated
    digest = manifest.sha256_file(entry.path)
    _edit_manifest(folder, lambda items: [e.update(sha256=digest) for e in items if e["id"] == "loco_limp"])
    assert manifest.read_set(folder).content_hash != prep.stimuli.content_hash  # a valid set, but another one
    with pytest.raises(InputError, match=r"stimulus set changed .*changed stimuli: loco_limp \(movie changed\)"):
        prepare(PAPER, folder, db, "P01", resume=True)

    _edit_manifest(folder, lambda items: [e.update(renderer="another GPU") for e in items if e["id"] == "loco_pca"])
    with pytest.raises(InputError, match=r"stimulus set changed"):
        prepare(PAPER, folder, db, "P01", resume=True)
    assert _sessions(db) == [("P01", "running", prep.protocol.name)]


# --- one process per session ----------------------------------------------------------------------------------
def test_a_running_session_is_locked_for_its_process(tmp_path, paper_set):
    db = tmp_path / "s.db"
    prep = prepare(PAPER, paper_set, db, "P01", INFO)
    lock = lock_path(db, prep.session)
    assert lock == tmp_path / "s.db.session-1.lock"
    holder = f"pid {os.getpid()} on {socket.gethostname()} since "
    assert lock.read_text().startswith(holder)
    for resume in (True, False):  # a second resume, or a second run of the same id, while it runs
        with pytest.raises(InputError, match=rf"'P01' in .* is running in another process \({holder}"):
            prepare(PAPER, paper_set, db, "P01", INFO if not resume else (), resume=resume)
    prep.close()
    assert not lock.exists()
    again = prepare(PAPER, paper_set, db, "P01", resume=True)
    assert again.resumed and lock.exists()
    again.close()


def test_a_participant_created_by_two_processes_at_once(tmp_path, paper_set, monkeypatch):
    """The second process looked the id up before the first committed its session: the UNIQUE constraint
    refuses it, as one line."""
    db = tmp_path / "s.db"
    first = prepare(PAPER, paper_set, db, "P01", INFO)
    monkeypatch.setattr(SessionDB, "session_of", lambda self, participant: None)
    with pytest.raises(InputError, match=r"^--participant: participant 'P01' already has a session in .*just now"):
        prepare(PAPER, paper_set, db, "P01", INFO)
    first.close()
    assert _sessions(db) == [("P01", "running", first.protocol.name)]


# --- the database ----------------------------------------------------------------------------------------------
def _db_with_answers(path: Path, paper_set: Path) -> None:
    prep = prepare(PAPER, paper_set, path, "P01", INFO)
    base = {"participant": "P01", "group": "naive", "block": "kata", "trial": 1, "stimulus": "kata_pca"}
    base.update(method="pca", simulated="no", session=prep.session, practice=False)
    for i in range(40):
        prep.db.answer({**base, "trial": i, "stimulus": f"s{i}"}, "whole", "naturalness", 3, 1.0, "x" * 500)
    prep.close()


def _truncated(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])


def _corrupt(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[4096:] = b"\x5a" * (len(data) - 4096)  # every page after the first overwritten
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("kind", ["folder", "text", "truncated", "corrupt"])
def test_database_that_is_no_database_is_one_line(tmp_path, paper_set, kind):
    db = tmp_path / "s.db"
    if kind == "folder":
        db.mkdir()
    elif kind == "text":
        db.write_text("participant,value\nP01,3\n")
    else:
        _db_with_answers(db, paper_set)
        (_truncated if kind == "truncated" else _corrupt)(db)
    before = db.read_bytes() if db.is_file() else None
    done = _run(PAPER, "--stimuli", paper_set, "--db", db, "--participant", "P02", *[f"--info={i}" for i in INFO])
    _one_line(done, str(db), "SQLite")
    if before is not None:
        assert db.read_bytes() == before  # nothing of it overwritten


@pytest.fixture
def ro_mount(tmp_path):
    """A tmpfs, remounted read-only by the test with ``remount_ro()``."""
    where = tmp_path / "ro"
    where.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=8m", "tmpfs", str(where)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.decode().strip()}): needs root and mount rights")

    def remount_ro():
        subprocess.run(["mount", "-o", "remount,ro", str(where)], check=True)

    yield where, remount_ro
    subprocess.run(["umount", str(where)], check=True)


def test_read_only_file_system_is_one_line_and_loses_nothing(tmp_path, paper_set, ro_mount):
    where, remount_ro = ro_mount
    db = where / "s.db"
    _db_with_answers(db, paper_set)
    saved = tmp_path / "saved.db"
    shutil.copy(db, saved)
    remount_ro()
    info = [f"--info={i}" for i in INFO]
    _one_line(_run(PAPER, "--stimuli", paper_set, "--db", db, "--participant", "P01", "--resume"), str(db))
    _one_line(_run(PAPER, "--stimuli", paper_set, "--db", db, "--participant", "P02", *info), str(db))
    _one_line(_run(PAPER, "--stimuli", paper_set, "--db", where / "new.db", "--participant", "P03", *info))
    assert db.read_bytes() == saved.read_bytes()


# --- the protocol --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("size", ["[100000, 100000]", "[true, 800]", "[50, 50]", "[1280.5, 1024]", "[1280]"])
def test_absurd_display_size_refused_before_any_session_row(tmp_path, paper_set, size):
    text = PAPER.read_text().replace("size = [1680, 1050]", f"size = {size}", 1)
    protocol = tmp_path / "p.toml"
    protocol.write_text(text)
    db = tmp_path / "s.db"
    done = _run(protocol, "--stimuli", paper_set, "--db", db, "--participant", "P01", *[f"--info={i}" for i in INFO])
    _one_line(done, f"{protocol}, display.size: expected [width, height] in pixels, each 100..16384")
    assert _sessions(db) == []


def test_one_database_holds_one_study(tmp_path, paper_set):
    db = tmp_path / "s.db"
    prepare(PAPER, paper_set, db, "P01", INFO).close()
    other = tmp_path / "other.toml"
    other.write_text(PAPER.read_text().replace('name = "', 'name = "pilot: ', 1))
    name = re.escape(read_protocol(PAPER).name)
    with pytest.raises(InputError, match=rf"^--db: .* holds the sessions of the study '{name}', .*"
                       rf"is 'pilot: {name}': one database holds one study"):  # fmt: skip
        prepare(other, paper_set, db, "P02", INFO)
    assert [s[0] for s in _sessions(db)] == ["P01"]


# --- in a window (Xvfb), a simulated observer answering ------------------------------------------------------
def _start(cmd: list[str], env: dict, out: Path) -> subprocess.Popen:
    with open(out.with_suffix(".out"), "w") as fo, open(out.with_suffix(".err"), "w") as fe:
        return subprocess.Popen(cmd, env=env, stdout=fo, stderr=fe)


def _order(db: Path) -> list[str]:
    return [r[0] for r in _query(db, "SELECT stimulus FROM trials ORDER BY seq")]


def _answers(db: Path) -> list[tuple]:
    return _query(db, "SELECT stimulus, scale, value, text FROM responses ORDER BY stimulus, scale")


def test_sigkill_leaves_a_stale_lock_that_resume_takes_over(xdisplay, tmp_path):  # noqa: F811
    stimuli = make_set(tmp_path / "set", ids=LOCO, frames=6)
    db, log = tmp_path / "demo.db", tmp_path / "run"
    cmd = session_command(DEMO, stimuli, db, "SIM01", "--simulate")
    proc = _start(cmd, xdisplay, log)
    Events(db).wait("rating", seq=2, proc=proc)
    for extra in (["--resume"], []):  # a second run of the participant while the first runs: refused
        done = subprocess.run([*cmd, *extra], env=xdisplay, capture_output=True, text=True, timeout=60)
        _one_line(done, "'SIM01'", f"is running in another process (pid {proc.pid} on {socket.gethostname()}")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(30)
    assert lock_path(db, 1).exists(), "the killed process's lock file stays (stale)"
    done = subprocess.run([*cmd, "--resume"], env=xdisplay, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "completed, 8 of 8 trials done" in done.stdout, done.stdout + done.stderr
    assert not lock_path(db, 1).exists()
    assert _sessions(db)[0][1] == "completed" and len(_answers(db)) == 7 * 4


def test_movie_swapped_during_the_session_stops_it_cleanly(xdisplay, tmp_path):  # noqa: F811
    stimuli = make_set(tmp_path / "set", ids=LOCO, frames=6)
    db, log = tmp_path / "demo.db", tmp_path / "run"
    cmd = session_command(DEMO, stimuli, db, "SIM01", "--simulate")
    proc = _start(cmd, xdisplay, log)
    Events(db).wait("movie", seq=1, proc=proc)
    victim = _order(db)[4]  # the movie of trial 5
    movie = stimuli / "movies" / f"{victim}.mp4"
    saved = tmp_path / "saved.mp4"
    shutil.copy(movie, saved)
    write_movie(tmp_path / "other.mp4", 40, size=(96, 64), seed=7)  # another size and length
    os.replace(tmp_path / "other.mp4", movie)
    assert proc.wait(120) == 2
    err = log.with_suffix(".err").read_text().strip().splitlines()
    assert [line for line in err if not line.startswith("morphlab session: warning:")] == [err[-1]], err
    assert err[-1].startswith(f"morphlab session run: {stimuli.resolve() / 'manifest.json'}, stimulus {victim}.sha256")
    done = [r[0] for r in _query(db, "SELECT stimulus FROM trials WHERE done IS NOT NULL ORDER BY seq")]
    shown = _query(db, "SELECT showings FROM trials WHERE stimulus = ? AND practice = 0", (victim,))[0][0]
    events = [r[0] for r in _query(db, "SELECT detail FROM events WHERE kind = 'error'")]
    assert _sessions(db)[0][1] == "stopped" and shown == 0 and len(events) == 1
    kept = "the session stopped, every answer stored before is kept (--resume continues it)"
    assert err[-1] == f"morphlab session run: {events[0]}; {kept}"
    assert len(done) == 4 and {a[0] for a in _answers(db)} == set(done[1:])  # trial 1 is practice
    before = _answers(db)

    shutil.copy(saved, movie)  # the right movie back: the session continues at trial 5
    done = subprocess.run([*cmd, "--resume"], env=xdisplay, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "completed, 8 of 8 trials done" in done.stdout, done.stdout + done.stderr
    answers = _answers(db)
    assert set(before) <= set(answers) and len(answers) == 7 * 4


PLAYER = """
import json, sys
from dataclasses import replace
from morphlab.errors import InputError
from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.screens import movie
from morphlab.experiment.screens.ui import Screen
from morphlab.manifest import read_set

uploads = []
upload = movie._upload
movie._upload = lambda image, frame, w, h: (uploads.append(len(frame)), upload(image, frame, w, h))
sset = read_set(sys.argv[2])
stim = sset.stimuli["loco_walk"]
protocol = read_protocol(sys.argv[1])
screen = Screen(protocol.display, protocol.texts)
for name, change in [("ok", {}), ("width", {"width": 32}), ("fewer", {"frames": 12}), ("more", {"frames": 3})]:
    uploads.clear()
    try:
        stats = movie.play(screen, sset, replace(stim, **change), 60.0, True, "native")
        said = f"shown {stats.frames_shown + stats.skipped}"  # a late flip skips a frame on a busy machine
    except InputError as exc:
        said = str(exc)
    print(json.dumps([name, said, uploads]), flush=True)
screen.close()
"""


def test_the_player_checks_the_decoded_stream_against_the_entry(xdisplay, tmp_path):  # noqa: F811
    stimuli = make_set(tmp_path / "set", ids=LOCO[:1], frames=6)
    done = subprocess.run(
        [sys.executable, "-c", PLAYER, str(DEMO), str(stimuli)], env=xdisplay, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-3000:]
    got = {name: (said, uploads) for name, said, uploads in map(json.loads, done.stdout.splitlines())}
    where = f"{stimuli.resolve() / 'manifest.json'}, stimulus loco_walk: movie 'movies/loco_walk.mp4' decodes to"
    assert got["ok"][0] == "shown 6" and 1 <= len(got["ok"][1]) <= 6 and set(got["ok"][1]) == {64 * 48 * 3}
    assert got["width"] == (f"{where} 64x48 pixels, the manifest says 32x48", [])  # nothing uploaded
    assert got["fewer"][0] == f"{where} 6 frames, the manifest says 12"
    assert got["more"] == (f"{where} more than 3 frames, the manifest says 3", [64 * 48 * 3] * 3)


def test_no_display_is_one_line_after_the_checks_and_stores_nothing(tmp_path, paper_set):
    db = tmp_path / "s.db"
    done = _run(PAPER, "--stimuli", paper_set, "--db", db, "--participant", "P01", *[f"--info={i}" for i in INFO])
    _one_line(done, "display: expected a display for the session window", "xvfb-run")
    assert _sessions(db) == []
    bad = _run(PAPER, "--stimuli", tmp_path / "none", "--db", db, "--participant", "P01")
    _one_line(bad, "stimulus set folder not found")  # bad input is still said first
