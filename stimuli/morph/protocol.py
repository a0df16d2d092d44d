"""A morph job from a protocol file or command-line arguments, and running it (`morphlab stimuli morph`).

Protocol format (a [morph] table). Paths are relative to the protocol file; "mocap:<path>" is relative to the
motion-capture folder ($MORPHLAB_MOCAP_DIR, default ../shared/mocap beside the repository), on the command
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
    out = "kata_morph.bvh"           # optional (the command line's --out wins)
    # optional: steps = 200 (correspondence samples per primitive), fps = 100 (output, Hz; default the first
    # prototype's), lambda = 1.0 (time-shift penalty, [x]² per primitive duration²), reference = "average" or
    # a prototype index, pca_components = 10 (default: 99 % of the variance), extrapolate = false
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from morphlab.errors import InputError, load_toml
from morphlab.resources import mocap_dir
from morphlab.stimuli.core.motion import Motion
from morphlab.stimuli.morph.correspondence import DEFAULT_LAMBDA
from morphlab.stimuli.morph.schedule import Schedule, constant, per_primitive, piecewise, ramp

SCHEDULES = ("weights", "per_primitive", "ramp", "piecewise")
FIELDS = {
    "prototypes",
    "segmentation",
    "method",
    "out",
    "steps",
    "fps",
    "lambda",
    "reference",
    "pca_components",
    "extrapolate",
    *SCHEDULES,
}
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
}


# numeric protocol fields: (field, MorphJob attribute, what is expected, check)
NUMBERS = (
    ("steps", "steps", "an integer >= 3", lambda v: isinstance(v, int) and v >= 3),
    ("fps", "fps", "a positive number (Hz)", lambda v: isinstance(v, (int, float)) and v > 0),
    ("lambda", "lam", "a number >= 0", lambda v: isinstance(v, (int, float)) and v >= 0),
    ("pca_components", "pca_components", "an integer >= 1", lambda v: isinstance(v, int) and v >= 1),
)


@dataclass(frozen=True)
class MorphJob:
    prototypes: tuple[Path, ...]
    segmentations: tuple[Path, ...] = ()  # () whole motions; one: template for prototype 0; else one each
    method: str = "hstmm-continuous"
    schedule: Schedule | None = None  # None: equal weights
    out: Path | None = None
    steps: int = 200
    fps: float | None = None
    lam: float = DEFAULT_LAMBDA
    reference: str | int = "average"
    pca_components: int | None = None
    source: str = "command line"  # where the job came from, for error messages

    def where(self, key: str) -> str:
        """How the error message names a field: morph.<key> in a protocol, the option on the command line."""
        return OPTIONS.get(key, key) if self.source == "command line" else f"morph.{key}"


def resolve_path(text: str, base: Path = Path()) -> Path:
    """A job's path: "mocap:<path>" in the motion-capture folder, else relative to base (or absolute)."""
    if text.startswith("mocap:"):
        return mocap_dir() / text[len("mocap:") :]
    p = Path(os.path.expanduser(text))
    return p if p.is_absolute() else base / p


def schedule_from_table(table: dict, source, prefix: str = "morph") -> Schedule | None:
    """The one schedule field of a table (see module docstring); None when there is none."""
    given = [k for k in SCHEDULES if k in table]
    if len(given) > 1:
        raise InputError(source, f"{prefix}.{given[1]}", f"expected one weight schedule, found {', '.join(given)}")
    extrapolate = table.get("extrapolate", False)
    if not isinstance(extrapolate, bool):
        raise InputError(source, f"{prefix}.extrapolate", f"expected true or false, found {extrapolate!r}")
    if not given:
        return None
    key, value = given[0], table[given[0]]
    try:
        if key == "weights":
            return constant(_numbers(value), extrapolate)
        if key == "per_primitive":
            return per_primitive(np.array([_numbers(v) for v in value]), extrapolate)
        if key == "ramp":
            return ramp(_numbers(value["start"]), _numbers(value["end"]), extrapolate)
        return piecewise(_numbers(value["knots"]), np.array([_numbers(v) for v in value["values"]]), extrapolate)
    except (KeyError, TypeError) as exc:
        raise InputError(source, f"{prefix}.{key}", f"expected {_FORMS[key]}, found {value!r} ({exc})") from None
    except ValueError as exc:
        raise InputError(source, f"{prefix}.{key}", str(exc)) from None


_FORMS = {
    "weights": "a list of weights, one per prototype",
    "per_primitive": "a list of weight lists",
    "ramp": "a table {start = [...], end = [...]}",
    "piecewise": "a table {knots = [...], values = [[...], ...]}",
}


def _numbers(value) -> list[float]:
    if not isinstance(value, (list, tuple)) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
    ):
        raise TypeError("not a list of numbers")
    return [float(v) for v in value]


