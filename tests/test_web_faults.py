"""The browser session's server under faults and load, over real HTTP on loopback: `morphlab session serve`
SIGKILLed at seeded random moments while scripted participants answer (some retrying each request as the page
does, some reopening the link), and many participants at once; checked against the database: no answer lost,
none stored twice, every participant at the right trial after each restart, the file intact."""

from __future__ import annotations

import random
import sqlite3
import threading
import time

import pytest

from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.stimuli import open_stimuli
from morphlab.experiment.trials import assign_list, plan_trials
from morphlab.experiment.web import vendor
from tests.stimset import make_set
from tests.web_harness import (
    DEMO,
    DEMO_IDS,
    ApiParticipant,
    Server,
    answer_concurrently,
    complete_reopening,
    http_post,
    lost_and_duplicated,
)

pytestmark = pytest.mark.slow  # a server killed while participants answer (not in the quick lane)

pytest.importorskip("starlette")
pytest.importorskip("httpx")
if not vendor.DEFAULT_NPM.joinpath("node_modules", "jspsych").is_dir():
    pytest.skip(f"jsPsych not installed in {vendor.DEFAULT_NPM} (run scripts/setup.sh)", allow_module_level=True)


@pytest.fixture(scope="module")
def demo_set(tmp_path_factory):
    return make_set(tmp_path_factory.mktemp("set"), ids=DEMO_IDS, frames=6)


def _planned_movies(demo_set, participant: str) -> list[tuple[int, str]]:
    """(seq, movie URL) of the participant's planned trials, in the lab session's order."""
    protocol = read_protocol(DEMO)
    trials = plan_trials(protocol, open_stimuli([demo_set], verify=False), assign_list(protocol, participant))
    return [(t.seq, f"movies/{t.stimulus.id}{t.stimulus.path.suffix.lower()}") for t in trials]


def _check_database(db, participants: list[ApiParticipant]) -> None:
    """Every answer given stored once and as given; every trial done, its movie stored once; the file intact."""
    assert lost_and_duplicated(db, participants) == (0, 0)
    with sqlite3.connect(db) as con:
        assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        assert con.execute("SELECT COUNT(*) FROM trials WHERE done IS NULL").fetchone() == (0,)
        assert con.execute("SELECT COUNT(*) FROM trials WHERE showings != 1").fetchone() == (0,)
        assert con.execute("SELECT COUNT(DISTINCT status), MIN(status) FROM sessions").fetchone() == (1, "completed")
        assert con.execute("SELECT COUNT(*) FROM sessions").fetchone() == (len(participants),)


def _progress(db, than: int, timeout: float = 60.0) -> None:
    """Wait until the database holds more than `than` answers (at most `timeout` s; the test then says so)."""
    end = time.monotonic() + timeout
    while _answers(db) <= than and time.monotonic() < end:
        time.sleep(0.05)


@pytest.mark.parametrize("kills", [3, pytest.param(20, marks=pytest.mark.slow)])
def test_the_server_killed_at_random_moments_loses_and_duplicates_nothing(demo_set, tmp_path, kills):
    """SIGKILL at `kills` seeded random moments while three participants at a time answer over HTTP (each new
    one as the one before ends): two retry every request until the server confirms it (as the page does), one
    reopens the link after each lost connection (a new run that resumes). After the last kill the participants
    finish. Every answer is stored once, every step of every participant is the trial after the last one it
    finished (`ApiParticipant.check_order`), the trials come in the participant's planned order, and the file
    passes integrity_check after every kill."""
    db = tmp_path / "web.db"
    server = Server(demo_set, db).start()
    killing = threading.Event()
    killing.set()
    done: list[ApiParticipant] = []
    errors: list[BaseException] = []

    def answer(k: int) -> None:
        reopen = k == 2
        try:
            for n in range(100):
                if n and not killing.is_set():
                    return
                post = http_post(server.url, pause_s=0.02, reopen=reopen)
                p = ApiParticipant(post, f"P{k + 1}{n:02d}", check_order=True)
                last = complete_reopening(p, f"run-{k}-{n:04d}") if reopen else p.complete(f"run-{k}-{n:04d}")
                assert last["finished"]
                done.append(p)
        except BaseException as exc:  # noqa: BLE001  (reported by the test)
            errors.append(exc)

    threads = [threading.Thread(target=answer, args=(k,)) for k in range(3)]
    rng = random.Random(21)
    answered = []
    try:
        for t in threads:
            t.start()
        for _ in range(kills):
            time.sleep(rng.uniform(0.1, 0.8))
            answered.append(_answers(db))
            server.kill()
            with sqlite3.connect(db) as con:
                assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
            server.start()
            _progress(db, answered[-1])  # the next kill after an answer: a loaded machine restarts slowly
        killing.clear()
        for t in threads:
            t.join(180)
    finally:
        server.stop()
    assert not errors, errors
    assert not any(t.is_alive() for t in threads)
    assert all(b > a for a, b in zip(answered, answered[1:], strict=False)), answered  # answers between all kills
    _check_database(db, done)
    with sqlite3.connect(db) as con:  # the one who reopens the link did so (a resumed run) at least once
        assert con.execute("SELECT MAX(runs) FROM sessions WHERE participant LIKE 'P3%'").fetchone()[0] > 1
    for p in done:  # the planned trials in order, each served until it was done (again after a lost answer)
        served = [s for i, s in enumerate(p.steps) if i == 0 or s != p.steps[i - 1]]
        assert served == _planned_movies(demo_set, p.participant), p.participant


def _answers(db) -> int:
    with sqlite3.connect(db) as con:
        return con.execute("SELECT COUNT(*) FROM answer_history").fetchone()[0]


def test_ten_participants_at_once_lose_and_duplicate_nothing(demo_set, tmp_path):
    """The load benchmark's run, bounded: ten participants over HTTP at the same time, each through the whole
    session; the database holds exactly what each gave, once."""
    db = tmp_path / "web.db"
    server = Server(demo_set, db, "--rate", "100000").start()  # ten participants behind one loopback address
    try:
        run = answer_concurrently(server.url, [f"P{k:02d}" for k in range(10)])
    finally:
        server.stop()
    assert run.errors == []
    _check_database(db, run.participants)
    answers = sum(1 for p in run.participants for (_, s, _), v in p.given.items() if s != "free_report" or v)
    assert len(run.answer_s) == answers and all(0 < t < 30 for t in run.answer_s)
