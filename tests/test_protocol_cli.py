"""`morphlab protocol check` and `morphlab protocol schema`: every shipped protocol passes (real motion capture);
what a file points at is checked (prototypes and segmentation files match, a session's ids exist in the sets, a
plan's blocks, scales and levels exist in the data); hostile files and paths are one stderr line each (exit 2),
never a traceback, and the command writes nothing."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from morphlab.analysis import responses as rsp
from morphlab.analysis.simulate import simulate_study
from morphlab.schema import KINDS, schema_text
from morphlab.schema.check import MAX_FILE_BYTES
from tests.stimset import PAPER_IDS, make_set
from tests.test_schema import PROTOCOLS, SHIPPED, lay_out_builtin
from tests.writers_support import run_main, snapshot

CHECK = ["protocol", "check"]


def check(capsys, *args) -> tuple[int, list[str], list[str]]:
    """Exit code, stdout lines and stderr lines of `morphlab protocol check ARGS`, one of them per file."""
    code, out, err = run_main([*CHECK, *map(str, args)], capsys)
    assert code in (0, 2) and "Traceback" not in err, err
    return code, out.splitlines(), err.splitlines()


@pytest.fixture(scope="module")
def builtin(tmp_path_factory) -> Path:
    return lay_out_builtin(tmp_path_factory.mktemp("demo"))


def test_every_shipped_protocol_passes(mocap_dir, builtin, capsys):
    files = [f for f in SHIPPED if f.name != builtin.name] + [builtin]  # the built-in one as the demo lays it out
    code, out, err = check(capsys, *files)
    assert (code, err) == (0, [])
    assert [line.split(": ", 1)[0] for line in out] == [str(f) for f in files]  # one line per file, in order
    said = dict(line.split(": ", 1) for line in out)
    assert said[str(PROTOCOLS / "stimuli_kata.toml")].startswith(
        "stimulus-set protocol: 7 movies (block kata), 2 prototypes"
    )
    assert "22 primitives" in said[str(PROTOCOLS / "morph_kata.toml")]
    assert said[str(PROTOCOLS / "segmentation" / "pinan_nidan_marcin.toml")].endswith("frames match the motion")


def test_a_session_is_checked_against_the_sets_given(tmp_path, capsys):
    sets = make_set(tmp_path / "set", ids=PAPER_IDS, frames=3)
    paper = PROTOCOLS / "session_paper.toml"
    code, out, err = check(capsys, paper, "--stimuli", sets)
    assert code == 0 and out[0].endswith(f"every stimulus id in {sets / 'manifest.json'}")
    short = make_set(tmp_path / "short", ids=[i for i in PAPER_IDS if i[0] != "loco_pca"], frames=3)
    code, out, err = check(capsys, paper, "--stimuli", short)
    assert code == 2 and out == []
    assert err == [
        f"morphlab protocol check: {paper}, blocks[1].stimuli[6]: unknown stimulus id 'loco_pca': "
        f"{short / 'manifest.json'} has " + ", ".join(sorted(i[0] for i in PAPER_IDS if i[0] != "loco_pca"))
    ]


@pytest.fixture(scope="module")
def responses(tmp_path_factory) -> Path:
    return rsp.write_responses(simulate_study(seed=1).responses, tmp_path_factory.mktemp("data") / "r.csv")


def test_a_plan_is_checked_against_the_data_given(responses, tmp_path, capsys):
    plan = PROTOCOLS / "paper_analysis.toml"
    code, out, _ = check(capsys, plan, "--data", responses)
    assert code == 0 and out[0].endswith(f"every column, block, scale and level in {responses}")
    text = plan.read_text(encoding="utf-8")
    cases = {  # a plan that names what the data lack, and the field or column named
        'scale = "walk_limp"': ('scale = "walk_or_limp"', "column 'scale'", "unknown scale level 'walk_limp'"),
        'reference = "hstmm-continuous"': (
            'reference = "hstmm-cont"',
            "posthoc[0]",
            "expected a level of method in the data",
        ),
        'part = ["beginning", "end"]': ('part = ["beginning", "middle", "end"]', "levels.part", "found 'middle'"),
        'between = ["martial_arts"]': ('between = ["karate"]', "column 'karate'", "which the data lack"),
    }
    for old, (new, where, says) in cases.items():
        bad = tmp_path / "plan.toml"
        bad.write_text(text.replace(old, new, 1), encoding="utf-8")
        code, out, err = check(capsys, bad, "--data", responses)
        assert code == 2 and len(err) == 1 and where in err[0] and says in err[0], err


def test_prototypes_and_segmentations_must_match(tmp_path, capsys):
    protocol = lay_out_builtin(tmp_path)
    assert check(capsys, protocol)[0] == 0
    seg = tmp_path / "segmentation" / "builtin_limp_cycle.toml"
    text = seg.read_text(encoding="utf-8")
    cases = [
        (seg, text.replace("frames = 640", "frames = 641"), f"{seg}, segmentation.frames: the boundaries refer to"),
        (
            seg,
            text.replace('motion = "motions/loco_limp.bvh"', 'motion = "motions/loco_walk.bvh"'),
            f"{seg}, segmentation.motion: expected the motion of prototype 1 (loco_limp.bvh)",
        ),
        (
            seg,
            text.replace("boundaries = [0, 160]", "boundaries = [0, 80, 160]").replace('names = ["', 'names = ["a", "'),
            f"{protocol}, morph.segmentation[1]: expected 1 primitives like builtin_walk_cycle.toml, found 2",
        ),
        (
            protocol,
            protocol.read_text().replace("weights = [0.5, 0.5]", "weights = [0.2, 0.3, 0.5]"),
            f"{protocol}, morph.weights: expected 2 weights per vector",
        ),
        (
            protocol,
            protocol.read_text().replace("weights = [0.5, 0.5]", "per_primitive = [[0.5, 0.5], [0.5, 0.5]]"),
            f"{protocol}, morph.per_primitive: expected 1 weight vectors (one per primitive), found 2",
        ),
    ]
    for file, changed, says in cases:
        original = file.read_text(encoding="utf-8")
        assert changed != original
        file.write_text(changed, encoding="utf-8")
        code, _, err = check(capsys, protocol)
        file.write_text(original, encoding="utf-8")
        assert code == 2 and err[0].startswith(f"morphlab protocol check: {says}"), err


ODD_NAMES = ["with space.toml", "'; DROP TABLE x;--.toml", "%41%2e.toml", "Ünïcødé 李.toml", "-dash.toml"]


@pytest.mark.parametrize("name", ODD_NAMES)
def test_odd_file_names_are_checked_and_named(tmp_path, name, capsys):
    good = tmp_path / name
    shutil.copy(PROTOCOLS / "session_demo.toml", good)
    code, out, _ = check(capsys, good)
    assert code == 0 and out[0].startswith(f"{good}: session protocol: 1 block, 7 rated movies")
    good.write_text(good.read_text(encoding="utf-8").replace('order = "random"', 'order = "shuffled"'), "utf-8")
    code, _, err = check(capsys, good)
    assert code == 2 and err == [
        f"morphlab protocol check: {good}, session.order: expected one of fixed, random, "
        "latin, counterbalanced, found 'shuffled'"
    ]


def _hostile(folder: Path, pipes: Path) -> dict[str, tuple[Path, str]]:
    """Files no check may pass, and what the one line about each says (a named pipe in ``pipes``: reading it
    would block, the snapshot of ``folder`` too)."""
    (folder / "binary.toml").write_bytes(bytes(range(256)) * 4)
    (folder / "huge.toml").write_bytes(b"# " + b"x" * (MAX_FILE_BYTES + 1))
    (folder / "a folder.toml").mkdir()
    (folder / "empty.toml").write_text("")
    (folder / "kindless.toml").write_text('[sesion]\nname = "x"\n')
    (folder / "garbage.toml").write_text("[plan\nname = ")
    os.mkfifo(pipes / "fifo.toml")
    etc = "[morph]\nprototypes = ['mocap:../../etc/passwd', 'mocap:/etc/passwd']\n"
    (folder / "etc.toml").write_text(etc)
    (folder / "seg_etc.toml").write_text(
        "[segmentation]\nmotion = '../../etc/passwd'\nfps = 100\nframes = 10\nboundaries = [0, 9]\nnames = ['a']\n"
    )
    up = "../" * len(folder.resolve().parts)
    (folder / "relative_etc.toml").write_text(f"[morph]\nprototypes = ['{up}etc/passwd', '/etc/passwd']\n")
    return {
        "binary": (folder / "binary.toml", "not valid TOML: not UTF-8 text"),
        "huge": (
            folder / "huge.toml",
            f"expected a study file of at most {MAX_FILE_BYTES} bytes (a protocol), found {MAX_FILE_BYTES + 3} bytes",
        ),
        "folder": (folder / "a folder.toml", "expected a TOML file, found a folder"),
        "missing": (folder / "missing.toml", "file not found"),
        "empty": (folder / "empty.toml", "expected a study file with a [session]"),
        "kindless": (folder / "kindless.toml", "found 'sesion' (did you mean [session]?)"),
        "garbage": (folder / "garbage.toml", "line 1: not valid TOML"),
        "fifo": (pipes / "fifo.toml", "expected a TOML file, found a device, pipe or socket"),
        "device": (Path("/dev/zero"), "expected a TOML file, found a device, pipe or socket"),
        "mocap ../../etc/passwd": (
            folder / "etc.toml",
            "mocap:../../etc/passwd: expected a file inside the motion-capture folder",
        ),
        "segmentation ../../etc/passwd": (
            folder / "seg_etc.toml",
            "segmentation.motion: expected a path inside the motion-capture folder",
        ),
        "relative path to /etc/passwd": (
            folder / "relative_etc.toml",
            f"morph.prototypes[0]: {folder}/{up}etc/passwd: expected a motion file",
        ),
    }


def test_hostile_files_are_one_line_each_and_nothing_is_written(tmp_path, capsys, monkeypatch):
    files, pipes = tmp_path / "files", tmp_path / "pipes"
    files.mkdir()
    pipes.mkdir()
    monkeypatch.chdir(files)
    cases = _hostile(files, pipes)
    for what, (file, says) in cases.items():
        before = snapshot(files)
        code, out, err = check(capsys, file)
        assert (code, out, len(err)) == (2, [], 1), (what, err)
        assert err[0].startswith(f"morphlab protocol check: {file}") and says in err[0], (what, err)
        assert snapshot(files) == before, what
    code, out, err = check(capsys, *(f for f, _ in cases.values()), PROTOCOLS / "session_demo.toml")
    assert code == 2 and len(err) == len(cases) and len(out) == 1  # one line per file, the good one passes


def test_options_without_a_file_they_serve_are_refused(responses, tmp_path, capsys):
    code, out, err = check(capsys, PROTOCOLS / "paper_analysis.toml", "--stimuli", tmp_path)
    assert (
        code == 2
        and len(out) == 1
        and err == ["morphlab protocol check: --stimuli: given, but no file checked is a session protocol"]
    )
    code, _, err = check(capsys, PROTOCOLS / "session_demo.toml", "--stimuli", tmp_path / "none")
    assert code == 2 and err[0].endswith(f"{tmp_path / 'none'}: stimulus set folder not found")
    code, _, err = check(capsys, PROTOCOLS / "paper_analysis.toml", "--data", tmp_path)
    assert code == 2 and len(err) == 1 and str(tmp_path) in err[0]


@pytest.mark.parametrize("kind", list(KINDS))
def test_schema_prints_the_exported_json_schema(kind, capsys):
    code, out, err = run_main(["protocol", "schema", kind], capsys)
    assert (code, err) == (0, "") and out == schema_text(kind)
    assert json.loads(out)["title"] == KINDS[kind].title


def test_schema_of_an_unknown_kind_is_a_usage_error(capsys):
    code, out, err = run_main(["protocol", "schema", "protocol"], capsys)
    assert code == 2 and out == "" and len(err.splitlines()) == 1 and "invalid choice: 'protocol'" in err
