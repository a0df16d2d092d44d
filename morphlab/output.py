"""Writing outputs safely: atomic files, outputs checked before the work starts, run folders that never mix.

Every command writes through this module:

- ``atomic_open`` / ``write_text`` / ``write_bytes``: the data goes to a temporary file beside the target and
  is renamed over it when complete, so a killed process leaves either the old file or the new one, never a
  truncated one.
- ``check_output_file``: before any computation, the output path must be a writable file path that is not
  one of the inputs (the same file, not only the same name).
- ``RunFolder``: an output folder owned by one kind of run. A run writes into a new or empty folder, or
  into a folder of an earlier run of the same kind, whose files (listed in the folder's index) it removes
  first; any other content is refused unless ``force``. The index says whether the run finished, so a
  half-finished run is never mistaken for a finished one.
- ``Lock``: one process at a time on a folder (every ``RunFolder``) or a participant's session; the kernel
  drops the lock of a process that dies, so a lock left by a run killed with SIGKILL is taken over.
- ``connect_sqlite`` / ``sqlite_errors``: SQLite databases opened by their path (never a URI built from a
  user's path) and their errors (corrupt, not a database, disk full, read-only) as one InputError naming the file.
- ``os_errors``: an OSError while writing (a full disk, a read-only file system) as one InputError naming the file.
- ``spreadsheet_safe`` / ``from_spreadsheet``: text cells of CSVs a lab opens in a spreadsheet, made safe
  from formula injection and back, so that the data stays verbatim.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import re
import sqlite3
import tempfile
import uuid
from collections.abc import Iterable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import IO

from morphlab.errors import InputError

INDEX = ".morphlab-run.json"
LOCK = ".morphlab-run.lock"  # in a run folder: held by the run writing into it
_RESERVED = {INDEX, LOCK}  # never a run's file, never foreign


@contextlib.contextmanager
def atomic_open(
    path: str | Path, mode: str = "w", encoding: str | None = "utf-8", newline: str | None = None
) -> Iterator[IO]:
    """Open a temporary file beside ``path`` for writing; it replaces ``path`` only if the block succeeds."""
    path = Path(path)
    binary = "b" in mode
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(
            fd, "wb" if binary else "w", encoding=None if binary else encoding, newline=None if binary else newline
        ) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_text(path: str | Path, text: str) -> Path:
    """Write text (UTF-8) atomically; returns the path."""
    with atomic_open(path, "w", newline="") as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write bytes atomically; returns the path."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def _temp_target(name: str) -> str | None:
    """The file that the temporary file ``name`` of ``atomic_open`` was to become (relative names), or the folder
    that a temporary folder holding ``name`` was to become (a movie of PNG frames), else None."""
    parts = name.split("/")
    for i, part in enumerate(parts):
        found = re.fullmatch(r"\.(.+)\.[^.]+\.part", part)
        if found is not None:
            return "/".join([*parts[:i], found.group(1)])
    return None


def _below(name: str, names: set[str]) -> bool:
    """Whether ``name`` is one of ``names`` or lies in a folder among them (a registered folder owns its files)."""
    parts = name.split("/")
    return any("/".join(parts[:i]) in names for i in range(1, len(parts) + 1))


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def writable(path: Path) -> bool:
    """Writable by this process and not marked read-only: root may write anywhere, but a file or folder whose
    owner took every write bit away is one the lab means to keep (an atomic rename would replace it)."""
    return os.access(path, os.W_OK) and bool(path.stat().st_mode & 0o222)


def check_output_file(
    path: str | Path | None, where: str = "--out", inputs: Iterable[str | Path] = (), suffixes: tuple[str, ...] = ()
) -> Path:
    """The output file path, checked before the work starts (InputError naming ``where`` otherwise).

    It must be given, end in one of ``suffixes`` (when given), not be a folder, lie in an existing writable
    folder, and not be one of ``inputs``.
    """
    if path is None or str(path).strip() == "":
        raise InputError(where, None, "expected an output file path, found an empty one")
    out = Path(path)
    if out.is_dir():
        raise InputError(where, None, f"expected a file path, found the folder {str(out)!r}")
    if suffixes and out.suffix.lower() not in suffixes:
        raise InputError(where, None, f"expected a {' or '.join(suffixes)} file, found {str(out)!r}")
    parent = out.parent
    if not parent.is_dir():
        found = "a file" if parent.exists() else "nothing"
        raise InputError(where, None, f"expected an existing folder for {str(out)!r}, found {found} at {str(parent)!r}")
    if not writable(parent) or (out.exists() and not writable(out)):
        raise InputError(where, None, f"expected a writable location, {str(out)!r} cannot be written (read-only)")
    for given in inputs:
        if _same_file(out, Path(given)) or out.resolve() == Path(given).resolve():
            raise InputError(where, None, f"the output {str(out)!r} is the input {str(given)!r}; choose another file")
    return out


def inside(base: str | Path, path: str | Path, where: str, source: str | Path = "command line") -> Path:
    """``path`` (relative paths taken from ``base``) if it stays inside ``base``; InputError otherwise."""
    base = Path(base).resolve()
    full = (base / path).resolve()
    if not full.is_relative_to(base):
        raise InputError(source, where, f"expected a path inside {str(base)!r}, found {str(path)!r}")
    return full


def _describe(exc: OSError) -> str:
    if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
        return "no space left on the device (the disk or the file-size limit is full)"
    if exc.errno == errno.EROFS:
        return "the file system is read-only"
    return exc.strerror or str(exc)


@contextlib.contextmanager
def os_errors(path: str | Path, doing: str = "write") -> Iterator[None]:
    """An OSError inside the block (a full disk, a read-only file system, a vanished folder) as one InputError:
    "<path>: cannot write: no space left on the device". Whatever the block wrote atomically stays as it was."""
    try:
        yield
    except OSError as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(path, None, f"cannot {doing}: {_describe(exc)}") from None


class Lock:
    """An exclusive lock held through the file ``path``, for one process at a time.

    ``flock`` on the file: it conflicts between processes and between two Lock objects of one process, and the
    kernel releases it when its holder dies, SIGKILL included. The holder removes the file when it releases the
    lock; a file left by a killed holder is stale: nobody holds it, and the next ``acquire`` takes it over.
    ``acquire`` never waits: it returns False while another holder has the lock.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._fd: int | None = None  # the open, locked file while held

    def acquire(self) -> bool:
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                return False
            except BaseException:
                os.close(fd)
                raise
            try:  # the holder before may have removed the file between our open and our flock: lock the new one
                if os.stat(self.path).st_ino == os.fstat(fd).st_ino:
                    self._fd = fd
                    return True
            except FileNotFoundError:
                pass
            os.close(fd)

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)  # before the unlock, so that a waiting process sees the file gone
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> Lock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self) -> None:  # a holder dropped without release (an error in a notebook): let others run
        self.release()


