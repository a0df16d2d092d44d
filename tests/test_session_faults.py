"""Fault injection: the session process is SIGKILLed at 20 random moments (during a movie, between two
ratings, while typing a report) and resumed each time. After every kill the database passes
PRAGMA integrity_check, every answer given before the kill is in it, and the resume starts at the trial
where the kill happened; at the end the database holds exactly the answers meant."""

from __future__ import annotations

import os
import signal
import sqlite3
import time

import numpy as np
import pytest

from morphlab.experiment.protocol import read_protocol
from tests.session_harness import (
    REPO,
    Events,
    Input,
    drive,
    plan_pages,
    session_command,
    xdisplay,  # noqa: F401  (a fixture)
)
from tests.stimset import make_set
from tests.test_session_window import _start, _trials

pytestmark = pytest.mark.slow  # sessions killed mid-run (not in the quick lane)

PAPER = REPO / "protocols" / "session_paper.toml"
KILLS = 20
SETTLE = 0.3  # an answer counts as given once it has been on screen this long
TEXTS = {1: 'rutscht, "komisch"\nja', 3: "Füße gleiten", 6: "arm, hand", 8: "o'k", 11: "x y"}
OTHER_TEXT = "ok"  # every page has some typing, so a kill while typing can fall on any trial


class Killed(Exception):
    pass


def _state(db) -> tuple[dict, dict, list]:
    """(stimulus, scale, part) -> value, stimulus -> report, trials as (seq, movie_end, done, showings)."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        rows = con.execute("SELECT stimulus, scale, part, value, text FROM responses").fetchall()
        trials = con.execute("SELECT seq, movie_end, done, showings FROM trials ORDER BY seq").fetchall()
    finally:
        con.close()
    values = {(s, sc, p): v for s, sc, p, v, _ in rows if sc != "free_report"}
    texts = {s: t for s, sc, _, _, t in rows if sc == "free_report"}
    return values, texts, trials


def test_sigkill_at_20_random_moments_loses_nothing(xdisplay, tmp_path):  # noqa: F811
    rng = np.random.default_rng(20051)
    stimuli = make_set(tmp_path / "set", frames=9)  # 0.15 s movies
    db, log = tmp_path / "session.db", tmp_path / "session.log"
    info = [f"--info={kv}" for kv in ("group=expert", "martial_arts=no", "martial_arts_years=0", "age=31")]
    cmd = session_command(PAPER, stimuli, db, "K01", *info, "--info=sex=male", "--info=vision=normal")
    inp, events = Input(xdisplay), Events(db)
    proc = _start(cmd, xdisplay, log)
    events.wait("screen", proc=proc)
    trials = _trials(db)
    texts = {seq: TEXTS.get(seq, OTHER_TEXT) for seq, _, _ in trials}
    pages = plan_pages(inp, read_protocol(PAPER), trials, "K01", rng, texts)
    stim_of = {seq: stim for seq, _, stim in trials}
    given: dict[tuple, int] = {}  # every rating on screen for at least SETTLE s before a kill
    typed: dict[str, str] = {}  # the report typed so far, per stimulus
    kills, lost, shown = [], 0, dict.fromkeys(pages, 0)
    after, expected = 0, None
    for run in range(KILLS + 1):
        # the kill: at the m-th movie start, rating or typed character of this run (m small: kills spread
        # over the session and all 20 fall before its end)
        moment = str(rng.choice(["movie", "rate", "type"]))
        target = None if run == KILLS else (moment, int(rng.integers(1, 3 if moment == "movie" else 4)))
        seen = dict.fromkeys(("movie", "rate", "type"), 0)
        where: list[int] = []
        resumed_at: list[tuple] = []

        def hook(kind, seq, step, step_kind, what):
            if expected and kind in ("movie", "rating") and step == -1 and not resumed_at:
                resumed_at.append((kind, seq))
                assert resumed_at[0] == expected, f"run {run} resumed at {resumed_at[0]}, expected {expected}"
            page = pages[seq] if seq in pages else None
            if step_kind == "rate":
                given[(stim_of[seq], *page.keys[what])] = page.values[what]
            elif step_kind == "type":
                typed[stim_of[seq]] = typed.get(stim_of[seq], "") + what
            if kind == "movie":
                shown[seq] += 1
            moment = "movie" if kind == "movie" else step_kind
            if target is None or moment != target[0]:
                return
            seen[moment] += 1
            if seen[moment] < target[1]:
                return
            time.sleep(float(rng.uniform(0.0, 0.12)) if moment == "movie" else SETTLE)
            os.kill(proc.pid, signal.SIGKILL)
            where.append(seq)
            raise Killed(moment)

        try:
            after = drive(inp, events, pages, db, proc, after=after, hook=hook)
        except Killed as exc:
            kills.append(str(exc))
        proc.wait(30)
        values, texts, rows = _state(db)
        lost += sum(values.get(key) != value for key, value in given.items())
        lost += sum(not texts.get(stim, "").startswith(t) for stim, t in typed.items())
        if run == KILLS:
            break
        todo = next(seq for seq, _, done, _ in rows if done is None)
        assert todo == where[0], f"kill {run + 1} on trial {where[0]}, but trial {todo} is the first not done"
        expected = ("rating" if rows[todo - 1][1] is not None else "movie", todo)
        after = max(r[0] for r in events.rows())
        proc = _start([*cmd, "--resume"], xdisplay, log)
    assert proc.returncode == 0 and "completed, 12 of 12" in log.read_text(), log.read_text()[-2000:]
    values, texts, rows = _state(db)
    for seq, page in pages.items():
        for key, value in zip(page.keys, page.values, strict=True):
            assert values[(stim_of[seq], *key)] == value
        assert texts[stim_of[seq]] == page.text
    assert [r[3] for r in rows] == [shown[r[0]] for r in rows], "a movie was shown again without a kill"
    counts = ", ".join(f"{k}: {kills.count(k)}" for k in ("movie", "rate", "type"))
    print(f"\nSIGKILL at {len(kills)} random moments ({counts}); answers lost: {lost}")
    assert len(kills) == KILLS and lost == 0
