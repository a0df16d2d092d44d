"""Where morphlab finds its own study files and the lab's motion-capture folder."""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path


def protocol_file(name: str) -> Path:
    """A study file shipped with morphlab, e.g. ``protocol_file("paper_analysis.toml")``.

    Read from the installed package (``morphlab.protocols``), so it works from a wheel as from a checkout.
    """
    return Path(str(files("morphlab.protocols").joinpath(name)))


def mocap_dir() -> Path:
    """The motion-capture folder: ``$MORPHLAB_MOCAP_DIR``, else ``../shared/mocap`` from the current folder."""
    env = os.environ.get("MORPHLAB_MOCAP_DIR")
    return Path(env) if env else Path.cwd().parent / "shared" / "mocap"
