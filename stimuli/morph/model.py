"""The morph model: prototypes prepared for the five methods (morph.methods), built by build_model().

build_model() checks its inputs and prepares what the methods share: flat trajectories with shared reference
rotations (core.trajectory), registered ground-plane frames (morph.registration), primitive boundaries
(morph.segmentation), foot-contact features (morph.contact_events) and, on first use, the space-time
correspondence (eq. 1-2, morph.correspondence) of every normalised primitive (eq. 5) to its reference.

Grids over the primitive clock s (s = i + tau in primitive i, tau in [0, 1]): the correspondence runs on
`steps` uniform samples per primitive (the paper's 200; MorphModel.uniform). The sample grid
(MorphModel.clock) holds those steps plus the clock position of every frame of every prototype, where
prototypes are interpolated (cubic, or linear as in the paper; MorphModel.samples). The prototypes at
corresponding times (MorphModel.aligned) lie on the reference's clock u: each prototype p is evaluated at its
corresponding clock position s_p(u) (the inverse of its warp), every column included, root and heading too,
on a grid that holds the steps and the image of every prototype frame. Both grids thus hold every prototype's
own frames, which is what lets a unit weight give its prototype back exactly (morph.methods).

Skeletons whose root joint stands still (the Bandai files: joint_Root at the origin, the pelvis path in the
Hips translation) are registered on the pelvis, and the pelvis's translation and rotation columns are the
ones the continuous methods integrate as root and heading (MorphModel.columns).
"""

from __future__ import annotations

import difflib
import inspect
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from typing import TypedDict

import numpy as np
from scipy.interpolate import make_interp_spline

from morphlab.errors import ArgumentError, InputError
from morphlab.stimuli.core.motion import Motion, check_rate, forward_kinematics
from morphlab.stimuli.core.quaternion import quat_rotate
from morphlab.stimuli.core.rotations import continuous_sign, split_heading, yaw_quat
from morphlab.stimuli.core.trajectory import TrajectoryLayout, reference_rotations, to_trajectory
from morphlab.stimuli.morph.contact_events import N_FLAGS, contact_features
from morphlab.stimuli.morph.contact_events import anchors as event_anchors
from morphlab.stimuli.morph.contact_events import misalignment as event_misalignment
from morphlab.stimuli.morph.correspondence import average_reference, correspond, sample
from morphlab.stimuli.morph.defaults import (
    DEFAULT_CONTACT_EVENTS,
    DEFAULT_CONTACT_WEIGHT,
    DEFAULT_ITERATIONS,
    DEFAULT_LAMBDA,
    DEFAULT_MAX_SLOPE,
    DEFAULT_REFERENCE,
    DEFAULT_SMOOTH,
    DEFAULT_STEPS,
    DEFAULT_SUBSTEPS,
    MISALIGNMENT_WARNING,
)
from morphlab.stimuli.morph.registration import check_topology, common_end_sites, register
from morphlab.stimuli.morph.segmentation import Segmentation, segment_like

INTERPOLATIONS = ("cubic", "linear")
MERGE = 1e-9  # sample-grid positions closer than this (in primitives) are one sample
STATIC_ROOT = 1e-6  # m: a root joint that moves less than this carries no path
MOVING_PELVIS = 0.01  # m: a root child whose translation moves more than this carries the path


