"""A morph job from a protocol file or command-line arguments, and running it (`morphlab stimuli morph`).

Protocol format (a [morph] table). Paths are relative to the protocol file; "mocap:<path>" is relative to the
motion-capture folder ($MORPHLAB_MOCAP_DIR, else the folder `morphlab data fetch` downloads into), on the command
line as well:

    [morph]
    prototypes = ["mocap:hachaj_kata_pairs/pinian_nidan.bvh", "mocap:hachaj_kata_pairs/2-pinian_nidan.bvh"]
    segmentation = "segmentation/pinan_nidan_marcin.toml"   # one file: template for prototype 0, the others
                                                           # are segmented like it (by the file's `joints`);
                                                           # a list: one per prototype; absent: every
                                                           # motion is one primitive
    method = "hstmm-continuous"      # hstmm-constant, hstmm-constant-notw, hstmm-continuous(-notw), pca
    ramp = { start = [1, 0], end = [0, 1] }   # at most one schedule: weights = [0.5, 0.5] (constant),
                                              # per_primitive = [[1, 0], ...], ramp = {start, end},
                                              # piecewise = {knots = [...], values = [[...], ...]};
                                              # absent: equal weights
    out = "kata_morph.bvh"           # optional (the command line's --out wins): a .bvh file in the protocol's
                                     # folder (or below it), never one of the inputs
    # optional: steps = 200 (correspondence samples per primitive), fps = 100 (output, Hz; default the first
    # prototype's), lambda = 1.0 (time-shift penalty, [x]² per primitive duration²), reference = "average" or
    # a prototype index, pca_components = 10 (default: 99 % of the variance), extrapolate = false

The table's schema (every field's type, range and rules): morphlab.schema.morph.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from morphlab.errors import ArgumentError, InputError, load_toml
from morphlab.output import check_output_file, inside
from morphlab.resources import resolve_input as resolve_path  # a job's path: mocap:<path> or relative to base
from morphlab.schema.core import accepts, describe, validate
from morphlab.schema.morph import (
    BYTES_PER_VALUE,
    DP_BYTES_PER_STEP2,
    SCHEDULES,
    Components,
    Lambda,
    MorphTable,
    Rate,
    ScheduleFields,
    Steps,
    gb,
)
from morphlab.stimuli.core.motion import MarkerMotion, Motion
from morphlab.stimuli.morph.defaults import DEFAULT_LAMBDA, DEFAULT_METHOD, DEFAULT_REFERENCE, DEFAULT_STEPS
from morphlab.stimuli.morph.schedule import Schedule, constant, per_primitive, piecewise, ramp

if TYPE_CHECKING:  # a heavy module: prepare_job imports it when it runs
    from morphlab.stimuli.morph.model import MorphModel

# the command-line option that sets a protocol field, for errors in jobs made from arguments
OPTIONS = {
    "prototypes": "--prototype",
    "segmentation": "--segmentation",
    "lambda": "--lambda",
    "pca_components": "--pca-components",
    "weights": "--weights",
    "ramp": "--ramp",
    "steps": "--steps",
    "fps": "--fps",
    "reference": "--reference",
    "method": "--method",
    "out": "--out",
    "extrapolate": "--extrapolate",
}
# numeric fields that options set too: (field, MorphJob attribute, what is expected, check), from the schema
NUMBERS = tuple(
    (key, attr, describe(kind), accepts(kind))
    for key, attr, kind in (
        ("steps", "steps", Steps),
        ("fps", "fps", Rate),
        ("lambda", "lam", Lambda),
        ("pca_components", "pca_components", Components),
    )
)
MAX_JOB_BYTES = 4 * 2**30  # the whole job's memory (check_job_size)


@dataclass(frozen=True)
class MorphJob:
    prototypes: tuple[Path, ...]
    segmentations: tuple[Path, ...] = ()  # () whole motions; one: template for prototype 0; else one each
    method: str = DEFAULT_METHOD
    schedule: Schedule | None = None  # None: equal weights
    out: Path | None = None
    steps: int = DEFAULT_STEPS
    fps: float | None = None
    lam: float = DEFAULT_LAMBDA
    reference: str | int = DEFAULT_REFERENCE
    pca_components: int | None = None
    source: str = "command line"  # where the job came from, for error messages

    def where(self, key: str) -> str:
        """How the error message names a field: morph.<key> in a protocol, the option on the command line."""
        return OPTIONS.get(key, key) if self.source == "command line" else f"morph.{key}"


def check_job_size(job: MorphJob, protos: list[Motion]) -> None:
    """InputError naming --fps / --steps (or the protocol field) when the job would need more than
    MAX_JOB_BYTES of memory, with the estimate; called once the prototypes are loaded, before the work."""
    fps = job.fps or protos[0].fps
    frames = max(m.duration for m in protos) * fps
    channels = 3 + 3 * protos[0].skeleton.n_joints * (2 if protos[0].joint_translations is not None else 1)
    output = frames * channels * BYTES_PER_VALUE
    dp = DP_BYTES_PER_STEP2 * job.steps**2
    if output + dp > MAX_JOB_BYTES:
        key = "fps" if output > dp else "steps"
        raise InputError(
            job.source,
            job.where(key),
            f"expected a job that fits in {gb(MAX_JOB_BYTES)} of memory, found one that needs about "
            f"{gb(output + dp)}: {frames:.0f} output frames of {channels} channels at {fps:g} Hz "
            f"({gb(output)}) and {job.steps} correspondence steps ({gb(dp)}); lower the {key}",
        )


def extrapolate_hint(message: str, command_line: bool) -> str:
    """An engine message with its Python hint ("pass extrapolate=True") said as the user can act on it."""
    return message.replace(
        "pass extrapolate=True", "pass --extrapolate" if command_line else "set extrapolate = true in [morph]"
    )


def _detail(exc: ValueError) -> str:
    """An engine error's message without its location (the job's own field is named instead)."""
    return exc.detail if isinstance(exc, InputError) else str(exc)


def schedule_of(fields: ScheduleFields, source, prefix: str = "morph") -> Schedule | None:
    """The engine's schedule of a checked table; the engine's check of the weights names the field."""
    key = next((k for k in SCHEDULES if getattr(fields, k) is not None), None)
    extrapolate = fields.extrapolate
    try:
        if key == "weights":
            return constant(fields.weights, extrapolate)
        if key == "per_primitive":
            return per_primitive(np.array(fields.per_primitive), extrapolate)
        if key == "ramp" and fields.ramp is not None:
            return ramp(fields.ramp.start, fields.ramp.end, extrapolate)
        if key == "piecewise" and fields.piecewise is not None:
            return piecewise(fields.piecewise.knots, np.array(fields.piecewise.values), extrapolate)
    except ArgumentError as exc:  # an ArgumentError is also a TypeError
        raise InputError(source, f"{prefix}.{key}", extrapolate_hint(exc.detail, False)) from None
    return None


def schedule_key(schedule: Schedule) -> str:
    """The protocol field of a schedule's kind (a constant schedule is written as ``weights``)."""
    return {"constant": "weights"}.get(schedule.kind, schedule.kind)


