"""Counterbalancing by participant (issue 19): Williams' balanced Latin squares, the list of a session chosen by
the participant id or --list and never by the sessions a database holds, a practice movie never followed by the
same movie, `morphlab session orders` (read only), and an escaped session's exit status 3 with the command to
resume it."""

from __future__ import annotations

import csv
import io
import itertools
import json
import shlex
import signal
import sqlite3
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from morphlab.cli import main
from morphlab.errors import InputError
from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.session import prepare
from morphlab.experiment.trials import assign_list, balanced_latin_square_row, list_count, plan_trials, square_rows
from morphlab.manifest import read_set
from tests.session_harness import REPO, Events, Input, display, session_command, xdisplay  # noqa: F401  (fixtures)
from tests.stimset import PAPER_IDS, make_set

pytestmark = pytest.mark.slow  # sessions in PsychoPy windows (not in the quick lane)

PAPER = REPO / "protocols" / "session_paper.toml"
DEMO = REPO / "protocols" / "session_demo.toml"
INFO = ["group=naive", "martial_arts=no", "martial_arts_years=0", "age=30", "sex=female", "vision=normal"]
LATIN = {'order = "fixed"': 'order = "latin"', 'block_order = "fixed"': 'block_order = "latin"'}
PRACTICE = {
    'id = "kata"\n': 'id = "kata"\npractice = ["kata_hstmm-constant"]\n',
    'id = "locomotion"\n': 'id = "locomotion"\npractice = ["loco_walk"]\n',
}
IDS = [f"P{i:03d}" for i in range(1, 401)]


@pytest.fixture(scope="module")
def paper_set(tmp_path_factory):
    return make_set(tmp_path_factory.mktemp("set"), frames=3)


def _protocol(folder: Path, *changes: dict[str, str], base: Path = PAPER, name: str = "session.toml") -> Path:
    text = base.read_text(encoding="utf-8")
    for change in changes:
        for old, new in change.items():
            assert old in text, old
            text = text.replace(old, new, 1)
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def _blocks(trials) -> dict[str, list[str]]:
    """Rated movies by block, in the order shown."""
    out: dict[str, list[str]] = {}
    for t in trials:
        if not t.practice:
            out.setdefault(t.block, []).append(t.stimulus.id)
    return out


def _stored(db: Path) -> dict[str, tuple[int, list[str]]]:
    con = sqlite3.connect(db)
    try:
        rows = con.execute("SELECT participant, order_index, trial_order FROM sessions").fetchall()
    finally:
        con.close()
    return {p: (index, json.loads(order)) for p, index, order in rows}