def check_options(source: str, given: dict, valid: Sequence[str]) -> None:
    """InputError naming the first unknown keyword of `given`, the closest valid one and all valid ones."""
    for key in given:
        if key not in valid:
            close = difflib.get_close_matches(key, valid, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ArgumentError(source, key, f"unknown option; {hint}expected one of {', '.join(sorted(valid))}")


def keyword_options(fn: Callable) -> tuple[str, ...]:
    """The keyword-only parameters of `fn`: the options check_options accepts for it."""
    return tuple(p.name for p in inspect.signature(fn).parameters.values() if p.kind is p.KEYWORD_ONLY)


class DPOptions(TypedDict):
    """The dynamic-programming keywords of correspond() that CorrespondenceOptions sets."""

    lam: float
    substeps: int
    max_slope: float
    smooth: float


@dataclass(frozen=True, kw_only=True)
class CorrespondenceOptions:
    """How build_model corresponds the primitives (see build_model for each field)."""

    lam: float = DEFAULT_LAMBDA
    dim_weights: np.ndarray | None = None
    reference: str | int = DEFAULT_REFERENCE
    substeps: int = DEFAULT_SUBSTEPS
    max_slope: float = DEFAULT_MAX_SLOPE
    smooth: float = DEFAULT_SMOOTH
    iterations: int = DEFAULT_ITERATIONS
    contact_weight: float = DEFAULT_CONTACT_WEIGHT
    contact_events: bool = DEFAULT_CONTACT_EVENTS

    def dp(self) -> DPOptions:
        """correspond()'s keywords (weights are added per model: they cover the contact columns)."""
        return DPOptions(lam=self.lam, substeps=self.substeps, max_slope=self.max_slope, smooth=self.smooth)


@dataclass(frozen=True, eq=False, kw_only=True)
class Correspondences:
    """Correspondence of every prototype's normalised primitives to their references (eq. 1)."""

    references: np.ndarray  # (n, N, d) normalised reference of each primitive, on the steps grid
    warps: np.ndarray  # (P, n, N) reference sample position t + T_p(t) on the steps grid
    positions: np.ndarray  # (P, M) the same on the sample grid, as i * N + t + T_p(t) (see reference_at)
    misalignment: np.ndarray  # (P, n) largest distance of matched contact events, share of the primitive
    misalignment_frames: np.ndarray  # (P, n) the same in the prototype's frames (NaN: no matched events)

    def reference_at(self, positions: np.ndarray) -> np.ndarray:
        """x_r at positions (M,) of the form i * N + warp: reference i at sample `warp` of its steps grid."""
        return sample(self.references.reshape(-1, self.references.shape[-1]), positions)


@dataclass(frozen=True, eq=False, kw_only=True)
class Aligned:
    """The prototypes at corresponding times, on the reference's clock."""

    clock: np.ndarray  # (M,) reference clock u, increasing in [0, n], every integer included
    positions: np.ndarray  # (P, M) each prototype's clock position s_p(u) corresponding to u
    samples: np.ndarray  # (P, M, d) each prototype there, not normalised


@dataclass(frozen=True, eq=False, kw_only=True)
class MorphModel:
    """Prototypes prepared for morphing (build_model)."""

    prototypes: tuple[Motion, ...]
    segmentations: tuple[Segmentation, ...]
    layouts: tuple[TrajectoryLayout, ...]  # registered: from_trajectory inverts the registered trajectory
    trajectories: tuple[np.ndarray, ...]  # (F_p, d) registered flat trajectories
    clock: np.ndarray  # (M,) sample grid, increasing in [0, n], every integer included
    samples: np.ndarray  # (P, M, d) prototypes on the sample grid, not normalised
    uniform: np.ndarray  # (P, n, N, d) prototypes on the steps grid, not normalised
    durations: np.ndarray  # (P, n) primitive durations, s
    fps: float  # output frame rate
    columns: dict[str, np.ndarray]  # INTEGRATE_GROUPS -> column indices (where root and heading live)
    interpolation: str = "cubic"
    options: CorrespondenceOptions = CorrespondenceOptions()
    contacts: np.ndarray | None = None  # (P, n, N, 6) contact features on the steps grid (contact_events)
    notes: tuple[str, ...] = ()  # what build_model changed or assumed; every morph carries them

    def __repr__(self) -> str:
        names = ", ".join(m.name or f"prototype {k}" for k, m in enumerate(self.prototypes))
        return (
            f"MorphModel({names}; {self.n_primitives} primitives, {self.steps} steps, {self.fps:g} fps, "
            f"reference {self.options.reference!r})"
        )

    @property
    def n_prototypes(self) -> int:
        return self.samples.shape[0]

    @property
    def n_primitives(self) -> int:
        return self.uniform.shape[1]

    @property
    def steps(self) -> int:
        return self.uniform.shape[2]

    @cached_property
    def primitive(self) -> np.ndarray:
        """(M,) primitive of each sample (a boundary sample belongs to the primitive it starts)."""
        return primitive_of(self.clock, self.n_primitives)

    @cached_property
    def knots(self) -> np.ndarray:
        """(n+1,) indices of the boundary samples (integer clock positions)."""
        return np.searchsorted(self.clock, np.arange(self.n_primitives + 1.0))

    @cached_property
    def boundary_samples(self) -> np.ndarray:
        """(P, n+1, d) every prototype at the primitive boundaries."""
        return self.samples[:, self.knots]

    @cached_property
    def normalised(self) -> np.ndarray:
        """(P, M, d) eq. 5: each primitive minus the line through its end points."""
        return self.samples - lerp_knots(self.boundary_samples, self.clock, self.primitive)

    @cached_property
    def correspondences(self) -> Correspondences:
        """Warps of every primitive (eq. 1-2; foot contacts as build_model's options say); warns where matched
        contact events end up more than MISALIGNMENT_WARNING of a primitive apart."""
        opts = self.options
        n, steps, n_p = self.n_primitives, self.steps, self.n_prototypes
        primitive = np.repeat(np.arange(n), steps)
        tau = primitive + np.tile(np.linspace(0.0, 1.0, steps), n)
        line = lerp_knots(self.boundary_samples, tau, primitive)
        normalised = self.uniform - line.reshape(self.uniform.shape)  # eq. 5 on the steps grid
        d = normalised.shape[-1]
        weights = np.ones(d) if opts.dim_weights is None else opts.dim_weights
        contacts = self.contacts
        if contacts is not None:  # the contact columns join the cost; the reference's flags follow them
            normalised = np.concatenate([normalised, contacts], axis=-1)
            weights = np.concatenate([weights, np.full(contacts.shape[-1], opts.contact_weight)])
        dp = opts.dp()
        flags = slice(d, d + N_FLAGS)  # contact flag columns of the augmented trajectories
        refs: list[np.ndarray] = []
        warped: list[list[np.ndarray]] = []  # per primitive, each prototype's warp
        anchors: Callable[[int, np.ndarray], np.ndarray | None] | None  # prototype k's anchors against a reference
        for i in range(n):
            segs = normalised[:, i]
            anchors = None
            if contacts is not None and opts.contact_events:
                if opts.reference == "average":  # matched across the prototypes, at their mean time

                    def grouped(
                        k: int, ref: np.ndarray, groups: list[np.ndarray] = self._event_groups(contacts, i)
                    ) -> np.ndarray:
                        return groups[k]

                    anchors = grouped
                else:

                    def flagged(k: int, ref: np.ndarray, segs: np.ndarray = segs) -> np.ndarray:
                        return event_anchors(segs[k][:, flags], ref[:, flags])

                    anchors = flagged
            if opts.reference == "average":
                ref, corrs = average_reference(segs, iterations=opts.iterations, anchors=anchors, weights=weights, **dp)
            else:
                ref = segs[int(opts.reference)]
                corrs = [
                    correspond(s, ref, anchors=None if anchors is None else anchors(k, ref), weights=weights, **dp)
                    for k, s in enumerate(segs)
                ]
            refs.append(ref[:, :d])
            warped.append([c.warp for c in corrs])
        warps = np.stack(warped, axis=1)  # (P, n, N)
        share, frames = self._misalignment(warps, refs)
        flat = (warps + steps * np.arange(n)[:, None]).reshape(n_p, -1)
        at = self.primitive * steps + (self.clock - self.primitive) * (steps - 1)
        positions = np.stack([np.interp(at, np.arange(n * steps), f) for f in flat])
        return Correspondences(
            references=np.stack(refs), warps=warps, positions=positions, misalignment=share, misalignment_frames=frames
        )

    def _misalignment(self, warps: np.ndarray, refs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(P, n) largest misalignment of matched contact events (share of the primitive, and frames); warns."""
        n_p, n, steps = warps.shape
        share = np.full((n_p, n), np.nan)
        contacts = self.contacts
        if contacts is None:
            return share, share.copy()
        # events of the reference: its prototype's, or (average) each event matched in every prototype, at the
        # prototypes' mean time (the average's flags are no events: where the prototypes disagree they hover
        # about 1/2 and cross it at random, and a real event matched to such a crossing reads as misaligned)
        for i in range(n):
            if self.options.reference == "average":
                for p, pairs in enumerate(self._event_groups(contacts, i)):
                    if len(pairs):
                        gap = np.abs(np.interp(pairs[:, 0], np.arange(steps), warps[p, i]) - pairs[:, 1])
                        share[p, i] = gap.max() / (steps - 1)
                continue
            ref_flags = contacts[int(self.options.reference), i, :, :N_FLAGS]
            for p in range(n_p):
                gap = event_misalignment(contacts[p, i, :, :N_FLAGS], ref_flags, warps[p, i])
                if len(gap):
                    share[p, i] = gap.max() / (steps - 1)
        frames = share * np.diff(np.stack([s.boundaries for s in self.segmentations]), axis=1)
        worst = np.nan_to_num(share, nan=0.0)
        if worst.max() > MISALIGNMENT_WARNING:
            p, i = (int(k) for k in np.unravel_index(np.argmax(worst), worst.shape))
            a, b = self.segmentations[p].boundaries[i : i + 2]
            opts = self.options
            remedy = (
                "build_model(..., contact_events=True) anchors the warps at matched events"
                if not opts.contact_events or self.contacts is None
                else f"no warp with a local tempo ratio up to max_slope={opts.max_slope:g} aligns them all: the "
                "performers' contact events follow each other at different tempi there (or one has events the "
                "other lacks); put a primitive boundary between those events in every segmentation, raise "
                "build_model's max_slope (e.g. 20), or pin the feet afterwards with synthesize(..., cleanup=True)"
            )
            warnings.warn(
                f"matched foot-contact events of {_label(self.prototypes[p], p)} lie {share[p, i]:.0%} of primitive "
                f"{i + 1} (its frames {a}-{b}; {frames[p, i]:.1f} frames) from the reference's after warping "
                f"(warning above {MISALIGNMENT_WARNING:.0%}), so warped morphs may slide there; {remedy}. "
                "model.correspondences.misalignment lists every primitive",
                stacklevel=3,
            )
        return share, frames

    @staticmethod
    def _event_groups(contacts: np.ndarray, i: int) -> list[np.ndarray]:
        """Per prototype, (K, 2) pairs (its event's sample, the average reference's) for primitive i: the contact
        events of prototype 0 matched in every prototype (contact_events.anchors), placed at their mean time."""
        flags = contacts[:, i, :, :N_FLAGS]
        pairs = [event_anchors(f, flags[0]) for f in flags]  # (K_p, 2): (prototype p's, prototype 0's)
        common = np.array(sorted(set.intersection(*(set(p[:, 1].tolist()) for p in pairs))))
        if not len(common):
            return [np.zeros((0, 2)) for _ in pairs]
        times = np.stack([p[np.searchsorted(p[:, 1], common, sorter=np.argsort(p[:, 1])), 0] for p in pairs])
        return [np.stack([t, times.mean(axis=0)], axis=1) for t in times]

    @cached_property
    def aligned(self) -> Aligned:
        """The prototypes at corresponding times (module docstring), on a grid holding the steps and the image
        of every prototype frame under its warp."""
        c = self.correspondences
        n, steps = self.n_primitives, self.steps
        offset = steps * np.arange(n)[:, None]
        flat_warps = (c.warps + offset).reshape(self.n_prototypes, -1)  # increasing: reference position
        flat_own = np.arange(n * steps, dtype=float)  # prototype position i * N + k
        uniform = (np.arange(n)[:, None] + np.linspace(0.0, 1.0, steps)[None]).ravel()
        images = [uniform]
        for p, seg in enumerate(self.segmentations):
            s = np.interp(np.arange(seg.boundaries[0], seg.boundaries[-1] + 1), seg.boundaries, np.arange(n + 1.0))
            images.append(_from_flat(np.interp(_to_flat(s, n, steps), flat_own, flat_warps[p]), steps))
        clock = _merged(np.concatenate(images))
        at = _to_flat(clock, n, steps)
        positions = np.stack([_from_flat(np.interp(at, fw, flat_own), steps) for fw in flat_warps])
        samples = np.stack([self._at(p, positions[p]) for p in range(self.n_prototypes)])
        return Aligned(clock=clock, positions=positions, samples=samples)

    def _at(self, p: int, s: np.ndarray) -> np.ndarray:
        """Prototype p's trajectory at clock positions s (M,), (M, d)."""
        frames = np.interp(s, np.arange(self.n_primitives + 1.0), self.segmentations[p].boundaries)
        x = self.trajectories[p]
        return resample_rows(np.arange(len(x), dtype=float), x, frames, self.interpolation)

    @cached_property
    def warped_references(self) -> np.ndarray:
        """(P, M, d) x_r(t + T_p(t)): the reference warped to each prototype, on the sample grid."""
        c = self.correspondences
        return np.stack([c.reference_at(pos) for pos in c.positions])

    @cached_property
    def displacements(self) -> np.ndarray:
        """(P, M, d) X_p of the normalised primitives on the sample grid: x~_p(t) - x_r(t + T_p(t))."""
        return self.normalised - self.warped_references

    @cached_property
    def posture_pca(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mean (dp,), singular values (dp,), components (dp, dp)) of the posture columns over all samples,
        largest first (from the scatter matrix: the samples far outnumber the columns)."""
        rows = self.samples[..., self.posture].reshape(-1, self.samples.shape[-1] - self.posture.start)
        mean = rows.mean(axis=0)
        centred = rows - mean
        ev, vecs = np.linalg.eigh(centred.T @ centred)
        return mean, np.sqrt(np.clip(ev[::-1], 0.0, None)), vecs[:, ::-1].T

    @property
    def posture(self) -> slice:
        """Columns that PCA treats as posture: joint rotations and animated translations (not the root path)."""
        return slice(self.layouts[0].rotations.start, self.samples.shape[-1])


def primitive_of(clock: np.ndarray, n: int) -> np.ndarray:
    """Primitive (0 .. n-1) of each clock position: floor(clock), the last boundary in the last primitive."""
    return np.minimum(np.floor(clock).astype(int), n - 1)


def _to_flat(s: np.ndarray, n: int, steps: int) -> np.ndarray:
    """Clock positions (M,) -> positions i * N + tau * (N - 1) on the concatenated steps grids."""
    i = primitive_of(s, n)
    return i * steps + (s - i) * (steps - 1)


def _from_flat(f: np.ndarray, steps: int) -> np.ndarray:
    """Inverse of _to_flat (a position in the gap between two primitives' grids cannot occur)."""
    i = np.floor(f / steps)
    return i + (f - i * steps) / (steps - 1)


def _merged(positions: np.ndarray) -> np.ndarray:
    clock = np.sort(positions)
    return clock[np.concatenate([[True], np.diff(clock) > MERGE])]


def build_model(
    prototypes: Sequence[Motion],
    segmentations: Sequence[Segmentation] | Segmentation | None = None,
    *,
    steps: int = DEFAULT_STEPS,
    fps: float | None = None,
    lam: float = DEFAULT_LAMBDA,
    dim_weights: np.ndarray | None = None,
    reference: str | int = DEFAULT_REFERENCE,
    registration: bool = True,
    interpolation: str = "cubic",
    substeps: int = DEFAULT_SUBSTEPS,
    max_slope: float = DEFAULT_MAX_SLOPE,
    smooth: float = DEFAULT_SMOOTH,
    iterations: int = DEFAULT_ITERATIONS,
    contact_weight: float = DEFAULT_CONTACT_WEIGHT,
    contact_events: bool = DEFAULT_CONTACT_EVENTS,
    **unknown,
) -> MorphModel:
    """Prepare prototypes (Motions of one joint structure, any frame rates) for morphing.

    Parameters
    ----------
    prototypes : sequence of Motion
        P >= 1 motions with the same joints and parents (bone lengths and end sites may differ: end sites not
        all of them have are dropped, with a note).
    segmentations : sequence of Segmentation, Segmentation or None
        One per prototype (or boundary frame arrays), n primitives each; a single Segmentation is the template
        for prototype 0 and the others are segmented like it (segment_like with its default joints); None
        takes every motion whole as one primitive.
    steps : int
        Samples per primitive of the correspondence (default 200).
    fps : float, optional
        Output frame rate in Hz (default: prototype 0's).
    lam, dim_weights, substeps, max_slope, smooth : float, ndarray (d,), int, float, float
        The correspondence's options (morph.correspondence.correspond; lam in [x]² per primitive duration²).
    reference : "average" or int
        The reference of each primitive: the iterated space-time average, or a prototype index.
    iterations : int
        Refinements of the average reference.
    contact_weight : float
        Weight of the foot-contact columns in the DP cost (morph.contact_events; 0 = the paper's pure eq. 2).
    contact_events : bool
        Force the DP paths through matched foot-contact events.
    registration : bool
        Align the prototypes' ground-plane frames (morph.registration; on the pelvis for a static root).
    interpolation : "cubic" or "linear"
        How prototypes are resampled.

    Returns
    -------
    MorphModel
        The correspondences are computed on first use (model.correspondences).

    Raises
    ------
    InputError
        An unknown option (named, with the valid ones).

    Examples
    --------
    >>> from morphlab.stimuli.example import builtin_prototypes, gait_cycles
    >>> walk, limp = builtin_prototypes().values()
    >>> model = build_model([walk, limp], [gait_cycles(walk), gait_cycles(limp)])
    >>> model
    MorphModel(walk, limp; 4 primitives, 200 steps, 120 fps, reference 'average')
    >>> build_model([walk, limp], lamda=2.0)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    morphlab.errors.ArgumentError: build_model, lamda: unknown option; did you mean 'lam'? expected one of ...
    """
    check_options("build_model", unknown, keyword_options(build_model))
    protos = check_prototypes(prototypes)
    labels = [_label(m, k) for k, m in enumerate(protos)]
    check_topology(
        [replace(m.skeleton, end_parents=np.zeros(0, int), end_offsets=np.zeros((0, 3))) for m in protos], labels
    )
    skeletons, note = common_end_sites([m.skeleton for m in protos])
    protos = tuple(replace(m, skeleton=sk) for m, sk in zip(protos, skeletons, strict=True))
    notes: tuple[str, ...] = (note,) if note else ()
    if interpolation not in INTERPOLATIONS:
        raise ArgumentError(
            "build_model", "interpolation", f"expected one of {', '.join(INTERPOLATIONS)}, found {interpolation!r}"
        )
    if reference != "average" and not (
        isinstance(reference, int) and not isinstance(reference, bool) and 0 <= reference < len(protos)
    ):
        raise ArgumentError(
            "build_model",
            "reference",
            f"expected 'average' or a prototype index 0 .. {len(protos) - 1}, found {reference!r}",
        )
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 3:
        raise ArgumentError(
            "build_model", "steps", f"expected an integer >= 3 (samples per primitive), found {steps!r}"
        )
    if fps is not None:
        check_rate(fps, "build_model", "fps", ArgumentError)
    _check_number("build_model", "lam", lam, 0.0)
    _check_number("build_model", "contact_weight", contact_weight, 0.0)
    _check_number("build_model", "smooth", smooth, 0.0)
    _check_number("build_model", "max_slope", max_slope, 1.0)
    for key, value, low in (("substeps", substeps, 1), ("iterations", iterations, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ArgumentError("build_model", key, f"expected an integer >= {low}, found {value!r}")
    for key, value in (("registration", registration), ("contact_events", contact_events)):
        if not isinstance(value, (bool, np.bool_)):
            raise ArgumentError("build_model", key, f"expected True or False, found {value!r}")
    if dim_weights is not None:
        try:
            dim_weights = np.asarray(dim_weights, dtype=float)
        except (TypeError, ValueError):
            raise ArgumentError("build_model", "dim_weights", f"expected numbers, found {dim_weights!r}") from None
    segs = _segmentations(protos, segmentations, labels)
    refs = reference_rotations(protos)
    flat = [to_trajectory(m, refs) for m in protos]
    xs, layouts = [x for x, _ in flat], [lay for _, lay in flat]
    animated = [lab for lab, lay in zip(labels, layouts, strict=True) if lay.animated_translations]
    if animated and len(animated) < len(protos):
        raise ArgumentError(
            "build_model",
            "prototypes",
            f"only some prototypes animate joint translations ({', '.join(animated)}); morphing needs all or none to",
        )
    pelvis = _pelvis(protos)
    if pelvis:
        names = protos[0].skeleton.names
        notes += (f"the root joint {names[0]} stands still: registered and integrated on the pelvis ({names[pelvis]})",)
    if registration and len(protos) > 1:
        paths = [_pelvis_path(m, lay, pelvis) for m, lay in zip(protos, layouts, strict=True)] if pelvis else None
        xs, layouts = register(xs, layouts, [s.boundaries for s in segs], paths)
    n = segs[0].n_primitives
    knots = np.arange(n + 1.0)
    uniform = (np.arange(n)[:, None] + np.linspace(0.0, 1.0, steps)[None]).ravel()
    own = [np.interp(np.arange(s.boundaries[0], s.boundaries[-1] + 1), s.boundaries, knots) for s in segs]
    clock = _merged(np.concatenate([uniform] + own))
    samples, on_steps = [], []
    for x, s in zip(xs, segs, strict=True):
        pos = np.interp(np.concatenate([clock, uniform]), knots, s.boundaries)  # fractional frames
        y = resample_rows(np.arange(len(x), dtype=float), x, pos, interpolation)
        samples.append(y[: len(clock)])
        on_steps.append(y[len(clock) :].reshape(n, steps, -1))
    try:  # contact features, even for the pure eq. 2 (contact_weight=0): the misalignment diagnostic needs them
        contacts = np.stack(
            [
                resample_rows(
                    np.arange(m.n_frames, dtype=float),
                    contact_features(m),
                    np.interp(uniform, knots, s.boundaries),
                    "linear",
                ).reshape(n, steps, -1)
                for m, s in zip(protos, segs, strict=True)
            ]
        )
    except InputError as exc:  # no feet found: the paper's pure eq. 2
        contacts = None
        notes += (f"no foot contacts for the correspondence ({exc.detail}): pure eq. 2",)
    durations = np.stack([np.diff(s.boundaries) / m.fps for s, m in zip(segs, protos, strict=True)])
    options = CorrespondenceOptions(
        lam=float(lam),
        dim_weights=None if dim_weights is None else np.asarray(dim_weights, float),
        reference=reference,
        substeps=int(substeps),
        max_slope=float(max_slope),
        smooth=float(smooth),
        iterations=int(iterations),
        contact_weight=float(contact_weight),
        contact_events=bool(contact_events),
    )
    return MorphModel(
        prototypes=protos,
        segmentations=tuple(segs),
        layouts=tuple(layouts),
        trajectories=tuple(xs),
        clock=clock,
        samples=np.stack(samples),
        uniform=np.stack(on_steps),
        durations=durations,
        fps=float(protos[0].fps if fps is None else fps),
        interpolation=interpolation,
        options=options,
        contacts=contacts,
        columns=_columns(layouts[0], pelvis),
        notes=notes,
    )


def check_prototypes(prototypes, function: str = "build_model") -> tuple[Motion, ...]:
    """The prototypes as a tuple of Motions; ArgumentError naming `prototypes` otherwise (a file name is not a
    Motion: load it with morphlab.stimuli.io.load.load_motion)."""
    if isinstance(prototypes, (str, bytes, Motion)) or not isinstance(prototypes, Sequence):
        raise ArgumentError(
            function, "prototypes", f"expected a sequence of Motions, found {type(prototypes).__name__}"
        )
    protos = tuple(prototypes)
    if not protos:
        raise ArgumentError(function, "prototypes", "morphing needs at least one prototype, found none")
    for k, m in enumerate(protos):
        if not isinstance(m, Motion):
            hint = (
                " (a file name: load it first with morphlab.stimuli.io.load.load_motion)"
                if isinstance(m, (str, bytes)) or hasattr(m, "__fspath__")
                else ""
            )
            raise ArgumentError(
                function, "prototypes", f"item {k}: expected a Motion, found {type(m).__name__} {m!r}{hint}"
            )
    return protos


def _check_number(function: str, argument: str, value, low: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not value >= low:
        raise ArgumentError(function, argument, f"expected a number >= {low:g}, found {value!r}")


def _pelvis(protos: Sequence[Motion]) -> int:
    """Index of the joint that carries the body's path when the root stands still (0: the root carries it)."""
    # every prototype animates joint translations or none does (build_model checks)
    moving = [p.joint_translations for p in protos if p.joint_translations is not None]
    if any(np.ptp(p.root_positions, axis=0).max() > STATIC_ROOT for p in protos) or len(moving) < len(protos):
        return 0
    children = protos[0].skeleton.children(0)
    if not len(children):
        return 0
    reach = [min(np.ptp(t[:, c][:, [0, 2]], axis=0).max() for t in moving) for c in children]
    best = int(np.argmax(reach))
    return int(children[best]) if reach[best] > MOVING_PELVIS else 0


def _pelvis_path(motion: Motion, layout: TrajectoryLayout, pelvis: int) -> tuple[np.ndarray, np.ndarray]:
    """The pelvis's positions (F, 3) and headings (F,) in the frame of motion's flat trajectory."""
    pose = forward_kinematics(motion)
    heading, _ = split_heading(continuous_sign(pose.orientations[:, pelvis]))
    unturn = yaw_quat(np.full(motion.n_frames, -layout.heading0))  # as to_trajectory turns the root
    return quat_rotate(unturn, pose.positions[:, pelvis] - layout.origin), heading - layout.heading0


def _columns(layout: TrajectoryLayout, pelvis: int) -> dict[str, np.ndarray]:
    """INTEGRATE_GROUPS -> column indices: the root's (or, for a static root, also the pelvis's) path columns."""
    groups = {"root_horizontal": [0, 2], "root_height": [1], "heading": [3]}
    if pelvis:
        t = layout.translations.start + 3 * (pelvis - 1)
        groups["root_horizontal"] += [t, t + 2]
        groups["root_height"] += [t + 1]
        groups["heading"] += list(range(layout.joint(pelvis).start, layout.joint(pelvis).stop))
    used = {c for cols in groups.values() for c in cols}
    groups["joints"] = [c for c in range(layout.dims) if c not in used]
    return {k: np.array(sorted(v)) for k, v in groups.items()}


def _label(motion: Motion, k: int) -> str:
    return f"prototype {k} ({motion.name})" if motion.name else f"prototype {k}"


def _segmentations(protos, segmentations, labels) -> list[Segmentation]:
    for m, lab in zip(protos, labels, strict=True):
        if m.n_frames < 2:
            raise ArgumentError(
                "build_model", "prototypes", f"{lab} has {m.n_frames} frame(s); morphing needs at least 2"
            )
    if segmentations is None:
        return [Segmentation.whole(m.n_frames) for m in protos]
    template = isinstance(segmentations, Segmentation)
    if not template and (isinstance(segmentations, (str, bytes)) or not isinstance(segmentations, Sequence)):
        raise ArgumentError(
            "build_model",
            "segmentations",
            "expected a Segmentation, one per prototype (Segmentation or boundary frames) or None, found "
            f"{type(segmentations).__name__}",
        )
    try:
        segs = (
            [segmentations]
            if template
            else [s if isinstance(s, Segmentation) else Segmentation(np.asarray(s), ()) for s in segmentations]
        )
    except (TypeError, ValueError) as exc:
        raise ArgumentError("build_model", "segmentations", str(exc)) from None
    if not template and len(segs) != len(protos):
        raise ArgumentError("build_model", "segmentations", f"{len(segs)} segmentations for {len(protos)} prototypes")
    for k, (s, m) in enumerate(zip(segs, protos, strict=not template)):  # a template segments prototype 0
        if s.boundaries[-1] >= m.n_frames:
            raise ArgumentError(
                "build_model",
                "segmentations",
                f"segmentation {k} ends at frame {s.boundaries[-1]}, but {labels[k]} has {m.n_frames} "
                f"frames (0 .. {m.n_frames - 1})",
            )
        if s.n_primitives != segs[0].n_primitives:
            raise ArgumentError(
                "build_model",
                "segmentations",
                f"segmentation {k} has {s.n_primitives} primitives, segmentation 0 has {segs[0].n_primitives}",
            )
    return segs + [segment_like(protos[0], segs[0], m) for m in protos[1:]] if template else segs


def resample_rows(t: np.ndarray, y: np.ndarray, t_new: np.ndarray, kind: str) -> np.ndarray:
    """Rows of y (M, d) sampled at increasing times t (M,), evaluated at t_new (clamped to the range)."""
    t_new = np.clip(t_new, t[0], t[-1])
    if kind == "cubic" and len(t) >= 4:  # the natural cubic spline (scipy's CubicSpline is 2x slower)
        return make_interp_spline(t, y, k=3, bc_type="natural", axis=0)(t_new)
    return sample(y, np.interp(t_new, t, np.arange(len(t), dtype=float)))


def lerp_knots(values: np.ndarray, clock: np.ndarray, primitive: np.ndarray) -> np.ndarray:
    """(..., M, d) piecewise-linear function through values (..., n+1, d) at the integer clock positions."""
    u = (clock - primitive)[:, None]
    return values[..., primitive, :] * (1.0 - u) + values[..., primitive + 1, :] * u
