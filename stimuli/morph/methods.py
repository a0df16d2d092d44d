"""The five morphing methods of the study (paper sections 2, 3 and 5), their registry METHODS, the calls that run them.

The methods work on the flat trajectory view (core.trajectory). synthesize() combines a prepared model
(morph.model.build_model) by one of METHODS with a weight schedule (morph.schedule) and maps the result back to
a Motion whose bone lengths and world frame are blended with the time-averaged weights;
synthesize_trajectory() stops at the flat trajectory; morph_prototypes() is build_model() and synthesize() in
one call.

The methods without warping combine on the model's sample grid (MorphModel.clock, see morph.model). Time is
then rescaled to the combined durations (dt/ds = sum_p w_p(s) D_p,i, D in seconds, so prototypes may differ in
frame rate) and the sequence resampled at the output rate. A unit weight maps a prototype's own frames back to
their own times, so it returns that prototype exactly (to rounding) at any `steps`.

The methods with warping combine at corresponding times (combination="corresponding", the default): on the
reference's clock u, each prototype p is evaluated at its corresponding clock position s_p(u)
(MorphModel.aligned), and a step of u lasts sum_p w_p D_p,i ds_p (the prototypes' local tempi blended). That
grid holds the image of every prototype frame, so a unit weight is exact here too. combination="eq4" is the
paper's form: x_r(t + sum_p w_p T_p(t)) + sum_p w_p X_p(t), residuals blended at one prototype time t while
root and limbs are timed apart; with it, warped morphs of the built-in walk and limp slide more than unwarped
ones.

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
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from morphlab.errors import ArgumentError
from morphlab.stimuli.core.motion import Motion
from morphlab.stimuli.core.trajectory import from_trajectory
from morphlab.stimuli.morph.defaults import (
    COMBINATIONS,
    DEFAULT_CLEANUP,
    DEFAULT_COMBINATION,
    DEFAULT_INTEGRATE,
    INTEGRATE_GROUPS,
    METHOD_NAMES,
    PAPER_LITERAL,
    PCA_VARIANCE,
)
from morphlab.stimuli.morph.model import (
    MorphModel,
    build_model,
    check_options,
    check_prototypes,
    keyword_options,
    lerp_knots,
    primitive_of,
    resample_rows,
)
from morphlab.stimuli.morph.registration import blend_layout, blend_skeleton
from morphlab.stimuli.morph.schedule import Schedule, constant
from morphlab.stimuli.morph.segmentation import Segmentation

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
        return _Grid(clock=a.clock, positions=a.positions, samples=a.samples)
    everywhere = np.broadcast_to(model.clock, (model.n_prototypes, len(model.clock)))  # no warp: s_p(u) = u
    return _Grid(clock=model.clock, positions=everywhere, samples=model.samples)


def _step_durations(model: MorphModel, grid: _Grid, w_steps: np.ndarray) -> np.ndarray:
    """(M-1,) sum_p w_p D_p,i ds_p: each prototype's duration of the step, blended."""
    d = model.durations[:, primitive_of(grid.clock[:-1], model.n_primitives)]  # (P, M-1)
    return np.einsum("kp,pk->k", w_steps, d * np.diff(grid.positions, axis=1))


def _hstmm_constant(
    model: MorphModel, schedule: Schedule, warping: bool, combination: str, integrate=DEFAULT_INTEGRATE, **_
):
    cols = integrated_columns(model, integrate, constant=True)
    n = model.n_primitives
    grid = _grid(model, warping, combination)
    primitive = primitive_of(grid.clock, n)
    w = schedule.per_primitive_weights(n)[primitive]  # (M, P)
    b = schedule.boundary_weights(n)  # (n+1, P)
    w_steps = w[:-1]
    dt = _step_durations(model, grid, w_steps)
    if warping and combination == "eq4":
        shape = _warped_reference(model, w) + _blend(w, model.displacements)
        ends = np.einsum("kp,pkd->kd", b, model.boundary_samples)
        return grid.clock, shape + lerp_knots(ends, grid.clock, primitive), w_steps, dt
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
    """A method's morph as a flat trajectory (synthesize_trajectory)."""

    x: np.ndarray  # (F, d) at the output rate, in the registered frame of the model's layouts
    weights: np.ndarray  # (P,) time-averaged weights
    boundaries: np.ndarray  # (n+1,) primitive boundary times, s


