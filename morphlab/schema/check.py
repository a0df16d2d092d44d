"""`morphlab protocol check`: a study file validated against its schema and against what it points at.

Beyond its schema, each kind is read by its own reader (what `stimuli morph`, `stimuli build`, `session run` and
`analyze` would read) and checked against the files and data it names: a morph or set protocol's prototypes and
segmentation files exist, load, and match (each segmentation file's frame count and rate against its motion,
the same primitive count in every file, a per-primitive schedule's rows); a session's stimulus ids exist in the
sets given (``--stimuli``); a plan's columns, blocks, scales and levels exist in the data given (``--data``); a
segmentation file's frames match its motion where the motion-capture folder has it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from morphlab.errors import InputError, load_toml
from morphlab.schema import KINDS, document_model, kind_of
from morphlab.schema.core import validate

if TYPE_CHECKING:  # imported where used: checking one kind of file loads only what that kind needs
    from morphlab.stimuli.morph.protocol import MorphJob

MAX_FILE_BYTES = 4 * 2**20  # a study file is a few kB; a larger file is no protocol (and is not parsed)


@dataclass(frozen=True)
class Checked:
    """One file that passed: its kind and what was checked, in one line."""

    path: Path
    kind: str
    summary: str


def check_file(path: str | Path, stimuli: tuple[str, ...] = (), data: str | None = None) -> Checked:
    """Validate one study file and what it points at.

    Parameters
    ----------
    path : str or Path
        The file (any kind: morphlab.schema.KINDS).
    stimuli : tuple of str
        Built stimulus sets a session protocol's stimulus ids are checked against.
    data : str, optional
        Tidy responses (CSV or session database) an analysis plan is checked against.

    Returns
    -------
    Checked

    Raises
    ------
    InputError
        The first problem: the file, the field, what was expected and what was found.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        if not path.is_file():
            raise InputError(path, None, "expected a TOML file, found a device, pipe or socket")
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise InputError(
                path, None, f"expected a study file of at most {MAX_FILE_BYTES} bytes (a protocol), found {size} bytes"
            )
    doc = load_toml(path)
    kind = kind_of(doc, path)
    validate(document_model(kind), doc, path)
    summary = _CHECKS[kind](path, doc, stimuli, data)
    return Checked(path, kind, f"{KINDS[kind].title.removeprefix('morphlab ')}: {summary}")


def _morph(path: Path, doc: dict[str, Any], stimuli: tuple[str, ...], data: str | None) -> str:
    from morphlab.stimuli.morph.protocol import read_morph_protocol

    job = read_morph_protocol(path)
    weights = f"{job.schedule.kind} weights" if job.schedule else "equal weights"
    return f"{_inputs(job, path, doc)}, method {job.method}, {weights}"


def _stimuli(path: Path, doc: dict[str, Any], stimuli: tuple[str, ...], data: str | None) -> str:
    from morphlab.stimuli.render.protocol import read_set_protocol

    protocol = read_set_protocol(path)
    blocks = sorted({s.block for s in protocol.stimuli})
    return f"{count(len(protocol.stimuli), 'movie')} (block {', '.join(blocks)}), {_inputs(protocol.morph, path, doc)}"


