"""Fault injection on the writers (issue 18).

1. SIGKILL of `morphlab stimuli build --jobs 2` (the main process only) at seeded random fractions of a measured
   full build and at the moment the first temporary movie appears: no worker outlives it, and a rebuild ends
   complete with movies byte-identical to a clean build's.
2. A full disk (a small tmpfs, mounted here; we are root): `stimuli render`, `stimuli build`, `session run
   --simulate` (the disk fills mid-session) and `session export` exit 2 with one line, leave nothing under a final
   name that looks complete but is not, keep the session's committed answers, and finish once space is freed.
"""

from __future__ import annotations

import csv
import errno
import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from morphlab.manifest import MANIFEST, probe, read_set
from morphlab.output import INDEX, is_complete
from tests.session_harness import Events, xdisplay  # noqa: F401  (a fixture)
from tests.writers_support import MORPHLAB, SET_IDS, check_outcome, db_rows, run_main, write_inputs

pytestmark = pytest.mark.slow  # SIGKILL fault injection of every writer (not in the quick lane)

LONG_SET = "duration = 0.25"  # the set protocol's movie length, made longer for the kill test


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    folder = write_inputs(tmp_path_factory.mktemp("inputs"))
    text = (folder / "set.toml").read_text()
    (folder / "long.toml").write_text(text.replace(LONG_SET, "duration = 1.0"))  # 20 frames a movie
    return folder


def _build(protocol: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [*MORPHLAB, "stimuli", "build", str(protocol), "--out", str(out), "--no-progress", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


def _hashes(folder: Path) -> dict[str, str]:
    return {e.id: e.sha256 for e in read_set(folder, verify=True).stimuli.values()}


# -- 1. SIGKILL of a parallel build ------------------------------------------------------------------------------


def _in_session(sid: int) -> list[psutil.Process]:
    """Processes of the session the killed build led (it was started in a session of its own)."""
    found = []
    for p in psutil.process_iter():
        try:
            if os.getsid(p.pid) == sid:
                found.append(p)
        except (ProcessLookupError, PermissionError, psutil.Error):
            pass
    return found


def _mentions(folder: Path) -> list[psutil.Process]:
    found = []
    for p in psutil.process_iter(["cmdline"]):
        if p.pid != os.getpid() and any(str(folder) in part for part in (p.info["cmdline"] or [])):
            found.append(p)
    return found


def test_sigkill_of_a_parallel_build_takes_its_workers_and_the_rebuild_is_identical(inputs, tmp_path):
    protocol = inputs / "long.toml"
    start = time.monotonic()
    clean = _build(protocol, tmp_path / "clean", "--jobs", "2")
    full = time.monotonic() - start
    assert clean.returncode == 0, clean.stderr
    reference = _hashes(tmp_path / "clean")
    assert sorted(reference) == sorted(SET_IDS)
    rng = np.random.default_rng(18)
    moments: list[float | str] = [*(float(f) for f in rng.uniform(0.25, 0.95, 3)), "first .part", "first movie .part"]
    report, failures = [], []
    for i, moment in enumerate(moments):
        out = tmp_path / f"killed{i}"
        cmd = [*MORPHLAB, "stimuli", "build", str(protocol), "--out", str(out), "--no-progress", "--jobs", "2"]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
        pattern = "*.mp4*.part" if moment == "first movie .part" else "*.part"
        try:
            if isinstance(moment, float):
                time.sleep(moment * full)
            else:
                deadline = time.monotonic() + max(4 * full, 60)  # a loaded machine starts late
                while not list(out.rglob(pattern)) and time.monotonic() < deadline and proc.poll() is None:
                    time.sleep(0.005)
                ended = (
                    "" if proc.poll() is None else f"; the build ended first ({proc.returncode}): {proc.stderr.read()}"
                )
                assert list(out.rglob(pattern)), f"no {pattern} file ever appeared{ended}"
            parts = sorted(p.name for p in out.rglob("*.part"))
            workers = [p for p in _in_session(proc.pid) if p.pid != proc.pid]
            os.kill(proc.pid, signal.SIGKILL)  # the main process only: its workers must go with it
            proc.wait(30)
            _, alive = psutil.wait_procs(workers, timeout=10)
            gone = time.monotonic() + 10
            while (_in_session(proc.pid) or _mentions(out)) and time.monotonic() < gone:
                time.sleep(0.1)
            left = [p for p in (*alive, *_in_session(proc.pid), *_mentions(out)) if p.is_running()]
            if left:
                failures.append(f"kill at {moment}: processes outlive the build: {[p.cmdline() for p in left]}")
        finally:
            try:  # whatever is left must not run on into the next case
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        when = moment if isinstance(moment, str) else f"{moment:.2f} x {full:.1f} s"
        report.append(f"{when}: {len(workers)} workers, temporary files {parts}")
        rebuilt = _build(protocol, out, "--jobs", "2")
        if rebuilt.returncode != 0:
            failures.append(f"kill at {when} (temporary files then: {parts}): the rebuild failed: {rebuilt.stderr}")
            continue
        if _hashes(out) != reference:
            failures.append(f"kill at {when}: the rebuilt movies differ from a clean build's")
        if list(out.rglob("*.part")):
            failures.append(f"kill at {when}: temporary files left after the rebuild")
    print("\nSIGKILL of build --jobs 2 at: " + "; ".join(report))
    assert not failures, "\n".join(failures)


# -- 2. a full disk --------------------------------------------------------------------------------------------


@pytest.fixture
def tmpfs(tmp_path):
    """mount(size_kib) -> a folder on a tmpfs of that size; unmounted at the end."""
    mounted: list[Path] = []

    def mount(size_kib: int) -> Path:
        point = tmp_path / f"disk{len(mounted)}"
        point.mkdir()
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kib}k", "tmpfs", str(point)],
                              capture_output=True, text=True)  # fmt: skip
        if done.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here (root in a container that permits mount is needed): "
                        f"{done.stderr.strip()}")  # fmt: skip
        mounted.append(point)
        return point

    yield mount
    for point in reversed(mounted):
        subprocess.run(["umount", "-l", str(point)], check=False)


