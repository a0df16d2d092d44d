"""Weight schedules w_p(s): how much of each prototype a morph takes, over the course of the sequence.

Time here is the primitive clock s in [0, n] for n primitives: s = i + tau inside primitive i, tau in [0, 1]
its normalised time. (Real time follows from the weights themselves, through the combined durations, so
it cannot parametrise them.) Every method evaluates the same w(s): the constant-weight methods take each
primitive's weight at its middle (s = i + 1/2), and the boundary points between two primitives the mean of
the weights just before and just after; the time-continuous methods and PCA take w(s) at every sample (and
for the step between two samples, at its middle).

Kinds: constant (one weight vector), per_primitive (one vector per primitive: steps at the boundaries),
ramp (linear from `start` at s = 0 to `end` at s = n: the kata study's beginner -> master), and
piecewise (linear between knots in s, constant beyond the first and last knot).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from morphlab.errors import ArgumentError

KINDS = ("constant", "per_primitive", "ramp", "piecewise")


def float_array(function: str, argument: str, x) -> np.ndarray:
    """x as a contiguous float array; ArgumentError naming the argument where it holds no numbers."""
    try:
        return np.ascontiguousarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ArgumentError(function, argument, f"expected an array of numbers, found {type(x).__name__}") from None


def check_weights(
    w: np.ndarray, extrapolate: bool = False, tol: float = 1e-6, function: str = "check_weights", argument: str = "w"
) -> np.ndarray:
    """Validate convex weights (..., P): sum 1 along the last axis, each in [0, 1] unless extrapolate; an
    ArgumentError names `function` and `argument` otherwise."""
    w = float_array(function, argument, w)
    if w.ndim == 0 or w.shape[-1] == 0 or not np.all(np.isfinite(w)):
        raise ArgumentError(function, argument, f"weights must be finite numbers, one per prototype, got {w!r}")
    rows = w.reshape(-1, w.shape[-1])
    off = np.flatnonzero(np.abs(rows.sum(axis=1) - 1.0) > tol)
    out = np.flatnonzero(np.any((rows < -tol) | (rows > 1 + tol), axis=1)) if not extrapolate else np.zeros(0, int)
    for bad, rule in (
        (off, "must sum to 1 (convex combination)"),
        (out, "must lie in [0, 1] (pass extrapolate=True to allow extrapolation)"),
    ):
        if len(bad):
            k = bad[0]
            which = f"weight vector {k} of {len(rows)}" if len(rows) > 1 else "weights"
            raise ArgumentError(
                function, argument, f"weights {rule}; {which} {rows[k].tolist()} sum to {rows[k].sum():.6g}"
            )
    return w


@dataclass(frozen=True, eq=False)
class Schedule:
    """A weight schedule (see module docstring); build it with constant(), per_primitive(), ramp(), piecewise()."""

    kind: str
    values: np.ndarray  # constant (1, P); per_primitive (n, P); ramp (2, P); piecewise (K, P)
    knots: np.ndarray | None = None  # piecewise: (K,) increasing primitive-clock positions
    extrapolate: bool = False  # allow weights outside [0, 1] (they must still sum to 1)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ArgumentError("Schedule", "kind", f"expected one of {', '.join(KINDS)}, found {self.kind!r}")
        where = {"constant": "w", "per_primitive": "w", "ramp": "start, end", "piecewise": "values"}[self.kind]
        v = np.atleast_2d(check_weights(self.values, bool(self.extrapolate), function=self.kind, argument=where))
        if v.ndim != 2:
            raise ArgumentError(self.kind, where, f"expected weight vectors (K, P), found shape {v.shape}")
        object.__setattr__(self, "values", v)
        if self.kind == "piecewise":
            try:
                k = np.asarray(self.knots, dtype=float)
            except (TypeError, ValueError):
                k = np.zeros(0)
            if k.shape != (len(v),) or not np.all(np.isfinite(k)) or np.any(np.diff(k) <= 0):
                raise ArgumentError(
                    "piecewise", "knots", f"expected {len(v)} increasing knots (finite positions), found {self.knots!r}"
                )
            object.__setattr__(self, "knots", k)

    @property
    def n_prototypes(self) -> int:
        return self.values.shape[1]

    def at(self, s: np.ndarray, n: int) -> np.ndarray:
        """Weights (M, P) at primitive-clock positions s (M,) for a sequence of n primitives.

        per_primitive takes the primitive that contains s (the later one exactly at a boundary).
        """
        s = np.asarray(s, dtype=float)
        if self.kind == "constant":
            return np.broadcast_to(self.values[0], s.shape + (self.n_prototypes,)).copy()
        if self.kind == "per_primitive":
            if len(self.values) != n:
                raise ArgumentError(
                    "per_primitive",
                    "w",
                    f"per-primitive schedule has {len(self.values)} weight vectors for {n} primitives",
                )
            return self.values[np.clip(np.floor(s).astype(int), 0, n - 1)]
        knots = self.knots if self.kind == "piecewise" and self.knots is not None else np.array([0.0, float(n)])
        return np.stack([np.interp(s, knots, self.values[:, p]) for p in range(self.n_prototypes)], axis=-1)

    def per_primitive_weights(self, n: int) -> np.ndarray:
        """(n, P): each primitive's weights, taken at its middle."""
        return self.at(np.arange(n) + 0.5, n)

    def boundary_weights(self, n: int) -> np.ndarray:
        """(n+1, P): weights at the boundaries; where they step (per_primitive), the mean of both sides."""
        if self.kind != "per_primitive":
            return self.at(np.arange(n + 1.0), n)
        w = self.per_primitive_weights(n)
        return 0.5 * (np.concatenate([w[:1], w]) + np.concatenate([w, w[-1:]]))


