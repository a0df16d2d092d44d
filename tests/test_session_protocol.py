"""Session input checked before any window opens: protocol fields, stimulus sets, participant ids, resume
rules; trial orders; frame statistics. No display needed."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from morphlab.errors import InputError
from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.session import prepare
from morphlab.experiment.timing import FrameStats, rate_warnings
from morphlab.experiment.trials import assign_list, plan_trials
from morphlab.manifest import read_set
from tests.session_harness import REPO, display, xdisplay  # noqa: F401  (fixtures)
from tests.stimset import PAPER_IDS, make_set

PAPER = REPO / "protocols" / "session_paper.toml"
INFO = ["group=naive", "martial_arts=no", "martial_arts_years=0", "age=30", "sex=female", "vision=normal"]

# sessions prepared in PsychoPy windows (not in the quick lane); prepare() begins sessions only where a window can open
pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("display")]


@pytest.fixture(scope="module")
def stimset(tmp_path_factory):
    return make_set(tmp_path_factory.mktemp("set"), frames=4)


def _protocol(tmp_path, old: str, new: str):
    text = PAPER.read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / "session_bad.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


BAD = [
    ('low = "very unnatural"\n', "", "blocks[0] (kata).scales[0].low",
     "missing required field (a non-empty text): the label of 1 (every scale labels both ends, 1 and 5)"),
    ('"kata_hstmm-constant-notw", ', '"kata_bogus", ', "blocks[0].stimuli[1]", "unknown stimulus id 'kata_bogus'"),
    ('stimuli = ["loco_walk", "loco_limp", "loco_hstmm-constant", "loco_hstmm-constant-notw",\n'
     '           "loco_hstmm-continuous", "loco_hstmm-continuous-notw", "loco_pca"]', "stimuli = []",
     "blocks[1] (locomotion).stimuli",
     "expected at least one stimulus id (a block without trials), found an empty list"),
]  # fmt: skip


@pytest.mark.parametrize(("old", "new", "field", "says"), BAD, ids=["no-labels", "unknown-id", "no-trials"])
def test_bad_protocol_refused_before_the_window(tmp_path, stimset, old, new, field, says):
    """From the command line without a display: a window would fail differently (no X server)."""
    path = _protocol(tmp_path, old, new)
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    cmd = [sys.executable, "-m", "morphlab.cli", "session", "run", str(path), "--stimuli", str(stimset)]
    cmd += ["--db", str(tmp_path / "s.db"), "--participant", "P01", *[f"--info={i}" for i in INFO]]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert f"{path}, {field}: " in done.stderr and says in done.stderr, done.stderr
    assert not (tmp_path / "s.db").exists() or "sessions" not in done.stderr


def test_stimulus_set_without_manifest(tmp_path):
    (tmp_path / "movies").mkdir()
    with pytest.raises(InputError, match=r"manifest\.json: no manifest\.json: not a built stimulus set"):
        prepare(PAPER, tmp_path, tmp_path / "s.db", "P01", INFO)


def test_manifest_fields_and_movie_hashes_checked(tmp_path):
    folder = make_set(tmp_path / "set", ids=PAPER_IDS[:2], frames=3)
    doc = json.loads((folder / "manifest.json").read_text())
    doc["stimuli"][1]["fps"] = "fast"
    (folder / "manifest.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"stimuli\[1\]\.fps: expected a frame rate from 1 to 1000 Hz"):
        prepare(PAPER, folder, tmp_path / "s.db", "P01", INFO)
    doc["stimuli"][1]["fps"] = 60
    (folder / "manifest.json").write_text(json.dumps(doc))
    (folder / doc["stimuli"][0]["file"]).write_bytes(b"not the movie")
    with pytest.raises(InputError, match=r"stimuli\[0\]\.sha256: .*the file changed after the set was built"):
        prepare(PAPER, folder, tmp_path / "s.db", "P01", INFO)


def test_protocol_field_errors(tmp_path):
    path = _protocol(tmp_path, 'order = "fixed"', 'order = "shuffled"')
    with pytest.raises(InputError, match=r"session\.order: expected one of fixed, random, latin"):
        read_protocol(path)
    path = _protocol(tmp_path, "movie_size =", "movie_sise =")
    with pytest.raises(InputError, match=r"display\.movie_sise: unknown field \(did you mean 'movie_size'\?\)"):
        read_protocol(path)


def test_participant_ids_and_fields(tmp_path, stimset):
    db = tmp_path / "s.db"
    with pytest.raises(InputError, match=r"--participant: expected a pseudonymous id .* found 'Anna Muster'"):
        prepare(PAPER, stimset, db, "Anna Muster", INFO)
    with pytest.raises(InputError, match=r"--info, group: expected one of naive, expert, found 'novice'"):
        prepare(PAPER, stimset, db, "P01", [*INFO[1:], "group=novice"])
    with pytest.raises(InputError, match=r"--info, age: expected a whole number 16..99, found '7'"):
        prepare(PAPER, stimset, db, "P01", [*INFO[:3], "age=7", *INFO[4:]])


def test_used_id_refused_unless_resuming_and_changed_set_refused(tmp_path):
    folder = make_set(tmp_path / "set", frames=3)
    db = tmp_path / "s.db"
    prep = prepare(PAPER, folder, db, "P01", INFO)
    assert not prep.resumed
    prep.close()
    with pytest.raises(InputError, match=r"'P01' already has a session .* pass --resume to continue it"):
        prepare(PAPER, folder, db, "P01", INFO)
    with pytest.raises(InputError, match=r"--resume: no session of participant 'P02'"):
        prepare(PAPER, folder, db, "P02", INFO, resume=True)
    again = prepare(PAPER, folder, db, "P01", resume=True)
    assert again.resumed and again.info["group"] == "naive"
    again.close()
    make_set(folder, frames=4)  # rebuilt: other movies, other hashes
    with pytest.raises(
        InputError,
        match=r"manifest\.json, content_hash: the stimulus set changed since the "
        r"session of 'P01' began: .*changed stimuli: kata_hstmm-constant \(movie changed\)",
    ):
        prepare(PAPER, folder, db, "P01", resume=True)


def test_orders_fixed_random_latin(tmp_path, stimset):
    """More in tests/test_session_orders.py (Williams squares, lists by participant, practice)."""
    stimset = read_set(stimset)
    fixed = plan_trials(read_protocol(PAPER), stimset, 0)
    ids = [t.stimulus.id for t in fixed]
    assert ids[:5] == [f"kata_{m}" for m in ("hstmm-constant", "hstmm-constant-notw", "hstmm-continuous",
                                             "hstmm-continuous-notw", "pca")]  # fmt: skip
    assert [t.trial for t in fixed] == list(range(1, 13)) and {t.block for t in fixed[5:]} == {"locomotion"}
    random = read_protocol(_protocol(tmp_path, 'order = "fixed"', 'order = "random"'))
    a, b = (plan_trials(random, stimset, assign_list(random, p)) for p in ("P01", "P02"))
    assert [t.stimulus.id for t in a] != [t.stimulus.id for t in b]
    assert sorted(t.stimulus.id for t in a[:5]) == sorted(ids[:5])  # shuffled within the block
    latin = read_protocol(_protocol(tmp_path, 'block_order = "fixed"', 'block_order = "latin"'))
    assert plan_trials(latin, stimset, 1)[0].block == "locomotion"


def test_frame_statistics():
    period = 1 / 60
    intervals = np.array([period] * 10 + [2 * period] + [period] * 5 + [3.1 * period])
    stats = FrameStats(60.0, True, 60.0, 18, 18, intervals)
    assert stats.flips == 18 and stats.dropped == 1 + 2
    assert stats.on_time_share == pytest.approx(16 / 18)
    row = stats.as_row()
    assert len(json.loads(row["flip_intervals"])) == 17 and row["paced"] == 1
    assert rate_warnings(60, [60, 30]) == []
    assert "25 fps does not divide the display's 60.00 Hz" in rate_warnings(60, [25, 60])[0]