def parse_weights(text: str, source: str = "--weights") -> list[float]:
    """'0.3,0.7' -> [0.3, 0.7]."""
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(source, None, f"expected comma-separated numbers such as 0.5,0.5, found {text!r}") from None


def read_morph_protocol(path: str | Path) -> MorphJob:
    """Read and validate a morph protocol (see module docstring)."""
    from morphlab.stimuli.morph.methods import METHODS

    path = Path(path)
    table = load_toml(path).get("morph")
    if not isinstance(table, dict):
        raise InputError(path, "morph", "expected a [morph] table")
    unknown = sorted(set(table) - FIELDS)
    if unknown:
        raise InputError(path, f"morph.{unknown[0]}", f"unknown field; expected one of {', '.join(sorted(FIELDS))}")
    protos = table.get("prototypes")
    if not isinstance(protos, list) or not protos or not all(isinstance(p, str) for p in protos):
        raise InputError(path, "morph.prototypes", f"expected a list of motion file names, found {protos!r}")
    segs = table.get("segmentation", [])
    segs = [segs] if isinstance(segs, str) else segs
    if not isinstance(segs, list) or not all(isinstance(s, str) for s in segs) or len(segs) not in (0, 1, len(protos)):
        raise InputError(
            path,
            "morph.segmentation",
            f"expected one segmentation file or one per prototype ({len(protos)}), found {table.get('segmentation')!r}",
        )
    method = table.get("method", "hstmm-continuous")
    if method not in METHODS:
        raise InputError(path, "morph.method", f"expected one of {', '.join(METHODS)}, found {method!r}")
    out = table.get("out")
    if out is not None and not isinstance(out, str):
        raise InputError(path, "morph.out", f"expected an output file name, found {out!r}")
    base = path.parent
    job = MorphJob(
        tuple(resolve_path(p, base) for p in protos),
        tuple(resolve_path(s, base) for s in segs),
        method,
        schedule_from_table(table, path),
        None if out is None else resolve_path(out, base),
        source=str(path),
    )
    for key, attr, what, ok in NUMBERS:
        if key in table:
            value = table[key]
            if isinstance(value, bool) or not ok(value):
                raise InputError(path, f"morph.{key}", f"expected {what}, found {value!r}")
            job = replace(job, **{attr: value})
    if "reference" in table:
        ref = table["reference"]
        if ref != "average" and not (isinstance(ref, int) and not isinstance(ref, bool) and 0 <= ref < len(protos)):
            raise InputError(
                path,
                "morph.reference",
                f'expected "average" or a prototype index 0 .. {len(protos) - 1}, found {ref!r}',
            )
        job = replace(job, reference=ref)
    return job


def run_job(job: MorphJob) -> Motion:
    """Load the prototypes and segmentations, morph, and write BVH to job.out when set.

    Errors name the job's source and the field (or option) they concern."""
    from morphlab.stimuli.io.bvh import write_bvh
    from morphlab.stimuli.io.load import load_motion
    from morphlab.stimuli.morph.methods import build_model, synthesize
    from morphlab.stimuli.morph.segmentation import KATA_JOINTS, segment_like
    from morphlab.stimuli.morph.segmentation_file import read_segmentation

    protos = [load_motion(p) for p in job.prototypes]
    for p, m in zip(job.prototypes, protos, strict=True):
        if not isinstance(m, Motion):
            raise InputError(p, None, "expected a skeletal motion (.bvh or .amc); marker files cannot be morphed")
    files = [read_segmentation(s) for s in job.segmentations]
    # one file may be the template of the first prototype only; a count mismatch is reported below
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
        raise InputError(job.segmentations[0], "segmentation", str(exc)) from None
    n = len(protos)
    schedule = job.schedule or constant(np.full(n, 1.0 / n))
    key = {"constant": "weights"}.get(schedule.kind, schedule.kind)
    if schedule.n_prototypes != n:
        raise InputError(
            job.source,
            job.where(key),
            f"expected {n} weights per vector (one per prototype), found {schedule.n_prototypes}",
        )
    primitives = segs[0].n_primitives if segs else 1
    if schedule.kind == "per_primitive" and len(schedule.values) != primitives:
        raise InputError(
            job.source,
            job.where(key),
            f"expected {primitives} weight vectors (one per primitive), found {len(schedule.values)}",
        )
    try:
        model = build_model(protos, segs, steps=job.steps, fps=job.fps, lam=job.lam, reference=job.reference)
    except ValueError as exc:
        raise InputError(job.source, job.where("prototypes"), str(exc)) from None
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
        raise InputError(job.source, job.where(key), str(exc)) from None
    if job.out is not None:
        job.out.parent.mkdir(parents=True, exist_ok=True)
        write_bvh(result, job.out)
    return result
