"""Build a stimulus set: every movie of a protocol plus manifest.json (`morphlab stimuli build`).

Each stimulus is one task: morph (a unit-weight morph for a prototype movie), validate against the
prototypes (physics.validate), render and encode. Tasks run in this process, in ``jobs`` processes, or on a
dask.distributed cluster (``scheduler``: the workers need morphlab and the input files at the same paths;
the movies come back to this process, so the workers need not see the set folder). The manifest is the same
whichever way ran it.

manifest.json follows the set contract of morphlab.manifest (format "morphlab.stimulus-set/1"; its
content_hash covers the entries' content hashes, files, movie sha256 and renderers), written atomically after
every finished stimulus, complete once all are: one entry per stimulus in protocol order: id, block, method,
file, sha256 (of the mp4), content_hash (of every input: the
protocol's fields for it, the source and segmentation files' SHA-256, the morph options, the render
parameters, the software versions and morphlab's own stimulus code), fps, frames, duration_s, width, height,
schedule, sources [{path, sha256}], segmentations [{path, sha256}], render (the render parameters, anti-aliasing
included; a camera with fill at the distance and target height its framing chose), renderer (the OpenGL renderer
that drew it and the anti-aliasing it took: frames of different renderers may differ, so it is recorded though it
is no input), metrics, motion {frames, fps, duration_s, name}.

The set folder is a run folder of kind "stimuli-build" (morphlab.output.RunFolder): new, empty or an earlier
build's (a folder with other files, a web app's manifest.json among them, is refused without ``force``); one
build at a time holds it, and no movie may replace an input. A rebuild keeps a stimulus whose content hash and
movie are unchanged, and removes the earlier build's movies that the protocol no longer lists; ``force``
rebuilds all. Movies are renamed into place only when complete and verified, so a build killed at any point
and run again ends complete and correct; a killed build takes its worker processes with it.

Nothing is kept in module or thread state: what a worker keeps from one task to the next (its open render context
and morph preparation) is a Worker object that the task runner creates, passes to each task and closes; the
software versions and the code hash are read once per build and passed to the content hashes.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import tempfile
import traceback
from collections.abc import Generator
from contextlib import closing
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from morphlab import manifest
from morphlab.errors import InputError
from morphlab.extras import require
from morphlab.manifest import FORMAT, MANIFEST, SHEET, FileDigest, StimulusEntry, movie_digest, sha256_file
from morphlab.output import RunFolder, os_errors, write_bytes
from morphlab.stimuli.render.protocol import SetProtocol, Stimulus, read_set_protocol

if TYPE_CHECKING:  # imported where used: a build's main process loads neither the morph code nor the renderer
    from multiprocessing.connection import Connection
    from multiprocessing.process import BaseProcess

    from morphlab.stimuli.core.motion import Motion
    from morphlab.stimuli.morph.protocol import MorphJob, PreparedJob
    from morphlab.stimuli.render.movie import MovieInfo
    from morphlab.stimuli.render.renderer import RenderContext
    from morphlab.stimuli.render.settings import RenderSettings

KIND = "stimuli-build"  # the set folder's run kind
_PACKAGES = ("numpy", "scipy", "pyrender", "PyOpenGL", "trimesh", "imageio", "imageio-ffmpeg")


def software() -> dict[str, str | None]:
    """Versions of morphlab, Python, the packages that shape a movie, and ffmpeg (read anew on each call: a build
    reads them once)."""
    import platform

    import imageio_ffmpeg

    out: dict[str, str | None] = {"morphlab": metadata.version("morphlab"), "python": platform.python_version()}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    out["ffmpeg"] = imageio_ffmpeg.get_ffmpeg_version()
    return out


def code_hash() -> str:
    """SHA-256 over morphlab.stimuli's source files and shaders: a code change is an input change (read anew on
    each call: a build reads it once, so that its stimuli all see one version of the code)."""
    root = Path(__file__).parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.suffix in (".py", ".vert", ".frag") and "__pycache__" not in p.parts:
            h.update(f"{p.relative_to(root).as_posix()}\n".encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _canonical(doc: object) -> bytes:
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


Inputs = dict[str, list[FileDigest]]  # "sources", "segmentations"


@dataclass(frozen=True)
class Task:
    """What a worker needs for one stimulus (small and picklable)."""

    stimulus: Stimulus
    morph: MorphJob
    content_hash: str
    inputs: Inputs


def _inputs(sset: SetProtocol) -> Inputs:
    return {
        "sources": [{"path": str(p), "sha256": sha256_file(p)} for p in sset.morph.prototypes],
        "segmentations": [{"path": str(p), "sha256": sha256_file(p)} for p in sset.morph.segmentations],
    }


def _content_hash(s: Stimulus, sset: SetProtocol, inputs: Inputs, sw: dict[str, str | None], code: str) -> str:
    m = sset.morph
    doc = {
        "format": FORMAT,
        "stimulus": {
            "id": s.id,
            "block": s.block,
            "method": s.method,
            "prototype": s.prototype,
            "schedule": s.schedule_table,
            "duration": s.duration,
            "file": s.file,
        },  # fmt: skip
        "morph": {
            "steps": m.steps,
            "fps": m.fps,
            "lambda": m.lam,
            "reference": m.reference,
            "pca_components": m.pca_components,
        },  # fmt: skip
        "inputs": [[i["sha256"] for i in inputs[k]] for k in ("sources", "segmentations")],
        "render": s.render.as_dict(),
        "software": sw,
        "code": code,
    }
    return hashlib.sha256(_canonical(doc)).hexdigest()


def _plain(x):
    """JSON-safe metrics: NaN and infinities become None."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if hasattr(x, "item"):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _motion(task: Task, worker: Worker) -> tuple[Motion, dict[str, Any]]:
    """The stimulus' motion (its duration applied) and its validation metrics."""
    from morphlab.stimuli.core.ops import trim
    from morphlab.stimuli.morph.protocol import run_job
    from morphlab.stimuli.physics.validate import validate

    s = task.stimulus
    prepared = worker.prepared_for(task)
    motion = run_job(s.job(task.morph), prepared)
    if s.duration is not None:
        frames = int(round(s.duration * motion.fps))
        if frames > motion.n_frames:
            raise InputError(
                task.morph.source,
                f"{s.id}: duration",
                f"expected at most the motion's {motion.duration:.3f} s, found {s.duration:g} s",
            )
        motion = trim(motion, 0, frames)
    return motion, validate(motion, prepared.prototypes).metrics


