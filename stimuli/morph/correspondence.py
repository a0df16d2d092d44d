"""Space-time correspondence (paper eq. 1-4): x_p(t) = x_r(t + T_p(t)) + X_p(t), found by dynamic programming.

Both trajectories are sampled on one grid of N steps (a normalised movement primitive, 200 steps in the
morph). Units: t runs over the segment, 0 at its start and 1 at its end, so the time shift T is a fraction
of the segment's duration, and x has the units of the trajectory view (metres, radians).

The cost is eq. 2, E = ∫ |X_p(t)|²_w + λ T_p(t)² dt, with |.|_w a per-dimension weighted norm. Unlike
classic DTW, λ penalises the absolute time shift, not the local slope of the warp. The default λ = 1 rad²:
shifting a sample by 10 % of the segment costs as much as a residual of 0.1 rad (or 0.1 m) in one dimension.

The warp t + T(t) is strictly monotone with bounded slope: the DP places the reference on a grid refined
`substeps` times, and each prototype step advances it by 1 to max_slope * substeps sub-steps, so the slope lies
in [1/substeps, max_slope] and T' > -1 always holds. The DP warp is then smoothed by a Gaussian, with
point-symmetric extension at both ends: this keeps the end points pinned (T = 0 at the segment
boundaries) and keeps the warp monotone, because a non-negative kernel preserves monotonicity. X_p is the
residual against the smoothed warp, so x_r(t + T_p(t)) + X_p(t) gives x_p back exactly.

Anchors (pairs of a prototype sample and a reference position, e.g. matched foot-contact events, see
morph.contacts) restrict the DP to paths through them: the band of reachable cells is cut at each anchor,
so the optimum among those paths is still exact. Smoothing then moves an anchor by at most a fraction of a
sample where the warp bends there.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numba
import numpy as np

from morphlab.errors import ArgumentError
from morphlab.stimuli.morph.defaults import (
    DEFAULT_ITERATIONS,
    DEFAULT_LAMBDA,
    DEFAULT_MAX_SLOPE,
    DEFAULT_SMOOTH,
    DEFAULT_SUBSTEPS,
)
from morphlab.stimuli.morph.schedule import check_weights, float_array


@dataclass(frozen=True, eq=False)
class Correspondence:
    """One prototype against a reference on an N-sample grid.

    warp: (N,) position t + T(t) in the reference, in samples; strictly increasing, warp[0] = 0,
          warp[-1] = N - 1.
    X:    (N, d) spatial displacement, the residual x_p(t) - x_r(t + T(t)).
    """

    warp: np.ndarray
    X: np.ndarray

    @property
    def T(self) -> np.ndarray:
        """Temporal displacement in samples (divide by N - 1 for fractions of the segment)."""
        return self.warp - np.arange(len(self.warp))


def sample(x: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Linear interpolation of x (N, d) at fractional sample positions pos (M,), clamped to the ends."""
    return _sample(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(pos, dtype=float))


@numba.njit(cache=True, nogil=True)
def _sample(x, pos):
    n, d = x.shape
    out = np.empty((len(pos), d))
    for r in range(len(pos)):
        p = min(max(pos[r], 0.0), n - 1.0)
        i = min(int(p), n - 2) if n > 1 else 0
        u = p - i
        for c in range(d):
            out[r, c] = x[i, c] if u == 0.0 else (1.0 - u) * x[i, c] + u * x[i + 1, c]
    return out