def connect_sqlite(path: str | Path, where: str = "--db", *, readonly: bool = False, create: bool = False):
    """An SQLite connection to the file ``path``, checked to be a readable database (InputError naming the file
    otherwise). The file is opened by its absolute path, never as a URI, so ``%41`` or ``#`` in a name are
    plain characters. ``readonly``: no statement may write (``PRAGMA query_only``); ``create``: a missing file
    (in an existing folder) becomes a new database, else it is an error."""
    path = Path(path)
    if path.is_dir():
        raise InputError(where, None, f"expected an SQLite database file, found the folder {str(path)!r}")
    if not path.exists():
        if not create:
            raise InputError(path, None, "database not found")
        if not path.parent.is_dir():
            raise InputError(where, None, f"expected a file in an existing folder, found {str(path)!r}")
    with sqlite_errors(path):
        con = sqlite3.connect(str(path.absolute()), timeout=30)
        try:
            if readonly:
                con.execute("PRAGMA query_only = 1")
            con.execute("SELECT count(*) FROM sqlite_master").fetchone()  # a file that is no database fails here
        except BaseException:
            con.close()
            raise
    return con


@contextlib.contextmanager
def sqlite_errors(path: str | Path) -> Iterator[None]:
    """SQLite errors inside the block (not a database, corrupt, disk full, read-only, locked) as one InputError
    naming the database file. A transaction the error interrupted is rolled back by SQLite: what was committed
    before stays."""
    try:
        yield
    except sqlite3.Error as exc:
        text = str(exc)
        if "not a database" in text or "malformed" in text:
            text = f"not a readable SQLite database (truncated or corrupt?): {text}"
        raise InputError(path, None, text) from None
    except OSError as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(path, None, f"cannot use the database: {_describe(exc)}") from None


