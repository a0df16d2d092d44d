"""Format versions of the files one stage writes and another reads (the stimulus-set manifest, the responses record).

A versioned file names its format as ``NAME/MAJOR`` or ``NAME/MAJOR.MINOR`` (``morphlab.stimulus-set/1``, the
same as 1.0). A minor version only adds what a reader of its major may ignore; a new major changes what is there.
So a reader reads every minor version of the majors it knows, and refuses any other major with an InputError that
names the file, the version found and the versions it reads.

This module imports nothing but the standard library and morphlab.errors: every stage's reader uses it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from morphlab.errors import InputError

_TAG = re.compile(r"(?P<name>[a-z][a-z0-9.-]*)/(?P<major>[0-9]{1,6})(?:\.(?P<minor>[0-9]{1,6}))?")


@dataclass(frozen=True, order=True)
class Version:
    """A format version: ``major`` changes what a file holds, ``minor`` only adds to it."""

    major: int
    minor: int = 0

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}"


def tag(name: str, version: Version) -> str:
    """The format tag a file carries: ``NAME/MAJOR`` for minor 0 (as files written before minors existed), else
    ``NAME/MAJOR.MINOR``."""
    return f"{name}/{version.major}" + (f".{version.minor}" if version.minor else "")


def parse(found: object, name: str) -> Version | None:
    """The version of a format tag of format ``name``; None when ``found`` is no such tag."""
    if not isinstance(found, str):
        return None
    match = _TAG.fullmatch(found)
    if match is None or match["name"] != name:
        return None
    return Version(int(match["major"]), int(match["minor"] or 0))


def reads(majors: tuple[int, ...]) -> str:
    """The versions a reader of these majors reads, for messages: ``1.x`` or ``1.x or 2.x``."""
    return " or ".join(f"{m}.x" for m in majors)


def check(found: object, *, name: str, majors: tuple[int, ...], source: str | Path, where: str | None) -> Version:
    """Check a file's format tag: of format ``name``, its major one of ``majors``.

    Parameters
    ----------
    found : object
        The tag as the file holds it (any JSON or SQL value: a reader passes what it found).
    name : str
        The format's name (``morphlab.stimulus-set``).
    majors : tuple of int
        The major versions this reader reads, oldest first.
    source, where : str or Path, str or None
        The file and the field that holds the tag, for messages.

    Returns
    -------
    Version
        The version found.

    Raises
    ------
    InputError
        For a tag that is not one of format ``name`` (naming the tag expected), or of another major version
        (naming the version found and the versions read; a newer major: update morphlab).

    Examples
    --------
    >>> check("lab.set/1.2", name="lab.set", majors=(1,), source="m.json", where="format")
    Version(major=1, minor=2)
    >>> check("lab.set/2", name="lab.set", majors=(1,), source="m.json", where="format")
    Traceback (most recent call last):
    ...
    morphlab.errors.InputError: m.json, format: expected format version 1.x of lab.set (the versions this morphlab
    reads), found version 2.0 ('lab.set/2'), written by a newer morphlab: update morphlab to read it
    """
    version = parse(found, name)
    if version is None:
        shown = repr(found) if len(repr(found)) <= 60 else repr(found)[:57] + "..."
        raise InputError(source, where, f"expected {tag(name, Version(majors[-1]))!r}, found {shown}")
    if version.major not in majors:
        why = (
            "written by a newer morphlab: update morphlab to read it"
            if version.major > max(majors)
            else "a version this morphlab no longer reads"
        )
        raise InputError(
            source,
            where,
            f"expected format version {reads(majors)} of {name} (the versions this morphlab reads), found version "
            f"{version} ({found!r}), {why}",
        )
    return version


__all__ = ["Version", "check", "parse", "reads", "tag"]
