"""Segmentation into movement primitives (paper section 2.3; Ilg et al. 2004): key events and template matching.

Key events are the velocity zeros of chosen degrees of freedom: the local extrema of each smoothed signal,
kept when their prominence reaches a fraction of the signal's range. Each event carries its signal, its kind
(maximum or minimum) and a feature vector (all signals at that frame, standardised by their spread), so that
events from two performances of one movement sequence can be told apart beyond their order.

A template is a hand-segmented prototype: its key events and primitive boundaries. A dynamic program aligns
the template's event sequence with the event sequence of a new trajectory (an edit-distance alignment:
matched events must share signal and kind and cost their feature and normalised-time distance; an event left
unmatched on either side costs a fixed penalty), so extra and missing events are skipped. The matched
pairs define a monotone time map (piecewise linear through the pairs); each template boundary is carried
through it and then moved to the nearby frame where the chosen signals are slowest jointly (the minimum of
their summed squared velocity), since a boundary between primitives is where the movement stops.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from scipy.spatial.transform import Rotation

from morphlab.errors import ArgumentError, InputError
from morphlab.stimuli.core.derivatives import smooth_derivatives
from morphlab.stimuli.core.motion import Motion, forward_kinematics
from morphlab.stimuli.core.rotations import continuous_sign, split_heading, yaw_quat

KATA_JOINTS = ("LeftHand", "RightHand", "LeftFoot", "RightFoot")
DEFAULT_CUTOFF_HZ = 3.0  # smoothing of the signals before looking for velocity zeros
DEFAULT_PROMINENCE = 0.2  # fraction of a signal's spread an extremum must stand out by
DEFAULT_REFINE_S = 0.3  # how far a transferred boundary may move to the nearest stop


@dataclass(frozen=True, eq=False)
class Segmentation:
    """Primitive boundaries of one motion: primitive i spans frames boundaries[i] .. boundaries[i+1]."""

    boundaries: np.ndarray  # (n+1,) increasing frame indices
    names: tuple[str, ...]  # (n,) primitive names

    def __post_init__(self):
        try:
            b = np.asarray(self.boundaries, dtype=float)
        except (TypeError, ValueError):
            raise ArgumentError(
                "Segmentation", "boundaries", f"expected frame indices, found {self.boundaries!r}"
            ) from None
        if b.ndim != 1 or len(b) < 2 or not np.all(np.mod(b, 1) == 0) or np.any(np.diff(b) <= 0) or b[0] < 0:
            raise ArgumentError(
                "Segmentation",
                "boundaries",
                f"boundaries must be at least 2 increasing frame indices >= 0, got {self.boundaries!r}",
            )
        object.__setattr__(self, "boundaries", b.astype(int))
        names = tuple(self.names) if self.names else tuple(f"primitive {i + 1}" for i in range(len(b) - 1))
        if len(names) != len(b) - 1:
            raise ArgumentError(
                "Segmentation", "names", f"{len(b)} boundaries need {len(b) - 1} primitive names, got {len(names)}"
            )
        object.__setattr__(self, "names", names)

    @property
    def n_primitives(self) -> int:
        return len(self.boundaries) - 1

    @classmethod
    def whole(cls, n_frames: int, name: str = "whole motion") -> Segmentation:
        """One primitive spanning all frames."""
        return cls(np.array([0, n_frames - 1]), (name,))


@dataclass(frozen=True, eq=False)
class KeyEvents:
    """Velocity zeros of chosen signals, in time order, with the smoothed signals they were found in."""

    frames: np.ndarray  # (E,) int
    signals: np.ndarray  # (E,) int: which signal
    kinds: np.ndarray  # (E,) +1 maximum, -1 minimum
    trace: np.ndarray  # (F, k) the smoothed signals, standardised (centred on the median, / spread)
    fps: float

    def __post_init__(self):
        order = np.lexsort((self.signals, self.frames))
        for name in ("frames", "signals", "kinds"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=int)[order])
        if len(self.frames) and (self.frames.min() < 0 or self.frames.max() >= len(self.trace)):
            raise ArgumentError("KeyEvents", "frames", f"event frames must lie in 0 .. {len(self.trace) - 1}")

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def n_frames(self) -> int:
        return len(self.trace)

    def speed(self) -> np.ndarray:
        """(F,) summed squared velocity of the standardised signals (1/s²): small where all of them stop."""
        v = np.gradient(self.trace, axis=0) * self.fps
        return np.sum(v * v, axis=1)

    @property
    def features(self) -> np.ndarray:
        """(E, k) all signals at each event."""
        return self.trace[self.frames]

    def labels(self) -> np.ndarray:
        """(E,) one integer per (signal, kind): events may match only if their labels agree."""
        return 2 * self.signals + (self.kinds > 0)


def limb_signals(motion: Motion, joints: Sequence[str] = KATA_JOINTS, base: str | None = None) -> np.ndarray:
    """Signals for key events, (F, 3 * len(joints) + 1): each joint's position relative to the base joint
    (default the root) in the base's heading frame (m), then the base's heading (rad, unwrapped, from 0)."""
    names = motion.skeleton.names
    missing = [j for j in (*joints, *([base] if base else [])) if j not in names]
    if missing:
        raise ArgumentError(
            "limb_signals",
            "joints",
            f"key-event joints {', '.join(missing)} are not in the skeleton of "
            f"{motion.name or 'the motion'} (joints: {', '.join(names)}); choose others (joints=..., "
            "or the `joints` field of the segmentation file)",
        )
    pose = forward_kinematics(motion)
    b = 0 if base is None else motion.skeleton.index(base)
    heading, _ = split_heading(continuous_sign(pose.orientations[:, b]))
    unturn = Rotation.from_quat(yaw_quat(-heading))
    rel = [unturn.apply(pose.positions[:, motion.skeleton.index(j)] - pose.positions[:, b]) for j in joints]
    return np.concatenate(rel + [heading[:, None] - heading[0]], axis=1)


def key_events(
    signals: np.ndarray, fps: float, cutoff_hz: float = DEFAULT_CUTOFF_HZ, min_prominence: float = DEFAULT_PROMINENCE
) -> KeyEvents:
    """Velocity zeros (local extrema) of each column of signals after smoothing.

    Parameters
    ----------
    signals : ndarray, shape (F, k)
        k signals over F >= 3 frames (e.g. limb_signals).
    fps : float
        Frame rate, Hz.
    cutoff_hz : float
        Savitzky-Golay smoothing cut-off (core.derivatives).
    min_prominence : float
        An extremum is kept when its prominence is at least this fraction of the signal's spread (its 5-95 %
        percentile range), which drops noise wiggles and small corrections.

    Returns
    -------
    KeyEvents
        frames (E,), signals (E,), kinds (E,) (+1 maximum, -1 minimum), the standardised trace (F, k).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(300) / 100.0
    >>> ev = key_events(np.sin(2 * np.pi * t)[:, None], fps=100.0)  # 1 Hz: maxima at 0.25 s, 1.25 s, ...
    >>> ev.frames.tolist(), ev.kinds.tolist()
    ([25, 75, 125, 175, 225, 275], [1, -1, 1, -1, 1, -1])
    """
    x = np.asarray(signals, dtype=float)
    if x.ndim != 2 or len(x) < 3:
        raise ArgumentError("key_events", "signals", f"signals must be (frames >= 3, k), got shape {x.shape}")
    # imported here: scipy.signal takes 0.7 s to import, and morphing with segmentation files never needs it
    from scipy.signal import find_peaks

    smooth = smooth_derivatives(x, fps, cutoff_hz, orders=(0,))[0]
    lo, hi = np.percentile(smooth, [5, 95], axis=0)
    spread = np.maximum(hi - lo, 1e-9)
    frames, sig, kinds = [], [], []
    for c in range(x.shape[1]):
        for kind in (1, -1):
            peaks, _ = find_peaks(kind * smooth[:, c], prominence=min_prominence * spread[c])
            frames.append(peaks)
            sig.append(np.full(len(peaks), c))
            kinds.append(np.full(len(peaks), kind))
    trace = (smooth - np.median(smooth, axis=0)) / spread
    return KeyEvents(np.concatenate(frames), np.concatenate(sig), np.concatenate(kinds), trace, float(fps))


def match_events(
    template: KeyEvents, target: KeyEvents, gap: float = 1.0, time_scale: float = 0.05, feature_weight: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Align two event sequences; returns the indices (template, target) of the matched pairs, increasing.

    A pair may match only if signal and kind agree; it costs feature_weight * the summed squared difference of
    the standardised features + (difference of normalised times / time_scale)²; every unmatched event costs
    `gap`. Time is normalised
    to each motion's length, so time_scale is a fraction of it (0.05 of a 30 s kata = 1.5 s).
    """
    ta = template.frames / max(template.n_frames - 1, 1)
    tb = target.frames / max(target.n_frames - 1, 1)
    if template.features.shape[1] != target.features.shape[1]:
        raise ArgumentError(
            "transfer_boundaries",
            "target",
            f"template events have {template.features.shape[1]} signals, target {target.features.shape[1]}",
        )
    ia, ib = _align(
        ta,
        template.labels(),
        template.features,
        tb,
        target.labels(),
        target.features,
        float(gap),
        float(time_scale),
        float(feature_weight),
    )
    return ia, ib