class Worker:
    """What one worker keeps from one task to the next, for the next task to reuse: the open RenderContext of the
    last movie's render settings (``context``; opening EGL and compiling the shaders again for each movie is
    avoidable work) and the last morph preparation with its key (``preparation``: the stimuli of a set share the
    prototypes and the morph model). One of each is kept, so a worker holds at most one context and one model.

    The task runner that creates a Worker passes it to each of its tasks and closes it (a context manager): a
    local build for the tasks it runs itself, each worker process of a ``jobs`` build for its tasks, and each
    task on a dask worker for itself alone (dask runs a worker's tasks on any of its threads, and an OpenGL
    context is current in one thread). One thread uses a Worker.
    """

    def __init__(self) -> None:
        self.context: RenderContext | None = None
        self.preparation: tuple[tuple[object, ...], PreparedJob] | None = None  # (key, preparation)

    def prepared_for(self, task: Task) -> PreparedJob:
        """prepare_job's result for the task's morph inputs: the kept one when the task has the same files (by
        SHA-256) and morph options, else a new one (kept instead)."""
        from morphlab.stimuli.morph.protocol import prepare_job

        m = task.morph
        key = (m.source, m.prototypes, m.segmentations, m.steps, m.fps, m.lam, m.reference, _canonical(task.inputs))
        if self.preparation is None or self.preparation[0] != key:
            self.preparation = None  # the old one is freed before the next is built
            self.preparation = (key, prepare_job(m))
        return self.preparation[1]

    def context_for(self, settings: RenderSettings) -> RenderContext:
        """An open RenderContext for these render settings: the kept one when it was made for them
        (renderer.context_key), else a new one (kept instead; the old one is closed first)."""
        from morphlab.stimuli.render.renderer import RenderContext, context_key

        if self.context is None or self.context.key != context_key(settings):
            self.release_context()
            self.context = RenderContext(settings)
        return self.context

    def release_context(self) -> None:
        """Close the kept RenderContext, if any (its GL objects and the OpenGL context)."""
        context, self.context = self.context, None
        if context is not None:
            context.close()

    def close(self) -> None:
        """Release the context and the preparation (safe to call twice)."""
        self.preparation = None
        self.release_context()

    def __enter__(self) -> Worker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class Done:
    """A finished task as it comes back from a worker: its manifest entry, or the InputError that stopped it as
    (source, where, message) (an InputError does not survive pickling); ``data``: the movie itself (mp4 bytes, or
    {frame name: bytes}) from a worker that cannot see the set folder; ``exception``: any other exception a
    worker process's task raised (an interrupt, a bug), with the worker's traceback as a note, for the build to
    raise."""

    entry: StimulusEntry | None = None
    data: bytes | None = None
    error: tuple[str, str | int | None, str] | None = None
    exception: BaseException | None = None