def fill(folder: Path, leave: int = 0) -> Path:
    """A ballast file that leaves about `leave` bytes free on folder's filesystem."""
    path = folder / "ballast"
    with open(path, "wb", buffering=0) as fh:
        for chunk in (65536, 4096, 512):
            try:
                while fh.write(b"\0" * chunk):
                    pass
            except OSError as exc:
                assert exc.errno == errno.ENOSPC
    if leave:
        os.truncate(path, max(0, path.stat().st_size - leave))
    return path


def _final_movies(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*.mp4") if not any(part.startswith(".") for part in p.relative_to(folder).parts)]


def test_render_on_a_full_disk_leaves_no_truncated_movie(inputs, tmpfs, tmp_path, capsys):
    code, _, err = run_main(["stimuli", "render", inputs / "walk.bvh", "--out", tmp_path / "ref.mp4", "--size",
                             "64x48"], capsys)  # fmt: skip
    assert code == 0, err
    frames, size = probe(tmp_path / "ref.mp4").frames, (tmp_path / "ref.mp4").stat().st_size
    disk = tmpfs(1024)
    for leave in (0, size // 3, size // 2):
        ballast = fill(disk, leave)
        argv = ["stimuli", "render", inputs / "walk.bvh", "--out", disk / "walk.mp4", "--size", "64x48"]
        code, _, err = run_main(argv, capsys)
        check_outcome(argv, code, err)
        assert code == 2, f"{leave} bytes free: a {size}-byte movie cannot fit, yet exit {code}"
        target = disk / "walk.mp4"
        if target.exists():  # a movie under its final name is the complete movie
            assert probe(target).frames == frames, f"{leave} bytes free: a truncated movie under its final name"
        ballast.unlink()
        code, _, err = run_main(argv, capsys)
        assert code == 0 and probe(target).frames == frames, err
        target.unlink()


def test_build_on_a_full_disk_fails_cleanly_and_completes_after_space_is_freed(inputs, tmpfs, tmp_path):
    clean = _build(inputs / "set.toml", tmp_path / "clean")
    assert clean.returncode == 0, clean.stderr
    reference = _hashes(tmp_path / "clean")
    frames = {e.file: e.frames for e in read_set(tmp_path / "clean").stimuli.values()}
    movie = min((tmp_path / "clean" / f).stat().st_size for f in frames)
    disk = tmpfs(1024)
    for leave in (0, 2 * movie):  # nothing fits; one or two movies fit, not the manifest and the rest
        out = disk / f"set{leave}"
        ballast = fill(disk, leave)
        done = _build(inputs / "set.toml", out)
        check_outcome(["stimuli", "build", f"(about {leave} bytes free)"], done.returncode, done.stderr)
        assert done.returncode == 2, f"{leave} bytes free: exit {done.returncode}: {done.stdout}"
        if out.exists():
            for path in _final_movies(out):
                name = str(path.relative_to(out))
                assert probe(path).frames == frames[name], f"a truncated movie {name} under its final name"
            try:
                doc = json.loads((out / MANIFEST).read_text())
            except (FileNotFoundError, ValueError):
                doc = None
            if doc is not None and doc.get("complete"):
                read_set(out, verify=True)  # a manifest that says complete must be true
            assert not is_complete(out)
        ballast.unlink()
        again = _build(inputs / "set.toml", out)
        assert again.returncode == 0, again.stderr
        assert _hashes(out) == reference
        shutil.rmtree(out)


def _session(protocol: Path, stimuli: Path, db: Path, participant: str, *extra: str) -> list[str]:
    return [*MORPHLAB, "session", "run", str(protocol), "--stimuli", str(stimuli), "--db", str(db),
            "--participant", participant, "--simulate", *extra]  # fmt: skip


@pytest.fixture(scope="module")
def stimuli(inputs, tmp_path_factory) -> Path:
    from tests.writers_support import build_set

    return build_set(inputs, tmp_path_factory.mktemp("built") / "set")


def test_session_on_a_disk_that_fills_mid_session_keeps_its_answers_and_resumes(
    inputs,
    stimuli,
    tmpfs,
    xdisplay,  # noqa: F811
):
    disk = tmpfs(4096)
    db = disk / "study.db"
    cmd = _session(inputs / "session.toml", stimuli, db, "SIM05")
    proc = subprocess.Popen(cmd, env=xdisplay, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        Events(db).wait("rating", proc=proc, timeout=120)  # the first rating page is on screen
        committed = db_rows(db, "SELECT stimulus, scale, value, text FROM responses")
        ballast = fill(disk)  # the next answer finds the disk full
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    check_outcome(cmd, proc.returncode, err)
    assert proc.returncode == 2, f"the session went on with a full disk: {out} {err}"
    assert db_rows(db, "PRAGMA integrity_check") == [("ok",)]
    kept = db_rows(db, "SELECT stimulus, scale, value, text FROM responses")
    assert set(committed) <= set(kept), "answers committed before the disk filled are lost"
    ballast.unlink()
    resumed = subprocess.run([*cmd, "--resume"], env=xdisplay, capture_output=True, text=True, timeout=180)
    assert resumed.returncode == 0 and "completed, 2 of 2" in resumed.stdout, resumed.stdout + resumed.stderr
    final = db_rows(db, "SELECT stimulus, scale, value, text FROM responses")
    assert set(kept) <= set(final) and len(final) == 4  # two movies: one rating and one report each


@pytest.fixture(scope="module")
def study(inputs, stimuli, tmp_path_factory, xdisplay):  # noqa: F811
    db = tmp_path_factory.mktemp("study") / "study.db"
    for p in ("SIM01", "SIM02"):
        done = subprocess.run(_session(inputs / "session.toml", stimuli, db, p), env=xdisplay, capture_output=True,
                              text=True, timeout=180)  # fmt: skip
        assert done.returncode == 0, done.stdout + done.stderr
    return db


def test_export_onto_a_full_disk_leaves_only_complete_files(study, tmpfs, tmp_path, capsys):
    code, _, err = run_main(["session", "export", study, "--out", tmp_path / "ref"], capsys)
    assert code == 0, err
    reference = {str(p.relative_to(tmp_path / "ref")): p.read_bytes() for p in (tmp_path / "ref").rglob("*.csv")}
    disk = tmpfs(1024)
    for leave in (0, 4096, 8192):
        out = disk / f"export{leave}"
        ballast = fill(disk, leave)
        argv = ["session", "export", study, "--out", out]
        code, _, err = run_main(argv, capsys)
        check_outcome(argv, code, err)
        assert code == 2, f"{leave} bytes free: the export ({len(reference)} files) cannot fit, yet exit {code}"
        if out.exists():
            for path in out.rglob("*.csv"):
                name = str(path.relative_to(out))
                if any(part.startswith(".") for part in Path(name).parts):
                    continue
                assert path.read_bytes() == reference[name], f"{leave} bytes free: {name} incomplete"
                list(csv.reader(path.open(newline="", encoding="utf-8")))
            assert not is_complete(out), f"{leave} bytes free: {INDEX} says complete"
        ballast.unlink()
        code, _, err = run_main(argv, capsys)
        assert code == 0, err
        assert {str(p.relative_to(out)): p.read_bytes() for p in out.rglob("*.csv")} == reference
        shutil.rmtree(out)


def test_the_small_disk_is_small(tmpfs):
    """The mount is real and small: a write past it fails with ENOSPC (the other tests rely on it)."""
    disk = tmpfs(64)
    with pytest.raises(OSError) as exc, open(disk / "big", "wb") as fh:
        fh.write(b"\0" * 200_000)
        fh.flush()
    assert exc.value.errno == errno.ENOSPC
