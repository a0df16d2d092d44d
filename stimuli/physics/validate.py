"""Run every physical and artifact check on a motion: validate(motion) -> Validation, and tidy rows.

Skeletal motions get all metrics (ZMP and support polygon need the de Leva body model: a named skeleton
family or the generic mapping from joint names and topology, body_model). Marker motions (C3D) get
the metrics that need no mass model: foot contacts and sliding from the heel/ankle and toe markers,
bone-length change of marker pairs on one rigid segment, ground penetration and jerk; the others are NaN
with a note saying why. Every metric's unit, threshold and meaning is in METRICS (printed by
`morphlab stimuli validate`, written to validation.json); files and the figure: morphlab.stimuli.physics.validate_io.

Example:
    >>> from morphlab.stimuli.example import walk
    >>> v = validate(walk("normal"))
    >>> round(v.metrics["skating_ratio"], 2)    # the procedural walk plants its feet
    0.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from numbers import Real

import numpy as np

from morphlab.errors import ArgumentError, InputError
from morphlab.stimuli.core.derivatives import savgol_window, smooth_derivatives
from morphlab.stimuli.core.motion import MarkerMotion, Motion, check_rate, check_samples, forward_kinematics
from morphlab.stimuli.physics import artifacts as art
from morphlab.stimuli.physics.body_model import GENERIC, SEGMENTS, body_model, body_state
from morphlab.stimuli.physics.contacts import detect_contacts, floor_height, moving_average, support_distance
from morphlab.stimuli.physics.zmp import MIN_SUPPORT, zero_moment_point

MOVING_AVERAGE_S = 0.5  # Fig. 5 of the paper: 60 frames at 120 Hz
ZMP_OUTSIDE = 0.02  # m: a ZMP further than this outside the support polygon violates the criterion
# m/s: a root faster than this between two frames is no human movement (sprinters reach 12 m/s); such a jump
# is a corrupt sample or a cut between takes, and the metrics around it are not meaningful: a note says so
MAX_ROOT_SPEED = 50.0

# name: (unit, threshold, meaning); every metric is a float (NaN where it does not apply). Shares are of the
# motion's frames unless said otherwise; "support frames" have a foot point in contact and a ZMP.
METRICS = {
    "frames": ("frames", "", "number of frames"),
    "duration": ("s", "", "duration"),
    "zmp_distance_mean": ("m", "", "mean distance of the ZMP outside the support polygon (0 inside), support frames"),
    "zmp_distance_p95": ("m", "", "95th percentile of that distance"),
    "zmp_distance_ma_max": (
        "m",
        "",
        f"largest {MOVING_AVERAGE_S:g} s moving average of that distance (Fig. 5 of the paper: 60 frames at 120 Hz)",
    ),
    "zmp_outside_share": ("share", f"> {ZMP_OUTSIDE} m", "share of support frames with the ZMP further outside"),
    "unloaded_share": (
        "share",
        f"< {MIN_SUPPORT:g} body weight",
        "share of frames with a foot down whose "
        "accelerations imply a vertical ground force below this (near free fall; no ZMP there)",
    ),
    "flight_share": ("share", "", "share of frames with no foot point in contact"),
    "double_support_share": ("share", "", "share of frames with both feet in contact"),
    "sliding_speed_mean": (
        "m/s",
        "",
        "mean horizontal speed of planted feet (two or more points resting on the floor; the slowest point's speed)",
    ),
    "sliding_distance": ("m", "", "distance slid by planted feet"),
    "skating_ratio": ("share", f"> {art.SLIDE_SPEED} m/s", "share of frames with a planted foot sliding faster"),
    "collision_share": (
        "share",
        f"> {art.COLLISION_DEPTH} m",
        "share of frames with a capsule penetration deeper (non-adjacent body segments)",
    ),
    "collision_depth_max": ("m", "", "deepest penetration between non-adjacent body segments"),
    "joint_limit_share": (
        "share",
        "outside range",
        "share of frames with a joint angle outside its anatomical "
        "range (morphlab.stimuli.physics.artifacts.JOINT_LIMITS, degrees)",
    ),
    "joint_limit_excess_max": ("deg", "", "largest excess of a joint angle beyond its range"),
    "bone_length_change_max": ("%", f"> {art.BONE_CHANGE} %", "largest change of a bone's length from its median"),
    "ground_penetration_max": ("m", "", "deepest body point below the motion's floor"),
    "ground_penetration_share": ("share", f"> {art.PENETRATION_DEPTH} m", "share of frames with a point deeper"),
    "ldlj_mean": (
        "dimensionless",
        "",
        "log dimensionless jerk, mean over end effectors (more negative = jerkier; "
        "compare motions of similar content and duration)",
    ),
    "effector_speed_mean": ("m/s", "", "mean speed of hands, feet and head"),
    "posture_distance_mean": ("m", "", "mean RMS distance of a frame's posture to the nearest prototype posture"),
    "posture_distance_p95": ("m", "", "95th percentile of that distance"),
}

# the metrics a repr shows: one per artifact category that observers report
_REPR_METRICS = ("zmp_distance_mean", "sliding_speed_mean", "skating_ratio", "collision_share", "ldlj_mean")


@dataclass(frozen=True, eq=False)
class Validation:
    """Result of validate(): summary metrics (see METRICS), per-frame series, details and notes."""

    name: str
    fps: float
    metrics: dict[str, float]
    series: dict[str, np.ndarray] = field(default_factory=dict)  # zmp_distance, zmp_distance_ma, ...
    details: dict = field(default_factory=dict)  # per joint / effector / pair values
    notes: tuple[str, ...] = ()

    def row(self) -> dict:
        """One tidy row: stimulus (the motion's name) and every metric."""
        return {"stimulus": self.name, **self.metrics}

    def to_frame(self):
        """The metrics as a DataFrame, one row per metric: value, unit, threshold and meaning (see METRICS).

        Examples
        --------
        >>> import morphlab.stimuli as ms
        >>> v = ms.validate(ms.builtin_prototypes()["walk"])
        >>> v.to_frame().loc["skating_ratio", ["value", "unit"]].tolist()[1]
        'share'
        """
        import pandas as pd

        rows = {
            k: {"value": v, **dict(zip(("unit", "threshold", "meaning"), METRICS[k], strict=True))}
            for k, v in self.metrics.items()
        }
        return pd.DataFrame.from_dict(rows, orient="index").rename_axis("metric")

    def __repr__(self) -> str:
        shown = ", ".join(f"{k}={self.metrics[k]:.3g}" for k in _REPR_METRICS if k in self.metrics)
        return f"Validation({self.name!r}: {shown}; {len(self.metrics)} metrics, {len(self.notes)} notes)"


def table_rows(results) -> list[dict]:
    return [r.row() for r in results]


def _check(motion, source: str) -> None:
    """InputError for what the numeric code cannot take: < 2 frames, a rate outside 1 Hz - 10 kHz, non-finite
    frames, zero quaternions, samples farther than 1 km from the origin (morphlab.stimuli.core.motion)."""
    check_rate(motion.fps, source, "fps", InputError)
    if motion.n_frames < 2:
        raise InputError(source, "frames", f"expected a motion of at least 2 frames, found {motion.n_frames}")
    if isinstance(motion, MarkerMotion):  # unseen markers are NaN by design; a frame must see one
        pos = motion.positions
        bad = np.flatnonzero(np.isinf(pos).any(axis=(1, 2)) | np.isnan(pos).all(axis=(1, 2)))
        what = "frames with an infinite coordinate or no marker seen"
    else:
        sk = motion.skeleton
        if not (np.isfinite(sk.offsets).all() and np.isfinite(sk.end_offsets).all()):
            raise InputError(source, "skeleton offsets", "expected finite rest offsets, found NaN or infinity")
        arrays = [motion.root_positions, motion.rotations] + (
            [] if motion.joint_translations is None else [motion.joint_translations]
        )
        bad = np.any([~np.isfinite(a.reshape(motion.n_frames, -1)).all(axis=1) for a in arrays], axis=0)
        bad = np.flatnonzero(bad | (np.linalg.norm(motion.rotations, axis=-1) < 1e-12).any(axis=1))
        what = "frames with NaN or infinite root positions, rotations or translations, or zero quaternions"
    if len(bad):
        first = ", ".join(str(int(b)) for b in bad[:5])
        raise InputError(
            source,
            f"frames {first}{' ...' if len(bad) > 5 else ''}",
            f"expected finite values in every frame, found {len(bad)} {what}",
        )
    check_samples(motion, source)


def _arguments(motion, prototypes, height, mass, sex, cutoff_hz) -> tuple:
    """The prototypes as a tuple; ArgumentError naming the first argument of validate() that is of no use."""
    if not isinstance(motion, (Motion, MarkerMotion)):
        raise ArgumentError(
            "validate", "motion", f"expected a Motion or MarkerMotion (load_motion), found {type(motion).__name__}"
        )
    if isinstance(prototypes, (str, bytes, Motion, MarkerMotion)) or not hasattr(prototypes, "__iter__"):
        raise ArgumentError("validate", "prototypes", f"expected a list of Motions, found {type(prototypes).__name__}")
    prototypes = tuple(prototypes)
    for k, p in enumerate(prototypes):
        if not isinstance(p, (Motion, MarkerMotion)):
            raise ArgumentError("validate", f"prototypes[{k}]", f"expected a Motion, found {type(p).__name__}")
    for name, value in (("height", height), ("mass", mass), ("cutoff_hz", cutoff_hz)):
        if isinstance(value, bool) or not isinstance(value, Real) or not (math.isfinite(value) and float(value) > 0):
            raise ArgumentError("validate", name, f"expected a positive finite number, found {value!r}")
    if sex not in ("male", "female"):
        raise ArgumentError("validate", "sex", f"expected 'male' or 'female', found {sex!r}")
    return prototypes


def _jump_note(motion: Motion) -> list[str]:
    """A note on the fastest root jump between two frames if it exceeds MAX_ROOT_SPEED (see there)."""
    speed = np.linalg.norm(np.diff(motion.root_positions, axis=0), axis=1) * motion.fps
    f = int(np.argmax(speed))
    if speed[f] <= MAX_ROOT_SPEED:
        return []
    return [
        f"WARNING: the root moves {speed[f] / motion.fps:.3g} m between frames {f} and {f + 1} "
        f"({speed[f]:.3g} m/s; no human exceeds {MAX_ROOT_SPEED:g} m/s): a corrupt sample or a cut? "
        f"{int(np.sum(speed > MAX_ROOT_SPEED))} such jumps; the metrics around them are not meaningful"
    ]


def _model(motion: Motion, source: str, height: float, mass: float, sex: str):
    if not isinstance(motion, Motion):
        raise InputError(
            source,
            "prototypes",
            f"expected a skeletal motion (BVH, ASF/AMC) as posture reference, "
            f"found a {type(motion).__name__}: marker motions have no segment mass model",
        )
    try:
        return body_model(motion.skeleton, height=height, mass=mass, sex=sex)
    except InputError as exc:
        raise InputError(source, exc.where, exc.detail) from None


def _summary(x: np.ndarray, q: float | None = None) -> float:
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return np.nan
    return float(np.mean(x) if q is None else np.percentile(x, q))


def _contact_metrics(contacts, fps: float) -> tuple[dict[str, float], art.FootSliding]:
    slide = art.foot_sliding(contacts, fps)
    return {
        "flight_share": float(contacts.flight.mean()),
        "double_support_share": float(contacts.foot_contact.all(axis=1).mean()),
        "sliding_speed_mean": slide.mean_speed,
        "sliding_distance": slide.distance,
        "skating_ratio": slide.skating_ratio,
    }, slide


def validate(
    motion: Motion | MarkerMotion,
    prototypes=(),
    height: float = 1.75,
    mass: float = 79.0,
    sex: str = "male",
    cutoff_hz: float = 6.0,
) -> Validation:
    """All metrics of METRICS for one motion: ZMP against the support polygon, foot contacts and sliding,
    self-collision, joint limits, bone lengths, ground penetration, jerk, posture distance.

    Bad input (fewer than 2 frames, NaN frames, a skeleton without feet, marker prototypes) raises
    InputError naming the motion.

    Parameters
    ----------
    motion : Motion or MarkerMotion
        F frames (markers get the kinematic metrics only).
    prototypes : sequence of Motion
        Posture references: the distance to the nearest prototype posture.
    height, mass : float
        Body height (m) and mass (kg) of the de Leva model (the paper: 1.75 m, 79 kg).
    sex : {"male", "female"}
        Which de Leva table.
    cutoff_hz : float
        Cut-off of the smoothing differentiator for the ZMP (Hz).

    Returns
    -------
    Validation
        ``metrics`` (name -> value, see METRICS for units), per-frame ``series`` (F,), ``details``, ``notes``;
        ``to_frame()`` for a table.

    Examples
    --------
    >>> import morphlab.stimuli as ms
    >>> walk, limp = ms.builtin_prototypes().values()
    >>> v = ms.validate(walk, [walk, limp])
    >>> v.metrics["frames"], round(v.metrics["posture_distance_mean"], 6)  # a prototype is its own nearest
    (524.0, 0.0)
    """
    prototypes = _arguments(motion, prototypes, height, mass, sex, cutoff_hz)
    source = motion.name or "motion"
    _check(motion, source)
    for p in prototypes:
        _check(p, p.name or "prototype")
    if isinstance(motion, MarkerMotion):
        return _validate_markers(motion, source, bool(prototypes))
    model = _model(motion, source, height, mass, sex)
    proto_models = [_model(p, p.name or "prototype", height, mass, sex) for p in prototypes]
    pose = forward_kinematics(motion)
    state = body_state(model, motion, pose)
    fps = motion.fps
    contacts = detect_contacts(state.feet, fps)
    dyn = zero_moment_point(model, state, fps, floor=contacts.floor, cutoff_hz=cutoff_hz)
    dist = support_distance(dyn.zmp, contacts)
    ma = moving_average(dist, max(1, int(round(MOVING_AVERAGE_S * fps))))
    metrics = {
        "frames": float(motion.n_frames),
        "duration": motion.n_frames / fps,
        "zmp_distance_mean": _summary(dist),
        "zmp_distance_p95": _summary(dist, 95),
        "zmp_distance_ma_max": _max(ma),
        "zmp_outside_share": float(np.mean(dist[np.isfinite(dist)] > ZMP_OUTSIDE))
        if np.isfinite(dist).any()
        else np.nan,
        "unloaded_share": float(np.mean(np.isnan(dyn.zmp[:, 0]) & ~contacts.flight)),
    }
    contact_metrics, slide = _contact_metrics(contacts, fps)
    metrics |= contact_metrics
    coll = art.self_collision(model, state)
    limits = art.joint_limit_violations(art.joint_angles(state))
    sk = motion.skeleton
    bones = np.flatnonzero((sk.parents > 0) & (np.linalg.norm(sk.offsets, axis=1) > 0.01))  # not root-attached
    change = art.bone_length_change(pose.positions[:, sk.parents[bones]], pose.positions[:, bones])
    points = np.concatenate([state.origin, state.other, state.feet.reshape(motion.n_frames, -1, 3)], axis=1)
    floor = float(floor_height(state.feet, contacts.speed, fps, window_s=None)[0])
    pen = art.ground_penetration(points, floor)
    effectors = {e: state.com[:, SEGMENTS.index(e)] for e in art.EFFECTORS}
    ldlj = {e: art.log_dimensionless_jerk(t, fps) for e, t in effectors.items()}
    metrics |= {
        "collision_share": coll.share,
        "collision_depth_max": coll.max_depth,
        "joint_limit_share": limits.share,
        "joint_limit_excess_max": limits.max_excess,
        "bone_length_change_max": _max(change) if len(change) else 0.0,
        "ground_penetration_max": _max(pen),
        "ground_penetration_share": float(np.mean(pen > art.PENETRATION_DEPTH)),
        "ldlj_mean": _summary(np.array(list(ldlj.values()))),
        "effector_speed_mean": _mean_speed(effectors.values(), fps),
    }
    notes = list(motion.notes) + _jump_note(motion)
    window = max(savgol_window(fps, cutoff_hz, k) for k in (0, 1, 2))
    if motion.n_frames < window:
        notes.append(
            f"only {motion.n_frames} frames, fewer than the differentiator's window ({window} frames at "
            f"{cutoff_hz:g} Hz): derivatives are less smoothed"
        )
    how = "joints found by name and topology" if model.family == GENERIC else "named family"
    notes.append(f"body model: {model.family} skeleton ({how}), de Leva {sex}, {height:g} m, {mass:g} kg")
    post = np.full(motion.n_frames, np.nan)
    if prototypes:
        refs = np.concatenate([art.posture(body_state(pm, p)) for pm, p in zip(proto_models, prototypes, strict=True)])
        post = art.posture_distance(art.posture(state), refs)
    else:
        notes.append("posture distance: no prototypes given")
    metrics |= {"posture_distance_mean": _summary(post), "posture_distance_p95": _summary(post, 95)}
    series = {
        "time": np.arange(motion.n_frames) / fps,
        "zmp_distance": dist,
        "zmp_distance_ma": ma,
        "flight": contacts.flight,
        "foot_speed_in_contact": slide.speed,
        "collision_depth": coll.depth,
        "ground_penetration": pen,
        "posture_distance": post,
        "floor": contacts.floor,
    }
    details = {
        "collision_worst_pair": coll.worst_pair,
        "joint_limit_worst": limits.worst_joint,
        "joint_limit_excess_max": {k: float(v.max()) for k, v in limits.excess.items()},
        "ldlj": ldlj,
        "bone_length_change": {sk.names[b]: float(c) for b, c in zip(bones, change, strict=True)},
    }
    return Validation(source, fps, {k: float(metrics[k]) for k in METRICS}, series, details, tuple(notes))


def _mean_speed(tracks, fps: float) -> float:
    """Mean speed (m/s) of point tracks, by the smoothing differentiator at the jerk's cut-off."""
    cutoff = min(art.JERK_CUTOFF_HZ, 0.45 * fps)
    speeds = [np.linalg.norm(smooth_derivatives(t, fps, cutoff, orders=(1,))[0], axis=-1) for t in tracks]
    return _summary(np.concatenate(speeds)) if speeds else np.nan


def _max(x: np.ndarray) -> float:
    return float(np.nanmax(x)) if np.isfinite(x).any() else np.nan


# ---------------------------------------------------------------- marker motions

_RIGID_PAIRS = [("LASI", "RASI"), ("LASI", "SACR"), ("RASI", "SACR")] + [
    (f"{s}{a}", f"{s}{b}")
    for s in "LR"
    for a, b in (("THI", "KNE"), ("TIB", "ANK"), ("ANK", "HEE"), ("ANK", "TOE"), ("HEE", "TOE"), ("ELB", "WRI"))
]
_MARKER_EFFECTORS = ("LWRI", "RWRI", "LTOE", "RTOE")


def _marker_index(motion: MarkerMotion) -> dict[str, int]:
    """Plug-in-Gait style labels without a 'Subject:' prefix -> index, for markers seen in some frame."""
    seen = np.isfinite(motion.positions).all(axis=2).any(axis=0)
    return {lab.split(":")[-1].upper(): i for i, lab in enumerate(motion.labels) if seen[i]}


def _validate_markers(motion: MarkerMotion, source: str, with_prototypes: bool) -> Validation:
    idx = _marker_index(motion)
    fps, pos = motion.fps, motion.positions
    per_foot = []
    for s in "LR":
        heel = idx.get(f"{s}HEE", idx.get(f"{s}ANK"))
        toe = idx.get(f"{s}TOE")
        if heel is None or toe is None:
            raise InputError(
                source,
                "markers",
                f"expected heel (or ankle) and toe markers {s}HEE/{s}ANK and "
                f"{s}TOE for the foot contacts, found (seen) {', '.join(idx)}",
            )
        per_foot.append(np.stack([pos[:, heel], 0.5 * (pos[:, heel] + pos[:, toe]), pos[:, toe]], axis=1))
    feet = np.stack(per_foot, axis=1)
    contacts = detect_contacts(feet, fps)
    nan = np.nan
    metrics = {k: nan for k in METRICS} | {"frames": float(motion.n_frames), "duration": motion.n_frames / fps}
    contact_metrics, _ = _contact_metrics(contacts, fps)
    metrics |= contact_metrics
    pairs = [(a, b) for a, b in _RIGID_PAIRS if a in idx and b in idx]
    change = (
        art.bone_length_change(pos[:, [idx[a] for a, _ in pairs]], pos[:, [idx[b] for _, b in pairs]])
        if pairs
        else np.array([])
    )
    floor = float(floor_height(feet, contacts.speed, fps, window_s=None)[0])
    pen = art.ground_penetration(feet.reshape(motion.n_frames, -1, 3), floor)  # markers low on the body
    tracks = {e: pos[:, idx[e]] for e in _MARKER_EFFECTORS if e in idx}
    ldlj = {e: art.log_dimensionless_jerk(t, fps) for e, t in tracks.items()}
    metrics |= {
        "bone_length_change_max": _max(change),
        "ground_penetration_max": _max(pen),
        "ground_penetration_share": float(np.mean(pen > art.PENETRATION_DEPTH)),
        "ldlj_mean": _summary(np.array(list(ldlj.values()))),
        "effector_speed_mean": _mean_speed(tracks.values(), fps),
    }
    notes = list(motion.notes) + [
        "marker motion: no segment mass model, so no ZMP, self-collision, joint "
        "limits or posture distance" + (" (prototypes ignored)" if with_prototypes else "")
    ]
    series = {
        "time": np.arange(motion.n_frames) / fps,
        "zmp_distance": np.full(motion.n_frames, nan),
        "zmp_distance_ma": np.full(motion.n_frames, nan),
        "flight": contacts.flight,
        "ground_penetration": pen,
        "floor": contacts.floor,
    }
    details = {
        "ldlj": ldlj,
        "bone_length_change": {f"{a}-{b}": float(c) for (a, b), c in zip(pairs, change, strict=True)},
    }
    return Validation(source, fps, {k: float(metrics[k]) for k in METRICS}, series, details, tuple(notes))
