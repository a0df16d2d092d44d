"""Where morphlab finds its own study files and the lab's motion-capture folder."""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

from morphlab.errors import InputError


def protocol_file(name: str) -> Path:
    """A study file shipped with morphlab, e.g. ``protocol_file("paper_analysis.toml")``.

    Read from the installed package (``morphlab.protocols``), so it works from a wheel as from a checkout.
    """
    return Path(str(files("morphlab.protocols").joinpath(name)))


def mocap_dir() -> Path:
    """The motion-capture folder: ``$MORPHLAB_MOCAP_DIR``, else ``../shared/mocap`` from the current folder."""
    env = os.environ.get("MORPHLAB_MOCAP_DIR")
    return Path(env) if env else Path.cwd().parent / "shared" / "mocap"


def mocap_path(rest: str, source: str = "command line") -> Path:
    """The file that ``mocap:<rest>`` names, inside the motion-capture folder and never outside it.

    ``rest`` must be a relative path that stays in the folder (no absolute path, no ``..`` leading out); the
    check is on the text, so that links inside the folder still work. InputError naming source otherwise.
    """
    norm = os.path.normpath(rest) if rest else ""
    if not rest or os.path.isabs(rest) or norm == ".." or norm.startswith(".." + os.sep):
        raise InputError(
            source,
            f"mocap:{rest}",
            f"expected a file inside the motion-capture folder {str(mocap_dir())!r}, found {rest!r}",
        )
    return mocap_dir() / norm


def resolve_input(text: str, base: Path = Path(), source: str = "command line") -> Path:
    """An input path as commands and study files write it: "mocap:<path>" in the motion-capture folder (confined
    to it, see mocap_path), else relative to base (or absolute; ~ expanded)."""
    if text.startswith("mocap:"):
        return mocap_path(text[len("mocap:") :], source)
    p = Path(os.path.expanduser(text))
    return p if p.is_absolute() else base / p