def run_task(task: Task, out: str | None, worker: Worker, position: int | None = None) -> Done:
    """Morph, validate, render one stimulus: its manifest entry (and the movie, for a distributed worker).

    out: the movie's path (written there, renamed when complete); None: rendered into a temporary folder and
    returned as ``data`` (distributed workers). worker: what the task may reuse from the worker's earlier tasks,
    and keeps for its later ones (Worker); a movie that failed releases its render context, which it may have left
    in any state."""
    from threadpoolctl import threadpool_limits

    from morphlab.stimuli.render.movie import render_movie

    s = task.stimulus
    # one BLAS thread: sums in the same order in every process (dask workers default to one thread, a local
    # process to one per core), so that a set is byte-identical however it is built
    with threadpool_limits(1):
        motion, metrics = _motion(task, worker)
    bar = None
    if position is not None:
        from tqdm import tqdm

        bar = tqdm(total=None, desc=s.id, position=position, leave=False, unit="frame")

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.update(done - bar.n)

    def render(target: str | Path) -> MovieInfo:
        try:
            return render_movie(motion, s.render, target, progress, worker.context_for(s.render))
        except BaseException:
            worker.release_context()
            raise

    try:
        if out is None:
            with tempfile.TemporaryDirectory() as tmp:
                target = Path(tmp) / Path(s.file).name
                info = render(target)
                data = target.read_bytes()
        else:
            info = render(out)
            data = None
    finally:
        if bar is not None:
            bar.close()
    assert info.sha256 is not None  # a movie written to a path has its digest (a RunFolder's frames have none)
    entry: StimulusEntry = {
        "id": s.id,
        "block": s.block,
        "method": s.method,
        "file": s.file,
        "sha256": info.sha256,
        "content_hash": task.content_hash,
        "fps": info.fps,
        "frames": info.frames,
        "duration_s": info.duration_s,
        "width": info.width,
        "height": info.height,
        "schedule": s.schedule_table,
        "sources": task.inputs["sources"],
        "segmentations": task.inputs["segmentations"],
        "render": {**s.render.as_dict(), "camera": info.camera},
        "renderer": info.renderer,
        "metrics": _plain(metrics),
        "motion": {"name": motion.name, "frames": motion.n_frames, "fps": motion.fps, "duration_s": motion.duration},
    }
    return Done(entry, data)


