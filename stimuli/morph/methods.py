"""The five morphing methods of the study, on the flat trajectory view (paper sections 2, 3 and 5).

build_model() prepares what the methods share: flat trajectories with shared reference rotations
(core.trajectory), registered ground-plane frames (morph.registration), primitive boundaries
(morph.segmentation), foot-contact features (morph.contact_events) and, on first use, the space-time
correspondence (eq. 1-2, morph.correspondence) of every normalised primitive (eq. 5) to its reference.
synthesize() combines them by one of METHODS with a weight schedule (morph.schedule) and maps the result back
to a Motion whose bone lengths and world frame are blended with the time-averaged weights.

Grids over the primitive clock s (s = i + tau in primitive i, tau in [0, 1]): the correspondence runs on
`steps` uniform samples per primitive (the paper's 200). The methods without warping combine on a finer
sample grid (MorphModel.clock): those steps plus the clock position of every frame of every prototype, where
prototypes are interpolated (cubic, or linear as in the paper). Time is then rescaled to the combined
durations (dt/ds = sum_p w_p(s) D_p,i, D in seconds, so prototypes may differ in frame rate) and the sequence
resampled at the output rate. A unit weight maps a prototype's own frames back to their own times, so it
returns that prototype exactly (to rounding) at any `steps`.

The methods with warping combine at corresponding times (combination="corresponding", the default): on the
reference's clock u, each prototype p is evaluated at its corresponding clock position s_p(u) (the inverse of
its warp), every column included, root and heading too, and a step of u lasts sum_p w_p D_p,i ds_p (the
prototypes' local tempi blended). Their grid (MorphModel.aligned) holds the steps and the image of every
prototype frame, so a unit weight is exact here too. combination="eq4" is the paper's form: x_r(t + sum_p w_p
T_p(t)) + sum_p w_p X_p(t), residuals blended at one prototype time t while root and limbs are timed apart;
with it, warped morphs of the built-in walk and limp slide more than unwarped ones.

- hstmm-constant(-notw): weights constant within a primitive (sections 2.2-2.4): normalised primitives
  combine linearly (eq. 5), boundary points with the boundary weights, durations with the primitive weights;
  un-normalising keeps positions continuous whatever the weights. Under a ramp the boundary weights differ
  from the primitive's, and eq. 5's line through the boundary points then adds a constant velocity to the
  primitive, a blend of the prototypes' stride differences: for the root's horizontal path and heading it
  moves the whole body over the planted feet (built-in walk -> limp ramp: sliding 0.062 m/s, skating ratio
  0.125 warped vs 0.105 unwarped). So the columns in `integrate` (default the root's horizontal path and
  heading, as for the continuous methods) combine as velocities blended with the primitive's weights and
  integrated from the start's boundary point (a unit weight telescopes to its prototype, positions stay
  continuous, constant weights give eq. 5's value); the others by eq. 5. integrate=() or "paper-literal"
  is eq. 5 for every column.
- hstmm-continuous(-notw): time-continuous weights (section 3). The columns in `integrate` (default the
  root's horizontal position and heading, DEFAULT_INTEGRATE) combine as velocities integrated from the combined
  start point (eq. 7-9, general form), so a changing weight adds no w'·X velocity where X is large and shows
  as sliding; every other column combines by eq. 6, so the style follows the weights at every moment.
  integrate="paper-literal" integrates every column, eq. 8 as printed (eq. 7's middle term read as the
  derivative of the warped reference): then x^C(T) = x_1(T) - integral w' (x_1 - x_0) dt, and a linear ramp
  cancels the prototypes' mean posture difference: on the kata ramp (22 primitives, marcin -> danuta) the
  last primitive's mean posture sits at alpha = 0.20 of the way to danuta instead of 1.
- pca: eigen-postures (section 5), no warping: a PCA of the posture columns (joint rotation vectors,
  animated translations) of all prototypes over all samples (without eq. 5); each sample's coefficients
  combine with w(s), the root path linearly. With all components this is eq. 6 without warping; the
  default keeps PCA_VARIANCE (99 %) of the variance.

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
from typing import NamedTuple

import numpy as np
from scipy.interpolate import make_interp_spline

from morphlab.errors import ArgumentError, InputError
from morphlab.stimuli.core.motion import Motion, check_rate, forward_kinematics
from morphlab.stimuli.core.quaternion import quat_rotate
from morphlab.stimuli.core.rotations import continuous_sign, split_heading, yaw_quat
from morphlab.stimuli.core.trajectory import TrajectoryLayout, from_trajectory, reference_rotations, to_trajectory
from morphlab.stimuli.morph.contact_events import N_FLAGS, contact_features
from morphlab.stimuli.morph.contact_events import anchors as event_anchors
from morphlab.stimuli.morph.contact_events import misalignment as event_misalignment
from morphlab.stimuli.morph.correspondence import average_reference, correspond, sample
from morphlab.stimuli.morph.defaults import (
    COMBINATIONS,
    DEFAULT_CLEANUP,
    DEFAULT_COMBINATION,
    DEFAULT_CONTACT_EVENTS,
    DEFAULT_CONTACT_WEIGHT,
    DEFAULT_INTEGRATE,
    DEFAULT_ITERATIONS,
    DEFAULT_LAMBDA,
    DEFAULT_MAX_SLOPE,
    DEFAULT_REFERENCE,
    DEFAULT_SMOOTH,
    DEFAULT_STEPS,
    DEFAULT_SUBSTEPS,
    INTEGRATE_GROUPS,
    METHOD_NAMES,
    MISALIGNMENT_WARNING,
    PAPER_LITERAL,
    PCA_VARIANCE,
)
from morphlab.stimuli.morph.registration import (
    blend_layout,
    blend_skeleton,
    check_topology,
    common_end_sites,
    register,
)
from morphlab.stimuli.morph.schedule import Schedule, constant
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


def _keywords(fn: Callable) -> tuple[str, ...]:
    return tuple(p.name for p in inspect.signature(fn).parameters.values() if p.kind is p.KEYWORD_ONLY)


@dataclass(frozen=True)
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

    def dp(self) -> dict:
        """correspond()'s keywords (weights are added per model: they cover the contact columns)."""
        return dict(lam=self.lam, substeps=self.substeps, max_slope=self.max_slope, smooth=self.smooth)