# -- the square ------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", range(2, 10))
def test_williams_square_balances_positions_and_carry_over(n):
    """Every row a permutation; each condition equally often at each position; each condition followed by each
    other exactly once (even n, n rows) or exactly twice across the square and its mirror (odd n, 2n rows)."""
    rows = [balanced_latin_square_row(n, r) for r in range(square_rows(n))]
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    assert all(sorted(r) == list(range(n)) for r in rows)
    for pos in range(n):
        assert Counter(r[pos] for r in rows) == dict.fromkeys(range(n), len(rows) // n)
    pairs = Counter((r[i], r[i + 1]) for r in rows for i in range(n - 1))
    assert pairs == dict.fromkeys(itertools.permutations(range(n), 2), 1 if n % 2 == 0 else 2)
    assert balanced_latin_square_row(n, len(rows)) == rows[0]  # list numbers wrap around the square


def test_latin_lists_follow_the_square(tmp_path, paper_set):
    """List k orders the blocks by row k of their square and each block's movies by row k of theirs."""
    protocol = read_protocol(_protocol(tmp_path, LATIN))
    assert list_count(protocol) == 70  # lcm(2 blocks, 2 * 5 kata movies, 2 * 7 locomotion movies)
    stimset = read_set(paper_set, verify=False)
    for k in range(list_count(protocol)):
        trials = plan_trials(protocol, stimset, k)
        blocks = [protocol.blocks[i] for i in balanced_latin_square_row(2, k)]
        assert list(_blocks(trials)) == [b.id for b in blocks]
        for b in blocks:
            assert _blocks(trials)[b.id] == [b.stimuli[i] for i in balanced_latin_square_row(len(b.stimuli), k)]


def test_counterbalanced_reads_as_latin(tmp_path):
    """The former name keeps old protocols (and their unfinished sessions) working; the message names the new."""
    old = read_protocol(_protocol(tmp_path, {'order = "fixed"': 'order = "counterbalanced"',
                                             'block_order = "fixed"': 'block_order = "counterbalanced"'}))  # fmt: skip
    assert (old.order, old.block_order) == ("latin", "latin")
    with pytest.raises(InputError, match=r"session\.block_order: expected one of fixed, latin, .*found 'random'"):
        read_protocol(_protocol(tmp_path, {'block_order = "fixed"': 'block_order = "random"'}))


# -- lists by participant, not by database ----------------------------------------------------------------------------


@pytest.mark.usefixtures("display")
def test_two_lab_computers_give_each_participant_its_own_list(tmp_path, paper_set):
    """Two databases (two lab computers): their first participants get their planned, different lists; the same
    participant gets the same list and order on both, whatever the database held before."""
    path = _protocol(tmp_path, LATIN)
    protocol = read_protocol(path)
    a, b = "P01", next(p for p in IDS if assign_list(protocol, p) != assign_list(protocol, "P01"))
    one, two = tmp_path / "lab1.db", tmp_path / "lab2.db"
    for db, who in ((one, a), (two, b), (two, a)):
        prepare(path, paper_set, db, who, INFO).close()
    first, second = _stored(one), _stored(two)
    stimset = read_set(paper_set, verify=False)
    for who in (a, b):
        row = assign_list(protocol, who)
        planned = [t.stimulus.id for t in plan_trials(protocol, stimset, row)]
        assert second[who] == (row, planned)
    assert first[a] == second[a]  # the second computer held a session already
    assert second[a] != second[b]


@pytest.mark.usefixtures("display")
def test_test_and_escaped_sessions_do_not_shift_later_orders(tmp_path, paper_set):
    path = _protocol(tmp_path, LATIN)
    fresh, used = tmp_path / "fresh.db", tmp_path / "used.db"
    for who in ("T01", "T02"):  # a test run and a session the participant escaped
        prep = prepare(path, paper_set, used, who, INFO)
        prep.db.end_session(prep.session, "escaped")
        prep.close()
    prepare(path, paper_set, used, "SIM01", simulate=True).close()
    for db in (fresh, used):
        prepare(path, paper_set, db, "P07", INFO).close()
    assert _stored(used)["P07"] == _stored(fresh)["P07"]


@pytest.mark.usefixtures("display")
def test_list_option_chooses_the_row_and_is_checked_before_anything_is_stored(tmp_path, paper_set):
    path = _protocol(tmp_path, LATIN)
    protocol, db = read_protocol(path), tmp_path / "s.db"
    chosen = (assign_list(protocol, "P01") + 1) % 70
    prepare(path, paper_set, db, "P01", INFO, order_list=chosen).close()
    planned = [t.stimulus.id for t in plan_trials(protocol, read_set(paper_set, verify=False), chosen)]
    assert _stored(db)["P01"] == (chosen, planned)
    other = 0 if chosen else 1
    with pytest.raises(InputError, match=rf"--list: the session of 'P01' was begun with list {chosen}, not {other}"):
        prepare(path, paper_set, db, "P01", resume=True, order_list=other)
    prepare(path, paper_set, db, "P01", resume=True, order_list=chosen).close()  # the same list: resumed
    for bad in (-1, 70):
        with pytest.raises(InputError, match=rf"--list: expected a list number from 0 to 69 .* found {bad}$"):
            prepare(path, paper_set, tmp_path / "other.db", "P02", INFO, order_list=bad)
    with pytest.raises(InputError, match=r"--list: expected a list number from 0 to 0 .*have 1 list\), found 1"):
        prepare(PAPER, paper_set, tmp_path / "other.db", "P02", INFO, order_list=1)  # fixed: one list
    assert not (tmp_path / "other.db").exists()


# -- the practice movie is not shown twice in a row -------------------------------------------------------------------


def _practice_holds(trials) -> None:
    for before, after in itertools.pairwise(trials):
        if before.practice and not after.practice:
            assert after.block == before.block and after.stimulus.id != before.stimulus.id


@pytest.mark.parametrize("order", ["latin", "random"])
def test_practice_movie_never_followed_by_the_same_movie(tmp_path, paper_set, order):
    """The paper protocol with a practice movie per block (one of the block's rated movies) for every list of the
    Latin orders and 400 participant ids: the first rated movie after practice is another movie; the lists whose
    order would not begin with the practice movie keep exactly the order they have without practice, the others
    differ only there (Latin: the row's first movie moved to its end)."""
    mode = {'order = "fixed"': f'order = "{order}"', 'block_order = "fixed"': 'block_order = "latin"'}
    protocol = read_protocol(_protocol(tmp_path, mode, PRACTICE))
    plain = read_protocol(_protocol(tmp_path, mode, name="plain.toml"))
    stimset = read_set(paper_set, verify=False)
    rows = {assign_list(protocol, p) for p in IDS}
    rows |= set(range(list_count(protocol))) if order == "latin" else set()
    changed = 0
    for row in sorted(rows):
        trials, without = plan_trials(protocol, stimset, row), _blocks(plan_trials(plain, stimset, row))
        _practice_holds(trials)
        for block, movies in _blocks(trials).items():
            practice = protocol.block(block).practice[-1]
            if without[block][0] != practice:
                assert movies == without[block]
                continue
            changed += 1
            assert sorted(movies) == sorted(without[block])
            if order == "latin":
                assert movies == without[block][1:] + without[block][:1]
    assert changed > len(rows) // 20  # the constraint was met often, not avoided by luck


def test_fixed_order_that_repeats_the_practice_movie_is_refused(tmp_path, paper_set):
    path = _protocol(tmp_path, PRACTICE)
    says = r"blocks\[0\]\.practice: the practice movie 'kata_hstmm-constant' is the first rated movie of the fixed"
    with pytest.raises(InputError, match=says + " order: it would be shown twice in a row"):
        plan_trials(read_protocol(path), read_set(paper_set, verify=False), 0)


# -- morphlab session orders --------------------------------------------------------------------------------------


def _orders(capsys, *args) -> tuple[int, str, str]:
    try:
        code = main(["session", "orders", *map(str, args)])
    except SystemExit as exc:  # argparse
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def test_orders_prints_each_participants_planned_list(tmp_path, paper_set, capsys):
    path = _protocol(tmp_path, LATIN, PRACTICE)
    protocol, stimset = read_protocol(path), read_set(paper_set, verify=False)
    who = ["P01", "P02", "Q17"]
    code, out, err = _orders(capsys, path, "--stimuli", paper_set, "--participants", *who, "--csv")
    assert (code, err) == (0, "")
    rows = list(csv.DictReader(io.StringIO(out, newline="")))
    for p in who:
        planned = plan_trials(protocol, stimset, assign_list(protocol, p))
        mine = [r for r in rows if r["participant"] == p]
        assert {r["list"] for r in mine} == {str(assign_list(protocol, p))}
        assert [(r["stimulus"], r["practice"]) for r in mine] == [
            (t.stimulus.id, str(int(t.practice))) for t in planned
        ]
    code, out, err = _orders(capsys, path, "--stimuli", paper_set, "--participants", *who, "--list", 5)
    lines = out.splitlines()
    assert code == 0 and len(lines) == 4 and lines[0].startswith("participant")
    first = [t.stimulus.id + ("(p)" if t.practice else "") for t in plan_trials(protocol, stimset, 5)[:7]]
    for p, line in zip(who, lines[1:], strict=True):
        assert line.split()[:2] == [p, "5"] and " ".join(first) in line


def test_orders_hostile_input_is_one_line(tmp_path, paper_set, capsys):
    latin = _protocol(tmp_path, LATIN)
    bad_order = _protocol(tmp_path, {'order = "fixed"': 'order = "sideways"'}, name="bad.toml")
    no_manifest = tmp_path / "empty"
    no_manifest.mkdir()
    wrong = tmp_path / "wrong"
    wrong.mkdir()
    (wrong / "manifest.json").write_text("[]")
    loco = make_set(tmp_path / "loco", ids=[t for t in PAPER_IDS if t[1] == "locomotion"], frames=2)
    ok = ["--stimuli", paper_set, "--participants", "P01"]
    cases = {
        "missing protocol": ([tmp_path / "none.toml", *ok], "none.toml"),
        "protocol is a folder": ([tmp_path, *ok], str(tmp_path)),
        "bad order": (
            [bad_order, *ok],
            "session.order: expected one of fixed, random, latin, counterbalanced, found 'sideways'",
        ),
        "no set": ([latin, "--stimuli", tmp_path / "nope", "--participants", "P01"], "not found"),
        "no manifest": ([latin, "--stimuli", no_manifest, "--participants", "P01"], "no manifest.json"),
        "manifest []": ([latin, "--stimuli", wrong, "--participants", "P01"], "format"),
        "set lacks ids": ([latin, "--stimuli", loco, "--participants", "P01"], "unknown stimulus id 'kata_"),
        "name as id": ([latin, *ok, "Anna Muster"], "--participants: expected a pseudonymous id"),
        "path as id": ([latin, *ok, "../P01"], "found '../P01'"),
        "empty id": ([latin, *ok, ""], "--participants: expected a pseudonymous id"),
        "negative list": ([latin, *ok, "--list", -1], "--list: expected a list number from 0 to 69"),
        "list too big": ([latin, *ok, "--list", 70], "found 70"),
        "list not a number": ([latin, *ok, "--list", "x"], "--list: invalid int value: 'x'"),
        "no participants": ([latin, "--stimuli", paper_set], "--participants"),
    }
    for name, (args, says) in cases.items():
        code, out, err = _orders(capsys, *args)
        lines = err.strip().splitlines()
        assert code == 2 and out == "" and len(lines) == 1, (name, out, err)
        assert lines[0].startswith("morphlab session orders: ") and says in lines[0], (name, lines[0])


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(folder.rglob("*"))}


