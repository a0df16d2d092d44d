import itertools

import numpy as np
import pytest

from morphlab.stimuli.morph.correspondence import (
    average_reference,
    blend_correspondences,
    correspond,
    sample,
    smooth_warp,
)
from morphlab.stimuli.morph.schedule import check_weights


def smooth_signal(n=200, d=12, seed=0):
    """Smooth random trajectory (N, d): a few sinusoids per dimension over the segment."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n)[:, None, None]
    f = rng.uniform(0.5, 3.0, (1, d, 3))
    ph = rng.uniform(0, 2 * np.pi, (1, d, 3))
    a = rng.uniform(0.1, 0.6, (1, d, 3))
    return (a * np.sin(2 * np.pi * f * t + ph)).sum(-1)


def known_warp(n=200, amp=15.0):
    """A smooth, strictly monotone warp of 0..n-1 onto itself with fixed ends, shifting up to amp samples."""
    t = np.arange(n, dtype=float)
    return t + amp * np.sin(np.pi * t / (n - 1)) * np.sin(2 * np.pi * t / (n - 1) + 0.7)


def test_recovers_a_known_time_warp_within_two_frames():
    x_r = smooth_signal()
    phi = known_warp()
    assert np.all(np.diff(phi) > 0)
    x_p = sample(x_r, phi)  # x_p(t) = x_r(t + T(t)) with t + T(t) = phi(t)
    c = correspond(x_p, x_r)
    assert np.max(np.abs(c.warp - phi)) < 2.0
    assert np.max(np.abs(c.T - (phi - np.arange(len(phi))))) < 2.0


@pytest.mark.parametrize("lam", [0.0, 1.0, 100.0])
@pytest.mark.parametrize("seed", [1, 2])
def test_warp_is_strictly_monotone_with_bounded_slope_and_fixed_ends(lam, seed):
    a, b = smooth_signal(seed=seed), smooth_signal(seed=seed + 10)
    c = correspond(a, b, lam=lam)
    slope = np.diff(c.warp)
    assert slope.min() >= 0.5 - 1e-9 and slope.max() <= 2.0 + 1e-9  # T' > -1 with margin
    assert c.warp[0] == 0.0 and c.warp[-1] == len(a) - 1
    # eq. 1 holds exactly with the residual displacement
    np.testing.assert_allclose(sample(b, c.warp) + c.X, a, atol=1e-12)


def test_larger_lambda_means_smaller_time_shifts():
    a, b = smooth_signal(seed=3), smooth_signal(seed=4)
    shifts = [np.mean(np.abs(correspond(a, b, lam=lam).T)) for lam in (0.0, 1.0, 30.0, 1e6)]
    assert shifts[0] > 0.5
    assert all(s1 >= s2 - 1e-9 for s1, s2 in zip(shifts[:-1], shifts[1:], strict=True))
    assert shifts[-1] < 1e-9  # a huge penalty on T leaves no warp at all


def test_identical_trajectories_correspond_without_displacement():
    x = smooth_signal(seed=5)
    c = correspond(x, x)
    np.testing.assert_allclose(c.warp, np.arange(len(x)))
    np.testing.assert_allclose(c.X, 0.0, atol=1e-12)


def _brute_force(x_p, x_r, lam, k, steps):
    """Cost of every admissible path on the refined grid, by enumeration (reference for the DP)."""
    n = len(x_p)
    fine = sample(x_r, np.arange(k * (n - 1) + 1) / k)
    best, best_path = np.inf, None
    for incs in itertools.product(range(1, steps + 1), repeat=n - 1):
        m = np.concatenate([[0], np.cumsum(incs)])
        if m[-1] != k * (n - 1):
            continue
        cost = np.sum((x_p - fine[m]) ** 2) + lam * np.sum(((m / k - np.arange(n)) / (n - 1)) ** 2)
        if cost < best:
            best, best_path = cost, m / k
    return best, best_path


@pytest.mark.parametrize("lam", [0.0, 0.5, 5.0])
def test_dynamic_programme_finds_the_minimal_cost_path(lam):
    rng = np.random.default_rng(7)
    x_p, x_r = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    cost, path = _brute_force(x_p, x_r, lam, 2, 4)
    c = correspond(x_p, x_r, lam=lam, smooth=0)
    fine_cost = np.sum(c.X**2) + lam * np.sum((c.T / 5) ** 2)
    assert fine_cost == pytest.approx(cost, rel=1e-9)
    np.testing.assert_allclose(c.warp, path)


def test_per_dimension_weights_ignore_zero_weighted_dimensions():
    x_r = smooth_signal(d=4, seed=8)
    phi = known_warp(amp=10)
    x_p = sample(x_r, phi)
    x_p[:, 3] = np.random.default_rng(0).normal(size=len(x_p))  # noise in dimension 3 only
    c = correspond(x_p, x_r, weights=np.array([1.0, 1.0, 1.0, 0.0]))
    assert np.max(np.abs(c.warp - phi)) < 2.0


def test_smoothing_keeps_monotonicity_and_end_points():
    raw = np.concatenate([[0.0], np.cumsum(np.random.default_rng(1).choice([0.5, 1.0, 1.5, 2.0], 99))])
    raw *= 99 / raw[-1]
    s = smooth_warp(raw, 3.0)
    assert s[0] == pytest.approx(0.0, abs=1e-12) and s[-1] == pytest.approx(99.0)
    assert np.all(np.diff(s) > 0)


def test_weights_must_be_convex_unless_extrapolating():
    with pytest.raises(ValueError, match="sum to 1"):
        check_weights([0.5, 0.6])
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        check_weights([1.5, -0.5])
    np.testing.assert_allclose(check_weights([1.5, -0.5], extrapolate=True), [1.5, -0.5])


def test_combination_interpolates_between_two_warped_copies():
    base = smooth_signal(seed=9)
    phi = known_warp(amp=12)
    a, b = base, sample(base, phi)
    ref, corrs = average_reference([a, b])
    # the space-time average sits half way in time: the two shifts are opposite
    assert np.max(np.abs(corrs[0].T + corrs[1].T)) < 2.0
    np.testing.assert_allclose(blend_correspondences(ref, corrs, [1.0, 0.0]), a, atol=1e-12)
    np.testing.assert_allclose(blend_correspondences(ref, corrs, [0.0, 1.0]), b, atol=1e-12)
    half = blend_correspondences(ref, corrs, [0.5, 0.5])
    halfway = sample(base, 0.5 * (np.arange(len(phi)) + phi))  # base warped half as far
    assert np.max(np.abs(half - halfway)) < 0.05 * np.max(np.abs(base))


def test_bad_shapes_are_rejected_with_a_clear_message():
    with pytest.raises(ValueError, match="same number of steps"):
        correspond(np.zeros((10, 2)), np.zeros((12, 2)))
    with pytest.raises(ValueError, match="weights"):
        correspond(np.zeros((10, 2)), np.zeros((10, 2)), weights=np.array([1.0, -1.0]))
