"""Where morphlab finds its own study files and the motion capture of ``mocap:`` paths."""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

from morphlab.data.registry import cache_dir, load_registry
from morphlab.errors import InputError


def protocol_file(name: str) -> Path:
    """A study file shipped with morphlab, e.g. ``protocol_file("paper_analysis.toml")``.

    Read from the installed package (``morphlab.protocols``), so it works from a wheel as from a checkout.
    """
    return Path(str(files("morphlab.protocols").joinpath(name)))


def mocap_dir() -> Path:
    """The motion-capture folder: ``$MORPHLAB_MOCAP_DIR`` if set, else the folder ``morphlab data fetch``
    downloads into (``morphlab.data.registry.cache_dir()``)."""
    env = os.environ.get("MORPHLAB_MOCAP_DIR")
    return Path(env) if env else cache_dir()


def inside_mocap(rest: str) -> bool:
    """Whether ``rest`` names a place inside the motion-capture folder: a non-empty relative path, no ``..``
    leading out. The check is on the text, so that links inside the folder still work."""
    if not rest or os.path.isabs(rest):
        return False
    norm = os.path.normpath(rest)
    return norm != ".." and not norm.startswith(".." + os.sep)


def mocap_path(rest: str, source: str = "command line") -> Path:
    """The file that ``mocap:<rest>`` names: in ``$MORPHLAB_MOCAP_DIR`` if set and it is there, else in the
    download folder of ``morphlab data fetch``; never outside those folders.

    ``rest`` must be a relative path that stays in the folder (no absolute path, no ``..`` leading out); the
    check is on the text, so that links inside the folder still work. InputError naming source otherwise, and
    where neither folder has the file: the error names its dataset and the command that fetches it.
    """
    if not inside_mocap(rest):
        raise InputError(
            source,
            f"mocap:{rest}",
            f"expected a file inside the motion-capture folder {str(mocap_dir())!r}, found {rest!r}",
        )
    norm = os.path.normpath(rest)
    env = os.environ.get("MORPHLAB_MOCAP_DIR")
    folders = ([Path(env)] if env else []) + [cache_dir()]
    for folder in folders:
        if (folder / norm).exists():
            return folder / norm
    raise InputError(source, f"mocap:{rest}", _missing(norm, folders))


def _missing(norm: str, folders: list[Path]) -> str:
    """Why ``mocap:<norm>`` is in none of ``folders``, and what to do: the dataset and its fetch command."""
    looked = " nor in ".join(repr(str(f)) for f in folders)
    registry = load_registry()
    name, _, rest = norm.partition(os.sep)
    dataset = registry.get(name)
    if dataset is None:
        return (
            f"not found in {looked}, and {name!r} is no dataset of 'morphlab data list' "
            f"({', '.join(registry)}); set MORPHLAB_MOCAP_DIR to the folder that holds it"
        )
    if rest and dataset.file(rest) is None:
        return (
            f"not found in {looked}, and the dataset {name} has no file {rest!r} "
            f"(its files: {', '.join(f.name for f in dataset.files)})"
        )
    return f"not found in {looked}; it is a file of the dataset {name}: fetch it with `{dataset.fetch_command()}`"


def resolve_input(text: str, base: Path = Path(), source: str = "command line") -> Path:
    """An input path as commands and study files write it: "mocap:<path>" in the motion-capture folder (confined
    to it, see mocap_path), else relative to base (or absolute; ~ expanded)."""
    if text.startswith("mocap:"):
        return mocap_path(text[len("mocap:") :], source)
    p = Path(os.path.expanduser(text))
    return p if p.is_absolute() else base / p
