"""Movie timing that keeps each movie's duration at any refresh rate, the refuse-nonmultiple option, timing flags
and the session's timing summary, and what a resumed session shows (instructions, block and practice intros).
Real PsychoPy under Xvfb: flips paced by the clock at the protocol's refresh rate (no vsync)."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from morphlab.experiment.database import ADDED_COLUMNS, SessionDB
from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.timing import LATE, due_frame, held_frames, planned_refreshes
from tests.session_harness import (
    REPO,
    Events,
    Input,
    drive,
    plan_pages,
    session_command,
    xdisplay,  # noqa: F401  (a fixture)
)
from tests.stimset import PAPER_IDS, make_set
from tests.test_session_window import _start, _trials

pytestmark = pytest.mark.slow  # movies played in PsychoPy windows (not in the quick lane)

DEMO = REPO / "protocols" / "session_demo.toml"
LOCO = [t for t in PAPER_IDS if t[1] == "locomotion"]
INFO = [f"--info={kv}" for kv in ("group=naive", "martial_arts=no", "martial_arts_years=0", "age=30")]
INFO += ["--info=sex=female", "--info=vision=normal"]


def _protocol(tmp_path: Path, **display) -> Path:
    """The demo protocol with [display] fields set (TOML values)."""
    text = DEMO.read_text(encoding="utf-8")
    for key, value in display.items():
        if f"\n{key} = " in text:
            start = text.index(f"\n{key} = ") + 1
            text = text[:start] + f"{key} = {value}" + text[text.index("\n", start) :]
        else:
            text = text.replace("[display]\n", f"[display]\n{key} = {value}\n", 1)
    path = tmp_path / "protocol.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("hz", [60, 75, 100, 120, 144, 50, 30])
def test_schedule_keeps_the_duration(hz):
    """The planned schedule: the blank after the movie within half a refresh of its duration, frames in order,
    each frame at least once when the display is at least as fast as the movie."""
    frames, fps = 90, 60.0
    planned = planned_refreshes(frames, fps, hz)
    assert abs(sum(planned) / hz - frames / fps) <= 0.5 / hz + 1e-12
    order = [due_frame(s, fps, hz) for s in range(sum(planned))]
    assert order == sorted(order)
    if hz >= fps:
        assert min(planned) >= 1 and max(planned) - min(planned) <= 1  # held for n or n + 1 refreshes
    assert held_frames(order, list(range(len(order) + 1)), frames, fps, hz) == 0  # the schedule holds nothing


PLAYER = """
import json, sys, time
from dataclasses import replace
from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.screens import movie
from morphlab.experiment.screens.ui import Screen
from morphlab.manifest import read_set

protocol = read_protocol(sys.argv[1])
sset = read_set(sys.argv[2])
stim = sset.stimuli["loco_walk"]
screen = Screen(replace(protocol.display, fullscreen=False, size=(320, 240)), protocol.texts)
uploads = []
upload = movie._upload
def counted(image, frame, w, h):
    uploads.append(1)
    if slow:
        time.sleep(slow)
    upload(image, frame, w, h)
movie._upload = counted
slow = 0
movie.play(screen, sset, stim, 60, True, "native")  # warm up: the first flips of a window are slow
for hz, slow in [(60, 0), (75, 0), (144, 0), (100, 0), (120, 0), (60, 0.04)]:
    uploads.clear()
    s = movie.play(screen, sset, stim, hz, True, "native")
    print(json.dumps({"hz": hz, "slow": slow, "duration": s.duration_s, "intended": s.intended_s,
        "shown": s.frames_shown, "skipped": s.skipped, "held": s.held, "frames": s.movie_frames,
        "intervals": s.intervals.tolist(), "uploads": len(uploads), "flag": s.flag(None, 1)}), flush=True)