def constant(w, extrapolate: bool = False) -> Schedule:
    """The same weights throughout.

    Parameters
    ----------
    w : array_like, shape (P,)
        One weight per prototype, summing to 1 (in [0, 1] unless extrapolate).

    Examples
    --------
    >>> constant([0.25, 0.75]).at(np.array([0.0, 2.5]), 4).tolist()
    [[0.25, 0.75], [0.25, 0.75]]
    """
    w = check_weights(w, True, function="constant", argument="w")
    if w.ndim != 1:
        raise ArgumentError(
            "constant", "w", f"constant weights must be one vector (one weight per prototype), got shape {w.shape}"
        )
    return Schedule("constant", w[None], extrapolate=extrapolate)


def per_primitive(w, extrapolate: bool = False) -> Schedule:
    """One weight vector per primitive: steps at the boundaries.

    Parameters
    ----------
    w : array_like, shape (n, P)
        Row i: the weights of primitive i.

    Examples
    --------
    >>> per_primitive([[1, 0], [0, 1]]).boundary_weights(2).tolist()  # boundaries take the mean of both sides
    [[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]]
    """
    return Schedule("per_primitive", w, extrapolate=extrapolate)


def ramp(start, end, extrapolate: bool = False) -> Schedule:
    """Linear from start (s = 0) to end (s = n), the kata study's beginner -> master.

    Parameters
    ----------
    start, end : array_like, shape (P,)
        Weights at the first and the last frame.

    Examples
    --------
    >>> ramp([1, 0], [0, 1]).per_primitive_weights(4)[:, 1].tolist()  # taken at the primitives' middles
    [0.125, 0.375, 0.625, 0.875]
    """
    start = check_weights(start, True, function="ramp", argument="start")
    end = check_weights(end, True, function="ramp", argument="end")
    if start.ndim != 1 or start.shape != end.shape:
        raise ArgumentError(
            "ramp",
            "start, end",
            f"ramp start and end must be weight vectors of one length, got {start.tolist()} and {end.tolist()}",
        )
    return Schedule("ramp", np.stack([start, end]), extrapolate=extrapolate)


def piecewise(knots, values, extrapolate: bool = False) -> Schedule:
    """Linear between weight vectors at primitive-clock knots, constant beyond the first and the last.

    Parameters
    ----------
    knots : array_like, shape (K,)
        Increasing positions on the primitive clock (s = i + tau in primitive i).
    values : array_like, shape (K, P)
        The weights there.

    Examples
    --------
    >>> piecewise([0.5, 1.5], [[1, 0], [0, 1]]).at(np.array([0.0, 1.0, 2.0]), 2).tolist()
    [[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]]
    """
    return Schedule("piecewise", values, np.asarray(knots, dtype=float), extrapolate=extrapolate)
