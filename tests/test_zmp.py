"""ZMP against closed-form references: static pose, cart-table, rigid rotation about the CoM, free fall."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from morphlab.stimuli.core.derivatives import _f3db, _savgol, savgol_window, smooth_derivatives
from morphlab.stimuli.core.motion import Motion
from morphlab.stimuli.example import example_skeleton
from morphlab.stimuli.physics.body_model import body_model, body_state
from morphlab.stimuli.physics.zmp import GRAVITY, ML_AXIS, angular_momentum_rate, inertia_apply, zero_moment_point

FPS = 120.0


def posed(frames: int, seed: int = 1):
    """A non-symmetric pose of the example skeleton (random joint rotations up to ~30 degrees), held still."""
    sk = example_skeleton()
    rng = np.random.default_rng(seed)
    rv = rng.normal(0, 0.3, (sk.n_joints, 3))
    q = np.tile(Rotation.from_rotvec(rv).as_quat(), (frames, 1, 1))
    root = np.tile([0.3, 1.0, -0.2], (frames, 1))
    return sk, root, q


def com_of(model, state):
    return np.einsum("s,fsi->fi", model.masses, state.com) / model.mass


def test_static_pose_zmp_is_the_com_ground_projection():
    sk, root, q = posed(60)
    m = Motion(sk, root, q, FPS)
    model = body_model(sk)
    state = body_state(model, m)
    dyn = zero_moment_point(model, state, FPS, floor=0.05)
    com = com_of(model, state)
    np.testing.assert_allclose(dyn.zmp[:, [0, 2]], com[:, [0, 2]], atol=1e-9)
    np.testing.assert_allclose(dyn.zmp[:, 1], 0.05)
    np.testing.assert_allclose(dyn.vertical_force, model.mass * GRAVITY, rtol=1e-9)


@pytest.mark.parametrize("axis", [0, 2])
def test_cart_table_zmp_lags_the_com_by_height_times_acceleration_over_g(axis):
    sk, root, q = posed(121)
    t = np.arange(121) / FPS - 0.5
    a = 2.5  # m/s^2, constant horizontal acceleration
    root = root.copy()
    root[:, axis] += 0.4 * t + 0.5 * a * t**2
    m = Motion(sk, root, q, FPS)
    model = body_model(sk)
    state = body_state(model, m)
    floor = 0.02
    dyn = zero_moment_point(model, state, FPS, floor=floor)
    com = com_of(model, state)
    expected = com[:, axis] - (com[:, 1] - floor) * a / GRAVITY
    offset = com[:, axis] - dyn.zmp[:, axis]
    np.testing.assert_allclose(offset, com[:, axis] - expected, rtol=0.01)
    other = 2 - axis
    np.testing.assert_allclose(dyn.zmp[:, other], com[:, other], atol=1e-9)


@pytest.mark.parametrize("axis,sign", [(2, 1.0), (0, -1.0)])
def test_rigid_rotation_about_the_com_shifts_the_zmp_by_total_inertia_times_alpha(axis, sign):
    """theta = alpha t^2 / 2 about a horizontal axis through the CoM; at t = 0 (omega = 0) the ZMP moves by
    I_total alpha / (M g): +x for rotation about +Z, -z for rotation about +X (right-hand rule, Y up)."""
    sk, root, q0 = posed(1)
    model = body_model(sk)
    base = body_state(model, Motion(sk, root, q0, FPS))
    c = com_of(model, base)[0]
    n = 61
    t = (np.arange(n) - n // 2) / FPS
    alpha = 3.0
    spin = Rotation.from_rotvec(np.outer(0.5 * alpha * t**2, np.eye(3)[axis]))
    # rotate the whole body rigidly about c: root orientation and root position
    root_q = (spin * Rotation.from_quat(np.repeat(q0[:, 0], n, axis=0))).as_quat()
    q = np.repeat(q0, n, axis=0)
    q[:, 0] = root_q
    rootp = c + spin.apply(root[0] - c)
    state = body_state(model, Motion(sk, rootp, q, FPS))
    dyn = zero_moment_point(model, state, FPS, floor=0.0)
    # total inertia about the axis through c: the segments' own tensors, written out as 3x3 matrices
    # (full de Leva tensor for the trunk parts, mean transverse radius elsewhere), plus parallel-axis terms
    e = np.eye(3)[axis]
    seg = {s: k for k, s in enumerate(model.segments)}
    own = []
    for k, name in enumerate(model.segments):
        u = base.other[0, k] - base.origin[0, k]
        u /= np.linalg.norm(u)
        if name in ML_AXIS:
            left, right = ML_AXIS[name]
            b = base.origin[0, seg[right]] - base.origin[0, seg[left]]
            b -= (b @ u) * u
            b /= np.linalg.norm(b)
            a = np.cross(u, b)
            tensor = (
                model.r_sag[k] ** 2 * np.outer(a, a)
                + model.r_trans[k] ** 2 * np.outer(b, b)
                + model.r_long[k] ** 2 * np.outer(u, u)
            )
        else:
            rt2 = 0.5 * (model.r_sag[k] ** 2 + model.r_trans[k] ** 2)
            tensor = rt2 * (np.eye(3) - np.outer(u, u)) + model.r_long[k] ** 2 * np.outer(u, u)
        own.append(model.masses[k] * tensor)
    r = base.com[0] - c
    total = sum(e @ i @ e for i in own) + np.sum(model.masses * (np.sum(r * r, 1) - (r @ e) ** 2))
    shift = dyn.zmp[n // 2] - c
    target = 0 if axis == 2 else 2
    assert shift[target] == pytest.approx(sign * total * alpha / (model.mass * GRAVITY), rel=0.01)
    # without the segments' own angular momentum the shift is smaller by exactly their inertia
    flat = zero_moment_point(model, state, FPS, floor=0.0, rotation=False).zmp[n // 2] - c
    assert flat[target] == pytest.approx(
        sign * (total - sum(e @ i @ e for i in own)) * alpha / (model.mass * GRAVITY), rel=0.01
    )


def test_free_fall_has_no_zmp():
    sk, root, q = posed(60)
    t = np.arange(60) / FPS
    root = root.copy()
    root[:, 1] -= 0.5 * GRAVITY * t**2
    model = body_model(sk)
    dyn = zero_moment_point(model, body_state(model, Motion(sk, root, q, FPS)), FPS)
    assert np.all(np.isnan(dyn.zmp[:, [0, 2]]))
    np.testing.assert_allclose(dyn.vertical_force, 0.0, atol=1e-6)


def test_differentiator_is_exact_for_cubics_and_cuts_off_noise():
    t = np.arange(200) / FPS
    x = 1 + 2 * t - 3 * t**2 + 0.5 * t**3
    s, v, a = smooth_derivatives(x, FPS, 6.0)
    np.testing.assert_allclose(s, x, atol=1e-9)
    np.testing.assert_allclose(v, 2 - 6 * t + 1.5 * t**2, atol=1e-8)
    np.testing.assert_allclose(a, -6 + 3 * t, atol=1e-6)
    # a 30 Hz wiggle is removed far more than a 2 Hz movement is
    slow, fast = np.sin(2 * np.pi * 2 * t), np.sin(2 * np.pi * 30 * t)
    assert np.std(smooth_derivatives(fast, FPS, 6.0)[0][20:-20]) < 0.1 * np.std(fast)
    assert np.std(smooth_derivatives(slow, FPS, 6.0)[0][20:-20]) > 0.9 * np.std(slow)
    assert savgol_window(120.0, 6.0) > savgol_window(120.0, 12.0) >= 5


def test_savgol_equals_scipy_signal_edges_included():
    from scipy.signal import freqz, savgol_coeffs, savgol_filter

    rng = np.random.default_rng(5)
    for window in (1, 3, 5, 9, 23, 61):
        for poly in range(min(4, window)):
            for deriv, frames in ((0, window), (1, window + 11), (2, window + 11)):  # a window as long as x too
                x = rng.normal(size=(frames, 3, 2)).cumsum(axis=0)
                got = _savgol(x, window, poly, deriv, delta=0.01)
                ref = savgol_filter(x, window, poly, deriv=deriv, delta=0.01, axis=0, mode="interp")
                np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())
    # the -3 dB points behind savgol_window, against scipy's frequency response
    for half in (2, 11, 64):
        for deriv in range(3):
            w, h = freqz(savgol_coeffs(2 * half + 1, 3, deriv=deriv, use="conv"), worN=2048)
            below = np.flatnonzero(np.abs(h)[1:] / w[1:] ** deriv < 2**-0.5)
            assert _f3db(half, 3, deriv) == pytest.approx(w[1 + below[0]] / np.pi, abs=1e-12)


def test_angular_momentum_rate_has_the_gyroscopic_term_of_a_spin_about_an_oblique_axis():
    """Constant spin w about an axis that is no principal axis of the segments: H' = w x (I w) != 0, equal to
    the time derivative of I(t) w with each segment's world inertia tensor (also under angular acceleration)."""
    sk, root, q0 = posed(1)
    model = body_model(sk)
    n = 241
    t = (np.arange(n) - n // 2) / FPS
    axis = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
    for rate, alpha in ((4.0, 0.0), (2.0, 6.0)):  # rad/s, rad/s^2
        spin = Rotation.from_rotvec(np.outer(rate * t + 0.5 * alpha * t**2, axis))
        q = np.repeat(q0, n, axis=0)
        q[:, 0] = (spin * Rotation.from_quat(np.repeat(q0[:, 0], n, axis=0))).as_quat()
        state = body_state(model, Motion(sk, spin.apply(root[0]), q, FPS))
        w = np.repeat(np.outer(rate + alpha * t, axis)[:, None], len(model.segments), axis=1)
        reference = np.gradient(inertia_apply(model, state, w), 1 / FPS, axis=0)  # d/dt (I w), exact w
        got = angular_momentum_rate(model, state, FPS)
        inner = slice(40, -40)  # away from the filter's edge fits
        assert np.abs(reference[inner]).max() > 0.5  # N m: the term is not negligible
        np.testing.assert_allclose(got[inner], reference[inner], atol=0.02 * np.abs(reference[inner]).max())


@pytest.mark.parametrize("order", [0, 1, 2])
def test_each_derivative_order_has_its_cut_off_at_the_requested_frequency(order):
    # a sinusoid's k-th derivative, relative to the exact one: kept well below the cut-off, halved above it
    t = np.arange(1200) / FPS
    inner = slice(100, -100)
    for f, lo, hi in ((2.0, 0.9, 1.01), (6.0, 0.5, 0.75), (12.0, 0.0, 0.35)):
        x = np.sin(2 * np.pi * f * t)
        exact = (2 * np.pi * f) ** order * np.sin(2 * np.pi * f * t + order * np.pi / 2)
        gain = np.std(smooth_derivatives(x, FPS, 6.0, orders=(order,))[0][inner]) / np.std(exact[inner])
        assert lo <= gain <= hi, (f, gain)