screen.close()
"""


def test_player_keeps_the_movie_duration_at_any_refresh(xdisplay, tmp_path):  # noqa: F811
    """A 60 fps movie at 60, 75, 100, 120 and 144 Hz lasts its own duration within one refresh period (late flips
    are made up by skipping); frames shown + skipped = the movie's frames, each shown frame uploaded once, skipped
    ones never; with no late flip nothing is held or skipped and there is one flip per planned refresh. Uploads
    slowed to 40 ms at 60 Hz: frames are skipped to keep time, held frames counted, the showing flagged."""
    stimuli = make_set(tmp_path / "set", ids=LOCO[:1], frames=30)  # 0.5 s at 60 fps
    done = subprocess.run(
        [sys.executable, "-c", PLAYER, str(DEMO), str(stimuli)], env=xdisplay, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-3000:]
    for r in map(json.loads, done.stdout.splitlines()):
        period = 1 / r["hz"]
        case = f"{r['hz']} Hz, uploads {r['slow']} s: {r}"
        assert r["frames"] == 30 and r["shown"] + r["skipped"] == 30, case
        # skipped frames are never uploaded, shown ones once (one more: uploaded, then past the movie's end)
        assert r["shown"] <= r["uploads"] <= r["shown"] + 1, case
        late = sum(v > LATE * period for v in r["intervals"])
        # the duration is kept within a period unless the blank itself came late (a busy machine at the end:
        # late flips before it are made up, not added up)
        last = r["intervals"][-1]
        bound = last if last > LATE * period + r["slow"] else period + r["slow"]
        assert abs(r["duration"] - r["intended"]) <= bound, case
        if r["slow"]:
            assert r["skipped"] >= 10 and r["held"] >= 5, case
            assert r["flag"] == f"{r['skipped']} of 30 frames skipped (more than 1)", case
        elif not late:
            assert (r["skipped"], r["held"], r["flag"]) == (0, 0, None), case
            assert len(r["intervals"]) == sum(planned_refreshes(30, 60, r["hz"])), case


def test_refuse_nonmultiple_refuses_before_any_window(tmp_path):
    """timing = "refuse-nonmultiple" with a 75 Hz display and 60 fps movies: one line naming the movie, its fps
    and the refresh, before anything else: without a display (no window could open) and before the database.
    At 120 Hz the check passes (and the session stops at the missing display instead)."""
    stimuli = make_set(tmp_path / "set", ids=LOCO, frames=6)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    db = tmp_path / "s.db"
    for hz, expected in [(75, "refuse"), (120, "display")]:
        protocol = _protocol(tmp_path, timing='"refuse-nonmultiple"', refresh_hz=hz)
        cmd = session_command(protocol, stimuli, db, "P01", *INFO)
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=60)
        lines = done.stderr.splitlines()
        assert done.returncode == 2 and len(lines) == 1, done.stderr
        if expected == "refuse":
            assert lines[0].endswith(
                f": {protocol}, display.timing: refuse-nonmultiple: movie loco_walk is 60 fps and the "
                f"display refreshes at 75 Hz (display.refresh_hz), not a multiple of 60; use a display at a "
                'multiple of the movie rate, or timing = "keep-duration" (frames held or skipped to keep each '
                "movie's duration)"
            )
            assert not db.exists()
        else:
            assert "expected a display" in lines[0]


SLOW = """
import sys, time
from morphlab.experiment.screens import movie
upload = movie._upload
movie._upload = lambda *a: (time.sleep(0.04), upload(*a))  # a machine too slow for 60 Hz
from morphlab.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_late_trials_are_flagged_and_summarized(xdisplay, tmp_path):  # noqa: F811
    """A session whose frames are uploaded too slowly for 60 Hz: every trial skips frames and is flagged
    (max_dropped_frames = 1); a small duration threshold flags the duration too; the session ends with one
    timing line on stderr, the same text as its timing event."""
    stimuli = make_set(tmp_path / "set", ids=LOCO, frames=12)
    db = tmp_path / "s.db"
    protocol = _protocol(tmp_path, max_duration_error_ms=0)
    cmd = session_command(protocol, stimuli, db, "SIM01", "--simulate")
    done = subprocess.run(
        [sys.executable, "-c", SLOW, *cmd[3:]], env=xdisplay, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0 and "completed" in done.stdout, done.stdout + done.stderr
    con = sqlite3.connect(db)
    try:
        rows = con.execute(
            "SELECT seq, stimulus, intended_s, duration_s, frames_shown, skipped, held, timing_flag FROM trials"
        ).fetchall()
        summary = con.execute("SELECT detail FROM events WHERE kind = 'timing'").fetchall()
    finally:
        con.close()
    assert len(rows) == 8  # the practice movie and seven rated ones
    for seq, _, intended, duration, shown, skipped, held, flag in rows:
        assert intended == pytest.approx(12 / 60) and shown + skipped == 12 and skipped >= 2 and held >= 1
        assert f"{skipped} of 12 frames skipped (more than 1)" in flag, seq
        if abs(duration - intended) > 1e-9:
            assert "more than 0.0 ms" in flag, seq
    timing = [line for line in done.stderr.splitlines() if line.startswith("morphlab session: timing: ")]
    assert len(summary) == 1 and timing == [f"morphlab session: timing: {summary[0][0]}"]
    worst = max(rows, key=lambda r: abs(r[3] - r[2]))
    assert summary[0][0].startswith(
        f"8 trials, 8 flagged, worst duration error {(worst[3] - worst[2]) * 1000:+.1f} ms (trial {worst[0]} "
    )


def test_an_old_database_gains_the_timing_columns(tmp_path):
    """A database made before the timing columns: opened by the session, the columns are added, its rows kept."""
    db = tmp_path / "old.db"
    SessionDB(db).close()
    con = sqlite3.connect(db)
    for col in ADDED_COLUMNS["trials"]:
        con.execute(f"ALTER TABLE trials DROP COLUMN {col}")
    con.execute(
        "INSERT INTO trials (session, seq, practice, block, stimulus, method, file, sha256, content_hash, "
        "manifest_hash, duration_s) VALUES (1, 1, 0, 'b', 's', 'm', 'f', 'x', 'y', 'z', 0.5)"
    )
    con.commit()
    con.close()
    SessionDB(db).close()
    con = sqlite3.connect(db)
    try:
        have = {r[1] for r in con.execute("PRAGMA table_info(trials)")}
        row = con.execute("SELECT duration_s, intended_s, timing_flag FROM trials").fetchone()
    finally:
        con.close()
    assert set(ADDED_COLUMNS["trials"]) <= have and row == (0.5, None, None)


class Stop(Exception):
    pass


def test_resume_after_escape_shows_instructions_and_intros(xdisplay, tmp_path):  # noqa: F811
    """Escape in practice, then in the block: each resume shows the resume text, the instructions, the block
    intro, and the practice intro when it stopped in practice (the events' screen rows)."""
    stimuli = make_set(tmp_path / "set", ids=LOCO, frames=6)
    db, log = tmp_path / "s.db", tmp_path / "session.log"
    protocol = _protocol(tmp_path, fullscreen="true")  # the window that has the keyboard (no window manager)
    cmd = session_command(protocol, stimuli, db, "P01", *INFO)
    inp, events = Input(xdisplay), Events(db)
    screens: list[list[str]] = []
    after = 0
    for run, escape_at in enumerate([1, 3, None]):
        proc = _start(cmd + ["--resume"] * (run > 0), xdisplay, log)
        events.wait("screen", after=after, proc=proc)
        pages = plan_pages(inp, read_protocol(protocol), _trials(db), "P01", np.random.default_rng(run), {})

        def hook(kind, seq, step, step_kind, what, escape_at=escape_at):
            if kind == "rating" and seq == escape_at and step == -1:
                time.sleep(0.3)
                inp.key("Escape")
                time.sleep(0.2)
                inp.key("y")
                raise Stop

        try:
            drive(inp, events, pages, db, proc, after=after, hook=hook)
        except Stop:
            pass
        proc.wait(30)
        rows = [r for r in events.rows() if r[0] > after]
        screens.append([detail for _, kind, _, detail in rows if kind == "screen"])
        assert any(kind == "timing" for _, kind, _, _ in rows), log.read_text()  # a summary also when escaped
        after = max(r[0] for r in events.rows())
    con = sqlite3.connect(db)
    try:
        assert con.execute("SELECT status, runs FROM sessions").fetchone() == ("completed", 3)
    finally:
        con.close()
    assert screens == [
        ["instructions", "intro", "practice"],
        ["resume", "instructions", "intro", "practice", "practice_end"],
        ["resume", "instructions", "intro", "end"],
    ]


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("timing", '"fast"', "display.timing: expected one of keep-duration, refuse-nonmultiple, found 'fast'"),
        ("max_dropped_frames", "-1", "display.max_dropped_frames: expected a number of frames >= 0, found -1"),
        (
            "max_duration_error_ms",
            '"16"',
            "display.max_duration_error_ms: expected milliseconds >= 0 and <= 10000, found text '16'",
        ),
    ],
)
def test_timing_fields_are_checked(tmp_path, field, value, message):
    from morphlab.errors import InputError

    with pytest.raises(InputError) as exc:
        read_protocol(_protocol(tmp_path, **{field: value}))
    assert str(exc.value).endswith(message)
