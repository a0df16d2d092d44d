"""A stimulus-set protocol: the [morph] table of a morph protocol (stimuli/morph/protocol.py) plus what to render.

    [morph]                          # as in a morph protocol: prototypes, segmentation, the weight schedule of
    prototypes = ["mocap:...", ...]  # the morph movies, steps, lambda, reference, pca_components, fps ...
    segmentation = "segmentation/...toml"
    ramp = { start = [1, 0], end = [0, 1] }

    [stimuli]
    block = "kata"                   # the block of the session and analysis ("kata", "locomotion", ...)
    prefix = "kata"                  # stimulus ids: <prefix>_<method> and <prefix>_<prototype name>
    methods = ["hstmm-constant", ...]        # one movie per method with [morph]'s schedule (default: all five)
    prototype_names = ["walk", "limp"]       # one movie per prototype (at unit weight), named so; [] for none;
                                             # default: the prototype files' names
    file = "{id}.mp4"                # where each movie goes in the set folder ({id}: the stimulus id, the only
                                     # placeholder; a relative path, no "..", no hidden part, not manifest.json)
    duration = 2.0                   # optional: seconds of each movie (from its start); default: all of it

    [render]                         # rendering parameters (render/settings.py), for every movie

    [[stimulus]]                     # optional further movies, e.g. a sweep: id, method, any one schedule
    id = "kata_pca_30"               # field of [morph] (weights, ramp, per_primitive, piecewise), and
    method = "pca"                   # optionally file, duration and a render table that overrides [render]
    weights = [0.3, 0.7]

Prototype movies are the prototypes as the morphs see them (the segmented span, in the registered ground
frame): a unit-weight morph, which returns the prototype exactly. The file's schema is morphlab.schema.stimuli;
every field is checked before anything is morphed or rendered, and errors name the file and the field.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from morphlab.errors import InputError, load_toml
from morphlab.manifest import ID, check_file_name
from morphlab.output import inside
from morphlab.schema.core import field_path, validate
from morphlab.schema.morph import SCHEDULES
from morphlab.schema.stimuli import PROTOTYPE, StimuliDocument, StimuliTable, StimulusTable, movie_file
from morphlab.stimuli.morph.protocol import MorphJob, check_weight_count, morph_job, schedule_of
from morphlab.stimuli.morph.schedule import Schedule, constant
from morphlab.stimuli.render.settings import RenderSettings, settings_of


@dataclass(frozen=True)
class Stimulus:
    """One movie of a set: a morph method (or a prototype at unit weight) with a schedule and render settings."""

    id: str
    block: str
    method: str  # one of METHOD_NAMES, or "prototype"
    prototype: int | None  # the prototype's index for a prototype movie
    schedule: Schedule | None  # None: equal weights
    schedule_table: dict  # the schedule as written (for the manifest)
    file: str  # relative to the set folder
    render: RenderSettings
    duration: float | None

    def job(self, morph: MorphJob) -> MorphJob:
        """The morph job that makes this stimulus' motion."""
        if self.method == PROTOTYPE:
            w = np.zeros(len(morph.prototypes))
            w[self.prototype] = 1.0
            return replace(morph, method="hstmm-constant", schedule=constant(w), out=None)
        return replace(morph, method=self.method, schedule=self.schedule, out=None)


@dataclass(frozen=True)
class SetProtocol:
    """A stimulus set to build, as its protocol says (a set already built is experiment.stimset.StimulusSet)."""

    source: Path
    morph: MorphJob
    stimuli: tuple[Stimulus, ...]


