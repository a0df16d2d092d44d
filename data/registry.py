"""The registry of public motion-capture datasets (registry.toml beside this module) and the cache they go to.

A dataset is a folder of files, each known by name, size, SHA-256 and a URL at a pinned commit. The registry read
is the one shipped with morphlab, or the TOML file that ``$MORPHLAB_DATA_REGISTRY`` names (a mirror, or a test's
registry of a local server). Whatever registry is read, it is checked first: a name that could leave its folder,
a checksum that is not 64 hex digits or a URL that is not http(s) is an InputError naming the field.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

from morphlab.errors import InputError, load_toml

REGISTRY_ENV = "MORPHLAB_DATA_REGISTRY"
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*")  # a dataset's or a file's name: one plain path component
_SHA256 = re.compile(r"[0-9a-f]{64}")


@dataclass(frozen=True)
class DataFile:
    """One file of a dataset: its name in the dataset's folder, size in bytes (None: not known), SHA-256, URL."""

    name: str
    size: int | None
    sha256: str
    url: str


@dataclass(frozen=True)
class Dataset:
    """A dataset of the registry: its files and the terms under which they may be used."""

    name: str
    title: str
    licence: str
    source: str
    terms: str
    accept_terms: bool  # the terms are non-commercial or unclear: a download needs --accept-terms
    files: tuple[DataFile, ...]

    def file(self, name: str) -> DataFile | None:
        """The file called ``name``, or None."""
        return next((f for f in self.files if f.name == name), None)

    def fetch_command(self) -> str:
        """The command line that downloads this dataset into the cache."""
        return f"morphlab data fetch {self.name}" + (" --accept-terms" if self.accept_terms else "")


def registry_file() -> Path:
    """The registry read: ``$MORPHLAB_DATA_REGISTRY`` if set, else the one shipped with morphlab."""
    env = os.environ.get(REGISTRY_ENV)
    return Path(env) if env else Path(str(files("morphlab.data").joinpath("registry.toml")))


def cache_dir() -> Path:
    """The folder ``morphlab data fetch`` downloads into by default: ``<user data folder>/morphlab/mocap``
    (platformdirs: ``~/.local/share/morphlab/mocap`` on Linux, or under ``$XDG_DATA_HOME``)."""
    from platformdirs import user_data_dir

    return Path(user_data_dir("morphlab")) / "mocap"


def load_registry(path: str | Path | None = None) -> dict[str, Dataset]:
    """The datasets of a registry file (default: ``registry_file()``), by name, in the file's order.

    Parameters
    ----------
    path : str or Path, optional
        A registry TOML file: ``[datasets.NAME]`` tables with ``title``, ``licence``, ``source``, ``terms``,
        ``accept_terms`` and ``[[datasets.NAME.files]]`` entries of ``name``, ``sha256``, ``url`` and, optionally,
        ``size``.

    Returns
    -------
    dict of str to Dataset

    Raises
    ------
    InputError
        The file cannot be read, is not TOML, or a field is missing or wrong (named as ``datasets.NAME.files[i].x``).
    """
    path = Path(path) if path is not None else registry_file()
    doc = load_toml(path)
    tables = doc.get("datasets")
    if not isinstance(tables, dict) or not tables:
        raise InputError(path, "datasets", "expected [datasets.NAME] tables, found none")
    return {name: _dataset(path, name, table) for name, table in tables.items()}


def _field(path: Path, where: str, table: dict, key: str, kind: type, required: bool = True):
    value = table.get(key)
    if value is None and not required:
        return None
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        found = "nothing" if value is None else repr(value)
        raise InputError(path, f"{where}.{key}", f"expected a {kind.__name__}, found {found}")
    return value


def _name(path: Path, where: str, name: object) -> str:
    # a name becomes a path component under the download folder: nothing that could leave it or hide in it
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise InputError(path, where, f"expected a plain file name (letters, digits, . _ + -), found {name!r}")
    return name


def _dataset(path: Path, name: str, table: object) -> Dataset:
    where = f"datasets.{name}"
    _name(path, where, name)
    if not isinstance(table, dict):
        raise InputError(path, where, f"expected a table, found {table!r}")
    entries = _field(path, where, table, "files", list)
    found: list[DataFile] = []
    for i, entry in enumerate(entries):
        at = f"{where}.files[{i}]"
        if not isinstance(entry, dict):
            raise InputError(path, at, f"expected a table, found {entry!r}")
        file_name = _name(path, f"{at}.name", entry.get("name"))
        sha = _field(path, at, entry, "sha256", str)
        if not _SHA256.fullmatch(sha):
            raise InputError(path, f"{at}.sha256", f"expected 64 lower-case hex digits, found {sha!r}")
        url = _field(path, at, entry, "url", str)
        if not url.startswith(("https://", "http://")):
            raise InputError(path, f"{at}.url", f"expected an http(s) URL, found {url!r}")
        size = _field(path, at, entry, "size", int, required=False)
        if size is not None and size < 0:
            raise InputError(path, f"{at}.size", f"expected a size in bytes >= 0, found {size}")
        if any(f.name == file_name for f in found):
            raise InputError(path, f"{at}.name", f"expected each file once, found {file_name!r} twice")
        found.append(DataFile(file_name, size, sha, url))
    if not found:
        raise InputError(path, f"{where}.files", "expected at least one file, found none")
    return Dataset(
        name=name,
        title=_field(path, where, table, "title", str),
        licence=_field(path, where, table, "licence", str),
        source=_field(path, where, table, "source", str),
        terms=_field(path, where, table, "terms", str).strip(),
        accept_terms=_field(path, where, table, "accept_terms", bool),
        files=tuple(found),
    )