def test_orders_killed_while_printing_writes_nothing(tmp_path, paper_set):
    """SIGKILL while it prints 10,000 participants' orders (blocked writing into a pipe nobody reads): no file
    appears or changes, in the working folder, beside the protocol or in the set."""
    work = tmp_path / "work"
    work.mkdir()
    path = _protocol(tmp_path, LATIN)
    before = _snapshot(tmp_path), _snapshot(paper_set)
    cmd = [sys.executable, "-m", "morphlab.cli", "session", "orders", str(path), "--stimuli", str(paper_set)]
    cmd += ["--participants", *(f"P{i:04d}" for i in range(10000))]
    proc = subprocess.Popen(cmd, cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout.readline().startswith(b"participant")
    proc.send_signal(signal.SIGKILL)
    assert proc.wait(30) == -signal.SIGKILL  # still running: 1.5 MB do not fit into the pipe
    proc.stdout.close()
    proc.stderr.close()
    assert (_snapshot(tmp_path), _snapshot(paper_set)) == before


# -- an escaped session: exit status 3 and the whole command to resume it ---------------------------------------------


def test_escaped_session_exits_3_and_prints_the_command_that_resumes_it(xdisplay, tmp_path):  # noqa: F811
    """A simulated session with --list, ended with Escape and Y: exit 3; the printed command, run as printed,
    continues it (with --simulate, --seed and --list) to the end."""
    loco = [t for t in PAPER_IDS if t[0] in ("loco_walk", "loco_limp")]
    stimuli = make_set(tmp_path / "set", ids=loco, frames=20)
    protocol = _protocol(
        tmp_path,
        {'stimuli = ["loco_walk", "loco_limp", "loco_hstmm-constant", "loco_hstmm-constant-notw",\n'
         '           "loco_hstmm-continuous", "loco_hstmm-continuous-notw", "loco_pca"]':
         'stimuli = ["loco_walk", "loco_limp"]'},
        base=DEMO,
    )  # fmt: skip
    db = tmp_path / "s.db"
    cmd = session_command(protocol, stimuli, db, "SIM01", "--simulate", "--seed", "4", "--list", "3")
    proc = subprocess.Popen(cmd, env=xdisplay, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    Events(db).wait("movie", seq=1, proc=proc)
    inp = Input(xdisplay)
    for _ in range(20):  # Escape, then Y on the question; again if a key fell between two screens
        inp.key("Escape")
        time.sleep(0.3)
        inp.key("y")
        try:
            out, err = proc.communicate(timeout=3)
            break
        except subprocess.TimeoutExpired:
            continue
    else:
        proc.kill()
        raise AssertionError("the session did not end on Escape")
    assert proc.returncode == 3, err
    again = (
        f"morphlab session run {protocol} --stimuli {stimuli} --db {db} --participant SIM01 --resume --simulate "
        "--seed 4 --list 3"
    )
    assert f"continue with: {shlex.join(shlex.split(again))}\n" in out, out
    assert _stored(db)["SIM01"][0] == 3
    resumed = [sys.executable, "-m", "morphlab.cli", *shlex.split(again)[1:]]
    done = subprocess.run(resumed, env=xdisplay, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "completed, 3 of 3 trials done" in done.stdout, done.stdout + done.stderr
    assert _stored(db)["SIM01"][1] == ["loco_walk", "loco_limp", "loco_walk"]  # practice, then never it again at once