@numba.njit(cache=True, nogil=True)
def _align(ta, la, fa, tb, lb, fb, gap, time_scale, feature_weight):
    """Edit-distance DP over two labelled event sequences (see match_events)."""
    n, m, k = len(ta), len(tb), fa.shape[1]
    acc = np.empty((n + 1, m + 1))
    move = np.zeros((n + 1, m + 1), np.int8)  # 0 match, 1 skip template event, 2 skip target event
    for i in range(n + 1):
        acc[i, 0] = i * gap
        move[i, 0] = 1
    for j in range(m + 1):
        acc[0, j] = j * gap
        move[0, j] = 2
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            best = acc[i - 1, j] + gap
            mv = 1
            v = acc[i, j - 1] + gap
            if v < best:
                best, mv = v, 2
            if la[i - 1] == lb[j - 1]:
                dt = (ta[i - 1] - tb[j - 1]) / time_scale
                c = dt * dt
                if c < 2.0 * gap:
                    f = 0.0
                    for q in range(k):
                        e = fa[i - 1, q] - fb[j - 1, q]
                        f += e * e
                    v = acc[i - 1, j - 1] + c + feature_weight * f
                    if v < best:
                        best, mv = v, 0
            acc[i, j] = best
            move[i, j] = mv
    ia = np.empty(min(n, m), np.int64)
    ib = np.empty(min(n, m), np.int64)
    count = 0
    i, j = n, m
    while i > 0 or j > 0:
        mv = move[i, j]
        if mv == 0:
            ia[count] = i - 1
            ib[count] = j - 1
            count += 1
            i -= 1
            j -= 1
        elif mv == 1:
            i -= 1
        else:
            j -= 1
    return ia[:count][::-1].copy(), ib[:count][::-1].copy()


