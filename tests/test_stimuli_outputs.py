"""Hostile inputs of `stimuli build`, `render` and `preview`: each is one line on stderr (exit code 2) and leaves
every file a user made as it was; outputs are the run's own, complete and verified, or not there at all."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from morphlab.cli import main
from morphlab.manifest import MANIFEST, SHEET, read_set
from morphlab.output import INDEX, LOCK
from morphlab.stimuli import builtin_prototypes, write_bvh
from morphlab.stimuli.core.ops import trim

pytestmark = pytest.mark.slow  # stimulus sets built and rebuilt (not in the quick lane)

PROTOCOL = """
[morph]
prototypes = ["walk.bvh", "limp.bvh"]
weights = [0.5, 0.5]
[stimuli]
block = "locomotion"
prefix = "loco"
prototype_names = ["walk", "limp"]
methods = []
duration = 0.25
[render]
width = 64
height = 48
fps = 20
"""


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("inputs")
    for name, m in builtin_prototypes(cycles=1).items():
        write_bvh(m, folder / f"{name}.bvh")
    write_bvh(trim(builtin_prototypes(cycles=1)["walk"], 0, 30), folder / "short.bvh")
    (folder / "set.toml").write_text(PROTOCOL)
    return folder


def _protocol(folder: Path, extra: str = "", name: str = "bad.toml", **replace) -> Path:
    body = PROTOCOL + extra
    for old, new in replace.items():
        assert old in body
        body = body.replace(old, new)
    path = folder / name
    path.write_text(body)
    return path


@pytest.fixture(scope="module")
def built(inputs, tmp_path_factory):
    """A small set, built by the command."""
    out = tmp_path_factory.mktemp("built") / "set"
    assert main(["stimuli", "build", str(inputs / "set.toml"), "--out", str(out), "--no-progress"]) == 0
    return out


def _state(folder: Path) -> dict:
    """Every file below ``folder`` with its SHA-256."""
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _refused(capsys, argv: list[str], *expected: str) -> str:
    """Run the command: exit code 2, one line on stderr holding ``expected``; the line."""
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for text in expected:
        assert text in err, err
    return err


def _build(protocol: Path, out: Path, *more: str) -> list[str]:
    return ["stimuli", "build", str(protocol), "--out", str(out), "--no-progress", *more]


# -- build ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "pattern",
    ["{id}/..", "manifest.json", "contact_sheet.png", ".{id}.mp4", "/tmp/{id}.mp4", "../{id}.mp4", "a/../../{id}",
     "{id.__class__}", "{id!r}.mp4", "{id:>40}.mp4", "{id[0]}.mp4", "{0}.mp4", "{}.mp4", "{name}.mp4", "{id",
     "a\\{id}.mp4", ""],
)  # fmt: skip
def test_a_file_pattern_is_a_plain_path_inside_the_set(inputs, tmp_path, capsys, pattern):
    proto = _protocol(tmp_path, **{'prefix = "loco"': f'prefix = "loco"\nfile = {json.dumps(pattern)}'})
    shutil.copy(inputs / "walk.bvh", tmp_path)
    shutil.copy(inputs / "limp.bvh", tmp_path)
    before = _state(tmp_path)
    _refused(capsys, _build(proto, tmp_path / "out"), "bad.toml, stimuli.file")
    assert _state(tmp_path) == before and not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "change, field",
    [
        ({'prototype_names = ["walk", "limp"]': 'prototype_names = ["../../x", "limp"]'}, "stimuli.prototype_names"),
        ({'prototype_names = ["walk", "limp"]': 'prototype_names = ["walk\\n", "limp"]'}, "stimuli.prototype_names"),
        ({"fps = 20": "fps = 1e-300"}, "render.fps"),
        ({"fps = 20": "fps = 1e-10"}, "render.fps"),
        ({"fps = 20": "fps = 1001"}, "render.fps"),
        ({"[render]\nwidth = 64\nheight = 48\nfps = 20": "", "[morph]": "render = 5\n[morph]"}, "render"),
        ({"[render]\nwidth = 64\nheight = 48\nfps = 20": "", "[morph]": "render = []\n[morph]"}, "render"),
    ],
)
def test_bad_protocol_fields_are_one_line(inputs, tmp_path, capsys, change, field):
    proto = _protocol(inputs, **change)
    _refused(capsys, _build(proto, tmp_path / "out"), f"{proto.name}, {field}")
    assert not (tmp_path / "out").exists()


def test_movies_of_a_set_are_distinct_and_never_inside_one_another(inputs, tmp_path, capsys):
    twice = '[[stimulus]]\nid = "a"\nmethod = "pca"\nfile = "same.mp4"\n[[stimulus]]\nid = "b"\nmethod = "pca"\n'
    proto = _protocol(inputs, twice + 'file = "same.mp4"\n', name="twice.toml")
    _refused(capsys, _build(proto, tmp_path / "out"), "twice.toml, stimuli", "'same.mp4' twice")
    nested = '[[stimulus]]\nid = "a"\nmethod = "pca"\nfile = "m"\n[[stimulus]]\nid = "b"\nmethod = "pca"\n'
    proto = _protocol(inputs, nested + 'file = "m/b.mp4"\n', name="nested.toml")
    _refused(capsys, _build(proto, tmp_path / "out"), "nested.toml, stimuli", "inside the movie of 'a'")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("force", [False, True])
def test_a_build_into_its_own_inputs_folder_destroys_nothing(inputs, tmp_path, capsys, force):
    """The protocol's folder as the set, with a stimulus whose file is a prototype: refused, --force or not."""
    for name in ("walk.bvh", "limp.bvh"):
        shutil.copy(inputs / name, tmp_path)
    proto = _protocol(tmp_path, '[[stimulus]]\nid = "x"\nmethod = "pca"\nfile = "walk.bvh"\n')
    before = _state(tmp_path)
    _refused(capsys, _build(proto, tmp_path, *(["--force"] if force else [])), "--out")
    assert _state(tmp_path) == before


