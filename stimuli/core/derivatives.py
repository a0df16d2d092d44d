"""Smoothing differentiator for sampled trajectories: Savitzky-Golay with a cut-off frequency.

Raw second differences of 100-120 Hz motion capture amplify marker noise by (2 * fps)^2; ZMP, contact speeds
and jerk need derivatives that are smooth but unbiased for slow movement. A cubic Savitzky-Golay filter is
exact for polynomials up to degree 3 (so constant velocity and constant acceleration pass unchanged, edges
included, with mode='interp'), and its window is chosen per derivative order from the requested cut-off: the
smallest window whose response, relative to the ideal k-th derivative (j w)^k, has fallen to -3 dB at
cutoff_hz (computed from the filter coefficients). One window for all orders would not do: the window whose
smoothing (k = 0) has its -3 dB point at 6 Hz (23 frames at 120 Hz) passes only 79 % of a 3 Hz acceleration
and has its acceleration cut-off at 3.6 Hz; per order, position, velocity and acceleration share one
bandwidth (at 120 Hz and 6 Hz: 23, 27 and 15 frames), as after a low-pass filter and exact differentiation.

The filter is written out here (least squares over each window; the edges as scipy.signal.savgol_filter's
mode='interp') rather than taken from scipy.signal, whose import costs 0.7 s (it loads scipy.stats): a third
of a render worker's start-up (render/build.py). Tests check it against scipy.signal.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from morphlab.errors import ArgumentError

POLYORDER = 3
# Windows up to this half-length are searched exactly; beyond it the -3 dB point of a Savitzky-Golay filter
# falls as 1/window (the filter's shape converges), so longer windows follow from the last one in O(1) time
# instead of a search whose steps and cost grow with the frame rate (a 1 MHz Frame Time took minutes).
_EXACT_HALF = 64


def _fit(half: int, polyorder: int, deriv: int) -> tuple[np.ndarray, np.ndarray]:
    """Least squares over a window of 2 * half + 1 samples: (polyorder + 1, window) polynomial coefficients of
    the samples, and (window, polyorder + 1) the deriv-th derivative (per sample^deriv) of each power at each
    sample. Their product is the derivative of the fitted polynomial; its middle row, the filter."""
    t = np.arange(-half, half + 1, dtype=float)
    powers = np.arange(polyorder + 1)
    fit = np.linalg.pinv(t[:, None] ** powers)
    lowered = np.maximum(powers - deriv, 0)
    falling = np.array([math.perm(p, deriv) for p in powers], dtype=float)  # p! / (p - deriv)!, 0 for p < deriv
    return fit, falling * t[:, None] ** lowered


def _savgol(x: np.ndarray, window: int, polyorder: int, deriv: int = 0, delta: float = 1.0) -> np.ndarray:
    """Savitzky-Golay filter (or deriv-th derivative, per delta^deriv) along axis 0 of x, the first and last
    window // 2 samples from the polynomial fitted to the first and last window (scipy's mode='interp').
    window: odd, <= len(x); polyorder < window."""
    half = window // 2
    fit, slope = _fit(half, polyorder, deriv)
    flat = x.reshape(len(x), -1)
    out = np.empty_like(flat, dtype=float)
    out[half : len(x) - half] = sliding_window_view(flat, window, axis=0) @ (slope[half] @ fit)
    out[:half] = slope[:half] @ (fit @ flat[:window])
    out[len(x) - half :] = slope[half + 1 :] @ (fit @ flat[len(x) - window :])
    return (out / delta**deriv).reshape(x.shape)


def _f3db(half: int, polyorder: int, deriv: int, points: int = 2048) -> float:
    """-3 dB point, as a fraction of the Nyquist frequency, of the k-th derivative filter against (j w)^k."""
    fit, slope = _fit(half, polyorder, deriv)
    h = np.fft.rfft(slope[half] @ fit, 2 * points)[:points]  # the response at w = pi * k / points
    w = np.pi * np.arange(points) / points
    ratio = np.abs(h)[1:] / w[1:] ** deriv  # against |(j w)^k|, per sample^k
    low = np.flatnonzero(ratio < 2**-0.5)
    return w[1 + low[0]] / np.pi if len(low) else 1.0


@lru_cache(maxsize=16)
def _table(polyorder: int, deriv: int) -> tuple[tuple[float, ...], float]:
    """-3 dB points of the windows half = polyorder // 2 + 1 .. _EXACT_HALF, and window * -3 dB point of the
    longest (on a finer grid), the constant of the 1/window law beyond."""
    first = polyorder // 2 + 1
    exact = tuple(_f3db(half, polyorder, deriv) for half in range(first, _EXACT_HALF + 1))
    return exact, (2 * _EXACT_HALF + 1) * _f3db(_EXACT_HALF, polyorder, deriv, points=32768)


@lru_cache(maxsize=64)
def savgol_window(fps: float, cutoff_hz: float, deriv: int = 0, polyorder: int = POLYORDER) -> int:
    """Odd window length (frames) whose Savitzky-Golay k-th derivative (k = deriv), relative to the ideal
    derivative, has its -3 dB point at or below cutoff_hz. Constant time for any rate."""
    if not (math.isfinite(fps) and fps > 0):
        raise ArgumentError("savgol_window", "fps", f"expected a positive finite rate in Hz, found {fps!r}")
    if not (math.isfinite(cutoff_hz) and cutoff_hz > 0):
        raise ArgumentError("savgol_window", "cutoff_hz", f"expected a positive cut-off in Hz, found {cutoff_hz!r}")
    target = min(cutoff_hz / (0.5 * fps), 1.0)  # fraction of the Nyquist frequency
    exact, constant = _table(polyorder, deriv)
    first = polyorder // 2 + 1
    for k, f3db in enumerate(exact):
        if f3db <= target:
            return 2 * (first + k) + 1
    return 2 * math.ceil((constant / target - 1) / 2) + 1


def smooth_derivatives(x: np.ndarray, fps: float, cutoff_hz: float = 6.0, orders=(0, 1, 2)) -> list[np.ndarray]:
    """Smoothed x and its time derivatives along axis 0 (units of x per second^k), one array per order.

    Short sequences use the longest odd window that fits (and a lower polynomial order if needed);
    a single frame has zero derivatives. NaN samples (unseen markers) are bridged by linear interpolation
    for the filter and are NaN again in every output.
    """
    with np.errstate(over="ignore", divide="ignore"):
        steps = np.float64(1.0) / np.float64(fps) ** max(orders, default=0)
    if not (np.isfinite(fps) and fps > 0 and np.isfinite(steps)):  # 1/fps**k is the scale of the k-th derivative
        raise ArgumentError("smooth_derivatives", "fps", f"expected a positive rate in Hz, found {fps!r}")
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    missing = np.isnan(x)
    if missing.any():
        x = _bridge(x, missing)
    out = []
    for k in orders:
        window = min(savgol_window(float(fps), float(cutoff_hz), k), n if n % 2 else n - 1)
        poly = min(POLYORDER, window - 1)
        if window < 1 or k > poly:  # too short for this order (a single frame: no motion)
            out.append(x.copy() if k == 0 else np.zeros_like(x))
            continue
        out.append(_savgol(x, window, poly, deriv=k, delta=1.0 / fps))
    if missing.any():
        for o in out:
            o[missing] = np.nan
    return out


def _bridge(x: np.ndarray, missing: np.ndarray) -> np.ndarray:
    """x with NaN runs linearly interpolated along axis 0 (held at the ends; all-NaN columns become 0)."""
    flat, gaps = x.reshape(len(x), -1).copy(), missing.reshape(len(x), -1)
    t = np.arange(len(x))
    for c in np.flatnonzero(gaps.any(axis=0)):  # columns (marker coordinates), not frames
        ok = ~gaps[:, c]
        flat[:, c] = np.interp(t, t[ok], flat[ok, c]) if ok.any() else 0.0
    return flat.reshape(x.shape)
