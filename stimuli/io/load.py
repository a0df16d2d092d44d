"""load_motion: one entry point that picks the reader by file suffix."""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable
from pathlib import Path

from morphlab.errors import ArgumentError
from morphlab.stimuli.core.motion import MarkerMotion, Motion, MotionFormatError, check_rate
from morphlab.stimuli.io.asf_amc import AsfSkeleton, read_amc
from morphlab.stimuli.io.bvh import read_bvh
from morphlab.stimuli.io.c3d import read_c3d
from morphlab.stimuli.io.units import check_units

READERS: dict[str, Callable[..., Motion | MarkerMotion]] = {".bvh": read_bvh, ".amc": read_amc, ".c3d": read_c3d}


def load_motion(path: str | Path, **opts) -> Motion | MarkerMotion:
    """Read a .bvh or .amc file as a Motion, a .c3d file as a MarkerMotion (metres, Y up).

    opts go to the reader (read_bvh: units, fps; read_amc: asf, units, fps; read_c3d: units, up).
    An AMC needs its skeleton: asf= (path or AsfSkeleton), else <name>.asf beside it, else the ASF whose
    name is the AMC's subject prefix (135_06.amc -> 135.asf), else the folder's only .asf file.
    A bad argument (not a path, fps not a rate of 1 Hz to 10 kHz, an unknown unit) raises
    morphlab.errors.ArgumentError naming it; a bad file, MotionFormatError naming the file and line.

    Parameters
    ----------
    path : str or Path
        A .bvh, .amc or .c3d file.
    **opts
        Options of the reader: ``units`` ('auto', 'm', 'cm', 'mm', 'in'), ``fps`` (Hz, overrides the file),
        ``asf`` (AMC only), ``up`` (C3D only).

    Returns
    -------
    Motion or MarkerMotion
        F frames; ``notes`` says what was converted or assumed.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from morphlab.stimuli import builtin_prototypes, load_motion, write_bvh
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "walk.bvh"
    >>> write_bvh(builtin_prototypes()["walk"], path)
    >>> load_motion(path)
    Motion('walk': 524 frames at 120 Hz = 4.37 s, 21 joints)
    """
    if isinstance(path, bytes) or not isinstance(path, (str, os.PathLike)) or not str(path).strip():
        raise ArgumentError("load_motion", "path", f"expected a file path, found {type(path).__name__} {path!r}")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in READERS:
        hint = " (an ASF holds only a skeleton: load an .amc with it)" if suffix == ".asf" else ""
        raise MotionFormatError(
            path, None, f"expected a motion file ({', '.join(READERS)}), found suffix {path.suffix or '(none)'!r}{hint}"
        )
    if not path.is_file():
        raise MotionFormatError(path, None, "expected a file, found a folder" if path.is_dir() else "file not found")
    reader = READERS[suffix]
    allowed = [p for p in inspect.signature(reader).parameters if p != "path"]
    unknown = sorted(set(opts) - set(allowed))
    if unknown:
        raise MotionFormatError(
            path, None, f"expected options among {', '.join(allowed)} for a {suffix} file, found {', '.join(unknown)}"
        )
    if opts.get("fps") is not None:
        check_rate(opts["fps"], "load_motion", "fps", ArgumentError)
    if "units" in opts:
        check_units(opts["units"], "load_motion")
    asf = opts.get("asf")
    if asf is not None and not isinstance(asf, (AsfSkeleton, str, os.PathLike)):
        raise ArgumentError("load_motion", "asf", f"expected an ASF path or AsfSkeleton, found {type(asf).__name__}")
    if suffix == ".amc" and asf is None:
        opts["asf"] = find_asf(path)
    return reader(path, **opts)


def find_asf(amc: Path) -> Path:
    """The ASF skeleton for an AMC file (see load_motion)."""
    folder = amc.parent
    candidates = [folder / f"{amc.stem}.asf", folder / f"{amc.stem.split('_')[0]}.asf"]
    for c in candidates:
        if c.is_file():
            return c
    found = sorted(folder.glob("*.asf")) + sorted(folder.glob("*.ASF"))
    if len(set(found)) == 1:
        return found[0]
    raise MotionFormatError(
        amc,
        None,
        f"expected its skeleton as {candidates[0].name}, {candidates[1].name} or the "
        f"folder's only .asf, found {len(set(found))} .asf files (load_motion(..., asf=) names it)",
    )