class RunFolder:
    """An output folder owned by one run of one kind (e.g. "analyze"); see the module docstring.

    Use as a context manager: files are registered by ``path(name)`` (or written by ``write_text`` /
    ``write_bytes``); leaving the block normally marks the run complete in the index, an exception leaves it
    marked incomplete. ``run_id`` and ``started`` identify the run in the reports it writes.

    Construct it before the computation: the folder is checked (and created) at once, but the earlier run's
    files are removed, and the index is rewritten, only when the first file is registered, so a run that
    fails on bad input before writing anything leaves the earlier results as they were. ``inputs``: files the
    run reads; one among the files the run would remove, or one that a file of the run would replace, is refused
    (e.g. a motion validated with ``--force``). ``keep(name)`` makes an earlier run's file this run's without
    removing it (a rebuild keeps the movies that did not change). The run holds the folder's lock (``LOCK``)
    from the claim to the end of the ``with`` block: a second run into the folder is refused meanwhile. ``owns``:
    names that belong to a folder of this kind even when no run listed them (a set's contact sheet, which
    ``stimuli preview`` writes into a built set).
    """

    def __init__(
        self,
        folder: str | Path,
        kind: str,
        force: bool = False,
        where: str = "--out",
        inputs: Iterable = (),
        owns: Iterable[str] = (),
    ):
        if folder is None or str(folder).strip() == "":
            raise InputError(where, None, "expected an output folder, found an empty path")
        self.folder, self.kind, self.where = Path(folder), kind, where
        self.run_id = uuid.uuid4().hex[:12]
        self.started = datetime.now(UTC).replace(microsecond=0).isoformat()
        self.files: list[str] = []
        self.inputs = [Path(i) for i in inputs]
        self.owns = tuple(owns)  # names that are this kind's wherever they come from (a set's contact sheet)
        self._stale: list[str] | None = None  # the earlier files to remove when the run starts writing
        self._owned: set[str] = set()  # the earlier run's files
        self._lock = Lock(self.folder / LOCK)
        try:
            self._claim(force)
        except BaseException:
            self._lock.release()
            raise

    # -- the index ------------------------------------------------------------------------------------------
    def _index(self) -> dict | None:
        try:
            return json.loads((self.folder / INDEX).read_text(encoding="utf-8"))
        except (FileNotFoundError, ValueError, UnicodeDecodeError):
            return None

    def _write_index(self, complete: bool) -> None:
        doc = {
            "kind": self.kind,
            "run_id": self.run_id,
            "started": self.started,
            "complete": complete,
            "files": sorted(set(self.files)),
        }
        if complete:
            doc["finished"] = datetime.now(UTC).replace(microsecond=0).isoformat()
        write_text(self.folder / INDEX, json.dumps(doc, indent=1) + "\n")

    def _claim(self, force: bool) -> None:
        if self.folder.exists() and not self.folder.is_dir():
            raise InputError(self.where, None, f"expected a folder, found the file {str(self.folder)!r}")
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(
                self.where, None, f"cannot create the folder {str(self.folder)!r}: {exc.strerror}"
            ) from None
        if not writable(self.folder):
            raise InputError(self.where, None, f"expected a writable folder, {str(self.folder)!r} is not")
        with os_errors(self.folder / LOCK, "lock the folder"):
            if not self._lock.acquire():
                raise InputError(
                    self.where,
                    None,
                    f"another morphlab run is writing into {str(self.folder)!r}; wait until it ends or choose "
                    "another folder",
                )
        earlier = self._index()
        present = {
            p.relative_to(self.folder).as_posix() for p in self.folder.rglob("*") if p.is_file() and p.name != LOCK
        } - {INDEX}
        if earlier is not None and earlier.get("kind") != self.kind and not force:
            raise InputError(
                self.where,
                None,
                f"{str(self.folder)!r} holds the output of a {earlier.get('kind')!r} "
                f"run, not {self.kind!r}; choose another folder or pass --force",
            )
        mine = earlier is not None and earlier.get("kind") == self.kind
        listed = set(earlier.get("files", [])) | set(self.owns) if earlier is not None and mine else set()
        owned = {name for name in present if _below(name, listed)}
        if mine:  # temp files of a run killed while writing
            owned |= {n for n in present if (t := _temp_target(n)) is not None and _below(t, listed)}
        owned |= {n for n in present if _temp_target(n) == INDEX}  # a run killed while writing its first index
        foreign = sorted(present - owned)
        if foreign and not force:
            shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
            raise InputError(
                self.where,
                None,
                f"expected a new or empty folder (or one of an earlier "
                f"{self.kind!r} run), found other files in {str(self.folder)!r}: "
                f"{shown}; choose another folder or pass --force to replace them",
            )
        self._owned = owned
        self._stale = sorted(present if force else owned)
        stale = [(self.folder / name).resolve() for name in self._stale]
        for given in self.inputs:  # an input among the files to remove would be lost
            if any(_same_file(f, given) or f.is_relative_to(given.resolve()) for f in stale):
                raise InputError(
                    self.where,
                    None,
                    f"the input {str(given)!r} lies in the output folder {str(self.folder)!r} and would be "
                    "removed; choose another folder",
                )

    def _start(self) -> None:
        """Remove the earlier run's files (once, before this run's first file) and mark the run incomplete."""
        if self._stale is None:
            return
        for name in self._stale:
            with contextlib.suppress(FileNotFoundError):
                (self.folder / name).unlink()
        for d in sorted((p for p in self.folder.rglob("*") if p.is_dir()), key=lambda p: -len(p.parts)):
            with contextlib.suppress(OSError):
                d.rmdir()  # only empty folders
        self._stale = None
        self._write_index(complete=False)

    # -- writing ---------------------------------------------------------------------------------------------
    def target(self, name: str) -> Path:
        """The path of ``name`` in the folder, checked: inside it, not the folder itself, not the index or the lock,
        not one of the inputs (InputError otherwise). Registers nothing."""
        target = inside(self.folder, name, self.where)
        if target == self.folder.resolve() or target.name in _RESERVED and target.parent == self.folder.resolve():
            raise InputError(self.where, None, f"expected a file name inside {str(self.folder)!r}, found {name!r}")
        for given in self.inputs:
            if _same_file(target, given) or target == given.resolve() or given.resolve().is_relative_to(target):
                raise InputError(
                    self.where, None, f"the output {name!r} would replace the input {str(given)!r}; choose another name"
                )
        return target

    def keep(self, name: str) -> None:
        """Make the earlier run's file ``name`` one of this run's, as it is (call before this run writes)."""
        rel = self.target(name).relative_to(self.folder.resolve()).as_posix()
        kept = {f for f in self._owned if _below(f, {rel})}  # a folder (a movie of PNG frames): its files
        if not kept or self._stale is None:
            raise ValueError(f"keep({name!r}): not a file of the earlier run, or the run has begun writing")
        self._stale = [f for f in self._stale if f not in kept]
        self.files.append(rel)

    def path(self, name: str) -> Path:
        """The path of an output file of this run (folders created), registered in the index. A name may be a
        folder the run fills (a movie of PNG frames): it owns every file below it."""
        return self.paths([name])[0]

    def paths(self, names: Iterable[str]) -> list[Path]:
        """``path`` for several files, with one write of the index (e.g. the frames of a movie)."""
        names = list(names)
        targets = [self.target(name) for name in names]
        self._start()
        for target in targets:
            target.parent.mkdir(parents=True, exist_ok=True)
            self.files.append(target.relative_to(self.folder.resolve()).as_posix())
        self._write_index(complete=False)
        return [self.folder / name for name in names]

    def write_text(self, name: str, text: str) -> Path:
        return write_text(self.path(name), text)

    def write_bytes(self, name: str, data: bytes) -> Path:
        return write_bytes(self.path(name), data)

    def open(self, name: str, mode: str = "w", **kwargs):
        """``atomic_open`` on a registered output file."""
        return atomic_open(self.path(name), mode, **kwargs)

    def adopt(self, name: str) -> list[str]:
        """Register every file under the subfolder ``name`` (written by a nested run, e.g. ``analyze`` inside the
        demo's folder) as this run's, so that the next run of this kind replaces them too."""
        sub = inside(self.folder, name, self.where)
        self._start()
        found = sorted(
            p.relative_to(self.folder.resolve()).as_posix() for p in sub.rglob("*") if p.is_file() and p.name != LOCK
        )
        self.files += found
        self._write_index(complete=False)
        return found

    def __enter__(self) -> RunFolder:
        return self

    def finish(self) -> None:
        """Mark the run complete in the index (what leaving the ``with`` block normally does)."""
        self._start()
        self._write_index(complete=True)

    def close(self) -> None:
        """Release the folder's lock (what leaving the ``with`` block does, finished or not)."""
        self._lock.release()

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self.finish()
        finally:
            self.close()