@dataclass(frozen=True, eq=False)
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


@dataclass(frozen=True, eq=False)
class Aligned:
    """The prototypes at corresponding times, on the reference's clock."""

    clock: np.ndarray  # (M,) reference clock u, increasing in [0, n], every integer included
    positions: np.ndarray  # (P, M) each prototype's clock position s_p(u) corresponding to u
    samples: np.ndarray  # (P, M, d) each prototype there, not normalised


@dataclass(frozen=True, eq=False)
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
    interpolation: str = "cubic"
    options: CorrespondenceOptions = CorrespondenceOptions()
    contacts: np.ndarray | None = None  # (P, n, N, 6) contact features on the steps grid (contact_events)
    columns: dict | None = None  # INTEGRATE_GROUPS -> column indices (where root and heading live)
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
        return _primitive(self.clock, self.n_primitives)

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
        return self.samples - _lerp_knots(self.boundary_samples, self.clock, self.primitive)

    @cached_property
    def correspondences(self) -> Correspondences:
        """Warps of every primitive (eq. 1-2; foot contacts as build_model's options say); warns where matched
        contact events end up more than MISALIGNMENT_WARNING of a primitive apart."""
        opts = self.options
        n, steps, n_p = self.n_primitives, self.steps, self.n_prototypes
        primitive = np.repeat(np.arange(n), steps)
        tau = primitive + np.tile(np.linspace(0.0, 1.0, steps), n)
        line = _lerp_knots(self.boundary_samples, tau, primitive)
        normalised = self.uniform - line.reshape(self.uniform.shape)  # eq. 5 on the steps grid
        d = normalised.shape[-1]
        weights = np.ones(d) if opts.dim_weights is None else opts.dim_weights
        if self.contacts is not None:  # the contact columns join the cost; the reference's flags follow them
            normalised = np.concatenate([normalised, self.contacts], axis=-1)
            weights = np.concatenate([weights, np.full(self.contacts.shape[-1], opts.contact_weight)])
        dp = opts.dp() | {"weights": weights}
        flags = slice(d, d + N_FLAGS)  # contact flag columns of the augmented trajectories
        refs, warps = [], []
        for i in range(n):
            segs = normalised[:, i]
            if self.contacts is not None and opts.contact_events:
                if opts.reference == "average":  # matched across the prototypes, at their mean time

                    def anchors(k, ref, groups=self._event_groups(i)):
                        return groups[k]
                else:

                    def anchors(k, ref, segs=segs):
                        return event_anchors(segs[k][:, flags], ref[:, flags])
            else:
                anchors = None
            if opts.reference == "average":
                ref, corrs = average_reference(segs, iterations=opts.iterations, anchors=anchors, **dp)
            else:
                ref = segs[int(opts.reference)]
                corrs = [
                    correspond(s, ref, anchors=None if anchors is None else anchors(k, ref), **dp)
                    for k, s in enumerate(segs)
                ]
            refs.append(ref[:, :d])
            warps.append([c.warp for c in corrs])
        warps = np.stack(warps, axis=1)  # (P, n, N)
        share, frames = self._misalignment(warps, refs)
        flat = (warps + steps * np.arange(n)[:, None]).reshape(n_p, -1)
        at = self.primitive * steps + (self.clock - self.primitive) * (steps - 1)
        positions = np.stack([np.interp(at, np.arange(n * steps), f) for f in flat])
        return Correspondences(np.stack(refs), warps, positions, share, frames)

    def _misalignment(self, warps: np.ndarray, refs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(P, n) largest misalignment of matched contact events (share of the primitive, and frames); warns."""
        n_p, n, steps = warps.shape
        share = np.full((n_p, n), np.nan)
        if self.contacts is None:
            return share, share.copy()
        # events of the reference: its prototype's, or (average) each event matched in every prototype, at the
        # prototypes' mean time (the average's flags are no events: where the prototypes disagree they hover
        # about 1/2 and cross it at random, and a real event matched to such a crossing reads as misaligned)
        for i in range(n):
            if self.options.reference == "average":
                for p, pairs in enumerate(self._event_groups(i)):
                    if len(pairs):
                        gap = np.abs(np.interp(pairs[:, 0], np.arange(steps), warps[p, i]) - pairs[:, 1])
                        share[p, i] = gap.max() / (steps - 1)
                continue
            ref_flags = self.contacts[int(self.options.reference), i, :, :N_FLAGS]
            for p in range(n_p):
                gap = event_misalignment(self.contacts[p, i, :, :N_FLAGS], ref_flags, warps[p, i])
                if len(gap):
                    share[p, i] = gap.max() / (steps - 1)
        frames = share * np.diff(np.stack([s.boundaries for s in self.segmentations]), axis=1)
        worst = np.nan_to_num(share, nan=0.0)
        if worst.max() > MISALIGNMENT_WARNING:
            p, i = np.unravel_index(np.argmax(worst), worst.shape)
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

    def _event_groups(self, i: int) -> list[np.ndarray]:
        """Per prototype, (K, 2) pairs (its event's sample, the average reference's) for primitive i: the contact
        events of prototype 0 matched in every prototype (contact_events.anchors), placed at their mean time."""
        flags = self.contacts[:, i, :, :N_FLAGS]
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
        return Aligned(clock, positions, samples)

    def _at(self, p: int, s: np.ndarray) -> np.ndarray:
        """Prototype p's trajectory at clock positions s (M,), (M, d)."""
        frames = np.interp(s, np.arange(self.n_primitives + 1.0), self.segmentations[p].boundaries)
        x = self.trajectories[p]
        return _interpolate(np.arange(len(x), dtype=float), x, frames, self.interpolation)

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


def _primitive(clock: np.ndarray, n: int) -> np.ndarray:
    return np.minimum(np.floor(clock).astype(int), n - 1)


def _to_flat(s: np.ndarray, n: int, steps: int) -> np.ndarray:
    """Clock positions (M,) -> positions i * N + tau * (N - 1) on the concatenated steps grids."""
    i = _primitive(s, n)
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
    check_options("build_model", unknown, _keywords(build_model))
    protos = _prototypes(prototypes)
    labels = [_label(m, k) for k, m in enumerate(protos)]
    check_topology([replace(m.skeleton, end_parents=[], end_offsets=np.zeros((0, 3))) for m in protos], labels)
    skeletons, note = common_end_sites([m.skeleton for m in protos])
    protos = tuple(replace(m, skeleton=sk) for m, sk in zip(protos, skeletons, strict=True))
    notes = (note,) if note else ()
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
        y = _interpolate(np.arange(len(x), dtype=float), x, pos, interpolation)
        samples.append(y[: len(clock)])
        on_steps.append(y[len(clock) :].reshape(n, steps, -1))
    contacts = None
    if True:  # the misalignment diagnostic needs them even for the pure eq. 2
        try:
            contacts = np.stack(
                [
                    _interpolate(
                        np.arange(m.n_frames, dtype=float),
                        contact_features(m),
                        np.interp(uniform, knots, s.boundaries),
                        "linear",
                    ).reshape(n, steps, -1)
                    for m, s in zip(protos, segs, strict=True)
                ]
            )
        except InputError as exc:  # no feet found: the paper's pure eq. 2
            notes += (f"no foot contacts for the correspondence ({exc.detail}): pure eq. 2",)
    durations = np.stack([np.diff(s.boundaries) / m.fps for s, m in zip(segs, protos, strict=True)])
    options = CorrespondenceOptions(
        float(lam),
        None if dim_weights is None else np.asarray(dim_weights, float),
        reference,
        int(substeps),
        float(max_slope),
        float(smooth),
        int(iterations),
        float(contact_weight),
        bool(contact_events),
    )
    return MorphModel(
        protos,
        tuple(segs),
        tuple(layouts),
        tuple(xs),
        clock,
        np.stack(samples),
        np.stack(on_steps),
        durations,
        float(protos[0].fps if fps is None else fps),
        interpolation,
        options,
        contacts,
        _columns(layouts[0], pelvis),
        notes,
    )


def _prototypes(prototypes, function: str = "build_model") -> tuple[Motion, ...]:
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
    m = protos[0]
    if any(np.ptp(p.root_positions, axis=0).max() > STATIC_ROOT for p in protos) or m.joint_translations is None:
        return 0
    children = m.skeleton.children(0)
    if not len(children):
        return 0
    reach = [min(np.ptp(p.joint_translations[:, c][:, [0, 2]], axis=0).max() for p in protos) for c in children]
    best = int(np.argmax(reach))
    return int(children[best]) if reach[best] > MOVING_PELVIS else 0


def _pelvis_path(motion: Motion, layout: TrajectoryLayout, pelvis: int) -> tuple[np.ndarray, np.ndarray]:
    """The pelvis's positions (F, 3) and headings (F,) in the frame of motion's flat trajectory."""
    pose = forward_kinematics(motion)
    heading, _ = split_heading(continuous_sign(pose.orientations[:, pelvis]))
    unturn = yaw_quat(np.full(motion.n_frames, -layout.heading0))  # as to_trajectory turns the root
    return quat_rotate(unturn, pose.positions[:, pelvis] - layout.origin), heading - layout.heading0


def _columns(layout: TrajectoryLayout, pelvis: int) -> dict:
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


def _interpolate(t: np.ndarray, y: np.ndarray, t_new: np.ndarray, kind: str) -> np.ndarray:
    """Rows of y (M, d) sampled at increasing times t (M,), evaluated at t_new (clamped to the range)."""
    t_new = np.clip(t_new, t[0], t[-1])
    if kind == "cubic" and len(t) >= 4:  # the natural cubic spline (scipy's CubicSpline is 2x slower)
        return make_interp_spline(t, y, k=3, bc_type="natural", axis=0)(t_new)
    return sample(y, np.interp(t_new, t, np.arange(len(t), dtype=float)))


def _lerp_knots(values: np.ndarray, clock: np.ndarray, primitive: np.ndarray) -> np.ndarray:
    """(..., M, d) piecewise-linear function through values (..., n+1, d) at the integer clock positions."""
    u = (clock - primitive)[:, None]
    return values[..., primitive, :] * (1.0 - u) + values[..., primitive + 1, :] * u


# --- the methods. Each works on a grid (clock (M,), each prototype's clock positions s (P, M) there and its
# samples (P, M, d)) and returns (clock (M,), values (M, d), weights (M-1, P) of the steps between samples,
# durations (M-1,) of those steps in s) ----------------------------------------------------------------------


def _blend(w: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(M, d) sum_p w[:, p] x[p] for weights w (M, P) and prototype arrays x (P, M, d) (einsum is slower)."""
    out = w[:, 0, None] * x[0]
    for p in range(1, len(x)):
        out += w[:, p, None] * x[p]
    return out


class _Grid(NamedTuple):
    clock: np.ndarray
    positions: np.ndarray
    samples: np.ndarray


def _grid(model: MorphModel, warping: bool, combination: str) -> _Grid:
    if warping and combination == "corresponding":
        a = model.aligned
        return _Grid(a.clock, a.positions, a.samples)
    return _Grid(model.clock, np.broadcast_to(model.clock, (model.n_prototypes, len(model.clock))), model.samples)


def _step_durations(model: MorphModel, grid: _Grid, w_steps: np.ndarray) -> np.ndarray:
    """(M-1,) sum_p w_p D_p,i ds_p: each prototype's duration of the step, blended."""
    d = model.durations[:, _primitive(grid.clock[:-1], model.n_primitives)]  # (P, M-1)
    return np.einsum("kp,pk->k", w_steps, d * np.diff(grid.positions, axis=1))


def _hstmm_constant(
    model: MorphModel, schedule: Schedule, warping: bool, combination: str, integrate=DEFAULT_INTEGRATE, **_
):
    cols = integrated_columns(model, integrate, constant=True)
    n = model.n_primitives
    grid = _grid(model, warping, combination)
    primitive = _primitive(grid.clock, n)
    w = schedule.per_primitive_weights(n)[primitive]  # (M, P)
    b = schedule.boundary_weights(n)  # (n+1, P)
    w_steps = w[:-1]
    dt = _step_durations(model, grid, w_steps)
    if warping and combination == "eq4":
        shape = _warped_reference(model, w) + _blend(w, model.displacements)
        ends = np.einsum("kp,pkd->kd", b, model.boundary_samples)
        return grid.clock, shape + _lerp_knots(ends, grid.clock, primitive), w_steps, dt
    # eq. 5 written as the blend of the samples plus the lines through the boundary points weighted by
    # (boundary weight - primitive weight), so that at corresponding times each prototype's samples stay where
    # they correspond; the lines are taken at the common clock (at each prototype's own one their slopes, a
    # stride per primitive for the root, would turn timing differences into sliding). Without warping this
    # is eq. 5's value; with constant weights the lines vanish.
    u = (grid.clock - primitive)[:, None]
    ends = model.boundary_samples  # (P, n+1, d)
    w_prim = schedule.per_primitive_weights(n)  # (n, P)
    start_line = _blend(b[:-1] - w_prim, ends[:, :-1])  # (n, d) the lines' weighted ends, per primitive
    end_line = _blend(b[1:] - w_prim, ends[:, 1:])
    values = _blend(w, grid.samples)
    values += (1.0 - u) * start_line[primitive] + u * end_line[primitive]
    if len(cols):  # the root's path as velocities blended with the primitive weights (no boundary-line drift)
        inc = _blend(w_steps, np.diff(grid.samples[..., cols], axis=1))
        start = b[0] @ grid.samples[:, 0, cols]
        values[:, cols] = np.concatenate([start[None], start + np.cumsum(inc, axis=0)])
    return grid.clock, values, w_steps, dt


def _warped_reference(model: MorphModel, w: np.ndarray) -> np.ndarray:
    """x_r(t + sum_p w_p T_p(t)) for weights w (M, P) on the sample grid (eq. 3-4, 6, 8)."""
    c = model.correspondences
    pos = np.einsum("mp,pm->m", w, c.positions)
    back = np.flatnonzero(np.diff(pos) <= 0)
    if len(back):
        i = model.primitive[back[0]]
        spread = np.ptp(c.warps[:, i], axis=0).max() / (model.steps - 1)
        raise ArgumentError(
            "synthesize",
            "schedule",
            f"the combined time warp runs backwards in primitive {i + 1}: the weights change too fast "
            f"(or extrapolate too far) for the prototypes' timing there, which differs by up to "
            f"{spread:.0%} of the primitive; change them more slowly, or use a method that does not "
            "blend time warps within a primitive (hstmm-constant, or one without warping, or "
            'combination="corresponding")',
        )
    return c.reference_at(pos)


def integrated_columns(model: MorphModel, integrate, constant: bool = False) -> np.ndarray:
    """(k,) the columns a method integrates: INTEGRATE_GROUPS named in `integrate`; for "paper-literal" all of
    them (continuous methods, eq. 8) or none (constant-weight methods, eq. 5: `constant`)."""
    if integrate == PAPER_LITERAL:
        groups = () if constant else INTEGRATE_GROUPS
    else:
        groups = integrate
    if isinstance(groups, str) or not all(g in INTEGRATE_GROUPS for g in groups):
        raise ArgumentError(
            "synthesize",
            "integrate",
            f'expected "{PAPER_LITERAL}" or a tuple of {", ".join(INTEGRATE_GROUPS)}, found {integrate!r}',
        )
    return np.unique(np.concatenate([model.columns[g] for g in groups] + [np.zeros(0, int)])).astype(int)


def continuous_combination(
    model: MorphModel,
    schedule: Schedule,
    warping: bool,
    combination: str = DEFAULT_COMBINATION,
    integrate=DEFAULT_INTEGRATE,
    **_,
):
    """Time-continuous weights (section 3): columns in `integrate` as velocities integrated from the combined
    start point (eq. 8-9), the others by eq. 6 (see the module docstring).

    The velocity form is d/dt x^C(t) = sum_p w_p(t) d/dt x_p(s_p(t)) at corresponding times (without warping
    s_p(t) = t: sum_p w_p d/dt x_p), and with combination="eq4" the general form of eq. 7

        d/dt x^C(t) = d/dt x_r(t + T(t)) + sum_p w_p(t) d/dt X_p(t),   T(t) = sum_p w_p(t) T_p(t),

    X_p of the un-normalised primitive (eq. 5's line included; the printed eq. 7 lacks the derivative on its
    middle term; eq. 10's shortcut d/dt X_p = d/dt x_p - d/dt x_r(t) is exact only without warping, where it
    is the same, and with warping a unit weight would not give its prototype back, so it is not used). A
    velocity is the difference of consecutive samples weighted by the schedule at their midpoint, so a unit
    weight telescopes to its prototype. Integrated columns differ from eq. 6 by -integral w'_p X_p dt: a
    blend of the prototypes' differences for a ramp, and at each jump of the weights a step that stays."""
    grid = _grid(model, warping, combination)
    n = model.n_primitives
    w = schedule.at(grid.clock, n)
    w_steps = schedule.at(0.5 * (grid.clock[1:] + grid.clock[:-1]), n)
    if warping and combination == "eq4":
        ref = _warped_reference(model, w)
        disp = model.samples - model.warped_references  # X_p of the un-normalised primitive
    else:
        ref = np.zeros(grid.samples.shape[1:])  # any reference cancels when sum w = 1
        disp = grid.samples
    values = ref + _blend(w, disp)  # eq. 6
    cols = integrated_columns(model, integrate)
    inc = np.diff(ref[:, cols], axis=0) + _blend(w_steps, np.diff(disp[..., cols], axis=1))
    start = w[0] @ grid.samples[:, 0, cols]  # eq. 9
    values[:, cols] = np.concatenate([start[None], start + np.cumsum(inc, axis=0)])
    return grid.clock, values, w_steps, _step_durations(model, grid, w_steps)


def _pca(model: MorphModel, schedule: Schedule, pca_components: int | None = None, integrate=(), **_):
    integrated_columns(model, integrate)  # checked for every method, whether it uses it or not
    grid = _grid(model, False, DEFAULT_COMBINATION)
    n = model.n_primitives
    w, w_steps = schedule.at(grid.clock, n), schedule.at(0.5 * (grid.clock[1:] + grid.clock[:-1]), n)
    mean, s, vt = model.posture_pca
    components = pca_components
    if components is None:
        share = np.cumsum(s**2) / max(np.sum(s**2), 1e-300)
        components = int(np.searchsorted(share, PCA_VARIANCE - 1e-12) + 1)
    if isinstance(components, bool) or not isinstance(components, (int, np.integer)) or not 1 <= components <= len(s):
        raise ArgumentError("synthesize", "pca_components", f"expected an integer 1 .. {len(s)}, found {components!r}")
    basis = vt[:components]  # (k, dp) eigen-postures
    post = model.posture
    coef = (model.samples[..., post] - mean) @ basis.T  # (P, M, k)
    values = _blend(w, model.samples)
    values[:, post] = mean + _blend(w, coef) @ basis
    return grid.clock, values, w_steps, _step_durations(model, grid, w_steps)


METHODS: dict[str, Callable] = dict(
    zip(
        METHOD_NAMES,
        (
            lambda m, s, **o: _hstmm_constant(m, s, True, **o),
            lambda m, s, **o: _hstmm_constant(m, s, False, **o),
            lambda m, s, **o: continuous_combination(m, s, True, **o),
            lambda m, s, **o: continuous_combination(m, s, False, **o),
            lambda m, s, **o: _pca(m, s, **o),
        ),
        strict=True,
    )
)


def _as_schedule(schedule, n_prototypes: int) -> Schedule:
    if isinstance(schedule, Schedule):
        sched = schedule
    else:
        try:
            sched = constant(schedule)
        except ArgumentError as exc:
            raise ArgumentError("synthesize", "schedule", exc.detail) from None
    if sched.n_prototypes != n_prototypes:
        raise ArgumentError(
            "synthesize",
            "schedule",
            f"the weight schedule has {sched.n_prototypes} weights per vector for {n_prototypes} prototypes",
        )
    return sched


class Combined(NamedTuple):
    """A method's morph as a flat trajectory (combine)."""

    x: np.ndarray  # (F, d) at the output rate, in the registered frame of the model's layouts
    weights: np.ndarray  # (P,) time-averaged weights
    boundaries: np.ndarray  # (n+1,) primitive boundary times, s


def combine(
    model: MorphModel,
    method: str,
    schedule: Schedule | Sequence[float],
    *,
    pca_components: int | None = None,
    integrate=DEFAULT_INTEGRATE,
    combination: str = DEFAULT_COMBINATION,
    **unknown,
) -> Combined:
    """A method's morph as a flat trajectory (see synthesize for the parameters)."""
    check_options("combine", unknown, _keywords(combine))
    if not isinstance(model, MorphModel):
        raise ArgumentError("combine", "model", f"expected a MorphModel (build_model), found {type(model).__name__}")
    if not isinstance(method, str) or method not in METHODS:
        close = difflib.get_close_matches(method, list(METHODS), n=1) if isinstance(method, str) else []
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ArgumentError("combine", "method", f"{hint}expected one of {', '.join(METHODS)}, found {method!r}")
    if not isinstance(combination, str) or combination not in COMBINATIONS:
        raise ArgumentError(
            "combine", "combination", f"expected one of {', '.join(COMBINATIONS)}, found {combination!r}"
        )
    sched = _as_schedule(schedule, model.n_prototypes)
    opts = dict(combination=combination, integrate=integrate, pca_components=pca_components)
    clock, values, w_steps, dt = METHODS[method](model, sched, **opts)
    if np.any(dt <= 0):
        i = _primitive(clock[np.flatnonzero(dt <= 0)[0]], model.n_primitives)
        raise ArgumentError(
            "combine",
            "schedule",
            f"the combined duration of primitive {i + 1} is not positive (weights extrapolate too far)",
        )
    times = np.concatenate([[0.0], np.cumsum(dt)])
    frames = int(np.floor(times[-1] * model.fps + 1e-6)) + 1
    x = _interpolate(times, values, np.arange(frames) / model.fps, model.interpolation)
    mean_w = np.einsum("kp,k->p", w_steps, dt) / times[-1]
    return Combined(x, mean_w, times[np.searchsorted(clock, np.arange(model.n_primitives + 1.0))])


def synthesize(
    model: MorphModel,
    method: str,
    schedule: Schedule | Sequence[float],
    *,
    name: str = "",
    pca_components: int | None = None,
    integrate=DEFAULT_INTEGRATE,
    combination: str = DEFAULT_COMBINATION,
    cleanup: bool = DEFAULT_CLEANUP,
    **unknown,
) -> Motion:
    """The morph of a prepared model by one method and weight schedule, as a Motion.

    Parameters
    ----------
    model : MorphModel
        From build_model.
    method : str
        One of METHODS: hstmm-constant, hstmm-constant-notw, hstmm-continuous, hstmm-continuous-notw, pca.
    schedule : Schedule or sequence of float
        Weights w_p(s) (morph.schedule), or one weight vector (P,) for constant weights.
    name : str
        The motion's name (default: the method and the prototypes).
    pca_components : int, optional
        pca only: eigen-postures kept (default: PCA_VARIANCE of the variance).
    integrate : tuple of str or "paper-literal"
        HSTMM methods: the column groups (INTEGRATE_GROUPS) combined as integrated velocities (default the
        root's horizontal position and heading). "paper-literal" is the printed form: every column integrated
        (eq. 8) in the continuous methods, none (eq. 5) in the constant-weight ones.
    combination : "corresponding" or "eq4"
        Warped methods only: blend every column at corresponding times (default), or eq. 4's residuals.
    cleanup : bool
        Pin planted feet afterwards (morph.cleanup.foot_skate_cleanup); its report is in the motion's notes.

    Returns
    -------
    Motion
        Frames at model.fps; bone lengths and world frame blended with the time-averaged weights; notes say
        what the model and the cleanup changed.

    Examples
    --------
    >>> from morphlab.stimuli.example import builtin_prototypes, gait_cycles
    >>> walk, limp = builtin_prototypes().values()
    >>> model = build_model([walk, limp], [gait_cycles(walk), gait_cycles(limp)])
    >>> same = synthesize(model, "hstmm-continuous", [1.0, 0.0])  # a unit weight gives the prototype back
    >>> bool(abs(same.root_positions - walk.root_positions[: same.n_frames]).max() < 1e-9)
    True
    >>> half = synthesize(model, "hstmm-constant", [0.5, 0.5], name="half")
    >>> walk.duration < half.duration < limp.duration
    True
    """
    check_options("synthesize", unknown, _keywords(synthesize))
    if not isinstance(model, MorphModel):
        raise ArgumentError("synthesize", "model", f"expected a MorphModel (build_model), found {type(model).__name__}")
    if not isinstance(name, str):
        raise ArgumentError("synthesize", "name", f"expected a str, found {type(name).__name__}")
    if not isinstance(cleanup, (bool, np.bool_)):
        raise ArgumentError("synthesize", "cleanup", f"expected True or False, found {cleanup!r}")
    x, mean_w, _ = combine(
        model, method, schedule, pca_components=pca_components, integrate=integrate, combination=combination
    )
    skeleton = blend_skeleton([m.skeleton for m in model.prototypes], mean_w)
    layout = blend_layout(model.layouts, mean_w, skeleton)
    label = name or f"{method} morph of {', '.join(m.name or f'prototype {k}' for k, m in enumerate(model.prototypes))}"
    out = replace(from_trajectory(x, layout, model.fps, skeleton, name=label), notes=model.notes)
    if cleanup:
        from morphlab.stimuli.morph.cleanup import foot_skate_cleanup

        out, report = foot_skate_cleanup(out)
        out = replace(out, notes=out.notes + (report.note(),))
    return out


def morph(
    method: str,
    prototypes: Sequence[Motion],
    segmentation: Sequence[Segmentation] | Segmentation | None,
    schedule: Schedule | Sequence[float],
    **options,
) -> Motion:
    """One call: build_model(prototypes, segmentation, ...) then synthesize(model, method, schedule, ...).

    Parameters
    ----------
    method, schedule
        As synthesize's.
    prototypes, segmentation
        As build_model's.
    **options
        Any keyword of build_model or synthesize; an unknown one raises InputError naming it.

    Returns
    -------
    Motion

    Examples
    --------
    >>> from morphlab.stimuli.example import builtin_prototypes, gait_cycles
    >>> walk, limp = builtin_prototypes().values()
    >>> out = morph("pca", [walk, limp], [gait_cycles(walk), gait_cycles(limp)], [0.5, 0.5], pca_components=3)
    >>> out.skeleton.n_joints
    21
    >>> morph("pca", [walk, limp], None, [0.5, 0.5], pca_component=3)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    morphlab.errors.ArgumentError: morph, pca_component: unknown option; did you mean 'pca_components'? expected ...
    """
    build, synth = _keywords(build_model), _keywords(synthesize)
    check_options("morph", options, build + synth)
    _prototypes(prototypes, "morph")
    if not isinstance(method, str) or method not in METHODS:
        raise ArgumentError("morph", "method", f"expected one of {', '.join(METHODS)}, found {method!r}")
    model = build_model(prototypes, segmentation, **{k: v for k, v in options.items() if k in build})
    return synthesize(model, method, schedule, **{k: v for k, v in options.items() if k in synth})