def task_entry(task: Task, out: str | None, worker: Worker, position: int | None = None) -> Done:
    """run_task for another process: bad input comes back as Done.error."""
    try:
        return run_task(task, out, worker, position)
    except InputError as exc:
        return Done(error=(exc.source, exc.where, exc.detail))


def dask_task(task: Task) -> Done:
    """task_entry on a dask worker, with a Worker of its own, closed at its end (see Worker)."""
    with Worker() as worker:
        return task_entry(task, None, worker)


def _old_entries(folder: Path) -> dict[str, dict[str, Any]]:
    """The earlier build's entries by id, when the folder holds a set whose manifest checks (else none: all
    are built again)."""
    if not manifest.is_set(folder):
        return {}
    try:
        return {i: e.data for i, e in manifest.read_set(folder, verify=False, complete=False).stimuli.items()}
    except InputError:
        return {}


def build_set(
    protocol: str | Path,
    out: str | Path,
    *,
    force: bool = False,
    jobs: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    overrides: dict | None = None,
) -> dict:
    """Build (or bring up to date) the stimulus set of a protocol in ``out``; returns the manifest.

    Parameters
    ----------
    protocol : path
        A stimulus-set protocol (render/protocol.py).
    out : path
        The set folder: new, empty, or an earlier build's (whose unchanged movies are kept, and whose movies the
        protocol no longer lists are removed).
    force : bool
        Rebuild every stimulus, and replace whatever else the folder holds (never an input).
    jobs : int
        Processes for the tasks (1: in this process).
    scheduler : str, optional
        Address of a dask.distributed scheduler to run the tasks on instead.
    progress : bool
        Progress bars (tqdm) for the set and, in local builds, each movie.
    overrides : dict, optional
        A [render] table applied over every stimulus' settings (e.g. a small preview size).

    Raises
    ------
    InputError
        Bad protocol input or an output folder that cannot be used, before anything is morphed or rendered
        (another build writing into it included); a failed stimulus (the movies under way end, no other starts);
        morphlab's render extra not installed (morphlab.extras.MissingExtra, naming it).
    RuntimeError
        A worker process that ended without finishing its stimulus (killed, or crashed in a driver).
    """
    require("render", "building a stimulus set")
    from tqdm import tqdm

    from morphlab.stimuli.render.settings import read_render_settings

    sset = read_set_protocol(protocol, out)
    if overrides:
        sset = SetProtocol(
            sset.source,
            sset.morph,
            tuple(
                replace(s, render=read_render_settings(overrides, "overrides", "render", base=s.render))
                for s in sset.stimuli
            ),
        )
    for s in sset.stimuli:  # a set is built to be shown: PNG frames are for `stimuli render` only
        manifest.check_session_format(s.render.format, sset.source, "render.format", f" for stimulus {s.id!r}")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise InputError("--jobs", None, f"expected a number of processes >= 1, found {jobs!r}")
    inputs = [sset.source, *sset.morph.prototypes, *sset.morph.segmentations]
    # the folder is claimed (and locked) before any work; a preview's contact sheet in it is the set's
    with RunFolder(out, KIND, force, inputs=inputs, owns=(SHEET,)) as run:
        for s in sset.stimuli:  # no movie may replace an input (a prototype in the protocol's folder)
            run.target(s.file)
        folder = run.folder
        sw, code, given = software(), code_hash(), _inputs(sset)  # once: every stimulus sees the same
        old = {} if force else _old_entries(folder)
        entries: dict[str, StimulusEntry] = {}
        tasks = []
        for s in sset.stimuli:
            h = _content_hash(s, sset, given, sw, code)
            prev = old.get(s.id)
            if prev and prev["content_hash"] == h and prev["file"] == s.file:
                if movie_digest(folder / s.file) == prev["sha256"]:
                    run.keep(s.file)
                    entries[s.id] = cast(StimulusEntry, prev)  # of this content hash: written by this code
                    continue
            tasks.append(Task(s, sset.morph, h, given))
        created = datetime.now(UTC).replace(microsecond=0).isoformat()
        protocol_sha256 = sha256_file(sset.source)

        def save(complete: bool) -> dict[str, Any]:
            done = [entries[s.id] for s in sset.stimuli if s.id in entries]
            doc = manifest.document(created=created, protocol=sset.source.name, protocol_sha256=protocol_sha256,
                                    software=sw, entries=done, complete=complete)  # fmt: skip
            text = manifest.dumps(doc)
            with os_errors(folder / MANIFEST):
                run.write_text(MANIFEST, text)
            return json.loads(text)  # plain JSON values, as a reader of the file sees them

        bar = tqdm(total=len(sset.stimuli), initial=len(entries), desc="stimuli", unit="movie", disable=not progress)
        saved = save(complete=not tasks)
        # listed before written, so that a killed build's movies (and their temporary names) are the set's
        run.paths(t.stimulus.file for t in tasks)
        try:
            with closing(_run(tasks, folder, jobs, scheduler, progress)) as results:  # workers end with the build
                for done in results:
                    if done.error is not None:
                        raise InputError(*done.error)
                    entry = done.entry
                    assert entry is not None  # a task without an error has its entry
                    file = entry["file"]
                    if done.data is not None:
                        with os_errors(folder / file):
                            write_bytes(folder / file, done.data)  # a distributed worker's movie
                    entries[entry["id"]] = entry
                    saved = save(complete=len(entries) == len(sset.stimuli))
                    bar.update(1)
        finally:
            bar.close()
        return saved


