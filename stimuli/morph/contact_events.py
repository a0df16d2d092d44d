"""Foot contacts for the correspondence: contact features in the DP cost, matched contact events as anchors.

Eq. 2 matches joint-angle shapes and knows nothing of the feet; on the built-in walk -> limp pair its warps
put one prototype's heel strike up to a fifth of a stride away from the other's, and a morph that blends
such samples slides. Two remedies, each an option of build_model (morph.model):

- features: per frame and foot, its contact state (morphlab.stimuli.physics.contacts, smoothed over
  FLAG_SMOOTH_S so that the DP sees a slope; 0 = in the air, 1 = on the floor) and its lowest point's height
  above the floor (in units of HEIGHT_SCALE). They join the DP cost as extra columns (weight contact_weight), not the
  morph;
- events: the contact onsets (+1, foot strike) and offsets (-1, foot off) of each foot on a primitive's
  steps grid, where its flag crosses 1/2. A prototype's events are matched to the reference's (same foot
  and kind, in time order, nearest first, at most MATCH_TOLERANCE of the primitive apart), and the pairs
  become anchors of the DP (correspondence.correspond), so corresponding times agree at every foot event.

misalignment() reports, for one correspondence, how far matched events end up apart after warping (in
reference samples): the diagnostic the morph model keeps for every primitive and prototype.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from morphlab.stimuli.core.motion import Motion

FLAG_SMOOTH_S = 0.03  # s: Gaussian sigma of the contact flags
HEIGHT_SCALE = 0.1  # m: a foot this high above the floor weighs like a flag of 1
HEIGHT_CLIP = 0.3  # m: higher feet all count as swinging
MATCH_TOLERANCE = 0.25  # share of the primitive: events further apart are not the same event
N_FLAGS = 4  # left foot, right foot, left heel, right heel (toe and ball alone add noisy events)
N_FEATURES = N_FLAGS + 2  # and the feet's heights


def contact_features(motion: Motion) -> np.ndarray:
    """(F, 6) contact flags (smoothed, 0..1) of the left and right foot and of their heels, then the feet's
    heights (their lowest point's) / HEIGHT_SCALE.

    Raises InputError (from the body model) when the skeleton's feet cannot be found.
    """
    from morphlab.stimuli.core.motion import forward_kinematics
    from morphlab.stimuli.physics.body_model import body_model, foot_points
    from morphlab.stimuli.physics.contacts import detect_contacts

    # the feet only (body_state's segments and centres of mass are not needed here)
    feet = foot_points(body_model(motion.skeleton), forward_kinematics(motion), motion.skeleton, motion.fps)
    contacts = detect_contacts(feet, motion.fps)
    on = np.concatenate([contacts.foot_contact, contacts.in_contact[:, :, 0]], axis=1).astype(float)
    flags = gaussian_filter1d(on, FLAG_SMOOTH_S * motion.fps, axis=0)
    height = np.clip(np.nan_to_num(contacts.height, nan=HEIGHT_CLIP).min(axis=2), 0.0, HEIGHT_CLIP)
    return np.concatenate([flags, height / HEIGHT_SCALE], axis=1)


def events(flags: np.ndarray) -> np.ndarray:
    """Contact events of flags (N, k) on one grid: rows (sample position, flag column, kind +1 on / -1 off),
    sorted by position; a position is where the flag crosses 1/2 (linear between samples)."""
    f = np.asarray(flags, dtype=float) - 0.5
    rows = []
    for foot in range(f.shape[1]):
        a, b = f[:-1, foot], f[1:, foot]
        cross = np.flatnonzero((a < 0) != (b < 0))
        pos = cross + a[cross] / (a[cross] - b[cross])
        rows.append(np.stack([pos, np.full(len(cross), foot), np.sign(b[cross] - a[cross])], axis=1))
    out = np.concatenate(rows) if rows else np.zeros((0, 3))
    return out[np.argsort(out[:, 0], kind="stable")]


def match(ev_p: np.ndarray, ev_r: np.ndarray, n: int, tolerance: float = MATCH_TOLERANCE) -> np.ndarray:
    """Pairs (K, 2) of positions (prototype, reference) of events of the same foot and kind, nearest first,
    at most tolerance * (n - 1) samples apart, keeping every pair in the same order on both sides."""
    if not len(ev_p) or not len(ev_r):
        return np.zeros((0, 2))
    same = (ev_p[:, None, 1] == ev_r[None, :, 1]) & (ev_p[:, None, 2] == ev_r[None, :, 2])
    dist = np.abs(ev_p[:, None, 0] - ev_r[None, :, 0])
    dist[~same] = np.inf
    pairs: list[tuple[float, float]] = []
    for flat in np.argsort(dist, axis=None):
        i, j = np.unravel_index(flat, dist.shape)
        if dist[i, j] > tolerance * (n - 1):
            break
        a, b = ev_p[i, 0], ev_r[j, 0]
        if all((a - pa) * (b - pb) > 0 for pa, pb in pairs):  # distinct events, same order on both sides
            pairs.append((a, b))
    return np.array(sorted(pairs)).reshape(-1, 2)


def anchors(flags_p: np.ndarray, flags_r: np.ndarray) -> np.ndarray:
    """(K, 2) anchors of a correspondence of flags_p (N, k) to flags_r (N, k): its matched contact events."""
    return match(events(flags_p), events(flags_r), len(flags_p))


def misalignment(flags_p: np.ndarray, flags_r: np.ndarray, warp: np.ndarray) -> np.ndarray:
    """(K,) distance in reference samples between the warped prototype events (flags (N, k)) and the reference
    events they match: |warp(t_p) - t_r| (0 for a warp that aligns every matched event)."""
    pairs = anchors(flags_p, flags_r)
    return np.abs(np.interp(pairs[:, 0], np.arange(len(warp)), warp) - pairs[:, 1])
