"""The five morphing methods of the study, on the flat trajectory view (paper sections 2, 3 and 5).

build_model() prepares what the methods share: flat trajectories with shared reference rotations
(core.trajectory), registered ground-plane frames (morph.registration), primitive boundaries
(morph.segmentation) and, on first use, the space-time correspondence (eq. 1-2, morph.correspondence)
of every normalised primitive (eq. 5) to its reference. synthesize() combines them by one of METHODS with a
weight schedule (morph.schedule) and maps the result back to a Motion whose bone lengths and world frame
are blended with the time-averaged weights.

Grids over the primitive clock s (s = i + tau in primitive i, tau in [0, 1]): the correspondence runs on
`steps` uniform samples per primitive (the paper's 200). The methods combine on a finer sample grid
(MorphModel.clock): those steps plus the clock position of every frame of every prototype, where prototypes
are interpolated (cubic, or linear as in the paper) and warps and references come from the steps grid.
Time is then rescaled to the combined durations (dt/ds = sum_p w_p(s) D_p,i, D in seconds, so prototypes
may differ in frame rate) and the sequence resampled at the output rate. A unit weight maps a prototype's
own frames back to their own times, so it returns that prototype exactly (to rounding) at any `steps`;
resampled to 200 steps and back, the kata's primitives of up to 255 frames lose up to 5 mm.

- hstmm-constant(-notw): weights constant within a primitive (sections 2.2-2.4): normalised primitives
  combine by eq. 4 (linearly without warping), boundary points with the boundary weights, durations with
  the primitive weights; un-normalising keeps positions continuous whatever the weights.
- hstmm-continuous(-notw): time-continuous weights (section 3): velocities combine and are integrated from
  the combined start point (eq. 7-9, general form; see continuous_combination).
- pca: eigen-postures (section 5), no warping: a PCA of the posture columns (joint rotation vectors,
  animated translations) of all prototypes over all samples (without eq. 5); each sample's coefficients
  combine with w(s), the root path linearly. With all components this is eq. 6 without warping; the
  default keeps 99 % of the variance.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.interpolate import make_interp_spline

from morphlab.stimuli.core.motion import Motion
from morphlab.stimuli.core.trajectory import TrajectoryLayout, from_trajectory, reference_rotations, to_trajectory
from morphlab.stimuli.morph.correspondence import DEFAULT_LAMBDA, average_reference, correspond, sample
from morphlab.stimuli.morph.registration import blend_layout, blend_skeleton, check_topology, register
from morphlab.stimuli.morph.schedule import Schedule, constant
from morphlab.stimuli.morph.segmentation import Segmentation, segment_like

DEFAULT_STEPS = 200
PCA_VARIANCE = 0.99
INTERPOLATIONS = ("cubic", "linear")
MERGE = 1e-9  # sample-grid positions closer than this (in primitives) are one sample


@dataclass(frozen=True, eq=False)
class Correspondences:
    """Correspondence of every prototype's normalised primitives to their references (eq. 1)."""

    references: np.ndarray  # (n, N, d) normalised reference of each primitive, on the steps grid
    warps: np.ndarray  # (P, n, N) reference sample position t + T_p(t) on the steps grid
    positions: np.ndarray  # (P, M) the same on the sample grid, as i * N + t + T_p(t) (see reference_at)

    def reference_at(self, positions: np.ndarray) -> np.ndarray:
        """x_r at positions (M,) of the form i * N + warp: reference i at sample `warp` of its steps grid."""
        return sample(self.references.reshape(-1, self.references.shape[-1]), positions)


