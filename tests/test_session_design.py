"""Design options of a session (issue 19, items 5, 7, 8): movies from several stimulus sets, each checked by its own
manifest; repeated showings with their own answers; breaks every N trials or minutes; test sessions marked."""

from __future__ import annotations

import json
import sqlite3
import subprocess
from collections import Counter
from pathlib import Path

import pytest

from morphlab.errors import InputError
from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.session import prepare
from morphlab.experiment.stimuli import of_sets, open_stimuli
from morphlab.experiment.trials import plan_trials
from morphlab.manifest import read_set
from tests.session_harness import REPO, display, session_command, xdisplay  # noqa: F401  (fixtures)
from tests.stimset import PAPER_IDS, make_set
from tests.test_session_orders import INFO, LATIN, _protocol

pytestmark = pytest.mark.slow  # sessions in PsychoPy windows (not in the quick lane)

PAPER = REPO / "protocols" / "session_paper.toml"
DEMO = REPO / "protocols" / "session_demo.toml"
KATA = [t for t in PAPER_IDS if t[1] == "kata"]
LOCO = [t for t in PAPER_IDS if t[1] == "locomotion"]


@pytest.fixture(scope="module")
def two_sets(tmp_path_factory):
    """The paper's movies as the README builds them: a kata set and a locomotion set."""
    root = tmp_path_factory.mktemp("sets")
    return make_set(root / "kata", KATA, frames=3), make_set(root / "loco", LOCO, frames=3)


@pytest.fixture(scope="module")
def practice_set(tmp_path_factory):
    """A separate set holding only a practice movie."""
    return make_set(tmp_path_factory.mktemp("practice"), [("practice_walk", "practice", "prototype")], frames=3)


def _session(db: Path) -> tuple[sqlite3.Connection, list]:
    con = sqlite3.connect(db)
    return con, con.execute(
        "SELECT seq, trial, block, stimulus, repetition, practice FROM trials ORDER BY seq"
    ).fetchall()


# -- several sets ------------------------------------------------------------------------------------------------


def test_the_paper_session_plans_from_two_sets(two_sets):
    """The paper's protocol takes its kata and locomotion movies from two sets; each movie keeps its own set."""
    kata, loco = two_sets
    stimuli = open_stimuli([kata, loco], verify=True)
    protocol = read_protocol(PAPER)
    trials = plan_trials(protocol, stimuli, 0)
    assert [t.stimulus.id for t in trials] == [*protocol.block("kata").stimuli, *protocol.block("locomotion").stimuli]
    assert {stimuli.set_of(t.stimulus.id).folder for t in trials} == {kata.resolve(), loco.resolve()}
    with pytest.raises(InputError, match="unknown stimulus id 'loco_walk'") as err:
        plan_trials(read_protocol(PAPER), open_stimuli([kata]), 0)  # a set missing
    assert str(kata / "manifest.json") in str(err.value)


def test_the_hash_of_several_sets_is_independent_of_their_order_and_not_of_their_movies(two_sets, tmp_path):
    kata, loco = two_sets
    a, b = open_stimuli([kata, loco]), open_stimuli([loco, kata])
    assert a.content_hash == b.content_hash != read_set(kata).content_hash
    assert open_stimuli([kata]).content_hash == read_set(kata).content_hash  # one set: as sessions stored before
    other = make_set(tmp_path / "loco2", LOCO[:-1] + [(LOCO[-1][0], "locomotion", "pca")], frames=4)
    assert open_stimuli([kata, other]).content_hash != a.content_hash


def test_an_id_in_two_sets_and_a_set_named_twice_are_refused(two_sets, tmp_path):
    kata, loco = two_sets
    clash = make_set(tmp_path / "clash", [("kata_pca", "extra", "pca")], frames=3)
    with pytest.raises(InputError, match="the id 'kata_pca' is also in") as err:
        open_stimuli([kata, clash])
    assert str(clash / "manifest.json") in str(err.value) and str(kata / "manifest.json") in str(err.value)
    with pytest.raises(InputError, match="is the same set as"):
        of_sets([read_set(kata), read_set(kata)])