def test_folders_and_unreadable_files_given_as_the_protocol_are_one_line(tmp_path, capsys):
    _refused(capsys, _build(tmp_path, tmp_path / "out"), str(tmp_path), "found a folder")
    (tmp_path / "latin1.toml").write_bytes(b'[morph]\nname = "\xe9"\n')
    _refused(capsys, _build(tmp_path / "latin1.toml", tmp_path / "out"), "latin1.toml", "UTF-8")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("size", ["²x48", "64x⁴⁸", "64x", "x48", "64*48", "99999x48", "64x100000000000000000000"])
def test_bad_sizes_are_one_line(inputs, tmp_path, capsys, size):
    render = ["stimuli", "render", str(inputs / "short.bvh"), "--size", size, "--out", str(tmp_path / "m.mp4")]
    for argv in (_build(inputs / "set.toml", tmp_path / "out", "--size", size), render):
        _refused(capsys, argv)
    assert list(tmp_path.iterdir()) == []


def test_a_folder_of_other_files_is_no_set(inputs, tmp_path, capsys, built):
    """A web app's manifest.json, or a set built before sets had an index (taken as another program's), is
    refused without --force and left as it was."""
    app = tmp_path / "app"
    app.mkdir()
    (app / MANIFEST).write_text('{"name": "my web app", "icons": []}')
    (app / "index.html").write_text("<html></html>")
    old = tmp_path / "old"
    shutil.copytree(built, old)
    (old / INDEX).unlink()
    for folder in (app, old):
        before = _state(folder)
        _refused(capsys, _build(inputs / "set.toml", folder), "--out", "other files", "--force")
        assert _state(folder) == before


def test_a_rebuild_with_another_protocol_keeps_nothing_of_the_earlier_set(inputs, tmp_path, capsys, built):
    out = tmp_path / "set"
    shutil.copytree(built, out)
    assert main(["stimuli", "preview", str(out)]) == 0  # a contact sheet in the set is the set's
    assert (out / SHEET).is_file()
    unchanged = main(_build(inputs / "set.toml", out))  # nothing to build: the movies are kept as they are
    assert unchanged == 0 and _state(out)["loco_walk.mp4"] == _state(built)["loco_walk.mp4"]
    other = _protocol(inputs, name="other.toml", **{'prefix = "loco"': 'prefix = "other"', "duration = 0.25": ""})
    assert main(_build(other, out, "--sheet")) == 0
    sset = read_set(out, verify=True)
    assert sorted(sset.stimuli) == ["other_limp", "other_walk"]
    assert sorted(p.name for p in out.iterdir()) == sorted([INDEX, MANIFEST, SHEET, "other_limp.mp4", "other_walk.mp4"])


def _wait_for(check, proc, what: str):
    deadline = time.monotonic() + 120
    while not check():
        assert proc.poll() is None, f"the build ended before {what}: {proc.stderr.read()[-2000:]}"
        assert time.monotonic() < deadline, f"no {what}"
        time.sleep(0.01)


def _build_process(proto: Path, out: Path, *more: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "morphlab.cli", *_build(proto, out, *more)]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _longer(inputs: Path, name: str) -> Path:
    """Longer movies (the whole cycle at 60 fps), so that a build is under way long enough to be caught."""
    return _protocol(inputs, name=name, **{"duration = 0.25": "", "fps = 20": "fps = 60"})