@dataclass(frozen=True, eq=False)
class MorphModel:
    """Prototypes prepared for morphing (build_model)."""

    prototypes: tuple[Motion, ...]
    segmentations: tuple[Segmentation, ...]
    layouts: tuple[TrajectoryLayout, ...]  # registered: from_trajectory inverts the registered trajectory
    clock: np.ndarray  # (M,) sample grid, increasing in [0, n], every integer included
    samples: np.ndarray  # (P, M, d) prototypes on the sample grid, not normalised
    uniform: np.ndarray  # (P, n, N, d) prototypes on the steps grid, not normalised
    durations: np.ndarray  # (P, n) primitive durations, s
    fps: float  # output frame rate
    interpolation: str = "cubic"
    lam: float = DEFAULT_LAMBDA
    dim_weights: np.ndarray | None = None  # (d,) weights of the correspondence cost
    reference: str | int = "average"
    options: dict = field(default_factory=dict)  # further correspond() options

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
        return np.minimum(np.floor(self.clock).astype(int), self.n_primitives - 1)

    @cached_property
    def knots(self) -> np.ndarray:
        """(n+1,) indices of the boundary samples (integer clock positions)."""
        return np.searchsorted(self.clock, np.arange(self.n_primitives + 1.0))

    @cached_property
    def normalised(self) -> np.ndarray:
        """(P, M, d) eq. 5: each primitive minus the line through its end points."""
        return self.samples - _lerp_knots(self.samples[:, self.knots], self.clock, self.primitive)

    @cached_property
    def correspondences(self) -> Correspondences:
        opts = dict(lam=self.lam, weights=self.dim_weights, **self.options)
        n, steps = self.n_primitives, self.steps
        primitive = np.repeat(np.arange(n), steps)
        line = _lerp_knots(self.samples[:, self.knots], primitive + np.tile(np.linspace(0.0, 1.0, steps), n), primitive)
        normalised = self.uniform - line.reshape(self.uniform.shape)  # eq. 5 on the steps grid
        refs, warps = [], []
        for i in range(self.n_primitives):
            if self.reference == "average":
                ref, corrs = average_reference(normalised[:, i], **opts)
            else:
                ref = normalised[int(self.reference), i]
                corrs = [correspond(s, ref, **opts) for s in normalised[:, i]]
            refs.append(ref)
            warps.append([c.warp for c in corrs])
        warps = np.stack(warps, axis=1)  # (P, n, N)
        flat = (warps + steps * np.arange(n)[:, None]).reshape(len(warps), -1)
        at = self.primitive * steps + (self.clock - self.primitive) * (steps - 1)
        positions = np.stack([np.interp(at, np.arange(n * steps), f) for f in flat])
        return Correspondences(np.stack(refs), warps, positions)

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