def test_resume_refuses_a_changed_movie_in_the_second_set(two_sets, tmp_path, display):  # noqa: F811
    kata, loco = two_sets
    copy = tmp_path / "loco"
    make_set(copy, LOCO, frames=3)
    db = tmp_path / "s.db"
    prep = prepare(PAPER, [kata, copy], db, "P01", INFO)
    prep.close()
    stored = json.loads(sqlite3.connect(db).execute("SELECT stimuli FROM sessions").fetchone()[0])
    assert [Path(s["folder"]) for s in stored] == [kata.resolve(), copy.resolve()]
    make_set(copy, LOCO[:1] + [(LOCO[1][0], "locomotion", "prototype")] + LOCO[2:], frames=4)  # all movies new
    with pytest.raises(InputError, match="the stimulus set changed since the session of 'P01' began") as err:
        prepare(PAPER, [kata, copy], db, "P01", resume=True)
    assert "loco_walk (movie changed)" in str(err.value)
    prep = prepare(PAPER, [copy, kata], tmp_path / "t.db", "P02", INFO)  # the order of the sets is free
    prep.close()


def test_practice_from_a_separate_set(two_sets, practice_set, tmp_path):
    """A practice movie from a set of its own: shown first, answers apart, never rated in the block."""
    kata, loco = two_sets
    path = _protocol(tmp_path, {'id = "locomotion"\n': 'id = "locomotion"\npractice = ["practice_walk"]\n'})
    trials = plan_trials(read_protocol(path), open_stimuli([kata, loco, practice_set]), 0)
    loco_trials = [t for t in trials if t.block == "locomotion"]
    assert loco_trials[0].practice and loco_trials[0].stimulus.id == "practice_walk"
    assert [t.stimulus.id for t in trials if not t.practice].count("practice_walk") == 0


# -- repeats -------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("order", ["fixed", "latin", "random"])
@pytest.mark.parametrize("repeats", [2, 3])
def test_repeats_show_every_movie_once_per_pass(two_sets, tmp_path, order, repeats):
    """Each rated movie `repeats` times, once in each pass over its block, repetition r in pass r; the rated
    trials numbered 1..n; no movie straight after itself (also across passes and after the practice movie)."""
    kata, loco = two_sets
    changes = {'order = "fixed"': f'order = "{order}"\nrepeats = {repeats}'}
    path = _protocol(tmp_path, changes, {'id = "kata"\n': 'id = "kata"\npractice = ["kata_pca"]\n'})
    protocol = read_protocol(path)
    stimuli = open_stimuli([kata, loco], verify=False)
    for row in range(12):
        trials = plan_trials(protocol, stimuli, row)
        rated = [t for t in trials if not t.practice]
        assert [t.trial for t in rated] == list(range(1, len(rated) + 1))
        for block in protocol.blocks:
            shown = [t for t in rated if t.block == block.id]
            n = len(block.stimuli)
            assert len(shown) == repeats * n
            for r in range(repeats):
                passed = shown[r * n : (r + 1) * n]
                assert {t.repetition for t in passed} == {r + 1}
                assert sorted(t.stimulus.id for t in passed) == sorted(block.stimuli)
        ids = [t.stimulus.id for t in trials]
        assert all(a != b for a, b in zip(ids, ids[1:], strict=False)), (order, row, ids)


def test_latin_repeats_take_the_next_rows(two_sets, tmp_path):
    kata, loco = two_sets
    stimuli = open_stimuli([kata, loco], verify=False)
    once = read_protocol(_protocol(tmp_path, LATIN, name="once.toml"))
    twice = read_protocol(_protocol(tmp_path, LATIN, {"seed = ": "repeats = 2\nseed = "}, name="twice.toml"))
    kata_of = lambda trials, rep: [t.stimulus.id for t in trials if t.block == "kata" and t.repetition == rep]  # noqa: E731
    for row in range(4):
        assert kata_of(plan_trials(twice, stimuli, row), 1) == kata_of(plan_trials(once, stimuli, row), 1)
        second = kata_of(plan_trials(twice, stimuli, row), 2)
        nxt = kata_of(plan_trials(once, stimuli, row + 1), 1)
        assert second in (nxt, nxt[1:] + nxt[:1])  # moved on by one where it would follow its own last movie