def _die_with(parent: int) -> bool:
    """Have the kernel kill this process when ``parent`` (the build) dies, SIGKILL included, which the build
    cannot catch to stop its workers (Linux; elsewhere nothing). False when it died already."""
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    return os.getppid() == parent


def _attempt(job: tuple[Task, str, int | None], worker: Worker) -> Done:
    """task_entry for a worker process: any exception comes back as Done.exception (picklable, with the worker's
    traceback as a note)."""
    import pickle

    task, out, position = job
    try:
        return task_entry(task, out, worker, position)
    except BaseException as exc:
        note = f"in the build's worker process {os.getpid()}, for {task.stimulus.id}:\n{traceback.format_exc()}"
        try:
            pickle.dumps(exc)
        except Exception:  # an exception that cannot travel: its type and message do
            exc = RuntimeError(f"{type(exc).__name__}: {exc}")
        exc.add_note(note)
        return Done(exception=exc)


def _worker_main(conn: Connection, raster_threads: int, parent: int) -> None:
    """A worker process of a ``jobs`` build: runs the tasks the build sends over ``conn`` ((task, movie path, bar
    position); None: no more) with one Worker, sends each Done back, and ends normally."""
    import gc

    if not _die_with(parent):
        return
    # Mesa's llvmpipe draws with one thread per core by default; with a worker per core those threads only
    # contend: drawing in the worker's own thread ("0") took 12 instead of 16 ms of CPU per 640x480 frame
    # (1.5-2 s of the 10 s locomotion set). GPU drivers ignore it; a value set by the user is kept.
    os.environ.setdefault("LP_NUM_THREADS", str(raster_threads))
    try:
        with Worker() as worker:
            while (job := conn.recv()) is not None:
                conn.send(_attempt(job, worker))
    except (EOFError, OSError, KeyboardInterrupt):  # the build is gone, or was interrupted with it (Ctrl-C): end
        pass
    # The interpreter's exit collects garbage over every object the numeric stack, numba and pyrender made, which
    # was most of a worker's half-second exit, and the build waits for it: the objects alive now are exempt
    # (gc.freeze) and go with the process. The exit is otherwise normal (atexit handlers, flushed streams); movies
    # are closed and renamed, and the context released, before this.
    gc.freeze()