def build_model(
    prototypes: Sequence[Motion],
    segmentations: Sequence[Segmentation] | Segmentation | None = None,
    *,
    steps: int = DEFAULT_STEPS,
    fps: float | None = None,
    lam: float = DEFAULT_LAMBDA,
    dim_weights: np.ndarray | None = None,
    reference: str | int = "average",
    registration: bool = True,
    interpolation: str = "cubic",
    **correspondence_options,
) -> MorphModel:
    """Prepare prototypes (Motions of one skeleton topology, any frame rates) for morphing.

    segmentations: one Segmentation (or boundary frame array) per prototype; a single Segmentation is the
    template for prototype 0 and the others are segmented like it (segment_like with its default joints; call
    it yourself for others); None takes every motion whole as one primitive.
    steps: samples per primitive of the correspondence (module
    docstring); fps: output rate in Hz (default: prototype 0's); lam, dim_weights and correspondence_options
    go to the correspondence (morphlab.stimuli.morph.correspondence; lam in [x]² per primitive duration²); reference:
    "average" (the iterated space-time average) or a prototype index; registration: align the prototypes'
    ground-plane frames (morphlab.stimuli.morph.registration); interpolation: "cubic" or "linear" resampling.
    """
    protos = tuple(prototypes)
    if not protos:
        raise ValueError("morphing needs at least one prototype")
    labels = [_label(m, k) for k, m in enumerate(protos)]
    check_topology([m.skeleton for m in protos], labels)
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"interpolation must be one of {INTERPOLATIONS}, got {interpolation!r}")
    if reference != "average" and not (
        isinstance(reference, int) and not isinstance(reference, bool) and 0 <= reference < len(protos)
    ):
        raise ValueError(f"reference must be 'average' or a prototype index 0 .. {len(protos) - 1}, got {reference!r}")
    if not isinstance(steps, (int, np.integer)) or steps < 3:
        raise ValueError(f"steps per primitive must be an integer >= 3, got {steps!r}")
    if fps is not None and not fps > 0:
        raise ValueError(f"output frame rate must be positive, got {fps!r}")
    segs = _segmentations(protos, segmentations, labels)
    refs = reference_rotations(protos)
    flat = [to_trajectory(m, refs) for m in protos]
    xs, layouts = [x for x, _ in flat], [lay for _, lay in flat]
    animated = [lab for lab, lay in zip(labels, layouts, strict=True) if lay.animated_translations]
    if animated and len(animated) < len(protos):
        raise ValueError(
            f"only some prototypes animate joint translations ({', '.join(animated)}); morphing needs all or none to"
        )
    if registration and len(protos) > 1:
        xs, layouts = register(xs, layouts, [s.boundaries for s in segs])
    n = segs[0].n_primitives
    knots = np.arange(n + 1.0)
    uniform = (np.arange(n)[:, None] + np.linspace(0.0, 1.0, steps)[None]).ravel()
    own = [np.interp(np.arange(s.boundaries[0], s.boundaries[-1] + 1), s.boundaries, knots) for s in segs]
    clock = np.sort(np.concatenate([uniform] + own))
    clock = clock[np.concatenate([[True], np.diff(clock) > MERGE])]
    samples, on_steps = [], []
    for x, s in zip(xs, segs, strict=True):
        pos = np.interp(np.concatenate([clock, uniform]), knots, s.boundaries)  # fractional frames
        y = _interpolate(np.arange(len(x), dtype=float), x, pos, interpolation)
        samples.append(y[: len(clock)])
        on_steps.append(y[len(clock) :].reshape(n, steps, -1))
    durations = np.stack([np.diff(s.boundaries) / m.fps for s, m in zip(segs, protos, strict=True)])
    return MorphModel(
        protos,
        tuple(segs),
        tuple(layouts),
        clock,
        np.stack(samples),
        np.stack(on_steps),
        durations,
        float(protos[0].fps if fps is None else fps),
        interpolation,
        float(lam),
        None if dim_weights is None else np.asarray(dim_weights, float),
        reference,
        dict(correspondence_options),
    )


def _label(motion: Motion, k: int) -> str:
    return f"prototype {k} ({motion.name})" if motion.name else f"prototype {k}"