@pytest.mark.parametrize(
    ("old", "new", "field", "says"),
    [
        ("seed = ", "repeats = 0\nseed = ", "session.repeats", "expected showings of each movie >= 1 and <= 100"),
        ("seed = ", "repeats = true\nseed = ", "session.repeats", "each movie >= 1 and <= 100, found true"),
        ("seed = ", "break_every_trials = -1\nseed = ", "session.break_every_trials", r">= 0 and <= 1e\+06, found -1"),
        ("seed = ", 'break_every_minutes = "5"\nseed = ', "session.break_every_minutes", "minutes .*, found text '5'"),
        ("[display]\n", "[display]\nmovie_width_deg = 10\n", "display.movie_width_deg", "sizes in degrees need"),
        ("[display]\n", "[display]\nscreen_width_cm = 52\n", "display.viewing_distance_cm", "missing field"),
        ("[display]\n", "[display]\nviewing_distance_cm = 2\n", "display.viewing_distance_cm", ">= 5 and <= 5000"),
        (
            "[display]\n",
            "[display]\nscreen_width_cm = 52\nviewing_distance_cm = 57\nmovie_width_deg = 10\n",
            "display.movie_size",
            "either movie_size or movie_width_deg",
        ),  # fmt: skip
    ],
)
def test_design_fields_are_checked(tmp_path, old, new, field, says):
    with pytest.raises(InputError, match=says) as err:
        read_protocol(_protocol(tmp_path, {old: new}, base=DEMO))
    assert err.value.where == field


def test_geometry_fields_read(tmp_path):
    text = "[display]\nscreen_width_cm = 52.5\nviewing_distance_cm = 57\ntext_height_deg = 0.8\n"
    display_ = read_protocol(_protocol(tmp_path, {"[display]\n": text}, base=DEMO)).display
    assert (display_.screen_width_cm, display_.viewing_distance_cm, display_.text_height_deg) == (52.5, 57.0, 0.8)
    assert display_.in_degrees and display_.movie_width_deg is None
    profile = read_protocol(_protocol(tmp_path, {"[display]\n": '[display]\nmonitor = "lab"\n'}, base=DEMO)).display
    assert profile.monitor == "lab" and not profile.in_degrees


# -- a real session: two sets, repeats, breaks, --test --------------------------------------------------------------


def _run(env, protocol, sets, db, participant, *extra, timeout=300):
    cmd = session_command(protocol, sets[0], db, participant, "--simulate", *extra)
    for s in sets[1:]:
        cmd += ["--stimuli", str(s)]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)


def test_a_session_with_repeats_breaks_and_two_sets(xdisplay, two_sets, tmp_path):  # noqa: F811
    """The paper's session from two sets, every movie twice, a break after every 4 rated showings of a block:
    each showing has its own answers; the breaks come where the protocol says; a --test session is marked."""
    kata, loco = two_sets
    path = _protocol(tmp_path, {"seed = ": "repeats = 2\nbreak_every_trials = 4\nseed = "})
    db = tmp_path / "s.db"
    done = _run(xdisplay, path, [kata, loco], db, "SIM01", "--test")
    assert done.returncode == 0, done.stderr
    con, trials = _session(db)
    try:
        rated = [t for t in trials if not t[5]]
        assert Counter((t[3], t[4]) for t in rated) == {(sid, r): 1 for sid, _, _ in PAPER_IDS for r in (1, 2)
                                                        if any(t[3] == sid for t in rated)}  # fmt: skip
        rows = con.execute(
            "SELECT stimulus, repetition, scale, value, test FROM responses WHERE scale != 'free_report'"
        ).fetchall()
        per_showing = Counter((s, r) for s, r, *_ in rows)
        assert set(per_showing) == {(t[3], t[4]) for t in rated} and len(set(per_showing.values())) <= 2
        assert {r[4] for r in rows} == {"yes"}
        assert con.execute("SELECT test FROM sessions").fetchone() == (1,)
        history = con.execute("SELECT COUNT(*) FROM answer_history WHERE practice = 0").fetchone()[0]
        assert history >= len(rows)  # every answer given, the last of each in responses
        breaks = [seq for (seq,) in con.execute("SELECT seq FROM events WHERE kind = 'screen' AND detail = 'break'")]
        expected = []
        for block in ("kata", "locomotion"):
            shown = [t for t in rated if t[2] == block]
            expected += [t[0] for k, t in enumerate(shown) if k and k % 4 == 0]
        expected.append(next(t[0] for t in trials if t[2] == "locomotion"))  # between the blocks
        assert sorted(breaks) == sorted(expected)
        environment = json.loads(con.execute("SELECT environment FROM sessions").fetchone()[0])
        assert environment["protocol_sha256"] == read_protocol(path).sha256 and environment["window_px"]
        con.execute("UPDATE sessions SET status = 'escaped'")  # as if ended early: resumable
        con.commit()
    finally:
        con.close()
    again = _run(xdisplay, path, [kata, loco], db, "SIM01", "--resume")
    assert again.returncode == 2 and "was begun with --test; resume it the same way" in again.stderr