def check_weight_count(schedule: Schedule | None, n: int, source: str | Path, where: Callable[[str], str]) -> None:
    """InputError unless the schedule's weight vectors have one weight for each of the ``n`` prototypes (None,
    equal weights, always fits); ``where`` names the schedule's field (or option) by its key."""
    if schedule is not None and schedule.n_prototypes != n:
        raise InputError(
            source,
            where(schedule_key(schedule)),
            f"expected {n} weights per vector (one per prototype), found {schedule.n_prototypes}",
        )


def parse_weights(text: str, source: str = "--weights") -> list[float]:
    """'0.3,0.7' -> [0.3, 0.7]."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = None
    if values is None or not all(np.isfinite(values)):
        raise InputError(source, None, f"expected comma-separated finite numbers such as 0.5,0.5, found {text!r}")
    return values


def read_morph_protocol(path: str | Path) -> MorphJob:
    """Read and validate a morph protocol (see module docstring; schema: morphlab.schema.morph).

    Only its [morph] table is read (a set protocol has more); paths are resolved (mocap:<path> in the
    motion-capture folder), ``out`` is confined to the protocol's folder.
    """
    path = Path(path)
    return morph_job(validate(MorphTable, load_toml(path).get("morph"), path, "morph"), path)


def morph_job(spec: MorphTable, path: Path) -> MorphJob:
    """The job of the checked [morph] table of the protocol ``path`` (see read_morph_protocol)."""
    base = path.parent
    return MorphJob(
        prototypes=tuple(resolve_path(p, base, str(path)) for p in spec.prototypes),
        segmentations=tuple(resolve_path(s, base, str(path)) for s in spec.segmentations),
        method=spec.method,
        schedule=schedule_of(spec, path),
        out=None if spec.out is None else inside(base, spec.out, "morph.out", path),  # never anywhere on the disk
        steps=spec.steps,
        fps=spec.fps,
        lam=spec.lam,
        reference=spec.reference,
        pca_components=spec.pca_components,
        source=str(path),
    )


@dataclass(frozen=True, eq=False)
class PreparedJob:
    """What a job's morph starts from and what depends on neither its method nor its weights: the prototypes as
    loaded (the model's own have their end sites made common) and the morph model (morph.model.build_model). Jobs
    that share prototypes, segmentations, steps, fps, lambda and reference can share one (a set's movies do)."""

    prototypes: tuple[Motion, ...]
    model: MorphModel


def _skeletal(motion: Motion | MarkerMotion, path: Path) -> Motion:
    if not isinstance(motion, Motion):
        raise InputError(path, None, "expected a skeletal motion (.bvh or .amc); marker files cannot be morphed")
    return motion


def prepare_job(job: MorphJob) -> PreparedJob:
    """Load the prototypes and segmentations of a job, segment, and build the morph model.

    Errors name the job's source and the field they concern."""
    from morphlab.stimuli.io.load import load_motion
    from morphlab.stimuli.morph.model import build_model
    from morphlab.stimuli.morph.segmentation import KATA_JOINTS, segment_like
    from morphlab.stimuli.morph.segmentation_file import read_segmentation

    loaded = [load_motion(p) for p in job.prototypes]  # every file read before any is refused for its kind
    protos = [_skeletal(m, p) for p, m in zip(job.prototypes, loaded, strict=True)]
    check_job_size(job, protos)
    files = [read_segmentation(s) for s in job.segmentations]
    # one file may be the template of the first prototype only; a count mismatch is reported by build_model
    for f, m in zip(files, protos, strict=False):
        f.check_motion(m)
    segs = None
    try:
        if len(files) == 1 and len(protos) > 1:
            joints = files[0].joints or KATA_JOINTS
            segs = [files[0].segmentation] + [
                segment_like(protos[0], files[0].segmentation, m, joints) for m in protos[1:]
            ]
        elif files:
            segs = [f.segmentation for f in files]
    except ValueError as exc:
        raise InputError(job.segmentations[0], "segmentation", _detail(exc)) from None
    try:
        model = build_model(protos, segs, steps=job.steps, fps=job.fps, lam=job.lam, reference=job.reference)
    except ValueError as exc:
        raise InputError(job.source, job.where("prototypes"), _detail(exc)) from None
    return PreparedJob(prototypes=tuple(protos), model=model)


def run_job(job: MorphJob, prepared: PreparedJob | None = None) -> Motion:
    """Morph (from ``prepared``, prepare_job's result for this job's inputs, when given), and write BVH to
    job.out when set.

    Errors name the job's source and the field (or option) they concern."""
    from morphlab.stimuli.io.bvh import write_bvh
    from morphlab.stimuli.morph.methods import synthesize

    if job.out is not None:
        inputs = (*job.prototypes, *job.segmentations) + ((job.source,) if job.source != "command line" else ())
        check_output_file(job.out, job.where("out"), inputs, (".bvh",))
    n = len(job.prototypes)
    schedule = job.schedule or constant(np.full(n, 1.0 / n))
    check_weight_count(schedule, n, job.source, job.where)
    key = schedule_key(schedule)
    prepared = prepared or prepare_job(job)
    model = prepared.model
    if schedule.kind == "per_primitive" and len(schedule.values) != model.n_primitives:
        raise InputError(
            job.source,
            job.where(key),
            f"expected {model.n_primitives} weight vectors (one per primitive), found {len(schedule.values)}",
        )
    if job.method == "pca" and job.pca_components is not None and job.pca_components > len(model.posture_pca[1]):
        raise InputError(
            job.source,
            job.where("pca_components"),
            f"expected at most {len(model.posture_pca[1])} components, found {job.pca_components}",
        )
    try:
        result = synthesize(
            model,
            job.method,
            schedule,
            pca_components=job.pca_components,
            name=f"{job.method} morph of {', '.join(p.stem for p in job.prototypes)}",
        )
    except ValueError as exc:  # what is left depends on the weights: a warp or a duration they break
        raise InputError(
            job.source, job.where(key), extrapolate_hint(_detail(exc), job.source == "command line")
        ) from None
    if job.out is not None:
        write_bvh(result, job.out)  # atomic: a killed run leaves the old file or the new one
    return result
