"""A movie on disk: written under a temporary name beside the target, SHA-256 digests of files and frame folders.

Kept apart from the rendering (no numpy, no OpenGL), so that a build's main process can check and clean its
folder without importing the renderer.
"""

from __future__ import annotations

import contextlib
import hashlib
import shutil
from pathlib import Path


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def part_path(out: Path) -> Path:
    """Where ``out`` is written until complete (a hidden name in the same folder: the rename is atomic)."""
    return out.with_name(f".{out.name}.part")


def folder_digest(folder: Path) -> str:
    """SHA-256 over the frames' names and SHA-256s, in order."""
    h = hashlib.sha256()
    for p in sorted(folder.iterdir()):
        h.update(f"{p.name} {sha256_file(p)}\n".encode())
    return h.hexdigest()


def output_digest(path: Path) -> str | None:
    """The SHA-256 of a written movie (file or PNG folder), None when it is missing."""
    if path.is_file():
        return sha256_file(path)
    if path.is_dir():
        return folder_digest(path)
    return None


def remove(path: Path) -> None:
    """Delete a file or a frame folder, if there."""
    if path.is_dir():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