def test_timed_breaks(xdisplay, two_sets, tmp_path):  # noqa: F811
    """break_every_minutes: a break once the time has passed since the last one (here: before every rated showing
    after the first of each block)."""
    kata, loco = two_sets
    path = _protocol(tmp_path, {"seed = ": "break_every_minutes = 0.0001\nseed = "}, base=DEMO)
    db = tmp_path / "s.db"
    done = _run(xdisplay, path, [loco], db, "SIM02")
    assert done.returncode == 0, done.stderr
    con, trials = _session(db)
    try:
        breaks = [seq for (seq,) in con.execute("SELECT seq FROM events WHERE kind = 'screen' AND detail = 'break'")]
    finally:
        con.close()
    rated = [t for t in trials if not t[5]]
    assert breaks == [t[0] for t in rated[1:]]


def test_a_schema_1_database_is_brought_up_to_date(tmp_path):
    """A database of the first schema (no repetition, test, history, sets): opened by a session, the columns and the
    history table are added, its answers kept as first showings, and a second showing gets its own row."""
    from morphlab.experiment.database import ADDED_COLUMNS, SessionDB

    db = tmp_path / "old.db"
    base = dict(participant="P1", group="naive", block="b", trial=1, stimulus="s", method="m", session=1,
                practice=False)  # fmt: skip
    store = SessionDB(db, ("group",))
    store.answer(base, "whole", "naturalness", 3, 1.0, None)
    store.close()
    con = sqlite3.connect(db)
    for table in ("responses", "practice_responses"):
        con.execute(f"DROP INDEX {table}_answer")
        con.execute(f"ALTER TABLE {table} DROP COLUMN repetition")
        con.execute(f"ALTER TABLE {table} DROP COLUMN test")
        con.execute(f"CREATE UNIQUE INDEX {table}_answer ON {table} (participant, block, stimulus, part, scale)")
    for table, added in ADDED_COLUMNS.items():
        for col in added:
            con.execute(f"ALTER TABLE {table} DROP COLUMN {col}")
    con.execute("DROP TABLE answer_history")
    con.execute("UPDATE meta SET value = '1' WHERE key = 'schema'")
    con.execute("DELETE FROM meta WHERE key = 'responses_format'")  # a first-schema database stored no format
    con.commit()
    con.close()
    store = SessionDB(db, ("group",))
    store.answer(base | {"repetition": 2}, "whole", "naturalness", 5, 2.0, None)
    store.answer(base | {"repetition": 2}, "whole", "naturalness", 4, 2.5, None)  # changed: updated in place
    store.close()
    con = sqlite3.connect(db)
    try:
        rows = con.execute("SELECT repetition, value, rt_s FROM responses ORDER BY repetition").fetchall()
        history = con.execute("SELECT repetition, value FROM answer_history ORDER BY id").fetchall()
        schema = con.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()[0]
        have = {r[1] for r in con.execute("PRAGMA table_info(sessions)")}
    finally:
        con.close()
    assert rows == [(1, 3, 1.0), (2, 4, 2.5)]
    assert history == [(2, 5), (2, 4)] and schema == "2" and set(ADDED_COLUMNS["sessions"]) <= have


def test_orders_lists_every_showing(two_sets, tmp_path, capsys):
    """`session orders --csv` from two sets with repeats: one row per showing, its repetition, as run plans it."""
    import csv

    from morphlab.cli import main

    kata, loco = two_sets
    path = _protocol(tmp_path, {'order = "fixed"': 'order = "random"\nrepeats = 2'})
    code = main(["session", "orders", str(path), "--stimuli", str(kata), "--stimuli", str(loco), "--participants",
                 "P01", "--csv"])  # fmt: skip
    rows = list(csv.DictReader(capsys.readouterr().out.splitlines()))
    planned = plan_trials(read_protocol(path), open_stimuli([kata, loco]), _list(path))
    assert code == 0
    assert [(r["stimulus"], int(r["repetition"])) for r in rows] == [(t.stimulus.id, t.repetition) for t in planned]
    assert Counter(int(r["repetition"]) for r in rows) == {1: 12, 2: 12}


def _list(path: Path) -> int:
    from morphlab.experiment.trials import assign_list

    return assign_list(read_protocol(path), "P01")


def test_resume_without_a_database_makes_none(two_sets, tmp_path):
    """--resume of a database that does not exist: refused, and no database file is left (found by the writers'
    property suite: an exit 2 changes nothing)."""
    kata, loco = two_sets
    with pytest.raises(InputError, match="no session of participant 'P01' in .*no such file"):
        prepare(PAPER, [kata, loco], tmp_path / "none.db", "P01", INFO, resume=True)
    assert list(tmp_path.iterdir()) == []