def transfer_boundaries(
    template: KeyEvents, boundaries: np.ndarray, target: KeyEvents, refine_s: float = DEFAULT_REFINE_S, **match_options
) -> np.ndarray:
    """Carry template boundaries (frames) to the target through the matched key events.

    The time map runs through the matched pairs and the two motions' first and last frames. Each mapped inner
    boundary then moves to the target frame within refine_s seconds where its signals are slowest
    (KeyEvents.speed; refine_s = 0 keeps the mapped frame); first and last boundaries at the template's ends
    map to the target's ends. match_options go to match_events. Returns increasing frame indices (n+1,).
    """
    b = np.asarray(boundaries, dtype=float)
    ia, ib = match_events(template, target, **match_options)
    xa = np.concatenate([[0.0], template.frames[ia], [template.n_frames - 1.0]])
    xb = np.concatenate([[0.0], target.frames[ib], [target.n_frames - 1.0]])
    keep = np.concatenate([[True], (np.diff(xa) > 0) & (np.diff(xb) > 0)])  # coincident frames: keep the first
    out = np.rint(np.interp(b, xa[keep], xb[keep])).astype(int)
    r = int(round(refine_s * target.fps))
    if r > 0:
        speed = target.speed()
        for i in range(1, len(b) - 1):
            lo, hi = max(out[i] - r, 1), min(out[i] + r, target.n_frames - 2)
            out[i] = lo + int(np.argmin(speed[lo : hi + 1]))
    if b[0] == 0:
        out[0] = 0
    if b[-1] == template.n_frames - 1:
        out[-1] = target.n_frames - 1
    if np.any(np.diff(out) <= 0):
        raise InputError(
            "transfer_boundaries",
            "target",
            f"transferred boundaries are not increasing: {out.tolist()} (the target's key events do "
            "not match the template's; check the chosen signals)",
        )
    return out


def segment_like(
    template: Motion,
    segmentation: Segmentation,
    target: Motion,
    joints: Sequence[str] = KATA_JOINTS,
    base: str | None = None,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    min_prominence: float = DEFAULT_PROMINENCE,
    refine_s: float = DEFAULT_REFINE_S,
    **match_options,
) -> Segmentation:
    """Segment target like the hand-segmented template (key events matched by transfer_boundaries).

    Parameters
    ----------
    template, target : Motion
        Two performances of one movement sequence, skeletons with the named joints.
    segmentation : Segmentation
        The template's primitive boundaries (n+1 frames).
    joints, base : sequence of str, str
        Joints whose key events are matched (limb_signals), relative to base (default the root).
    cutoff_hz, min_prominence : float
        key_events' options; refine_s: how far (s) a boundary may move to the nearest stop.
    **match_options
        match_events' gap, time_scale, feature_weight.

    Returns
    -------
    Segmentation
        n+1 increasing frames of target, the template's primitive names.

    Examples
    --------
    >>> from morphlab.stimuli.example import builtin_prototypes, gait_cycles
    >>> walk, limp = builtin_prototypes().values()
    >>> seg = segment_like(walk, gait_cycles(walk), limp, joints=("LeftFoot", "RightFoot"))
    >>> seg.n_primitives, seg.names[0]
    (4, 'stride 1')
    """
    for argument, value in (("template", template), ("target", target)):
        if not isinstance(value, Motion):
            raise ArgumentError("segment_like", argument, f"expected a Motion, found {type(value).__name__}")
    if not hasattr(segmentation, "boundaries"):  # a Segmentation (duck-typed: this module may be loaded twice)
        raise ArgumentError(
            "segment_like", "segmentation", f"expected a Segmentation, found {type(segmentation).__name__}"
        )
    if segmentation.boundaries[-1] >= template.n_frames:
        raise ArgumentError(
            "segment_like",
            "segmentation",
            f"segmentation ends at frame {segmentation.boundaries[-1]}, but the template has {template.n_frames} "
            "frames",
        )
    events = [key_events(limb_signals(m, joints, base), m.fps, cutoff_hz, min_prominence) for m in (template, target)]
    frames = transfer_boundaries(events[0], segmentation.boundaries, events[1], refine_s, **match_options)
    return Segmentation(frames, segmentation.names)