def correspond(
    x_p: np.ndarray,
    x_r: np.ndarray,
    *,
    lam: float = DEFAULT_LAMBDA,
    weights: np.ndarray | None = None,
    substeps: int = DEFAULT_SUBSTEPS,
    max_slope: float = DEFAULT_MAX_SLOPE,
    smooth: float = DEFAULT_SMOOTH,
    anchors: np.ndarray | None = None,
) -> Correspondence:
    """Correspondence of prototype x_p to reference x_r minimising eq. 2 (see the module docstring).

    Parameters
    ----------
    x_p, x_r : ndarray, shape (N, d)
        Prototype and reference on one grid of N samples.
    lam : float
        Time-shift penalty λ >= 0, in [x]² per segment duration².
    weights : ndarray, shape (d,), optional
        Non-negative per-dimension weights of |X|² (default 1).
    substeps, max_slope : int, float
        DP reference-grid refinement and largest local slope of the warp.
    smooth : float
        Gaussian smoothing sigma of the warp as a fraction of the segment (0 = the raw DP warp), so the warp
        does not depend on N.
    anchors : ndarray, shape (K, 2), optional
        Pairs (prototype sample, reference sample position) the warp must pass through; pairs that no
        monotone warp within the slope limits can join are dropped (later ones first).

    Returns
    -------
    Correspondence
        warp (N,) and residual X (N, d).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 1.0, 101)
    >>> ref = np.sin(2 * np.pi * t)[:, None]
    >>> late = np.sin(2 * np.pi * (t - 0.05 * np.sin(np.pi * t)))[:, None]  # the same shape, shifted in time
    >>> c = correspond(late, ref, lam=0.0, smooth=0.0)
    >>> bool(c.T[50] < -3)  # sample 50 of the late copy corresponds to about sample 45 of the reference
    True
    >>> bool(np.abs(c.X).max() < 0.05)
    True
    """
    x_p, x_r = float_array("correspond", "x_p", x_p), float_array("correspond", "x_r", x_r)
    if x_p.ndim != 2 or x_p.shape != x_r.shape or len(x_p) < 2:
        raise ArgumentError(
            "correspond",
            "x_p, x_r",
            f"correspondence needs two trajectories of one shape (N >= 2, d); got {x_p.shape} "
            f"and {x_r.shape} (resample both to the same number of steps first)",
        )
    if isinstance(lam, bool) or not isinstance(lam, (int, float, np.integer, np.floating)) or not lam >= 0:
        raise ArgumentError("correspond", "lam", f"expected a number >= 0, found {lam!r}")
    d = x_p.shape[1]
    w = np.ones(d) if weights is None else float_array("correspond", "weights", weights)
    if w.shape != (d,) or not np.all(w >= 0) or not np.all(np.isfinite(w)):
        raise ArgumentError("correspond", "weights", f"expected {d} finite non-negative numbers, found {w!r}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ArgumentError("correspond", "substeps", f"expected an integer >= 1, found {substeps!r}")
    if isinstance(max_slope, bool) or not isinstance(max_slope, (int, float, np.integer, np.floating)):
        raise ArgumentError("correspond", "max_slope", f"expected a number, found {max_slope!r}")
    k = int(substeps)
    steps = int(round(max_slope * k))
    if steps < k or steps > 127:
        raise ArgumentError(
            "correspond", "max_slope", f"expected 1 <= max_slope <= 127 / substeps ({127 / k:g}), found {max_slope!r}"
        )
    if isinstance(smooth, bool) or not isinstance(smooth, (int, float, np.integer, np.floating)) or not smooth >= 0:
        raise ArgumentError("correspond", "smooth", f"expected a number >= 0, found {smooth!r}")
    if anchors is not None:
        anchors = float_array("correspond", "anchors", anchors)
        if anchors.ndim != 2 or anchors.shape[1] != 2:
            raise ArgumentError("correspond", "anchors", f"expected (K, 2) sample pairs, found shape {anchors.shape}")
    a, b, norms = _centred(x_p, x_r, np.sqrt(w))
    lo, hi = band(len(x_p), k, steps, anchors)
    warp = _dp_path(a @ b.T, norms, float(lam), k, steps, lo, hi) / k
    if smooth > 0:
        warp = smooth_warp(warp, smooth * (len(warp) - 1))
    return Correspondence(warp, x_p - _sample(x_r, warp))


def band(n: int, k: int, steps: int, anchors: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest refined-grid cell (n,) each DP row may use: reachable from the previous anchor and
    able to reach the next (start and end are anchors), with increments of 1 .. steps cells per row."""
    last = k * (n - 1)
    pts = [(0, 0)]
    if anchors is not None and len(anchors):
        a = np.asarray(anchors, dtype=float).reshape(-1, 2)
        for i, m in a[np.argsort(a[:, 0])]:
            i, m = int(round(i)), int(round(m * k))
            pi, pm = pts[-1]
            if 0 < i < n - 1 and i > pi and i - pi <= m - pm <= steps * (i - pi):
                if (n - 1 - i) <= last - m <= steps * (n - 1 - i):  # the end stays reachable
                    pts.append((i, m))
    pts.append((n - 1, last))
    ia, ma = np.array(pts).T
    rows = np.arange(n)
    nxt = np.searchsorted(ia, rows)  # first anchor at or after each row
    prv = np.searchsorted(ia, rows, side="right") - 1  # last anchor at or before
    lo = np.maximum(ma[prv] + (rows - ia[prv]), ma[nxt] - (ia[nxt] - rows) * steps)
    hi = np.minimum(ma[prv] + (rows - ia[prv]) * steps, ma[nxt] - (ia[nxt] - rows))
    return lo.astype(np.int64), hi.astype(np.int64)


@numba.njit(cache=True, nogil=True)
def _centred(x_p, x_r, sw):
    """Both trajectories scaled by the root weights and centred on x_p's mean (which keeps the expansion
    |a - b|² = |a|² + |b|² - 2 a.b clear of cancellation), and the norms the DP needs: |a_i|², |b_i|², b_i.b_(i+1)."""
    n, d = x_p.shape
    mu = np.zeros(d)
    for i in range(n):
        for c in range(d):
            mu[c] += x_p[i, c]
    for c in range(d):
        mu[c] /= n
    a = np.empty((n, d))
    b = np.empty((n, d))
    norms = np.zeros((3, n))
    for i in range(n):
        sa = 0.0
        sb = 0.0
        for c in range(d):
            u = (x_p[i, c] - mu[c]) * sw[c]
            v = (x_r[i, c] - mu[c]) * sw[c]
            a[i, c] = u
            b[i, c] = v
            sa += u * u
            sb += v * v
        norms[0, i] = sa
        norms[1, i] = sb
    for i in range(n - 1):
        s = 0.0
        for c in range(d):
            s += b[i, c] * b[i + 1, c]
        norms[2, i] = s
    return a, b, norms


@numba.njit(cache=True, nogil=True)
def _dp_path(g, norms, lam, k, steps, lo_rows, hi_rows):
    """Minimal-cost path m(0) = 0 .. m(N-1) = M-1 on the k-times refined reference grid, increments 1..steps,
    within the band lo_rows .. hi_rows of each row (band()).

    The cost |X|² + lam T² of cell (i, m) comes from the BLAS product g = a b^T: the reference between samples
    is linear, b(j + u) = (1-u) b_j + u b_(j+1), so its dot products are the same blend of g's columns and its
    squared norms follow from those of neighbouring samples (norms: |a_i|², |b_i|², b_i.b_(i+1)). Rows are
    filled only inside the band of cells a path can use; the minimum over the `steps` predecessors is built
    from pairwise minima, and the path is read back from the accumulated costs. Returns m (N,) as float.
    """
    n = g.shape[0]
    na, bb, nxt = norms[0], norms[1], norms[2]
    m = k * (n - 1) + 1
    last = m - 1
    off = steps  # inf-padded columns left of cell 0
    frac = np.zeros(m + off)
    base = np.zeros(m + off, np.int64)
    shift = np.zeros(m + off)
    nb = np.zeros(m + off)
    for j in range(m):
        q = min(j // k, n - 2)
        u = j / k - q
        base[j + off] = q
        frac[j + off] = u
        shift[j + off] = j / k
        nb[j + off] = (1 - u) * (1 - u) * bb[q] + 2 * u * (1 - u) * nxt[q] + u * u * bb[q + 1]
    scale = lam / ((n - 1.0) * (n - 1.0))
    acc = np.empty((n, m + off))
    acc[0, :] = np.inf
    acc[0, off] = max(na[0] + nb[off] - 2.0 * g[0, 0], 0.0)
    pair = np.full(m + off, np.inf)
    half = steps // 2
    for i in range(1, n):
        lo = lo_rows[i] + off
        hi = hi_rows[i] + off
        gi, prev, cur = g[i], acc[i - 1], acc[i]
        for j in range(max(lo - 2 * (half - 1), 2), hi + 1):
            x, y = prev[j - 1], prev[j - 2]
            pair[j] = x if x < y else y
        if steps == 4:  # the default (substeps 2, max_slope 2), spelt out: faster
            for j in range(lo, hi + 1):
                x, y = pair[j], pair[j - 2]
                cur[j] = x if x < y else y
        else:
            for j in range(lo, hi + 1):
                best = pair[j]
                for t in range(1, half):
                    v = pair[j - 2 * t]
                    best = v if v < best else best
                if steps % 2 == 1:
                    v = prev[j - steps]
                    best = v if v < best else best
                cur[j] = best
        nai = na[i]
        for j in range(lo, hi + 1):
            u = frac[j]
            q = base[j]
            c = nai + nb[j] - 2.0 * ((1.0 - u) * gi[q] + u * gi[q + 1])
            t = shift[j] - i
            cur[j] += (c if c > 0.0 else 0.0) + scale * t * t
        for j in range(lo - off, lo):  # the next row reads up to `steps` cells either side
            cur[j] = np.inf
        for j in range(hi + 1, min(m + off, hi + steps + 1)):
            cur[j] = np.inf
    path = np.empty(n)
    j = last + off
    path[n - 1] = last
    for i in range(n - 1, 0, -1):
        best = np.inf
        arg = 1
        for s in range(1, steps + 1):
            if acc[i - 1, j - s] < best:
                best = acc[i - 1, j - s]
                arg = s
        j -= arg
        path[i - 1] = j - off
    return path


def smooth_warp(warp: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing of a monotone warp with fixed ends (point-symmetric extension at both ends)."""
    n = len(warp)
    r = min(int(np.ceil(4.0 * sigma)), n - 1)
    if r < 1:
        return warp.copy()
    x = np.arange(-r, r + 1)
    kernel = np.exp(-0.5 * (x / sigma) ** 2)
    out = _smooth(np.ascontiguousarray(warp, dtype=float), kernel / kernel.sum())
    out[0], out[-1] = warp[0], warp[-1]  # exact in theory; drop the rounding
    return out


@numba.njit(cache=True, nogil=True)
def _smooth(warp, kernel):
    n = len(warp)
    r = len(kernel) // 2
    out = np.empty(n)
    for i in range(n):
        s = 0.0
        for t in range(-r, r + 1):
            j = i + t
            if j < 0:  # point reflection about (0, warp[0])
                v = 2.0 * warp[0] - warp[-j]
            elif j > n - 1:  # and about (n-1, warp[n-1])
                v = 2.0 * warp[n - 1] - warp[2 * (n - 1) - j]
            else:
                v = warp[j]
            s += kernel[t + r] * v
        out[i] = s
    return out


def blend_correspondences(
    x_r: np.ndarray, corrs: Sequence[Correspondence], w: np.ndarray, extrapolate: bool = False
) -> np.ndarray:
    """Eq. 3-4 with constant weights w (P,): x(t) = x_r(t + Σ w_p T_p(t)) + Σ w_p X_p(t)."""
    w = check_weights(w, extrapolate, function="blend_correspondences", argument="w")
    if len(w) != len(corrs):
        raise ArgumentError("blend_correspondences", "w", f"{len(w)} weights for {len(corrs)} prototypes")
    warp = np.tensordot(w, np.stack([c.warp for c in corrs]), axes=1)
    if np.any(np.diff(warp) <= 0):
        raise ArgumentError(
            "blend_correspondences", "w", "the combined time warp is not monotone (extrapolation too far)"
        )
    return sample(x_r, warp) + np.tensordot(w, np.stack([c.X for c in corrs]), axes=1)


def average_reference(
    segments: Sequence[np.ndarray],
    *,
    iterations: int = DEFAULT_ITERATIONS,
    anchors: Callable[[int, np.ndarray], np.ndarray | None] | None = None,
    **options,
) -> tuple[np.ndarray, list[Correspondence]]:
    """Reference as the space-time average of all segments (each (N, d)), refined iteratively.

    Starts from the plain mean. Each iteration corresponds every segment to the current reference, maps each
    segment onto the reference's time axis (through its inverse warp) and averages them there, and places
    that average at the mean of the segments' times. The average is built from the segments afresh each
    time; re-warping the previous reference instead (eq. 4 with equal weights) would copy its sample-scale
    detail, such as single-frame capture glitches, to several times at once and amplify it from one iteration
    to the next. anchors(k, reference) gives segment k's anchors against a reference (correspond()), so that
    matched events stay matched in every iteration and the average keeps them at their mean time; options
    are correspond()'s keywords. Returns the reference and the correspondences to it.
    """
    segs = [np.ascontiguousarray(s, dtype=float) for s in segments]
    grid = np.arange(len(segs[0]), dtype=float)

    def corr(k, ref):
        return correspond(segs[k], ref, anchors=None if anchors is None else anchors(k, ref), **options)

    ref = np.mean(segs, axis=0)
    for _ in range(iterations):
        inverse = [np.interp(grid, corr(k, ref).warp, grid) for k in range(len(segs))]
        aligned = np.mean([_sample(s, t) for s, t in zip(segs, inverse, strict=True)], axis=0)
        ref = _sample(aligned, np.interp(grid, np.mean(inverse, axis=0), grid))
    return ref, [corr(k, ref) for k in range(len(segs))]