def synthesize_trajectory(
    model: MorphModel,
    method: str,
    schedule: Schedule | Sequence[float],
    *,
    pca_components: int | None = None,
    integrate=DEFAULT_INTEGRATE,
    combination: str = DEFAULT_COMBINATION,
    **unknown,
) -> Combined:
    """A method's morph as a flat trajectory, before synthesize maps it to a Motion (see synthesize for the
    parameters)."""
    check_options("synthesize_trajectory", unknown, keyword_options(synthesize_trajectory))
    if not isinstance(model, MorphModel):
        raise ArgumentError(
            "synthesize_trajectory", "model", f"expected a MorphModel (build_model), found {type(model).__name__}"
        )
    if not isinstance(method, str) or method not in METHODS:
        close = difflib.get_close_matches(method, list(METHODS), n=1) if isinstance(method, str) else []
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ArgumentError(
            "synthesize_trajectory", "method", f"{hint}expected one of {', '.join(METHODS)}, found {method!r}"
        )
    if not isinstance(combination, str) or combination not in COMBINATIONS:
        raise ArgumentError(
            "synthesize_trajectory", "combination", f"expected one of {', '.join(COMBINATIONS)}, found {combination!r}"
        )
    sched = _as_schedule(schedule, model.n_prototypes)
    opts = dict(combination=combination, integrate=integrate, pca_components=pca_components)
    clock, values, w_steps, dt = METHODS[method](model, sched, **opts)
    if np.any(dt <= 0):
        i = primitive_of(clock[np.flatnonzero(dt <= 0)[0]], model.n_primitives)
        raise ArgumentError(
            "synthesize_trajectory",
            "schedule",
            f"the combined duration of primitive {i + 1} is not positive (weights extrapolate too far)",
        )
    times = np.concatenate([[0.0], np.cumsum(dt)])
    frames = int(np.floor(times[-1] * model.fps + 1e-6)) + 1
    x = resample_rows(times, values, np.arange(frames) / model.fps, model.interpolation)
    mean_w = np.einsum("kp,k->p", w_steps, dt) / times[-1]
    boundaries = times[np.searchsorted(clock, np.arange(model.n_primitives + 1.0))]
    return Combined(x=x, weights=mean_w, boundaries=boundaries)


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
    check_options("synthesize", unknown, keyword_options(synthesize))
    if not isinstance(model, MorphModel):
        raise ArgumentError("synthesize", "model", f"expected a MorphModel (build_model), found {type(model).__name__}")
    if not isinstance(name, str):
        raise ArgumentError("synthesize", "name", f"expected a str, found {type(name).__name__}")
    if not isinstance(cleanup, (bool, np.bool_)):
        raise ArgumentError("synthesize", "cleanup", f"expected True or False, found {cleanup!r}")
    x, mean_w, _ = synthesize_trajectory(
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


def morph_prototypes(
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
    >>> segs = [gait_cycles(walk), gait_cycles(limp)]
    >>> out = morph_prototypes("pca", [walk, limp], segs, [0.5, 0.5], pca_components=3)
    >>> out.skeleton.n_joints
    21
    >>> morph_prototypes("pca", [walk, limp], None, [0.5, 0.5], pca_component=3)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    morphlab.errors.ArgumentError: morph_prototypes, pca_component: unknown option; did you mean 'pca_components'? ...
    """
    build, synth = keyword_options(build_model), keyword_options(synthesize)
    check_options("morph_prototypes", options, build + synth)
    check_prototypes(prototypes, "morph_prototypes")
    if not isinstance(method, str) or method not in METHODS:
        raise ArgumentError("morph_prototypes", "method", f"expected one of {', '.join(METHODS)}, found {method!r}")
    model = build_model(prototypes, segmentation, **{k: v for k, v in options.items() if k in build})
    return synthesize(model, method, schedule, **{k: v for k, v in options.items() if k in synth})