def test_a_second_build_into_a_folder_in_use_is_refused(inputs, tmp_path, capsys):
    out = tmp_path / "set"
    proc = _build_process(_longer(inputs, "long.toml"), out)
    try:
        _wait_for(lambda: (out / MANIFEST).is_file() and any(out.glob(".*.movie.part")), proc, "movie under way")
        _refused(capsys, _build(inputs / "set.toml", out), "another morphlab run is writing into")
        assert proc.wait(timeout=300) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    sset = read_set(out, verify=True)  # the first build's set, whole and as its manifest says
    assert sorted(sset.stimuli) == ["loco_limp", "loco_walk"] and sset.complete
    assert not (out / LOCK).exists()


def test_sigkill_of_a_parallel_build_takes_its_workers_with_it(inputs, tmp_path):
    out = tmp_path / "set"
    proc = _build_process(_longer(inputs, "kill.toml"), out, "--jobs", "2")
    try:
        build = psutil.Process(proc.pid)
        _wait_for(lambda: any(out.glob(".*.movie.part")), proc, "movie under way")
        workers = build.children(recursive=True)
        assert len(workers) >= 2  # the pool's processes (and their ffmpeg)
        os.kill(proc.pid, signal.SIGKILL)  # the build alone: nothing is sent to its workers
        proc.wait()
        movies = sorted(p.name for p in out.glob("*.mp4"))
        _, alive = psutil.wait_procs(workers, timeout=60)
        assert alive == []
        assert sorted(p.name for p in out.glob("*.mp4")) == movies  # no worker finished its movie after the build
    finally:  # whatever of this build is left (its own process group)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert main(_build(_longer(inputs, "kill.toml"), out)) == 0  # and a rerun ends complete
    assert read_set(out, verify=True).complete


# -- render ---------------------------------------------------------------------------------------------------


def _render(motion: Path, out: Path, *more: str) -> list[str]:
    return ["stimuli", "render", str(motion), "--size", "64x48", "--out", str(out), *more]


def test_render_never_replaces_what_it_does_not_own(inputs, tmp_path, capsys, monkeypatch):
    work = tmp_path / "work"
    (work / "keep").mkdir(parents=True)
    (work / "keep" / "notes.txt").write_text("mine")
    motion = work / "walk.bvh"
    shutil.copy(inputs / "short.bvh", motion)
    before = _state(tmp_path)
    monkeypatch.chdir(work / "keep")
    for out in (work / "keep", motion, work, Path("..")):
        _refused(capsys, _render(motion, out), "--out")
    for out in (motion, work):  # --force never replaces the input
        _refused(capsys, _render(motion, out, "--force"), "--out")
    _refused(capsys, _render(motion, work / "walk.bvh.mp4", "--settings", str(work)), "found a folder")
    assert _state(tmp_path) == before


def test_a_second_render_replaces_its_own_frames(inputs, tmp_path, capsys):
    out = tmp_path / "frames"
    assert main(_render(inputs / "short.bvh", out, "--fps", "20")) == 0
    first = sorted(p.name for p in out.glob("frame_*.png"))
    assert len(first) == 5  # 30 frames at 120 Hz: 0.25 s at 20 fps
    assert main(_render(inputs / "short.bvh", out, "--fps", "8")) == 0
    assert sorted(p.name for p in out.glob("frame_*.png")) == first[:2]  # no frame of the first render is left


@pytest.mark.parametrize(
    "table", ["render = 5", 'render = "avatar"', "[render]\nfps = 1e-300", "[render]\nfps = 1e-10"]
)
def test_bad_render_settings_files_are_one_line(inputs, tmp_path, capsys, table):
    (tmp_path / "settings.toml").write_text(table + "\n")
    settings = str(tmp_path / "settings.toml")
    _refused(capsys, _render(inputs / "short.bvh", tmp_path / "m.mp4", "--settings", settings), "settings.toml, render")
    _refused(capsys, _render(inputs / "short.bvh", tmp_path / "m.mp4", "--fps", "1e-10"), "render.fps")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["settings.toml"]


def _limited(limit: int):
    return lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))


@pytest.mark.parametrize("out", ["m.mp4", "frames"])
def test_a_movie_that_cannot_be_written_whole_is_one_line_and_not_there(inputs, tmp_path, out):
    """The file-size limit (EFBIG, as a full disk gives ENOSPC) cuts ffmpeg or the PNG frames short."""
    cmd = [sys.executable, "-m", "morphlab.cli", *_render(inputs / "walk.bvh", tmp_path / out, "--size", "320x240")]
    run = subprocess.run(cmd, capture_output=True, text=True, preexec_fn=_limited(3000))
    assert run.returncode == 2, run.stderr[-2000:]
    assert len(run.stderr.strip().splitlines()) == 1 and str(tmp_path / out) in run.stderr, run.stderr
    assert "cannot write" in run.stderr
    left = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file())
    if out == "m.mp4":
        assert left == []  # neither the movie nor its temporary file
    else:
        assert json.loads((tmp_path / out / INDEX).read_text())["complete"] is False  # not a finished movie


