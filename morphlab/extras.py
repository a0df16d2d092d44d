"""morphlab's optional parts (the extras of pyproject.toml) and the one-line error that names the extra a command
lacks.

- render: movies (``stimuli build``, ``render``, ``preview``; the demo's stimulus set);
- session: a lab session (``session run``); web: the browser session (``session serve``);
- test: everything the tests and benchmarks use.

The base install reads and writes motion files, morphs, validates, analyses and exports; a command that needs an
extra checks for it before any work and, when it is not installed here, ends with MissingExtra (an InputError:
one line, exit code 2) naming the extra, what of it is missing and the pip command. What each extra holds is read
from morphlab's installed metadata (pyproject.toml is its one source); a requirement counts as installed when its
distribution is found at a version the extra allows (pyrender's pin included).
"""

from __future__ import annotations

from importlib import metadata

from morphlab.errors import InputError


class MissingExtra(InputError):
    """A command needs an extra of morphlab that is not installed (completely, at the versions it allows)."""

    def __init__(self, extra: str, purpose: str, missing: list[str]):
        self.extra, self.missing = extra, missing
        super().__init__(
            purpose,
            None,
            f"needs morphlab's {extra!r} extra, not installed here (missing: {', '.join(missing)}); install it with: "
            f"pip install 'morphlab[{extra}]'",
        )


def missing(extra: str) -> list[str]:
    """What of morphlab's ``extra`` is not installed here: each requirement whose distribution is not found, or is
    found at a version the extra does not allow ("pyrender 0.1.46, needs ==0.1.45"), in pyproject.toml's order.
    Empty when all is there, and when morphlab itself is not installed (a source tree on the path: its imports
    tell).

    Raises
    ------
    ValueError
        An extra that morphlab does not declare.
    """
    from packaging.requirements import Requirement

    try:
        dist = metadata.distribution("morphlab")
    except metadata.PackageNotFoundError:
        return []
    if extra not in (dist.metadata.get_all("Provides-Extra") or []):
        raise ValueError(f"morphlab has no extra {extra!r}")
    lacking = []
    for line in dist.requires or []:
        req = Requirement(line)
        if req.marker is None or not req.marker.evaluate({"extra": extra}) or req.marker.evaluate({"extra": ""}):
            continue  # not of this extra (a base requirement, or one of another extra)
        try:
            version = metadata.version(req.name)
        except metadata.PackageNotFoundError:
            lacking.append(req.name)
            continue
        if not req.specifier.contains(version, prereleases=True):
            lacking.append(f"{req.name} {version}, needs {req.specifier}")
    return lacking


def require(extra: str, purpose: str) -> None:
    """Raise MissingExtra, saying that ``purpose`` (e.g. "building a stimulus set") needs ``extra``, unless it is
    installed (see missing)."""
    lacking = missing(extra)
    if lacking:
        raise MissingExtra(extra, purpose, lacking)
