"""Stimulus sets: manifest, hashes, skipping and rebuilding, interrupted builds, dask, bad protocols."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from morphlab.errors import InputError
from morphlab.manifest import FORMAT, MANIFEST, read_set, set_hash
from morphlab.stimuli import builtin_prototypes, write_bvh
from morphlab.stimuli.render.build import build_set
from morphlab.stimuli.render.protocol import read_set_protocol
from tests.writers_support import SET_PROTOCOL_TEMPLATE as PROTOCOL

pytestmark = pytest.mark.slow  # stimulus sets built with the renderer (not in the quick lane)

KEYS = {"id", "block", "method", "file", "sha256", "content_hash", "fps", "frames", "duration_s", "width", "height",
        "schedule", "sources", "render", "renderer", "metrics"}  # fmt: skip


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("inputs")
    for name, m in builtin_prototypes(cycles=1).items():
        write_bvh(m, folder / f"{name}.bvh")
    return folder


def _protocol(inputs: Path, name="set.toml", duration=0.25, text=PROTOCOL, **replace) -> Path:
    body = text.format(duration=duration)
    for old, new in replace.items():
        body = body.replace(old, new)
    path = inputs / name
    path.write_text(body)
    return path


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _mtimes(folder: Path) -> dict:
    return {p.name: p.stat().st_mtime_ns for p in folder.glob("*.mp4")}


def _without_created(doc: dict) -> dict:
    return {k: v for k, v in doc.items() if k != "created"}


@pytest.fixture(scope="module")
def built(inputs, tmp_path_factory):
    out = tmp_path_factory.mktemp("set")
    return out, build_set(_protocol(inputs), out, progress=False)


def test_manifest_is_complete_and_verifiable(built):
    import imageio_ffmpeg

    out, doc = built
    assert doc["format"] == FORMAT and doc["complete"] and doc["protocol"] == "set.toml"
    assert set(doc) >= {"format", "content_hash", "created", "protocol", "software", "stimuli"}
    assert doc["software"]["pyrender"] and doc["software"]["ffmpeg"]
    assert [e["id"] for e in doc["stimuli"]] == ["loco_walk", "loco_limp", "loco_hstmm-constant", "loco_pca_30"]
    assert [e["method"] for e in doc["stimuli"]] == ["prototype", "prototype", "hstmm-constant", "pca"]
    assert doc["stimuli"][3]["schedule"] == {"weights": [0.3, 0.7]}
    assert json.loads((out / MANIFEST).read_text()) == doc
    assert doc["content_hash"] == set_hash(doc["stimuli"])  # over the movies' sha256 and renderers too
    assert read_set(out, verify=True).content_hash == doc["content_hash"]  # what a session opens
    assert len({e["renderer"] for e in doc["stimuli"]}) == 1  # e.g. "llvmpipe (LLVM 15.0.6, 256 bits); 4.5 ..."
    assert doc["stimuli"][0]["renderer"].split("; ")[1][0].isdigit()  # renderer; OpenGL version
    for e in doc["stimuli"]:
        assert KEYS <= set(e)
        assert _sha(out / e["file"]) == e["sha256"]
        for src in e["sources"]:
            assert _sha(Path(src["path"])) == src["sha256"]
        assert e["render"]["width"] == 64 and e["metrics"]["zmp_distance_mean"] is not None
        # anti-aliased by default, the settings and the path taken recorded (llvmpipe, NVIDIA: 4 samples offered)
        assert (e["render"]["samples"], e["render"]["antialias"]) == (4, "auto")
        assert e["renderer"].rsplit("; ", 1)[1] in ("MSAA 4x", "supersampling 2x2")
        reader = imageio_ffmpeg.read_frames(str(out / e["file"]))
        meta = next(reader)
        assert meta["size"] == (e["width"], e["height"]) and meta["fps"] == e["fps"]
        assert sum(1 for _ in reader) == e["frames"] == 5 and e["duration_s"] == pytest.approx(0.25)


def test_rebuild_skips_unchanged_and_rebuilds_changed(inputs, tmp_path):
    proto = _protocol(inputs, "skip.toml")
    first = build_set(proto, tmp_path, progress=False)
    before = _mtimes(tmp_path)
    again = build_set(proto, tmp_path, progress=False)
    assert _mtimes(tmp_path) == before
    assert _without_created(again) == _without_created(first)
    _protocol(inputs, "skip.toml", **{"weights = [0.3, 0.7]": "weights = [0.4, 0.6]"})
    changed = build_set(proto, tmp_path, progress=False)
    after = _mtimes(tmp_path)
    assert [k for k in before if after[k] != before[k]] == ["loco_pca_30.mp4"]
    assert changed["stimuli"][3]["content_hash"] != first["stimuli"][3]["content_hash"]
    assert changed["stimuli"][:3] == first["stimuli"][:3]
    build_set(proto, tmp_path, force=True, progress=False)
    assert all(_mtimes(tmp_path)[k] != after[k] for k in after)


def test_killed_build_then_rerun_is_complete_and_correct(inputs, tmp_path, built):
    proto = _protocol(inputs)
    out = tmp_path / "set"
    cmd = [sys.executable, "-m", "morphlab.cli", "stimuli", "build", str(proto), "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # kill it once one movie is done and the next is under way
        try:
            done = json.loads((out / MANIFEST).read_text())["stimuli"]
        except (FileNotFoundError, ValueError, KeyError):
            done = []
        if done and any(out.glob(".*.part")):
            break
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    doc = json.loads((out / MANIFEST).read_text())
    assert not doc["complete"]
    listed = {e["file"]: e["sha256"] for e in doc["stimuli"]}
    for movie in out.glob("*.mp4"):  # every movie that looks complete is complete and listed
        assert listed.get(movie.name) == _sha(movie)
    rerun = build_set(proto, out, progress=False)
    assert rerun["complete"] and not list(out.rglob("*.part"))
    assert _without_created(rerun) == _without_created(built[1])  # deterministic: the same movies, byte for byte


def test_jobs_and_local_cluster_give_the_same_manifest(inputs, tmp_path, built):
    from distributed import LocalCluster

    proto = _protocol(inputs)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        remote = build_set(proto, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
    assert _without_created(remote) == _without_created(built[1])
    parallel = build_set(proto, tmp_path / "jobs", jobs=2, progress=False)
    assert _without_created(parallel) == _without_created(built[1])


def test_a_worker_keeps_its_context_for_the_next_movie_but_not_after_a_failed_one(inputs, tmp_path, monkeypatch):
    """A Worker keeps its render context for the next movie at the same settings, closes it for other settings,
    after a movie that failed in it, and when it is closed."""
    from morphlab.stimuli.render import build, renderer

    sset = read_set_protocol(_protocol(inputs), tmp_path / "set")
    a, b = (build.Task(s, sset.morph, "x", build._inputs(sset)) for s in sset.stimuli[:2])
    (tmp_path / "set").mkdir()
    with build.Worker() as worker:
        build.run_task(a, str(tmp_path / "set" / "a.mp4"), worker)
        kept = worker.context
        assert kept is not None and kept.renderer is not None
        build.run_task(b, str(tmp_path / "set" / "b.mp4"), worker)
        assert worker.context is kept  # the same settings: reused
        wider = replace(b, stimulus=replace(b.stimulus, render=replace(b.stimulus.render, width=80)))
        build.run_task(wider, str(tmp_path / "set" / "c.mp4"), worker)
        assert worker.context is not kept and kept.renderer is None  # another size: the old one closed
        again = worker.context

        def broken(self, k):
            raise RuntimeError("interrupted")

        monkeypatch.setattr(renderer.MovieRenderer, "frame", broken)
        with pytest.raises(RuntimeError):
            build.run_task(a, str(tmp_path / "set" / "d.mp4"), worker)
        assert worker.context is None and again.renderer is None
        monkeypatch.undo()
        build.run_task(a, str(tmp_path / "set" / "a.mp4"), worker)
        last = worker.context
    assert worker.context is None and worker.preparation is None and last.renderer is None


def test_a_worker_shares_one_morph_preparation_among_the_stimuli_of_a_set(inputs, tmp_path):
    """Loaded prototypes and the morph model are kept for the next stimulus with the same inputs: a changed input
    file (its SHA-256) or morph option gets its own; closing the Worker lets it go."""
    from morphlab.stimuli.render import build

    proto = _protocol(inputs)
    sset = read_set_protocol(proto, tmp_path / "set")
    given = build._inputs(sset)
    a, b = (build.Task(s, sset.morph, "x", given) for s in sset.stimuli[:2])
    with build.Worker() as worker:
        first = worker.prepared_for(a)
        assert worker.prepared_for(b) is first
        changed = {**given, "sources": [{**given["sources"][0], "sha256": "0" * 64}, *given["sources"][1:]]}
        second = worker.prepared_for(replace(a, inputs=changed))
        assert second is not first
        assert worker.prepared_for(replace(a, inputs=changed, morph=replace(sset.morph, steps=50))) is not second
        assert build.Worker().prepared_for(a) is not first  # nothing is shared between workers
    assert worker.preparation is None


def _worker_with_exit_note(conn, note: str) -> None:
    """A build's worker process (build._worker_main) that writes ``note`` from an atexit handler: it runs only
    when the interpreter exits normally (os._exit skips it)."""
    import atexit

    from morphlab.stimuli.render import build

    atexit.register(Path(note).write_text, "exited normally")
    build._worker_main(conn, 0, os.getppid())


def test_a_worker_process_runs_its_tasks_then_exits_normally(inputs, tmp_path):
    import multiprocessing

    from morphlab.stimuli.render import build

    sset = read_set_protocol(_protocol(inputs), tmp_path / "set")
    task = build.Task(sset.stimuli[0], sset.morph, "x", build._inputs(sset))
    (tmp_path / "set").mkdir()
    spawn = multiprocessing.get_context("spawn")
    ours, theirs = spawn.Pipe()
    worker = spawn.Process(target=_worker_with_exit_note, args=(theirs, str(tmp_path / "note")))
    worker.start()
    theirs.close()
    ours.send((task, str(tmp_path / "set" / "walk.mp4"), None))
    done = ours.recv()
    assert done.error is None and done.exception is None
    assert _sha(tmp_path / "set" / "walk.mp4") == done.entry["sha256"]  # complete before the answer
    ours.send(None)
    worker.join(120)
    assert worker.exitcode == 0 and (tmp_path / "note").read_text() == "exited normally"


def test_an_exception_in_a_worker_process_reaches_the_build_with_its_traceback(inputs, tmp_path):
    import multiprocessing

    from morphlab.stimuli.render import build

    sset = read_set_protocol(_protocol(inputs), tmp_path / "set")
    good = build.Task(sset.stimuli[0], sset.morph, "x", build._inputs(sset))
    bad = replace(good, stimulus=replace(good.stimulus, id="broken", file="broken.mp4"), morph=None)
    (tmp_path / "set").mkdir()
    with pytest.raises(AttributeError) as err:
        list(build._in_processes([bad, good], tmp_path / "set", 2, False))
    (note,) = err.value.__notes__
    assert note.startswith("in the build's worker process") and "for broken:" in note and "prepared_for" in note
    assert multiprocessing.active_children() == []  # both workers ended with the build


def test_a_worker_process_killed_mid_task_fails_the_build_naming_the_stimulus(inputs, tmp_path):
    import multiprocessing
    import threading

    from morphlab.stimuli.render import build

    sset = read_set_protocol(_protocol(inputs), tmp_path / "set")
    task = build.Task(sset.stimuli[0], sset.morph, "x", build._inputs(sset))
    (tmp_path / "set").mkdir()

    def kill():  # as soon as the worker exists: it cannot have finished (its imports alone take seconds)
        while not (children := multiprocessing.active_children()):
            time.sleep(0.005)
        os.kill(children[0].pid, signal.SIGKILL)

    killer = threading.Thread(target=kill)
    killer.start()
    with pytest.raises(RuntimeError, match=r"'loco_walk' ended without finishing it \(exit code -9\)"):
        list(build._in_processes([task], tmp_path / "set", 2, False))
    killer.join()
    assert multiprocessing.active_children() == [] and not list((tmp_path / "set").glob("*.mp4"))


@pytest.mark.parametrize(
    "jobs, unused",
    [
        # with --jobs 2 the main process only checks, hashes and writes the manifest: importing the renderer or the
        # morph engine there delayed the workers' start by 1.5-2.5 s
        (2, "pyrender OpenGL trimesh numba scipy.spatial scipy.signal scipy.stats"),
        # a worker's task (here in the main process): scipy.signal and scipy.stats took 0.7 s of its start-up
        (1, "scipy.signal scipy.stats"),
    ],
)
def test_build_imports_only_what_it_uses(inputs, tmp_path, jobs, unused):
    script = (
        "import sys\n"
        "from morphlab.stimuli.render.build import build_set\n"
        f"doc = build_set(sys.argv[1], sys.argv[2], jobs={jobs}, progress=False)\n"
        "assert doc['complete'] and len(doc['stimuli']) == 4\n"
        f"print(' '.join(m for m in {unused.split()!r} if m in sys.modules))\n"
    )
    run = subprocess.run([sys.executable, "-c", script, str(_protocol(inputs)), str(tmp_path / "set")],
                         capture_output=True, text=True)  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip() == ""


@pytest.mark.parametrize(
    "old, new, field",
    [
        ('methods = ["hstmm-constant"]', 'methods = ["hstmm-magic"]', "stimuli.methods"),
        ('method = "pca"', 'method = "morph"', "stimulus[0] (loco_pca_30).method"),
        ("weights = [0.3, 0.7]", "weights = [0.3, 0.8]", "stimulus[0] (loco_pca_30).weights"),
        ("weights = [0.5, 0.5]", "weights = [0.2, 0.3, 0.5]", "morph.weights"),
        ('"limp.bvh"]', '"missing.bvh"]', "morph.prototypes"),
        ("duration = 0.25", "duration = 0", "stimuli.duration"),
        ('prefix = "loco"', 'prefix = "loco"\nfile = "../{id}.mp4"', "stimuli.file"),
        ("width = 64", "width = 0", "render.width"),
        ("height = 48", "height = 47", "render.height"),
        ("fps = 20", 'fps = 20\nformat = "png"', "render.format"),
    ],
)
def test_bad_protocol_fails_before_rendering(inputs, tmp_path, old, new, field):
    proto = _protocol(inputs, "bad.toml", **{old: new})
    assert old in PROTOCOL.format(duration=0.25)
    with pytest.raises(InputError) as err:
        build_set(proto, tmp_path / "out", progress=False)
    assert f"bad.toml, {field}" in str(err.value)
    assert not (tmp_path / "out").exists()


def test_shipped_protocols_read(mocap_dir, monkeypatch):
    from morphlab.resources import protocol_file

    monkeypatch.setenv("MORPHLAB_MOCAP_DIR", str(mocap_dir))
    kata = read_set_protocol(protocol_file("stimuli_kata.toml"))
    loco = read_set_protocol(protocol_file("stimuli_locomotion.toml"))
    assert [s.id for s in kata.stimuli] == ["kata_marcin", "kata_danuta", "kata_hstmm-constant",
                                            "kata_hstmm-constant-notw", "kata_hstmm-continuous",
                                            "kata_hstmm-continuous-notw", "kata_pca"]  # fmt: skip
    assert [s.id for s in loco.stimuli][:2] == ["loco_walk", "loco_limp"] and len(loco.stimuli) == 7
    assert {s.block for s in kata.stimuli} == {"kata"} and {s.block for s in loco.stimuli} == {"locomotion"}
