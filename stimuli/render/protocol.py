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
frame): a unit-weight morph, which returns the prototype exactly. Every field is checked here, before
anything is morphed or rendered; errors name the file and the field.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from string import Formatter

import numpy as np

from morphlab.errors import InputError, load_toml
from morphlab.manifest import ID, check_file_name
from morphlab.output import inside
from morphlab.stimuli.morph.defaults import METHOD_NAMES
from morphlab.stimuli.morph.protocol import MorphJob, read_morph_protocol, schedule_from_table
from morphlab.stimuli.morph.schedule import Schedule, constant
from morphlab.stimuli.render.settings import RenderSettings, render_settings

PROTOTYPE = "prototype"  # the manifest's method of a prototype movie
STIMULI_FIELDS = {"block", "prefix", "methods", "prototype_names", "file", "duration"}
STIMULUS_FIELDS = {"id", "method", "prototype", "file", "duration", "render", "extrapolate",
                   "weights", "per_primitive", "ramp", "piecewise"}  # fmt: skip
TOP = {"morph", "stimuli", "render", "stimulus"}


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


def _schedule_table(table: dict) -> dict:
    return {k: table[k] for k in ("weights", "per_primitive", "ramp", "piecewise", "extrapolate") if k in table}


def _check_weights(schedule: Schedule | None, n: int, source, where: str) -> None:
    if schedule is not None and schedule.n_prototypes != n:
        raise InputError(
            source, where, f"expected {n} weights per vector (one per prototype), found {schedule.n_prototypes}"
        )


