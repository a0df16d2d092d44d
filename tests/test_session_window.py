"""A whole session of the paper's design in a real PsychoPy window under Xvfb, answered by synthetic mouse and
keyboard input; the database, the export and `morphlab analyze` hold exactly the answers given. Also the
rating page's screenshot."""

from __future__ import annotations

import csv
import json
import os
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from morphlab.analysis.responses import read_responses
from morphlab.experiment.database import SessionDB
from morphlab.experiment.protocol import read_protocol
from tests.session_harness import (
    REPO,
    SCREEN,
    Events,
    Input,
    drive,
    plan_pages,
    session_command,
    to_screen,
    xdisplay,  # noqa: F401  (a fixture)
)
from tests.stimset import PAPER_IDS, make_set

pytestmark = pytest.mark.slow  # PsychoPy windows under Xvfb (not in the quick lane)

PAPER = REPO / "protocols" / "session_paper.toml"
TEXTS = {
    1: 'Füße, "gleiten"\nArme: äöü',  # xdotool types umlauts lower-case only
    4: "kurz, dann",
    7: 'it\'s "ok"',
}


class Stop(Exception):
    pass


def _start(cmd: list[str], env: dict, log: Path) -> subprocess.Popen:
    """The session process, its output to a file (a pipe nobody reads would block it)."""
    with open(log, "w") as fh:
        return subprocess.Popen(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT)


def _trials(db: Path) -> list[tuple[int, str, str]]:
    con = sqlite3.connect(db)
    try:
        return con.execute("SELECT seq, block, stimulus FROM trials ORDER BY seq").fetchall()
    finally:
        con.close()


def _done(db: Path, seq: int) -> bool:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return con.execute("SELECT done FROM trials WHERE seq = ?", (seq,)).fetchone()[0] is not None
    finally:
        con.close()