def _segmentations(protos, segmentations, labels) -> list[Segmentation]:
    for m, lab in zip(protos, labels, strict=True):
        if m.n_frames < 2:
            raise ValueError(f"{lab} has {m.n_frames} frame(s); morphing needs at least 2")
    if segmentations is None:
        return [Segmentation.whole(m.n_frames) for m in protos]
    template = isinstance(segmentations, Segmentation)
    segs = (
        [segmentations]
        if template
        else [s if isinstance(s, Segmentation) else Segmentation(np.asarray(s), ()) for s in segmentations]
    )
    if not template and len(segs) != len(protos):
        raise ValueError(f"{len(segs)} segmentations for {len(protos)} prototypes")
    for k, (s, m) in enumerate(zip(segs, protos, strict=not template)):  # a template segments prototype 0
        if s.boundaries[-1] >= m.n_frames:
            raise ValueError(
                f"segmentation {k} ends at frame {s.boundaries[-1]}, but {labels[k]} has {m.n_frames} "
                f"frames (0 .. {m.n_frames - 1})"
            )
        if s.n_primitives != segs[0].n_primitives:
            raise ValueError(
                f"segmentation {k} has {s.n_primitives} primitives, segmentation 0 has {segs[0].n_primitives}"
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


# --- the methods: each returns (values (M, d) on the sample grid, weights (M-1, P) of the steps between
# samples, durations (M-1,) of those steps in s) ------------------------------------------------------------


def _sample_weights(model: MorphModel, schedule: Schedule) -> tuple[np.ndarray, np.ndarray]:
    """Weights at the samples (M, P) and at the middle of the steps between them (M-1, P)."""
    n = model.n_primitives
    return schedule.at(model.clock, n), schedule.at(0.5 * (model.clock[1:] + model.clock[:-1]), n)


def _step_durations(model: MorphModel, w_steps: np.ndarray) -> np.ndarray:
    d = model.durations[:, model.primitive[:-1]]  # (P, M-1)
    return np.diff(model.clock) * np.einsum("kp,pk->k", w_steps, d)


def _warped_reference(model: MorphModel, w: np.ndarray) -> np.ndarray:
    """x_r(t + sum_p w_p T_p(t)) for weights w (M, P) on the sample grid (eq. 3-4, 6, 8)."""
    # With constant weights, warping departs from the plain blend sum_p w_p x_p(t) only by the reference's
    # curvature over the spread of the warps, x_r(t + T) - sum_p w_p x_r(t + T_p). Eq. 2 matches joint-angle
    # shapes, not foot events: for the built-in walk -> limp pair the DP shifts the limp's contacts away from
    # the walk's, so this term brings toe-off into frames where both prototypes plant the foot and warped
    # morphs slide more than unwarped ones. Warps through the foot events make them slide less.
    c = model.correspondences
    pos = np.einsum("mp,pm->m", w, c.positions)
    back = np.flatnonzero(np.diff(pos) <= 0)
    if len(back):
        i = model.primitive[back[0]]
        spread = np.ptp(c.warps[:, i], axis=0).max() / (model.steps - 1)
        raise ValueError(
            f"the combined time warp runs backwards in primitive {i + 1}: the weights change too fast "
            f"(or extrapolate too far) for the prototypes' timing there, which differs by up to "
            f"{spread:.0%} of the primitive; change them more slowly, or use a method that does not "
            "blend time warps within a primitive (hstmm-constant, or one without warping)"
        )
    return c.reference_at(pos)


def _hstmm_constant(model: MorphModel, schedule: Schedule, warping: bool):
    n = model.n_primitives
    wp = schedule.per_primitive_weights(n)  # (n, P)
    w = wp[model.primitive]  # (M, P)
    if warping:
        shape = _warped_reference(model, w) + np.einsum("mp,pmd->md", w, model.displacements)
    else:
        shape = np.einsum("mp,pmd->md", w, model.normalised)
    ends = np.einsum("kp,pkd->kd", schedule.boundary_weights(n), model.samples[:, model.knots])
    values = shape + _lerp_knots(ends, model.clock, model.primitive)
    w_steps = w[:-1]
    return values, w_steps, _step_durations(model, w_steps)


def continuous_combination(model: MorphModel, schedule: Schedule, warping: bool, naive: bool = False):
    """Time-continuous weights (section 3), integrated from the combined start point (eq. 8-9) in the form

        d/dt x^C(t) = d/dt x_r(t + T(t)) + sum_p w_p(t) d/dt X_p(t),   T(t) = sum_p w_p(t) T_p(t),

    X_p of the un-normalised primitive (eq. 5's line included). The printed eq. 7 lacks the derivative on its
    middle term. Eq. 10's shortcut d/dt X_p = d/dt x_p - d/dt x_r(t) is exact only without warping (with it a
    unit weight does not give its prototype back), so it is not used; without warping both reduce to
    sum_p w_p d/dt x_p (warping=False). A velocity is the difference of consecutive samples weighted by the
    schedule at their midpoint, so a unit weight telescopes to its prototype. Positions differ from eq. 6 by
    -integral w'_p X_p dt: for a ramp a blend of the prototypes' differences, but weights that jump add a
    difference at each jump and drift (jumps belong to the constant-weight methods).

    naive=True gives eq. 6 instead, positions combined with w(t) directly: the reference the tests hold the
    integrated velocities against."""
    w, w_steps = _sample_weights(model, schedule)
    if warping:
        ref = _warped_reference(model, w)
        disp = model.samples - model.warped_references  # X_p of the un-normalised primitive
    else:
        ref = np.zeros(model.samples.shape[1:])  # any reference cancels when sum w = 1
        disp = model.samples
    dt = _step_durations(model, w_steps)
    if naive:
        return ref + np.einsum("mp,pmd->md", w, disp), w_steps, dt
    inc = np.diff(ref, axis=0) + np.einsum("kp,pkd->kd", w_steps, np.diff(disp, axis=1))
    start = w[0] @ model.samples[:, 0]  # eq. 9
    return np.concatenate([start[None], start + np.cumsum(inc, axis=0)]), w_steps, dt


def _pca(model: MorphModel, schedule: Schedule, components: int | None = None):
    w, w_steps = _sample_weights(model, schedule)
    mean, s, vt = model.posture_pca
    if components is None:
        share = np.cumsum(s**2) / max(np.sum(s**2), 1e-300)
        components = int(np.searchsorted(share, PCA_VARIANCE - 1e-12) + 1)
    if not 1 <= components <= len(s):
        raise ValueError(f"PCA components must be 1 .. {len(s)}, got {components}")
    basis = vt[:components]  # (k, dp) eigen-postures
    post = model.posture
    coef = (model.samples[..., post] - mean) @ basis.T  # (P, M, k)
    values = np.einsum("mp,pmd->md", w, model.samples)
    values[:, post] = mean + np.einsum("mp,pmq->mq", w, coef) @ basis
    return values, w_steps, _step_durations(model, w_steps)


METHODS: dict[str, Callable] = {
    "hstmm-constant": lambda m, s, **o: _hstmm_constant(m, s, warping=True),
    "hstmm-constant-notw": lambda m, s, **o: _hstmm_constant(m, s, warping=False),
    "hstmm-continuous": lambda m, s, **o: continuous_combination(m, s, warping=True),
    "hstmm-continuous-notw": lambda m, s, **o: continuous_combination(m, s, warping=False),
    "pca": lambda m, s, **o: _pca(m, s, o.get("pca_components")),
}


def _as_schedule(schedule, n_prototypes: int) -> Schedule:
    sched = schedule if isinstance(schedule, Schedule) else constant(schedule)
    if sched.n_prototypes != n_prototypes:
        raise ValueError(
            f"the weight schedule has {sched.n_prototypes} weights per vector for {n_prototypes} prototypes"
        )
    return sched


def combine(
    model: MorphModel, method: str, schedule: Schedule | Sequence[float], **options
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A method's morph as a flat trajectory: (x (F, d) at the output rate, time-averaged weights (P,),
    times of the sample grid (M,) in s). options: pca_components for "pca"."""
    if method not in METHODS:
        raise ValueError(f"unknown morph method {method!r}; expected one of {', '.join(METHODS)}")
    sched = _as_schedule(schedule, model.n_prototypes)
    values, w_steps, dt = METHODS[method](model, sched, **options)
    if np.any(dt <= 0):
        i = model.primitive[np.flatnonzero(dt <= 0)[0]]
        raise ValueError(f"the combined duration of primitive {i + 1} is not positive (weights extrapolate too far)")
    times = np.concatenate([[0.0], np.cumsum(dt)])
    frames = int(np.floor(times[-1] * model.fps + 1e-6)) + 1
    x = _interpolate(times, values, np.arange(frames) / model.fps, model.interpolation)
    mean_w = np.einsum("kp,k->p", w_steps, dt) / times[-1]
    return x, mean_w, times


def synthesize(
    model: MorphModel, method: str, schedule: Schedule | Sequence[float], name: str = "", **options
) -> Motion:
    """The morph of a prepared model by one method and weight schedule, as a Motion (see combine)."""
    x, mean_w, _ = combine(model, method, schedule, **options)
    skeleton = blend_skeleton([m.skeleton for m in model.prototypes], mean_w)
    layout = blend_layout(model.layouts, mean_w, skeleton)
    label = name or f"{method} morph of {', '.join(m.name or f'prototype {k}' for k, m in enumerate(model.prototypes))}"
    return from_trajectory(x, layout, model.fps, skeleton, name=label)


def morph(
    method: str,
    prototypes: Sequence[Motion],
    segmentation: Sequence[Segmentation] | Segmentation | None,
    schedule: Schedule | Sequence[float],
    **options,
) -> Motion:
    """One-call morph: build_model(prototypes, segmentation, **options) then synthesize(method, schedule).

    options may mix build_model's keywords and pca_components.
    """
    pca = {k: options.pop(k) for k in ("pca_components",) if k in options}
    return synthesize(build_model(prototypes, segmentation, **options), method, schedule, **pca)