def test_a_movie_that_does_not_read_back_as_written_is_not_kept(tmp_path, monkeypatch):
    from morphlab.errors import InputError
    from morphlab.manifest import Probe
    from morphlab.stimuli.render import movie
    from morphlab.stimuli.render.settings import read_render_settings

    monkeypatch.setattr(movie, "probe", lambda path: Probe(64, 48, 20.0, 4))  # as if a frame had been lost
    walk = trim(builtin_prototypes()["walk"], 0, 30)
    with pytest.raises(InputError, match="reads back as 4 frames of 64x48, expected 5") as err:
        movie.render_movie(
            walk, read_render_settings({"width": 64, "height": 48, "fps": 20}, "test"), tmp_path / "m.mp4"
        )
    assert str(tmp_path / "m.mp4") in str(err.value) and list(tmp_path.iterdir()) == []


# -- preview --------------------------------------------------------------------------------------------------


def _edited(built: Path, tmp_path: Path, edit) -> Path:
    folder = tmp_path / "set"
    shutil.copytree(built, folder)
    doc = json.loads((folder / MANIFEST).read_text())
    doc = edit(doc)
    (folder / MANIFEST).write_text(json.dumps(doc))
    return folder


def _entry(key, value):
    def edit(doc):
        doc["stimuli"][0][key] = value
        return doc

    return edit


@pytest.mark.parametrize(
    "edit, expected",
    [
        (lambda doc: [], "format"),
        (lambda doc: None, "format"),
        (lambda doc: 5, "format"),
        (lambda doc: {**doc, "stimuli": 5}, "stimuli"),
        (lambda doc: {**doc, "stimuli": []}, "stimuli"),
        (lambda doc: {**doc, "stimuli": [5]}, "stimuli[0]"),
        (lambda doc: {k: v for k, v in doc.items() if k != "complete"}, "complete"),
        (lambda doc: {**doc, "stimuli": [{k: v for k, v in doc["stimuli"][0].items() if k != "frames"}]},
         "stimuli[0].frames"),
        (_entry("width", 100000), "stimuli[0].width"),
        (_entry("width", "64"), "stimuli[0].width"),
        (_entry("frames", 99999), "stimuli[0]"),
        (_entry("fps", 1e-300), "stimuli[0].fps"),
        (_entry("file", "/etc/passwd"), "stimuli[0].file"),
        (_entry("file", "../set/loco_walk.mp4"), "stimuli[0].file"),
        (_entry("file", "manifest.json"), "stimuli[0].file"),
        (_entry("id", ["x"]), "stimuli[0].id"),
        (_entry("sha256", "0" * 64), "content_hash"),  # the set's hash covers the movies' sha256
    ],
)  # fmt: skip
def test_preview_of_a_malformed_manifest_is_one_line(built, tmp_path, capsys, edit, expected):
    folder = _edited(built, tmp_path, edit)
    before = _state(tmp_path)
    _refused(capsys, ["stimuli", "preview", str(folder)], f"{folder / MANIFEST}, {expected}")
    assert _state(tmp_path) == before


def test_preview_outputs_are_checked_before_the_work(built, tmp_path, capsys):
    folder = tmp_path / "set"
    shutil.copytree(built, folder)
    before = _state(tmp_path)
    outs = [(folder / MANIFEST, ".png"), (folder / "loco_walk.mp4", ".png"), (tmp_path / "sheet.jpg", ".png"),
            (folder, "folder"), (tmp_path / "no" / "s.png", "folder")]  # fmt: skip
    for out, expected in outs:
        _refused(capsys, ["stimuli", "preview", str(folder), "--out", str(out)], "--out", expected)
    (folder / "loco_walk.png").symlink_to(folder / "loco_walk.mp4")  # a movie under another name
    _refused(capsys, ["stimuli", "preview", str(folder), "--out", str(folder / "loco_walk.png")], "is the input")
    (folder / "loco_walk.png").unlink()
    for frames in ("0", "51", "-1"):
        _refused(capsys, ["stimuli", "preview", str(folder), "--frames", frames], "--frames", "1 .. 50")
    _refused(capsys, ["stimuli", "preview", str(tmp_path / "nothing")], "not found")
    _refused(capsys, ["stimuli", "preview", str(tmp_path)], "no manifest.json")
    assert _state(tmp_path) == before
    assert main(["stimuli", "preview", str(folder), "--frames", "2"]) == 0
    assert (folder / SHEET).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
