"""load_motion: one entry point that picks the reader by file suffix."""

from __future__ import annotations

import inspect
from pathlib import Path

from morphlab.stimuli.core.motion import MarkerMotion, Motion, MotionFormatError
from morphlab.stimuli.io.asf_amc import read_amc
from morphlab.stimuli.io.bvh import read_bvh
from morphlab.stimuli.io.c3d import read_c3d

READERS = {".bvh": read_bvh, ".amc": read_amc, ".c3d": read_c3d}


def load_motion(path: str | Path, **opts) -> Motion | MarkerMotion:
    """Read a .bvh or .amc file as a Motion, a .c3d file as a MarkerMotion (metres, Y up).

    opts go to the reader (read_bvh: units, fps; read_amc: asf, units, fps; read_c3d: units, up).
    An AMC needs its skeleton: asf= (path or AsfSkeleton), else <name>.asf beside it, else the ASF whose
    name is the AMC's subject prefix (135_06.amc -> 135.asf), else the folder's only .asf file.
    """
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
    if suffix == ".amc" and opts.get("asf") is None:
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
        f"folder's only .asf, found {len(set(found))} .asf files (pass asf=)",
    )
