"""A movie on disk while it is written: its temporary name beside the target, and removing it.

Kept apart from the rendering (no numpy, no OpenGL), so that a build's main process can place and clean its
movies without importing the renderer. The movies' digests are the manifest's (morphlab.manifest).
"""

from __future__ import annotations

import contextlib
import shutil
from pathlib import Path


def part_path(out: Path) -> Path:
    """Where ``out`` is written until complete: a hidden name in the same folder (the rename is atomic), of the
    form of morphlab.output's temporary files, so that a run folder knows it for the file of a killed run."""
    return out.with_name(f".{out.name}.movie.part")


def remove(path: Path) -> None:
    """Delete a file or a frame folder, if there."""
    if path.is_dir():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