def _run(tasks: list[Task], folder: Path, jobs: int, scheduler: str | None, progress: bool) -> Generator[Done]:
    """Manifest entries as the tasks finish (any order)."""
    if not tasks:
        return
    if scheduler is not None:
        yield from _on_dask(tasks, scheduler)
    elif jobs == 1:
        with Worker() as worker:
            for t in tasks:
                yield task_entry(t, str(folder / t.stimulus.file), worker, 1 if progress else None)
    else:
        yield from _in_processes(tasks, folder, jobs, progress)


def _on_dask(tasks: list[Task], scheduler: str) -> Generator[Done]:
    from distributed import Client
    from distributed import as_completed as dask_completed

    try:
        client = Client(scheduler, timeout="20s")
    except OSError as exc:
        raise InputError("--scheduler", None, f"cannot reach the dask scheduler {scheduler!r}: {exc}") from None
    with client:
        futures = [client.submit(dask_task, t, pure=False, key=f"stimulus-{t.stimulus.id}") for t in tasks]
        for fut in dask_completed(futures):
            yield fut.result()


def _in_processes(tasks: list[Task], folder: Path, jobs: int, progress: bool) -> Generator[Done]:
    """The tasks on ``jobs`` worker processes (_worker_main), each given its next task as it returns one; a worker
    with none left is told to end at once, so that it ends while the others finish theirs."""
    import multiprocessing
    from multiprocessing.connection import wait

    # spawn: a fresh interpreter per worker (no forked GL or numba state)
    spawn = multiprocessing.get_context("spawn")
    jobs = min(jobs, len(tasks))
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    threads = cores // jobs if cores >= 2 * jobs else 0  # "0": draw in the worker's thread
    waiting = list(reversed(tasks))  # the next one last
    workers: dict[Connection, tuple[BaseProcess, int]] = {}  # each worker's pipe -> its process, its bar's position
    busy: dict[Connection, str] = {}  # the pipes of the workers with a task -> its stimulus id
    told: set[Connection] = set()  # the pipes of the workers told to end

    def give(conn: Connection) -> None:
        """Send the worker its next task, or tell it to end."""
        if waiting:
            t = waiting.pop()
            conn.send((t, str(folder / t.stimulus.file), workers[conn][1] if progress else None))
            busy[conn] = t.stimulus.id
        else:
            told.add(conn)
            conn.send(None)

    def receive(conn: Connection) -> Done:
        stimulus = busy.pop(conn)
        try:
            return conn.recv()
        except (EOFError, OSError):  # the worker's end of the pipe closed (or reset) without an answer
            proc = workers[conn][0]
            proc.join()
            raise RuntimeError(f"the worker process building {stimulus!r} ended without finishing it (exit code "
                               f"{proc.exitcode})") from None  # fmt: skip

    try:
        for k in range(jobs):
            ours, theirs = spawn.Pipe()
            proc: BaseProcess = spawn.Process(target=_worker_main, args=(theirs, threads, os.getpid()), daemon=True)
            proc.start()
            theirs.close()  # the worker's end is the worker's alone: its exit reads as EOF here
            workers[ours] = (proc, 1 + k)
            give(ours)
        while busy:
            for conn in cast("list[Connection]", wait(list(busy))):  # the pipes it was given, those ready
                done = receive(conn)
                if done.exception is not None:
                    raise done.exception
                give(conn)
                yield done
    finally:  # a build that failed or was closed ends here: the movies under way end, the others never start
        waiting.clear()
        for conn in list(busy):
            try:
                receive(conn)
            except RuntimeError:  # it ended without an answer: nothing to wait for
                pass
        for conn, (proc, _) in workers.items():
            try:
                if conn not in told:
                    conn.send(None)
            except OSError:  # it has ended already
                pass
            proc.join()
            conn.close()
