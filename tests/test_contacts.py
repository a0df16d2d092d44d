"""Foot contacts, hysteresis, floor tracking, support polygon distance (against scipy.spatial), moving average."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import ConvexHull, Delaunay

from morphlab.stimuli.physics.contacts import (
    HEIGHT_ON,
    detect_contacts,
    hysteresis,
    moving_average,
    polygon_distance,
    sole_outline,
    support_distance,
)

FPS = 100.0


def feet(frames: int, left=(0.1, 0.0), right=(-0.1, 0.0), height=0.0) -> np.ndarray:
    """(F, 2, 3, 3) flat feet along +Z: heel at z, ball at z + 0.18, toe at z + 0.25 (x, z per foot)."""
    pts = np.zeros((frames, 2, 3, 3))
    for k, (x, z) in enumerate((left, right)):
        pts[:, k, :, 0] = x
        pts[:, k, :, 2] = z + np.array([0.0, 0.18, 0.25])
    pts[..., 1] = height
    return pts


def test_hysteresis_switches_on_and_off_and_holds_between():
    on = np.array([0, 1, 0, 0, 0, 0, 1, 0], bool)
    off = np.array([1, 0, 0, 1, 0, 0, 0, 0], bool)
    np.testing.assert_array_equal(hysteresis(on, off), [0, 1, 1, 0, 0, 0, 1, 1])
    assert not hysteresis(np.zeros(3, bool), np.zeros(3, bool)).any()  # starts off


def test_standing_feet_are_in_contact_and_a_jump_is_flight():
    pts = feet(300)
    t = np.arange(300) / FPS
    hop = (t > 1.0) & (t < 1.6)
    pts[hop, :, :, 1] += 0.3 * np.sin(np.pi * (t[hop] - 1.0) / 0.6)[:, None, None]
    c = detect_contacts(pts, FPS)
    assert c.in_contact[t < 0.9].all() and c.in_contact[t > 1.8].all()
    assert c.flight[(t > 1.1) & (t < 1.5)].all()
    assert not c.flight[t < 0.9].any()
    np.testing.assert_allclose(c.floor[t < 0.8], 0.0, atol=1e-9)


def test_floor_follows_a_drifting_recording_where_a_fixed_floor_loses_the_feet():
    # the Hachaj kata sink and rise by up to 10 cm within seconds while standing (../shared/mocap/SOURCES.md)
    t = np.arange(1000) / FPS
    pts = feet(1000, height=0.0)
    pts[..., 1] += (0.1 * t / t[-1])[:, None, None]
    tracked = detect_contacts(pts, FPS)
    assert tracked.in_contact.all()
    np.testing.assert_allclose(tracked.floor, pts[:, 0, 0, 1], atol=0.005)
    fixed = detect_contacts(pts, FPS, floor=0.0)
    assert not fixed.in_contact[-100:].any()


def test_raised_still_foot_is_not_in_contact_and_rest_height_of_a_toe_joint_is_allowed():
    pts = feet(200)
    pts[:, 1, :, 1] += 2 * HEIGHT_ON  # right foot held up, still
    pts[:, 0, 1, 1] += 0.03  # left ball is a joint 3 cm above the sole
    c = detect_contacts(pts, FPS)
    assert c.in_contact[:, 0].all()
    assert not c.in_contact[:, 1].any()


def _hull_distance_reference(q, pts):
    """Distance outside the convex hull by scipy.spatial (hull edges; Delaunay for inside)."""
    if len(pts) >= 3 and np.linalg.matrix_rank(pts[1:] - pts[0]) == 2:
        if Delaunay(pts).find_simplex(q) >= 0:
            return 0.0
        hull = ConvexHull(pts)
        edges = [pts[s] for s in hull.simplices]
    else:
        order = np.argsort(pts[:, 0] + 1e-3 * pts[:, 1])
        edges = [pts[[order[0], order[-1]]]]
    best = np.inf
    for a, b in edges:
        ab = b - a
        t = np.clip(np.dot(q - a, ab) / max(np.dot(ab, ab), 1e-18), 0, 1)
        best = min(best, np.linalg.norm(q - (a + t * ab)))
    return best


def test_polygon_distance_matches_scipy_convex_hull():
    rng = np.random.default_rng(3)
    f, p = 400, 6
    pts = rng.uniform(-0.3, 0.3, (f, p, 2))
    mask = rng.random((f, p)) < 0.6
    mask[0] = [True, False, False, False, False, False]  # a single point
    mask[1] = [True, True, False, False, False, False]  # a segment
    q = rng.uniform(-0.5, 0.5, (f, 2))
    q[2] = pts[2, mask[2]].mean(axis=0) if mask[2].any() else q[2]
    got = polygon_distance(q, pts, mask)
    for i in range(f):
        if not mask[i].any():
            assert np.isnan(got[i])
            continue
        assert got[i] == pytest.approx(_hull_distance_reference(q[i], pts[i, mask[i]]), abs=1e-9)
    assert (got == 0).sum() > 20  # the sample covers inside points too


def test_support_distance_uses_the_soles_breadth():
    pts = feet(1, left=(0.0, 0.0), right=(0.0, 5.0))  # right foot far away: not a double support polygon
    c = detect_contacts(np.repeat(pts, 20, axis=0), FPS)
    sole = sole_outline(c.points)[0, 0]  # left foot (3 points, 2 sides, x/z)
    half_ball = np.abs(sole[1, :, 0]).max()
    assert half_ball == pytest.approx(0.18 * 0.25)  # 0.18 foot lengths either side of the ball
    zmp = np.zeros((20, 3))
    zmp[:, 0] = half_ball - 0.001  # just inside the sole at the ball
    zmp[:, 2] = 0.18
    assert np.all(support_distance(zmp, c) == 0)
    zmp[:, 0] = half_ball + 0.05
    np.testing.assert_allclose(support_distance(zmp, c), 0.05, atol=1e-9)


def test_moving_average_matches_pandas_and_skips_nan():
    rng = np.random.default_rng(0)
    x = rng.normal(size=300)
    x[rng.random(300) < 0.2] = np.nan
    x[100:180] = np.nan  # a gap longer than the window
    ref = pd.Series(x).rolling(61, center=True, min_periods=1).mean().to_numpy()
    np.testing.assert_allclose(moving_average(x, 61), ref, atol=1e-12, equal_nan=True)
    assert np.isnan(moving_average(x, 61)[140])