def _inputs(job: MorphJob, path: Path, doc: dict[str, Any]) -> str:
    """The job's prototypes and segmentation files: each exists and loads, each segmentation file's frames match
    its prototype, every file has as many primitives, the weights fit. Returns them in words."""
    from morphlab.stimuli.core.motion import Motion
    from morphlab.stimuli.io.load import load_motion
    from morphlab.stimuli.morph.segmentation_file import read_segmentation

    morph = doc["morph"]
    for key, paths in (("prototypes", job.prototypes), ("segmentation", job.segmentations)):
        for i, given in enumerate(paths):
            where = f"morph.{key}" + (f"[{i}]" if isinstance(morph.get(key), list) else "")
            if not given.is_file():
                raise InputError(path, where, f"expected a motion or segmentation file, found no file {str(given)!r}")
    motions: list[Motion] = []
    for i, p in enumerate(job.prototypes):
        try:
            m = load_motion(p)
        except InputError as exc:  # the motion's own message, said as the protocol's field
            raise InputError(path, f"morph.prototypes[{i}]", str(exc)) from None
        if not isinstance(m, Motion):
            raise InputError(
                path,
                f"morph.prototypes[{i}]",
                f"expected a skeletal motion (.bvh or .amc), found marker data in {str(p)!r}",
            )
        motions.append(m)
    files = [read_segmentation(s) for s in job.segmentations]
    for i, (f, m, p) in enumerate(zip(files, motions, job.prototypes, strict=False)):  # one file: prototype 0's
        if Path(f.motion).name != p.name:
            raise InputError(
                f.source, "segmentation.motion", f"expected the motion of prototype {i} ({p.name}), found {f.motion!r}"
            )
        f.check_motion(m)
    counts = [f.segmentation.n_primitives for f in files] or [1]
    for i, c in enumerate(counts):
        if c != counts[0]:
            raise InputError(
                path,
                f"morph.segmentation[{i}]",
                f"expected {counts[0]} primitives like {Path(files[0].source).name}, found {c} in "
                f"{Path(files[i].source).name}",
            )
    n, schedule = len(motions), job.schedule
    key = {"constant": "weights"}.get(schedule.kind, schedule.kind) if schedule else ""
    if schedule is not None and schedule.n_prototypes != n:
        raise InputError(
            path, f"morph.{key}", f"expected {n} weights per vector (one per prototype), found {schedule.n_prototypes}"
        )
    if schedule is not None and schedule.kind == "per_primitive" and len(schedule.values) != counts[0]:
        raise InputError(
            path,
            f"morph.{key}",
            f"expected {counts[0]} weight vectors (one per primitive), found {len(schedule.values)}",
        )
    names = ", ".join(p.name for p in job.prototypes)
    segmented = (
        f"{count(counts[0], 'primitive')} ({count(len(files), 'segmentation file')})" if files else "whole motions"
    )
    return f"{count(n, 'prototype')} ({names}), {segmented}"


def _session(path: Path, doc: dict[str, Any], stimuli: tuple[str, ...], data: str | None) -> str:
    from morphlab.experiment.protocol import read_protocol

    protocol = read_protocol(path)
    rated = sum(len(b.stimuli) for b in protocol.blocks)
    said = f"{count(len(protocol.blocks), 'block')}, {count(rated, 'rated movie')}, "
    said += count(len(protocol.fields), "participant field")
    if not stimuli:
        return said + "; stimulus ids not checked (no --stimuli)"
    from morphlab.experiment.stimuli import open_stimuli
    from morphlab.experiment.trials import check_stimuli

    sets = open_stimuli(list(stimuli))
    check_stimuli(protocol, sets)
    return said + f"; every stimulus id in {sets.manifests}"


def _plan(path: Path, doc: dict[str, Any], stimuli: tuple[str, ...], data: str | None) -> str:
    from morphlab.analysis.plan import check_data, read_plan

    plan = read_plan(path)
    said = ", ".join(
        count(n, what)
        for n, what in (
            (len(plan.anovas), "ANOVA"),
            (len(plan.models), "mixed model"),
            (len(plan.posthocs), "post hoc test"),
        )
    )
    if data is None:
        return said + "; not checked against data (no --data)"
    from morphlab.analysis.responses import read_responses

    check_data(plan, read_responses(data), data)
    return said + f"; every column, block, scale and level in {data}"


def _segmentation(path: Path, doc: dict[str, Any], stimuli: tuple[str, ...], data: str | None) -> str:
    from morphlab.resources import mocap_path
    from morphlab.stimuli.io.load import load_motion
    from morphlab.stimuli.morph.segmentation_file import read_segmentation

    seg = read_segmentation(path)
    said = (
        f"{count(seg.segmentation.n_primitives, 'primitive')} of {seg.motion} ({seg.frames} frames at {seg.fps:g} Hz)"
    )
    try:
        motion = mocap_path(seg.motion, str(path))
    except InputError:  # not there: the schema keeps the path inside the motion-capture folder
        return said + "; frames not checked (the motion is not in the motion-capture folder)"
    seg.check_motion(load_motion(motion))
    return said + "; frames match the motion"


def count(n: int, thing: str) -> str:
    """ "1 block", "2 blocks"."""
    return f"{n} {thing}{'' if n == 1 else 's'}"


_CHECKS = {"morph": _morph, "stimuli": _stimuli, "session": _session, "plan": _plan, "segmentation": _segmentation}
