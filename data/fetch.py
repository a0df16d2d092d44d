"""Downloading the registry's datasets with pooch: verified, never half-written, one line for every failure.

``fetch`` writes ``<dest>/<dataset>/<file>``, the layout of ``mocap:<dataset>/<file>`` paths. Each file is
downloaded by ``pooch.retrieve`` with its known SHA-256: pooch streams it into a temporary file, checks the hash,
and only then moves it to its name; a file whose hash differs (changed at the source, broken in transit) is
deleted and refused. Pooch works inside ``<dest>/.morphlab-download``, and a verified file is renamed from there
to its final name, so a download killed at any moment (SIGKILL included) leaves nothing under a final name; the
next fetch clears what a killed one left there. Pooch has no byte-range resumption: a broken transfer starts over
from its first byte, and a fetch resumes file by file (verified files are kept and not downloaded again).
One fetch at a time per folder (``morphlab.output.Lock``).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

from morphlab.data.registry import DataFile, Dataset, cache_dir, load_registry
from morphlab.errors import InputError
from morphlab.manifest import sha256_file
from morphlab.output import Lock, os_errors, writable

STAGING = ".morphlab-download"  # pooch's working folder inside the destination: ours alone
LOCK = ".morphlab-fetch.lock"
TIMEOUT_S = 30  # for connecting and between received bytes, not for the whole file


def file_state(folder: Path, entry: DataFile) -> str:
    """``"cached"`` (the registry's file is there), ``"missing"``, or ``"changed"`` (something else has its name)."""
    path = folder / entry.name
    if not path.exists():
        return "missing"
    if not path.is_file() or (entry.size is not None and path.stat().st_size != entry.size):
        return "changed"
    return "cached" if sha256_file(path) == entry.sha256 else "changed"


def human_size(n: int | None) -> str:
    """A size in bytes as people read it: 983 B, 6.9 kB, 2.6 MB (SI units, as ``ls -h --si``)."""
    if n is None:
        return "size unknown"
    size: float = n
    for unit in ("B", "kB", "MB"):
        if size < 1000 or unit == "MB":
            return f"{size} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1000
    raise AssertionError("unreachable")


def listing(registry: dict[str, Dataset], folder: Path) -> str:
    """The text of ``morphlab data list``: every dataset, its licence and terms, each file's size and whether
    ``folder`` holds it (cached, missing, or changed: a file of that name that is not the registry's)."""
    lines = []
    for ds in registry.values():
        states = [file_state(folder / ds.name, f) for f in ds.files]
        total = sum(f.size or 0 for f in ds.files)
        lines += [
            f"{ds.name}: {ds.title}",
            f"  licence: {ds.licence}" + ("; fetch needs --accept-terms" if ds.accept_terms else ""),
            f"  source: {ds.source}",
            f"  {len(ds.files)} files, {human_size(total)}, {states.count('cached')} cached",
        ]
        width = max(len(f.name) for f in ds.files)
        lines += [
            f"    {f.name:<{width}}  {human_size(f.size):>9}  {state}"
            for f, state in zip(ds.files, states, strict=True)
        ]
        lines.append("")
    lines.append(f"folder: {folder}")
    lines.append("fetch: morphlab data fetch NAME... --accept-terms (terms shown first; --dest DIR for another folder)")
    return "\n".join(lines) + "\n"


def select(registry: dict[str, Dataset], names: Iterable[str]) -> list[Dataset]:
    """The datasets named (each once, in the order given); InputError naming an unknown one and the known ones."""
    chosen = []
    for name in names:
        if name not in registry:
            raise InputError(
                "NAME", None, f"expected a dataset of the registry ({', '.join(registry)}), found {name!r}"
            )
        if registry[name] not in chosen:
            chosen.append(registry[name])
    return chosen


def _check_dest(dest: Path) -> None:
    """InputError unless ``dest`` is a writable folder, or can be made one (its nearest existing parent is)."""
    existing = next(p for p in (dest, *dest.parents) if p.exists() or p == Path(p.anchor))
    if not existing.is_dir():
        raise InputError("--dest", None, f"expected a folder, found the file {str(existing)!r}")
    if not writable(existing):
        raise InputError("--dest", None, f"expected a writable folder, {str(existing)!r} is read-only")


def _plan(dest: Path, datasets: list[Dataset]) -> tuple[list[tuple[Dataset, DataFile]], int]:
    """The files still to download, and how many are cached already. A folder or file in the way, or a file of
    the registry's name that is another (changed since it was fetched, or someone else's), is refused: it is
    never replaced."""
    todo, cached = [], 0
    for ds in datasets:
        folder = dest / ds.name
        if folder.exists() and not folder.is_dir():
            raise InputError("--dest", None, f"expected a folder for {ds.name}, found the file {str(folder)!r}")
        for entry in ds.files:
            target = folder / entry.name
            state = file_state(folder, entry)
            if state == "changed":
                raise InputError(
                    target,
                    None,
                    f"expected {ds.name}'s file (SHA-256 {entry.sha256[:16]}...), found another file of that name "
                    "(changed since it was fetched?); it is left as it is: move it away and fetch again",
                )
            if state == "cached":
                cached += 1
            else:
                todo.append((ds, entry))
        if any(d is ds for d, _ in todo) and folder.is_dir() and not writable(folder):
            raise InputError("--dest", None, f"expected a writable folder, {str(folder)!r} is read-only")
    return todo, cached


def _download_error(exc: Exception) -> str:
    """What went wrong with a download, in words (requests' exceptions)."""
    import requests

    if isinstance(exc, requests.HTTPError) and exc.response is not None:
        return f"the server answered HTTP {exc.response.status_code} {exc.response.reason}"
    if isinstance(exc, requests.exceptions.ChunkedEncodingError | requests.exceptions.ContentDecodingError):
        return "the transfer broke off before the end of the file"
    if isinstance(exc, requests.Timeout):
        return f"no answer within {TIMEOUT_S} s"
    if isinstance(exc, requests.ConnectionError):
        return "cannot connect (offline, or the server is unreachable)"
    return " ".join(str(exc).split())


def _download(entry: DataFile, staging: Path, progress: bool) -> Path:
    """The file downloaded by pooch into ``staging``, its SHA-256 checked; InputError naming the URL otherwise
    (pooch has removed its temporary file by then)."""
    import pooch
    import requests

    pooch.get_logger().setLevel("WARNING")  # its "Downloading ... to <temporary file>" would mislead
    try:
        return Path(
            pooch.retrieve(
                entry.url,
                known_hash=f"sha256:{entry.sha256}",
                fname=entry.name,
                path=staging,
                downloader=pooch.HTTPDownloader(progressbar=progress, timeout=TIMEOUT_S),
            )
        )
    except requests.RequestException as exc:
        why = _download_error(exc)
    except ValueError as exc:
        if "does not match the known hash" not in str(exc):
            why = " ".join(str(exc).split())
        else:  # pooch's hash check: the downloaded bytes are not the registry's
            got = re.search(r"got ([0-9a-f]{64})", str(exc))
            why = (
                f"the downloaded file's SHA-256 is {got.group(1) if got else 'another'}, not the registry's "
                f"{entry.sha256}: the file changed at the source or broke in transit, and was removed"
            )
    raise InputError(entry.url, None, f"cannot download {entry.name}: {why}; run the command again to retry")


def _show_terms(datasets: list[Dataset], say: Callable[[str], None]) -> None:
    for ds in datasets:
        size = human_size(sum(f.size or 0 for f in ds.files))
        say(f"{ds.name}: {ds.title} ({len(ds.files)} files, {size})")
        say(f"  licence: {ds.licence}")
        say("  terms: " + "\n         ".join(ds.terms.splitlines()))


def fetch(
    names: Iterable[str],
    dest: str | Path | None = None,
    *,
    accept_terms: bool = False,
    registry: str | Path | None = None,
    say: Callable[[str], None] = print,
) -> Path:
    """Download the named datasets into ``dest`` (default: ``cache_dir()``), as ``dest/<dataset>/<file>``.

    Each dataset's licence and terms are shown (through ``say``) before anything is downloaded; where they are
    non-commercial or unclear, ``accept_terms`` must be given. Files already there and verified are kept.

    Parameters
    ----------
    names : iterable of str
        Dataset names of the registry.
    dest : str or Path, optional
        The folder to download into; created where missing.
    accept_terms : bool
        Accept the terms of the datasets that require it.
    registry : str or Path, optional
        A registry file other than ``registry_file()``.
    say : callable
        Where the terms and the progress lines go (default: print).

    Returns
    -------
    Path
        The folder the datasets are in.

    Raises
    ------
    InputError
        An unknown dataset, terms not accepted, a folder that cannot be written, a file of a dataset's name that
        is not the registry's, or a failed download (naming its URL: offline, an HTTP error, a broken transfer, a
        checksum that differs). What was verified before the failure is kept; nothing else is left behind.
    """
    datasets = select(load_registry(registry), names)
    if not datasets:
        raise InputError("NAME", None, "expected at least one dataset name, found none")
    if dest is not None and str(dest).strip() == "":  # Path("") would be the current folder
        raise InputError("--dest", None, "expected a folder, found an empty path")
    dest = Path(dest) if dest is not None else cache_dir()
    _check_dest(dest)
    _show_terms(datasets, say)
    refused = [ds.name for ds in datasets if ds.accept_terms]
    if refused and not accept_terms:
        raise InputError(
            "--accept-terms",
            None,
            f"the terms of {', '.join(refused)} (shown above) are non-commercial or unclear; "
            "pass --accept-terms to accept them and download",
        )
    made = [p for p in (dest, *dest.parents) if not p.exists()]  # the folders this fetch creates, deepest first
    with os_errors(dest, "create the folder"):
        dest.mkdir(parents=True, exist_ok=True)
    lock = Lock(dest / LOCK)
    with os_errors(dest / LOCK, "lock the folder"):
        if not lock.acquire():
            raise InputError("--dest", None, f"another morphlab data fetch is writing into {str(dest)!r}")
    staging = (dest / STAGING).absolute()  # absolute: pooch expands a leading ~ of a relative path
    try:
        with os_errors(staging, "clear the download folder"):
            if staging.exists() or staging.is_symlink():
                shutil.rmtree(staging)  # what a killed fetch left: its own temporary files
        todo, cached = _plan(dest, datasets)
        progress = sys.stderr.isatty() and _has_tqdm()
        for ds, entry in todo:
            target = dest / ds.name / entry.name
            with os_errors(target):
                staged = _download(entry, staging / ds.name, progress)
                with staged.open("rb") as fh:
                    os.fsync(fh.fileno())  # on disk before it takes the final name
                os.chmod(staged, 0o644)  # pooch's temporary file is private (0600), like atomic_open's
                target.parent.mkdir(exist_ok=True)
                os.replace(staged, target)
            say(f"  {ds.name}/{entry.name}  {human_size(entry.size)}  downloaded, SHA-256 verified")
        size = human_size(sum(e.size or 0 for _, e in todo))
        files = "file" if len(todo) == 1 else "files"
        say(f"{len(todo)} {files} downloaded ({size}), {cached} already there and verified, in {dest}")
        return dest
    finally:
        with contextlib.suppress(OSError):
            shutil.rmtree(staging)
        lock.release()
        for folder in made:
            with contextlib.suppress(OSError):
                folder.rmdir()  # only those a failed fetch left empty


def _has_tqdm() -> bool:
    try:
        import tqdm  # noqa: F401  (pooch's progress bar)
    except ImportError:
        return False
    return True
