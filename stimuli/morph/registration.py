"""Registration of prototypes before morphing, and blending of their world frames and bone lengths.

In the spirit of Kovar & Gleicher (2003), prototypes are aligned by a rigid 2-D transform of the ground plane
(rotation about the up axis, horizontal shift) that best overlays them at corresponding primitive boundaries:
least squares over the root positions there and the root headings (2-D Procrustes with a heading term, so
that motions performed on the spot, whose boundary positions nearly coincide, still align by their facing
direction). The transform acts on the flat trajectory (morphlab.stimuli.core.trajectory): the root position turns and
shifts, the root heading gains the angle, all joint rotations stay. The layout gets the inverse, so
from_trajectory still returns the prototype in its own world frame.

A morph is put back into a world frame blended from the prototypes' frames (origin and initial heading
combined with the morph's weights), so that a unit weight gives that prototype exactly. Bone lengths of
performers with the same skeleton topology are combined with the same weights.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from morphlab.stimuli.core.motion import UP_AXIS, Skeleton
from morphlab.stimuli.core.rotations import yaw_quat
from morphlab.stimuli.core.trajectory import TrajectoryLayout

PLANE = [k for k in range(3) if k != UP_AXIS]  # horizontal axes (x, z)
HEADING_SCALE = 0.5  # m: a heading mismatch of 1 rad weighs like a 0.5 m root offset (about the body's reach)


def _yaw(angle: float) -> Rotation:
    return Rotation.from_quat(yaw_quat(np.asarray(angle, dtype=float)))


def planar_alignment(
    source: np.ndarray,
    target: np.ndarray,
    source_heading: np.ndarray | None = None,
    target_heading: np.ndarray | None = None,
) -> tuple[float, np.ndarray]:
    """Yaw angle (rad) and horizontal shift (3,) that best map points source (K, 3) onto target (K, 3).

    Least squares over the horizontal components, minimising sum |yaw(angle) s_k + shift - t_k|² and, with
    headings (K,) given (rad), HEADING_SCALE² * sum |exp(i (h_s,k + angle)) - exp(i h_t,k)|². Without
    headings and with one point only the shift is fitted (angle 0).
    """
    s, t = np.asarray(source, float), np.asarray(target, float)
    if s.shape != t.shape or s.ndim != 2 or s.shape[1] != 3 or len(s) == 0:
        raise ValueError(f"planar_alignment needs two (K, 3) point sets, got {s.shape} and {t.shape}")
    sc, tc = s[:, PLANE] - s[:, PLANE].mean(0), t[:, PLANE] - t[:, PLANE].mean(0)
    # yaw(a) maps the plane vector (x, z) to (x cos a + z sin a, -x sin a + z cos a): as complex x + iz, a
    # product with exp(-ia); the best rotation is minus the phase of sum(conj(s) t), and a heading h becomes
    # h + a, which adds HEADING_SCALE² * sum(exp(i (h_s - h_t))) to that sum
    zs, zt = sc[:, 0] + 1j * sc[:, 1], tc[:, 0] + 1j * tc[:, 1]
    cross = np.sum(np.conj(zs) * zt)
    if source_heading is not None:
        dh = np.asarray(source_heading, float) - np.asarray(target_heading, float)
        if dh.shape != (len(s),):
            raise ValueError(f"planar_alignment needs one heading per point ({len(s)}), got {dh.shape}")
        cross += HEADING_SCALE**2 * np.sum(np.exp(1j * dh))
    angle = float(-np.angle(cross)) if abs(cross) > 1e-12 and (len(s) > 1 or source_heading is not None) else 0.0
    shift = np.zeros(3)
    shift[PLANE] = t[:, PLANE].mean(0) - _yaw(angle).apply(np.insert(s[:, PLANE].mean(0), UP_AXIS, 0.0))[PLANE]
    return angle, shift


def apply_alignment(
    x: np.ndarray, layout: TrajectoryLayout, angle: float, shift: np.ndarray
) -> tuple[np.ndarray, TrajectoryLayout]:
    """Turn and shift a flat trajectory in the ground plane; the returned layout still inverts it exactly."""
    x = np.array(x, dtype=float)
    root = layout.root_position
    x[:, root] = _yaw(angle).apply(x[:, root]) + shift
    x[:, layout.heading] += angle
    heading0 = layout.heading0 - angle
    origin = layout.origin - _yaw(heading0).apply(shift)
    return x, replace(layout, heading0=heading0, origin=origin)


def register(
    trajectories: Sequence[np.ndarray],
    layouts: Sequence[TrajectoryLayout],
    boundaries: Sequence[np.ndarray],
    paths: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
) -> tuple[list[np.ndarray], list[TrajectoryLayout]]:
    """Align every prototype to prototype 0 at corresponding boundary frames (planar_alignment with headings).

    paths: per prototype the body's path in the trajectory's frame, (positions (F, 3), headings (F,) rad),
    where the root joint does not carry it (a static root: morph.model finds the pelvis); default the root
    columns. The alignment turns and shifts the root, which carries the whole body."""

    def path(k):
        if paths is not None:
            return paths[k]
        return trajectories[k][:, layouts[k].root_position], trajectories[k][:, layouts[k].heading][:, 0]

    xs, outs = [np.asarray(trajectories[0], float)], [layouts[0]]
    b0 = np.asarray(boundaries[0])
    target, target_heading = (a[b0] for a in path(0))
    for k in range(1, len(trajectories)):
        b = np.asarray(boundaries[k])
        points, heading = path(k)
        angle, shift = planar_alignment(points[b], target, heading[b], target_heading)
        x2, lay2 = apply_alignment(np.asarray(trajectories[k]), layouts[k], angle, shift)
        xs.append(x2)
        outs.append(lay2)
    return xs, outs


def blend_layout(layouts: Sequence[TrajectoryLayout], w: np.ndarray, skeleton: Skeleton) -> TrajectoryLayout:
    """A layout whose world frame is the weighted blend of the prototypes' (initial headings unwrapped
    against the first prototype's); references must be shared (reference_rotations over all prototypes)."""
    first = layouts[0]
    for lay in layouts[1:]:
        if not np.array_equal(lay.references, first.references) or lay.dims != first.dims:
            raise ValueError("prototypes must share one trajectory layout and its reference rotations")
    h = np.array([lay.heading0 for lay in layouts])
    h = h[0] + np.angle(np.exp(1j * (h - h[0])))
    origin = np.tensordot(w, np.stack([lay.origin for lay in layouts]), axes=1)
    return replace(first, skeleton=skeleton, heading0=float(w @ h), origin=origin)


