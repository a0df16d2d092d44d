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
- ``spreadsheet_safe`` / ``from_spreadsheet``: text cells of CSVs a lab opens in a spreadsheet, made safe
  from formula injection and back, so that the data stays verbatim.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
import uuid
from collections.abc import Iterable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import IO

from morphlab.errors import InputError

INDEX = ".morphlab-run.json"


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
    """The file that the temporary file ``name`` of ``atomic_open`` was to become (relative names), else None."""
    folder, _, base = name.rpartition("/")
    found = re.fullmatch(r"\.(.+)\.[^.]+\.part", base)
    return None if found is None else (f"{folder}/" if folder else "") + found.group(1)


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def _writable(path: Path) -> bool:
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
    if not _writable(parent) or (out.exists() and not _writable(out)):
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


class RunFolder:
    """An output folder owned by one run of one kind (e.g. "analyze"); see the module docstring.

    Use as a context manager: files are registered by ``path(name)`` (or written by ``write_text`` /
    ``write_bytes``); leaving the block normally marks the run complete in the index, an exception leaves it
    marked incomplete. ``run_id`` and ``started`` identify the run in the reports it writes.

    Construct it before the computation: the folder is checked (and created) at once, but the earlier run's
    files are removed, and the index is rewritten, only when the first file is registered, so a run that
    fails on bad input before writing anything leaves the earlier results as they were. ``inputs``: files the
    run reads; one among the files the run would remove is refused (e.g. a motion validated with ``--force``).
    """

    def __init__(self, folder: str | Path, kind: str, force: bool = False, where: str = "--out", inputs: Iterable = ()):
        if folder is None or str(folder).strip() == "":
            raise InputError(where, None, "expected an output folder, found an empty path")
        self.folder, self.kind, self.where = Path(folder), kind, where
        self.run_id = uuid.uuid4().hex[:12]
        self.started = datetime.now(UTC).replace(microsecond=0).isoformat()
        self.files: list[str] = []
        self._stale: list[str] | None = None  # the earlier files to remove when the run starts writing
        self._claim(force, inputs)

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

    def _claim(self, force: bool, inputs: Iterable) -> None:
        if self.folder.exists() and not self.folder.is_dir():
            raise InputError(self.where, None, f"expected a folder, found the file {str(self.folder)!r}")
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(
                self.where, None, f"cannot create the folder {str(self.folder)!r}: {exc.strerror}"
            ) from None
        if not _writable(self.folder):
            raise InputError(self.where, None, f"expected a writable folder, {str(self.folder)!r} is not")
        earlier = self._index()
        present = {p.relative_to(self.folder).as_posix() for p in self.folder.rglob("*") if p.is_file()} - {INDEX}
        if earlier is not None and earlier.get("kind") != self.kind and not force:
            raise InputError(
                self.where,
                None,
                f"{str(self.folder)!r} holds the output of a {earlier.get('kind')!r} "
                f"run, not {self.kind!r}; choose another folder or pass --force",
            )
        owned = set(earlier.get("files", [])) if earlier is not None and earlier.get("kind") == self.kind else set()
        if earlier is not None and earlier.get("kind") == self.kind:  # temp files of a run killed while writing
            owned |= {name for name in present if _temp_target(name) in owned | {INDEX}}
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
        self._stale = sorted(present if force else owned)
        stale = {(self.folder / name).resolve() for name in self._stale}
        for given in inputs:  # an input among the files to remove would be lost
            if Path(given).resolve() in stale:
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
    def path(self, name: str) -> Path:
        """The path of an output file of this run (folders created), registered in the index."""
        target = inside(self.folder, name, self.where)
        self._start()
        target.parent.mkdir(parents=True, exist_ok=True)
        self.files.append(target.relative_to(self.folder.resolve()).as_posix())
        self._write_index(complete=False)
        return self.folder / name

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
        found = sorted(p.relative_to(self.folder.resolve()).as_posix() for p in sub.rglob("*") if p.is_file())
        self.files += found
        self._write_index(complete=False)
        return found

    def __enter__(self) -> RunFolder:
        return self

    def finish(self) -> None:
        """Mark the run complete in the index (what leaving the ``with`` block normally does)."""
        self._start()
        self._write_index(complete=True)

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.finish()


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
    "RunFolder",
    "atomic_open",
    "check_output_file",
    "from_spreadsheet",
    "inside",
    "is_complete",
    "spreadsheet_safe",
    "write_bytes",
    "write_text",
]