def read_set_protocol(path: str | Path, out: str | Path | None = None) -> SetProtocol:
    """Read and check a stimulus-set protocol (see the module docstring).

    Parameters
    ----------
    path : path
        The protocol (.toml).
    out : path, optional
        The set folder; no movie path may lead out of it through a link in it.

    Returns
    -------
    SetProtocol

    Raises
    ------
    InputError
        Naming the file and field: any field the schema refuses, missing prototype or segmentation files,
        weights that do not fit, movie paths outside the folder, two movies with one id or file.
    """
    path = Path(path)
    doc = load_toml(path)
    spec = validate(StimuliDocument, doc, path)
    morph = morph_job(spec.morph, path)
    n = len(morph.prototypes)
    for key, files in (("prototypes", morph.prototypes), ("segmentation", morph.segmentations)):
        for f in files:
            if not f.is_file():
                raise InputError(path, f"morph.{key}", f"file not found: {f}")
    check_weight_count(morph.schedule, n, path, lambda key: f"morph.{key}")
    table = spec.stimuli or StimuliTable()
    prefix = table.prefix or table.block
    names = table.prototype_names
    if names is None:  # each is part of a stimulus id
        names = [p.stem for p in morph.prototypes]
        bad = next((name for name in names if not ID.fullmatch(name)), None)
        if bad is not None:
            raise InputError(
                path,
                "stimuli.prototype_names",
                f"expected names of letters, digits and _ . + - (by default the prototype files' names), found {bad!r}",
            )
    render = RenderSettings() if spec.render is None else settings_of(spec.render, path)
    written = _as_written(doc["morph"]) or {"weights": [1.0 / n] * n}

    def movie(sid: str, method: str, k: int | None, schedule: Schedule | None, as_written: dict) -> Stimulus:
        return Stimulus(
            id=sid,
            block=table.block,
            method=method,
            prototype=k,
            schedule=schedule,
            schedule_table=as_written,
            file=_file(table.file, sid, path, "stimuli.file", out),
            render=render,
            duration=table.duration,
        )

    stimuli = [movie(f"{prefix}_{name}", PROTOTYPE, k, None, _unit(k, n)) for k, name in enumerate(names)]
    stimuli += [movie(f"{prefix}_{m}", m, None, morph.schedule, written) for m in table.methods]
    for i, s in enumerate(spec.stimulus):
        stimuli.append(_stimulus(s, doc["stimulus"][i], field_path(("stimulus", i), doc), path, n, table, render, out))
    ids = [s.id for s in stimuli]
    dup = next((v for v in ids if ids.count(v) > 1), None)
    if dup is not None:
        raise InputError(path, "stimuli", f"expected every stimulus to have its own id, found {dup!r} twice")
    _check_files(stimuli, path)
    return SetProtocol(path, morph, tuple(stimuli))


def _stimulus(
    s: StimulusTable, t: dict, where: str, path: Path, n: int, table: StimuliTable, render: RenderSettings, out
) -> Stimulus:
    """A [[stimulus]] movie (``t``: its table as written); what it leaves out is [stimuli]'s and [render]'s."""
    schedule = schedule_of(s, path, where)
    check_weight_count(schedule, n, path, lambda key: f"{where}.{key}")
    proto = s.prototype if s.method == PROTOTYPE else None
    return Stimulus(
        id=s.id,
        block=table.block,
        method=s.method,
        prototype=proto,
        schedule=schedule,
        schedule_table=_as_written(t) if proto is None else _unit(proto, n),
        file=_file(table.file if s.file is None else s.file, s.id, path, f"{where}.file", out),
        render=render if s.render is None else settings_of(s.render, path, f"{where}.render", render),
        duration=table.duration if s.duration is None else s.duration,
    )


def _as_written(table: dict) -> dict:
    """A table's schedule as the file writes it (for the manifest)."""
    return {k: table[k] for k in (*SCHEDULES, "extrapolate") if k in table}


def _unit(k: int, n: int) -> dict:
    """The schedule of prototype k's movie: unit weight on it."""
    return {"weights": [float(i == k) for i in range(n)]}


def _file(pattern: str, sid: str, source: Path, where: str, out: str | Path | None) -> str:
    """The movie's place in the set: the checked ``pattern`` with the id put in, checked as a set's file."""
    name = check_file_name(movie_file(pattern, sid), source, where)
    if out is not None:  # a folder of the set that is a link out of it
        inside(out, name, where, source)
    return name


def _check_files(stimuli: list[Stimulus], source: Path) -> None:
    """Every movie its own file, none inside another's (a PNG movie is a folder)."""
    seen: dict[str, str] = {}
    for s in stimuli:
        if s.file in seen:
            raise InputError(source, "stimuli", f"expected every stimulus to have its own file, found {s.file!r} twice")
        seen[s.file] = s.id
    for s in stimuli:
        parts = s.file.split("/")
        above = next((seen["/".join(parts[:i])] for i in range(1, len(parts)) if "/".join(parts[:i]) in seen), None)
        if above is not None:
            raise InputError(source, "stimuli", f"the file {s.file!r} of {s.id!r} lies inside the movie of {above!r}")
