"""Operations on motions as plain functions: resampling in time, frame-rate conversion, trimming; and the C2
smoothstep that fades one motion into another.

Frame k of a motion sits at time k / fps; a motion of F frames spans (F - 1) / fps seconds.
"""

from __future__ import annotations

import math
from dataclasses import replace
from numbers import Real

import numpy as np

from morphlab.errors import ArgumentError
from morphlab.stimuli.core.motion import Motion
from morphlab.stimuli.core.rotations import interval_positions, slerp_resample


def _lerp(a: np.ndarray, t: np.ndarray) -> np.ndarray:
    if len(a) == 1:
        return np.repeat(a, len(t), axis=0)
    i, u = interval_positions(len(a), t)
    u = u.reshape((-1,) + (1,) * (a.ndim - 1))
    return a[i] * (1.0 - u) + a[i + 1] * u


def resample_at(motion: Motion, t: np.ndarray, fps: float | None = None) -> Motion:
    """Sample a motion at fractional frame positions t (0 .. F-1): positions linearly, rotations by slerp."""
    t = np.asarray(t, dtype=float)
    jt = None if motion.joint_translations is None else _lerp(motion.joint_translations, t)
    return replace(
        motion,
        root_positions=_lerp(motion.root_positions, t),
        rotations=slerp_resample(motion.rotations, t),
        joint_translations=jt,
        fps=motion.fps if fps is None else fps,
    )


def resample_steps(motion: Motion, n: int) -> Motion:
    """Resample to exactly n frames spanning the same first-to-last interval (fps adjusted to match)."""
    if n < 2 or motion.n_frames < 2:
        raise ArgumentError(
            "resample_steps", "n", f"expected at least 2 frames in and out, found {motion.n_frames} -> {n}"
        )
    span = (motion.n_frames - 1) / motion.fps
    return resample_at(motion, np.linspace(0.0, motion.n_frames - 1, n), fps=(n - 1) / span)


def resample_fps(motion: Motion, fps: float) -> Motion:
    """Convert to another frame rate; the new frames cover the original time span from its first frame.

    Parameters
    ----------
    motion : Motion
        F frames at ``motion.fps``.
    fps : float
        The new rate (Hz). Positions are interpolated linearly, rotations by slerp.

    Returns
    -------
    Motion
        floor((F - 1) * fps / motion.fps) + 1 frames at ``fps``.

    Examples
    --------
    >>> from morphlab.stimuli import builtin_prototypes, resample_fps
    >>> walk = builtin_prototypes()["walk"]          # 524 frames at 120 Hz
    >>> resample_fps(walk, 60).n_frames
    262
    """
    if not (isinstance(fps, Real) and 0 < fps < math.inf):
        raise ArgumentError("resample_fps", "fps", f"expected a positive finite frame rate, found {fps!r}")
    span = (motion.n_frames - 1) / motion.fps
    n = int(np.floor(span * fps + 1e-9)) + 1
    return resample_at(motion, np.arange(n) * (motion.fps / fps), fps=fps)


def trim(motion: Motion, start: int = 0, stop: int | None = None) -> Motion:
    """Frames start .. stop-1 (Python slice semantics, negative indices allowed); at least one frame must remain.

    Examples
    --------
    >>> from morphlab.stimuli import builtin_prototypes, trim
    >>> trim(builtin_prototypes()["walk"], 0, 131).n_frames
    131
    """
    sl = slice(start, stop)
    if len(range(*sl.indices(motion.n_frames))) == 0:
        raise ArgumentError(
            "trim",
            "start, stop",
            f"expected at least one frame to remain, [{start}:{stop}] leaves none of {motion.n_frames}",
        )
    jt = None if motion.joint_translations is None else motion.joint_translations[sl]
    return replace(
        motion, root_positions=motion.root_positions[sl], rotations=motion.rotations[sl], joint_translations=jt
    )


def smoothstep(x) -> np.ndarray:
    """Quintic 0 -> 1 on [0, 1] (clipped outside) with zero first and second derivatives at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10 - 15 * x + 6 * x**2)