def _duration(value, source, where: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
        raise InputError(source, where, f"expected a duration > 0 s, found {value!r}")
    return float(value)


def _file(value, source, where: str, sid: str, out: Path | None) -> str:
    """The movie's place in the set: ``value`` with {id} put in (the only placeholder: no attribute, index,
    conversion or format spec, so that a pattern cannot reach into Python objects), checked as a set's file."""
    if not isinstance(value, str) or not value.strip():
        raise InputError(source, where, f"expected a file name such as '{{id}}.mp4', found {value!r}")
    try:
        fields = list(Formatter().parse(value))
    except ValueError:
        fields = None
    if fields is None or any(f is not None and (f != "id" or spec or conv) for _, f, spec, conv in fields):
        raise InputError(source, where, f"expected {{id}} as the only placeholder (no . [ ! :), found {value!r}")
    name = "".join(text + (sid if f is not None else "") for text, f, _, _ in fields)
    name = check_file_name(name, source, where)
    if out is not None:  # a folder of the set that is a link out of it
        inside(out, name, where, source)
    return name


def _check_files(stimuli: list[Stimulus], source) -> None:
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
        Naming the file and field: unknown fields or methods, weights that do not fit, missing prototype or
        segmentation files, bad durations, movie paths outside the folder, bad rendering parameters.
    """
    path = Path(path)
    doc = load_toml(path)
    unknown = sorted(set(doc) - TOP)
    if unknown:
        raise InputError(path, unknown[0], f"unknown table; expected {', '.join(sorted(TOP))}")
    morph = read_morph_protocol(path)
    n = len(morph.prototypes)
    for key, files in (("prototypes", morph.prototypes), ("segmentation", morph.segmentations)):
        for f in files:
            if not f.is_file():
                raise InputError(path, f"morph.{key}", f"file not found: {f}")
    key = next((k for k in ("weights", "per_primitive", "ramp", "piecewise") if k in doc["morph"]), "weights")
    _check_weights(morph.schedule, n, path, f"morph.{key}")
    table = doc.get("stimuli", {})
    if not isinstance(table, dict):
        raise InputError(path, "stimuli", f"expected a table, found {table!r}")
    bad = sorted(set(table) - STIMULI_FIELDS)
    if bad:
        raise InputError(
            path, f"stimuli.{bad[0]}", f"unknown field; expected one of {', '.join(sorted(STIMULI_FIELDS))}"
        )
    block = table.get("block", "stimuli")
    prefix = table.get("prefix", block)
    for k, v in (("block", block), ("prefix", prefix)):
        if not isinstance(v, str) or not ID.fullmatch(v):
            raise InputError(path, f"stimuli.{k}", f"expected a name of letters, digits, '_', '-', found {v!r}")
    methods = table.get("methods", list(METHOD_NAMES))
    if not isinstance(methods, list) or not all(isinstance(m, str) for m in methods):
        raise InputError(path, "stimuli.methods", f"expected a list of method names, found {methods!r}")
    for m in methods:
        if m not in METHOD_NAMES:
            raise InputError(path, "stimuli.methods", f"expected methods among {', '.join(METHOD_NAMES)}, found {m!r}")
    names = table.get("prototype_names", [p.stem for p in morph.prototypes])
    if not isinstance(names, list) or len(names) not in (0, n) or not all(isinstance(s, str) for s in names):
        raise InputError(
            path, "stimuli.prototype_names", f"expected {n} names (one per prototype) or [], found {names!r}"
        )
    for name in names:  # each is part of a stimulus id
        if not ID.fullmatch(name):
            raise InputError(
                path, "stimuli.prototype_names", f"expected names of letters, digits and _ . + -, found {name!r}"
            )
    file = table.get("file", "{id}.mp4")
    duration = _duration(table.get("duration"), path, "stimuli.duration")
    render = render_settings(doc.get("render"), path)
    sched = _schedule_table(doc["morph"]) or {"weights": [1.0 / n] * n}

    stimuli = [
        Stimulus(
            f"{prefix}_{name}",
            block,
            PROTOTYPE,
            k,
            None,
            {"weights": [float(i == k) for i in range(n)]},
            _file(file, path, "stimuli.file", f"{prefix}_{name}", out),
            render,
            duration,
        )  # fmt: skip
        for k, name in enumerate(names)
    ]
    stimuli += [
        Stimulus(
            f"{prefix}_{m}",
            block,
            m,
            None,
            morph.schedule,
            sched,
            _file(file, path, "stimuli.file", f"{prefix}_{m}", out),
            render,
            duration,
        )  # fmt: skip
        for m in methods
    ]
    extra = doc.get("stimulus", [])
    if not isinstance(extra, list):
        raise InputError(path, "stimulus", "expected [[stimulus]] tables")
    for i, t in enumerate(extra):
        stimuli.append(_stimulus(t, f"stimulus[{i}]", path, n, block, file, duration, render, out))
    ids = [s.id for s in stimuli]
    dup = next((v for v in ids if ids.count(v) > 1), None)
    if dup is not None:
        raise InputError(path, "stimuli", f"expected every stimulus to have its own id, found {dup!r} twice")
    _check_files(stimuli, path)
    if not stimuli:
        raise InputError(path, "stimuli", "expected at least one stimulus (methods, prototype_names or [[stimulus]])")
    return SetProtocol(path, morph, tuple(stimuli))


def _stimulus(t, where, path, n, block, file, duration, render, out) -> Stimulus:
    if not isinstance(t, dict):
        raise InputError(path, where, f"expected a table, found {t!r}")
    bad = sorted(set(t) - STIMULUS_FIELDS)
    if bad:
        raise InputError(
            path, f"{where}.{bad[0]}", f"unknown field; expected one of {', '.join(sorted(STIMULUS_FIELDS))}"
        )
    sid = t.get("id")
    if not isinstance(sid, str) or not ID.fullmatch(sid):
        raise InputError(path, f"{where}.id", f"expected an id of letters, digits, '_', '-', found {sid!r}")
    method = t.get("method")
    if method not in (*METHOD_NAMES, PROTOTYPE):
        raise InputError(
            path, f"{where}.method", f"expected one of {', '.join(METHOD_NAMES)}, {PROTOTYPE}, found {method!r}"
        )
    proto = None
    if method == PROTOTYPE:
        proto = t.get("prototype")
        if isinstance(proto, bool) or not isinstance(proto, int) or not 0 <= proto < n:
            raise InputError(path, f"{where}.prototype", f"expected a prototype index 0 .. {n - 1}, found {proto!r}")
    schedule = schedule_from_table(t, path, where)
    key = next((k for k in ("weights", "per_primitive", "ramp", "piecewise") if k in t), "weights")
    _check_weights(schedule, n, path, f"{where}.{key}")
    table = _schedule_table(t) if method != PROTOTYPE else {"weights": [float(i == proto) for i in range(n)]}
    return Stimulus(
        sid,
        block,
        method,
        proto,
        schedule,
        table,
        _file(t.get("file", file), path, f"{where}.file", sid, out),
        render_settings(t.get("render"), path, f"{where}.render", base=render),
        _duration(t.get("duration", duration), path, f"{where}.duration"),
    )