SPREADSHEET_TRIGGERS = ("=", "+", "-", "@", "\t", "\r", "\n")


def spreadsheet_safe(text):
    """A text cell as a spreadsheet shows it but never evaluates it (CSV formula injection).

    A cell starting with = + - @ (or a tab or line break) is run as a formula by Excel, LibreOffice and
    Sheets; a leading apostrophe makes it text, and the apostrophe itself is not shown. Cells that already
    start with an apostrophe get one more, so that ``from_spreadsheet`` gives every text back exactly.
    Anything that is not a str (numbers, NaN) is returned unchanged: only free text and names need this.
    """
    if isinstance(text, str) and text.startswith((*SPREADSHEET_TRIGGERS, "'")):
        return "'" + text
    return text


def from_spreadsheet(text):
    """The inverse of ``spreadsheet_safe``: the text as it was before it went into a spreadsheet-facing CSV."""
    if isinstance(text, str) and text.startswith("'"):
        return text[1:]
    return text


def is_complete(folder: str | Path) -> bool:
    """Whether ``folder`` holds the output of a run that finished."""
    try:
        return bool(json.loads((Path(folder) / INDEX).read_text(encoding="utf-8")).get("complete"))
    except (FileNotFoundError, ValueError):
        return False


__all__ = [
    "INDEX",
    "LOCK",
    "Lock",
    "RunFolder",
    "atomic_open",
    "check_output_file",
    "connect_sqlite",
    "from_spreadsheet",
    "inside",
    "is_complete",
    "os_errors",
    "spreadsheet_safe",
    "sqlite_errors",
    "write_bytes",
    "write_text",
]