def check_topology(skeletons: Sequence[Skeleton], labels: Sequence[str] | None = None) -> None:
    """Raise ValueError, naming the joints, unless all skeletons share one topology: the same joint names in
    the same order, the same parents and the same end sites (bone lengths may differ; common_end_sites
    reduces skeletons that differ only in end sites to the ones they share)."""
    labels = list(labels) if labels is not None else [f"skeleton {k}" for k in range(len(skeletons))]
    first = skeletons[0]
    for sk, label in zip(skeletons[1:], labels[1:], strict=True):
        if sk.names != first.names:
            only_a = [j for j in first.names if j not in sk.names]
            only_b = [j for j in sk.names if j not in first.names]
            if only_a or only_b:
                why = (
                    f"joints only in {labels[0]}: {', '.join(only_a) or '-'}; only in {label}: "
                    f"{', '.join(only_b) or '-'}"
                )
            else:
                k = next(k for k, (a, b) in enumerate(zip(first.names, sk.names, strict=True)) if a != b)
                why = f"the same joints in another order (joint {k} is {first.names[k]} vs {sk.names[k]})"
        elif not np.array_equal(sk.parents, first.parents):
            k = int(np.flatnonzero(sk.parents != first.parents)[0])
            why = (
                f"joint {first.names[k]} hangs from {first.names[first.parents[k]]} in {labels[0]} but from "
                f"{sk.names[sk.parents[k]]} in {label}"
            )
        elif not np.array_equal(sk.end_parents, first.end_parents):
            ends = lambda s: ", ".join(s.names[j] for j in s.end_parents) or "none"  # noqa: E731
            why = f"end sites differ: on {ends(first)} in {labels[0]}, on {ends(sk)} in {label}"
        else:
            continue
        raise ValueError(
            f"{labels[0]} and {label} differ in skeleton topology ({why}); morphing needs one "
            "topology, only bone lengths may differ"
        )


def common_end_sites(skeletons: Sequence[Skeleton]) -> tuple[list[Skeleton], str]:
    """Skeletons of one joint structure reduced to the end sites all of them have (the k-th end site of a
    joint is kept where every skeleton has one), and a note naming what was dropped ('' when nothing was).

    One BVH exporter writes end sites on the hands and another none: the joints, which are what morphs, are
    the same, and the output skeleton keeps the end sites every prototype can give a length."""

    def keys(sk):
        seen: dict[int, int] = {}
        out = []
        for j in sk.end_parents:
            out.append((sk.names[j], seen.get(j, 0)))
            seen[j] = seen.get(j, 0) + 1
        return out

    all_keys = [keys(sk) for sk in skeletons]
    shared = set(all_keys[0]).intersection(*all_keys[1:])
    if all(len(k) == len(shared) for k in all_keys):
        return list(skeletons), ""
    dropped = sorted({name for ks in all_keys for name, i in ks if (name, i) not in shared})
    out = []
    for sk, ks in zip(skeletons, all_keys, strict=True):
        keep = np.array([key in shared for key in ks], dtype=bool)
        out.append(replace(sk, end_parents=sk.end_parents[keep], end_offsets=sk.end_offsets[keep]))
    note = (
        f"the prototypes differ in end sites (on {', '.join(dropped)}); the morph uses the end sites they all "
        f"have ({', '.join(sorted({n for n, _ in shared})) or 'none'})"
    )
    return out, note


def blend_skeleton(skeletons: Sequence[Skeleton], w: np.ndarray) -> Skeleton:
    """Bone offsets (and end-site offsets) combined with weights w; the skeletons must share a topology."""
    check_topology(skeletons)
    first = skeletons[0]
    offsets = np.tensordot(w, np.stack([sk.offsets for sk in skeletons]), axes=1)
    ends = np.tensordot(w, np.stack([sk.end_offsets for sk in skeletons]), axes=1)
    return replace(first, offsets=offsets, end_offsets=ends)