def test_whole_paper_session_scripted_input(xdisplay, tmp_path):  # noqa: F811
    stimuli = make_set(tmp_path / "set")
    db = tmp_path / "session.db"
    protocol = read_protocol(PAPER)
    info = ["--info", "group=naive", "--info", "martial_arts=yes", "--info", "martial_arts_years=3"]
    info += ["--info", "age=29", "--info", "sex=female", "--info", "vision=corrected to normal"]
    cmd = session_command(PAPER, stimuli, db, "P01", *info)
    inp, events = Input(xdisplay), Events(db)
    log = tmp_path / "session.log"
    proc = _start(cmd, xdisplay, log)
    events.wait("screen", proc=proc)  # the trial list exists once the first screen is up
    pages = plan_pages(inp, protocol, _trials(db), "P01", np.random.default_rng(11), TEXTS)
    wrong = pages[1].values[0] % 5 + 1

    def hook(kind, seq, step, step_kind, what):
        if kind == "rating" and seq == 1 and step == -1:
            time.sleep(0.3)
            inp.click(*pages[1].lay.button_pos)  # nothing answered: the page must stay
            inp.click(*pages[1].lay.box(0, wrong))  # an answer changed later on the same page
            time.sleep(0.3)
            assert not _done(db, 1)
        if kind == "rating" and seq == 3 and step == 1:
            inp.key("Escape")
            time.sleep(0.2)
            inp.key("n")  # no: go on with the page
        if kind == "rating" and seq == 4 and step == 0:
            inp.key("Escape")
            time.sleep(0.2)
            inp.key("y")  # yes: the session ends cleanly, resumable
            raise Stop

    with pytest.raises(Stop):
        drive(inp, events, pages, db, proc, hook=hook)
    proc.wait(30)
    out = log.read_text()
    assert proc.returncode == 3, out  # ended early by the participant, resumable
    assert "escaped, 3 of 12 trials done" in out
    again = f"morphlab session run {PAPER} --stimuli {stimuli} --db {db} --participant P01 --resume"
    assert f"continue with: {again}\n" in out  # the whole command, to copy
    last = max(e[0] for e in events.rows())
    proc = _start([*cmd, "--resume"], xdisplay, log)
    drive(inp, events, pages, db, proc, after=last)
    proc.wait(30)
    out = log.read_text()
    assert proc.returncode == 0 and "completed, 12 of 12 trials done" in out, out

    con = sqlite3.connect(db)
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert con.execute("SELECT status, runs FROM sessions").fetchone() == ("completed", 2)
    shown = con.execute(
        "SELECT seq, trial, block, showings, flips, dropped, flip_intervals, frames_shown, skipped, movie_frames "
        "FROM trials"
    ).fetchall()
    assert [r[1] for r in shown] == list(range(1, 13))
    assert [r[2] for r in shown] == ["kata"] * 5 + ["locomotion"] * 7
    assert all(r[3] == 1 for r in shown), "a movie was shown twice"
    for _, _, _, _, flips, dropped, intervals, frames_shown, skipped, frames in shown:
        # every flip a frame or the blank after the movie; frames late for their time are skipped, not shown late
        assert frames_shown + skipped == frames == 18 and flips > frames_shown and dropped >= 0
        assert len(json.loads(intervals)) == flips - 1
    con.close()

    tidy = read_responses(db)  # the analysis reads the database directly
    assert len(tidy) == 5 * 7 + 7 * 4
    for seq, page in pages.items():
        rows = tidy[tidy["stimulus"] == page.row["stimulus"]]
        got = {(s, p): v for s, p, v in rows[["scale", "part", "value"]].itertuples(index=False) if s != "free_report"}
        assert got == {k: float(v) for k, v in zip(page.keys, page.values, strict=True)}, seq
        assert rows.loc[rows["scale"] == "free_report", "text"].tolist() == [page.text], seq
        assert (rows.loc[rows["scale"] != "free_report", "rt_s"] > 0).all()
    assert set(tidy["simulated"]) == {"no"} and set(tidy["group"]) == {"naive"}

    cli = [sys.executable, "-m", "morphlab.cli", "session", "export", str(db), "--out", str(tmp_path / "export")]
    done = subprocess.run(cli, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    raw = (tmp_path / "export" / "responses.csv").read_bytes()
    assert '"Füße, ""gleiten""\nArme: äöü"'.encode() in raw
    back = read_responses(tmp_path / "export" / "responses.csv")
    cols = ["participant", "group", "trial", "stimulus", "method", "part", "scale", "value", "rt_s", "text"]
    pd.testing.assert_frame_equal(back[cols].reset_index(drop=True), tidy[cols].reset_index(drop=True))
    with open(tmp_path / "export" / "wide" / "P01.csv", newline="", encoding="utf-8") as fh:
        wide = list(csv.DictReader(fh))
    assert len(wide) == 12 and wide[0]["free_report"] == TEXTS[1] and wide[0]["martial_arts"] == "yes"
    assert "trials.csv" in done.stdout

    _analyze_round_trip(db, tmp_path, pages, tidy)


def _analyze_round_trip(db: Path, tmp_path: Path, pages, tidy: pd.DataFrame) -> None:
    """`morphlab analyze` on the database: three more observers (experts, written through the session's own
    SessionDB.answer) make the designs estimable; the naive group's cell means are P01's answers."""
    copy = tmp_path / "analyze.db"
    src, dst = sqlite3.connect(db), sqlite3.connect(copy)
    src.backup(dst)
    src.close()
    dst.close()
    store = SessionDB(copy, ("group", "martial_arts", "martial_arts_years", "age", "sex", "vision"))
    rng = np.random.default_rng(3)
    for k, pid in enumerate(["X01", "X02", "X03"]):
        for r in tidy.itertuples(index=False):
            base = {
                "participant": pid,
                "group": "expert",
                "martial_arts": "yes" if k == 0 else "no",
                "block": r.block,
                "trial": int(r.trial),
                "stimulus": r.stimulus,
                "method": r.method,
                "simulated": "no",
                "session": 99 + k,
                "practice": False,
            }
            value = None if r.scale == "free_report" else int(rng.integers(1, 6))
            store.answer(base, r.part, r.scale, value, 1.0, "" if value is None else None)
    store.close()
    out = tmp_path / "analysis"
    env = dict(os.environ, MPLBACKEND="Agg")
    cmd = [str(REPO / ".venv" / "bin" / "morphlab"), "analyze", str(REPO / "protocols" / "paper_analysis.toml")]
    done = subprocess.run([*cmd, "--data", str(copy), "--out", str(out)], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    means = pd.read_csv(out / "cell_means.csv")
    naive = means[(means["analysis"] == "kata_naturalness") & (means["group"] == "naive")]
    mine = tidy[(tidy["block"] == "kata") & (tidy["scale"] == "naturalness")].set_index("method")["value"]
    assert len(naive) == 5
    for method, mean in naive.set_index("method")["mean"].items():
        assert mean == mine[method]


SHOT = """
import sys
from dataclasses import replace
from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.screens.rating import RatingPage
from morphlab.experiment.screens.ui import Screen

protocol = read_protocol(sys.argv[1])
screen = Screen(replace(protocol.display, fullscreen=False, size=(1280, 1024)), protocol.texts)
page = RatingPage(screen, protocol.block("kata"), {0: 4, 2: 2}, "rutscht, \u201eseltsam\u201c")
page.draw()
screen.win.getMovieFrame(buffer="back")
screen.win.saveMovieFrames(sys.argv[2])
screen.close()
"""


def test_rating_page_screenshot(xdisplay, tmp_path):  # noqa: F811
    """The page as drawn (in its own process, like a session): every scale's five boxes, both end labels,
    the question, the chosen answers, the text box with its text and the button."""
    shot = tmp_path / "rating_page.png"
    done = subprocess.run(
        [sys.executable, "-c", SHOT, str(PAPER), str(shot)], env=xdisplay, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-3000:]
    keep = os.environ.get("MORPHLAB_SCREENSHOT_DIR")  # to look at it
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        (Path(keep) / "rating_page.png").write_bytes(shot.read_bytes())
    from morphlab.experiment.screens.layout import layout

    lay = layout(6, SCREEN[0] / SCREEN[1])
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("L"), dtype=float)

    def ink(x0, y0, x1, y1) -> float:
        """Share of bright pixels in a box given in height units (corners)."""
        (a, b), (c, d) = to_screen(x0, y1), to_screen(x1, y0)
        return float((img[b:d, a:c] > 100).mean())

    half = lay.box_size / 2
    for r, y in enumerate(lay.rows):
        for v in range(1, 6):
            x, _ = lay.box(r, v)
            edge = ink(x - half - 0.004, y - half - 0.004, x - half + 0.004, y + half + 0.004)
            assert edge > 0.15, f"box {v} of scale {r} not drawn"
        assert ink(lay.question_x, y - 0.015, lay.question_x + 0.3, y + 0.015) > 0.02, f"question {r} missing"
        low = ink(lay.low_x - 0.06, y - 0.01, lay.low_x, y + 0.01)  # beside the boxes, in their own columns
        high = ink(lay.high_x, y - 0.01, lay.high_x + 0.06, y + 0.01)
        assert low > 0.02 and high > 0.02, f"end labels of scale {r} missing"
    x4, x3 = lay.box(0, 4)[0], lay.box(0, 3)[0]
    y0 = lay.rows[0]
    assert ink(x4 - 0.02, y0 - 0.02, x4 - 0.012, y0 + 0.02) > 0.9, "the chosen box is not filled"
    assert ink(x3 - 0.02, y0 - 0.02, x3 - 0.012, y0 + 0.02) < 0.1, "an unchosen box is filled"
    tx, ty = lay.text_pos
    w, h = lay.text_size
    assert ink(tx - w / 2 - 0.003, ty - h / 2, tx - w / 2 + 0.003, ty + h / 2) > 0.15, "text box border missing"
    assert ink(tx - w / 2 + 0.01, ty + h / 2 - 0.04, tx, ty + h / 2 - 0.01) > 0.02, "typed text missing"
    bx, by = lay.button_pos
    assert ink(bx - 0.1, by - 0.02, bx + 0.1, by + 0.02) > 0.05, "Continue button missing"


def test_demo_protocol_scripted_with_simulated_observer(xdisplay, tmp_path):  # noqa: F811
    """The README's scripted run: the demo protocol (practice, then the locomotion block in a seeded random
    order) answered by a simulated observer, every row marked simulated, practice kept apart."""
    ids = [t for t in PAPER_IDS if t[1] == "locomotion"]
    stimuli = make_set(tmp_path / "set", ids=ids, frames=6)
    db = tmp_path / "demo.db"
    cmd = session_command(REPO / "protocols" / "session_demo.toml", stimuli, db, "SIM01", "--simulate")
    done = subprocess.run(cmd, env=xdisplay, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "completed, 8 of 8 trials done" in done.stdout, done.stdout + done.stderr
    tidy = read_responses(db)
    assert len(tidy) == 7 * 4 and set(tidy["simulated"]) == {"yes"} and set(tidy["block"]) == {"locomotion"}
    con = sqlite3.connect(db)
    try:
        assert con.execute("SELECT COUNT(*) FROM practice_responses").fetchone()[0] == 4
        order = json.loads(con.execute("SELECT trial_order FROM sessions").fetchone()[0])
        screens = [r[0] for r in con.execute("SELECT detail FROM events WHERE kind = 'screen' ORDER BY id")]
    finally:
        con.close()
    assert order[0] == "loco_walk" and sorted(order[1:]) == sorted(i for i, _, _ in ids)
    assert order[1:] != [i for i, _, _ in ids]  # shuffled (seeded)
    assert screens == ["instructions", "intro", "practice", "practice_end", "end"]
