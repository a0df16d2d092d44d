"""Foot contacts, floor estimate, support polygon and the ZMP's distance from it.

Contact points are heel, ball and toe tip of each foot (body_model.foot_points), 6 points per frame.
A point is in contact when it is near the floor and slow, with hysteresis so that noise near a threshold
does not flicker: it enters contact when its height is below HEIGHT_ON and its speed below SPEED_ON, and
leaves when its height exceeds HEIGHT_OFF or its speed SPEED_OFF. Heights are measured above the floor and
above the point's own resting height (a toe joint sits a few cm above the sole; see detect_contacts).
The speed limits are loose on purpose: a foot that slides on the floor stays in contact, so that
morphlab.stimuli.physics.artifacts can measure the sliding.

Floor: recordings disagree on where the floor is (Bandai walks stand 2-4 cm above y = 0; in the Hachaj kata
the whole figure sinks and rises by up to 10 cm, within seconds, while standing), so the floor is estimated
from the data: in each frame the lowest contact point that stands still (slower than STILL_SPEED) is on the
floor; frames without one are interpolated, and the result is the FLOOR_QUANTILE-th percentile over a moving
window of FLOOR_WINDOW_S seconds, smoothed over the same window (window None: one floor for the motion).
The contact height limits are loose (5 cm) because the Hachaj feet disagree by up to ~5 cm while both stand.

Support polygon: convex hull of the (x, z) ground positions of the sole around the points in contact (each
point widened to the foot's breadth, sole_outline); a segment when only one point touches. The ZMP's
distance outside it is exact without building hulls: outside, the nearest hull point lies on an edge, so
the distance is the minimum over all point pairs' segments; inside means inside some triangle of contact
points (Caratheodory), where the distance is 0. The loops run over point pairs and triples, not frames.
The paper's Fig. 5 smooths this distance by 60-frame (0.5 s at 120 Hz) moving averages (moving_average).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np
from scipy.ndimage import percentile_filter, uniform_filter1d

from morphlab.stimuli.core.derivatives import smooth_derivatives
from morphlab.stimuli.core.motion import UP_AXIS

HEIGHT_ON, HEIGHT_OFF = 0.05, 0.07  # m above floor + resting height
SPEED_ON, SPEED_OFF = 0.5, 0.8  # m/s, 3-D speed of the point
MAX_REST_HEIGHT = 0.06  # m: resting height above its foot's sole allowed for a contact point
STILL_SPEED = 0.3  # m/s: a point this slow may be standing on the floor
FLOOR_WINDOW_S, FLOOR_QUANTILE = 0.5, 10.0
CONTACT_CUTOFF_HZ = 10.0  # Hz: point speeds; lower cut-offs smear the swing speed into contact
HALF_WIDTH = (0.11, 0.18, 0.09)  # heel, ball, toe: half the sole's breadth there, in foot lengths
HORIZONTAL = [k for k in range(3) if k != UP_AXIS]


@dataclass(frozen=True, eq=False)
class Contacts:
    """Contact state of the 6 foot points (left/right x heel/ball/toe) in every frame."""

    points: np.ndarray  # (F, 2, 3, 3) positions, m
    floor: np.ndarray  # (F,) floor height, m
    height: np.ndarray  # (F, 2, 3) height above floor and resting height, m
    speed: np.ndarray  # (F, 2, 3) 3-D speed, m/s
    horizontal_speed: np.ndarray  # (F, 2, 3) m/s
    in_contact: np.ndarray  # (F, 2, 3) bool

    @property
    def flight(self) -> np.ndarray:
        """(F,) True where no point touches the floor."""
        return ~np.asarray(self.in_contact.any(axis=(1, 2)))  # (numpy's stubs: any over an axis may be a scalar)

    @property
    def foot_contact(self) -> np.ndarray:
        """(F, 2) True where a foot has any point in contact."""
        return np.asarray(self.in_contact.any(axis=2))


def floor_height(
    points: np.ndarray, speed: np.ndarray, fps: float, window_s: float | None = FLOOR_WINDOW_S
) -> np.ndarray:
    """(F,) floor height (m): the lowest still contact point, tracked over time (see the module docstring).

    points (F, ..., 3) and their speeds (F, ...); a point is still below STILL_SPEED. Frames without a still
    point (flight, fast turns) are interpolated; a motion that is never still uses its lowest points.
    """
    f = len(points)
    height = points[..., UP_AXIS].reshape(f, -1)
    lowest = np.where(speed.reshape(f, -1) < STILL_SPEED, height, np.inf).min(axis=1)
    ok = np.isfinite(lowest)
    if not ok.any():
        lowest = np.where(np.isnan(height), np.inf, height).min(axis=1)
        ok = np.isfinite(lowest)
    if not ok.any():
        return np.zeros(f)
    if window_s is None:
        return np.full(f, np.percentile(lowest[ok], FLOOR_QUANTILE))
    lowest = np.interp(np.arange(f), np.flatnonzero(ok), lowest[ok])
    size = max(1, int(round(window_s * fps)))
    return uniform_filter1d(percentile_filter(lowest, FLOOR_QUANTILE, size=size, mode="nearest"), size, mode="nearest")


def hysteresis(on: np.ndarray, off: np.ndarray) -> np.ndarray:
    """Boolean state over axis 0 that switches on where `on`, off where `off` (on wins), else keeps; starts off."""
    trigger = np.where(on, 1, np.where(off, 0, -1))
    frames = np.arange(len(on)).reshape((-1,) + (1,) * (on.ndim - 1))
    last = np.maximum.accumulate(np.where(trigger >= 0, frames, -1), axis=0)
    state = np.take_along_axis(trigger, np.maximum(last, 0), axis=0)
    return (last >= 0) & (state == 1)


def detect_contacts(points: np.ndarray, fps: float, floor=None, cutoff_hz: float = CONTACT_CUTOFF_HZ) -> Contacts:
    """Contacts of foot points (F, 2, 3, 3): frames, left/right foot, heel/ball/toe, xyz (metres).

    floor: (F,) or scalar height, None for floor_height(points); cutoff_hz: the velocity smoothing cut-off.

    Each point's resting height is the 5th percentile over frames of its height above the lowest point of its
    foot (clipped to 0..MAX_REST_HEIGHT), so a ball joint a few cm above the sole counts as touching when the
    foot is flat, while a foot held up stays off the floor.
    """
    f = len(points)
    vel = smooth_derivatives(points, fps, cutoff_hz, orders=(1,))[0]
    speed = np.linalg.norm(vel, axis=-1)
    hspeed = np.linalg.norm(vel[..., HORIZONTAL], axis=-1)
    floor = (
        floor_height(points, speed, fps) if floor is None else np.broadcast_to(np.asarray(floor, float), (f,)).copy()
    )
    above = points[..., UP_AXIS] - floor[:, None, None]
    # resting height of each point above its foot's lowest point (a toe joint sits above the sole)
    lowest = np.where(np.isnan(above), np.inf, above).min(axis=2, keepdims=True)
    relative = np.where(np.isfinite(lowest), above - lowest, np.nan)
    seen = np.isfinite(relative).any(axis=0)
    rest = np.zeros(above.shape[1:])
    rest[seen] = np.clip(np.nanpercentile(relative[:, seen], 5.0, axis=0), 0.0, MAX_REST_HEIGHT)
    height = above - rest
    on = (height < HEIGHT_ON) & (speed < SPEED_ON)
    off = (height > HEIGHT_OFF) | (speed > SPEED_OFF) | np.isnan(height) | np.isnan(speed)  # unseen markers
    return Contacts(
        points=points, floor=floor, height=height, speed=speed, horizontal_speed=hspeed, in_contact=hysteresis(on, off)
    )


def _segment_distance(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from 2-D points q to segments a-b (all (..., 2)); a == b gives the point distance."""
    ab = b - a
    t = np.sum((q - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-18)
    closest = a + np.clip(t, 0.0, 1.0)[..., None] * ab
    return np.linalg.norm(q - closest, axis=-1)


def _cross(o, a, b):
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def polygon_distance(q: np.ndarray, pts: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(F,) distance of 2-D points q (F, 2) outside the convex hull of pts (F, P, 2) where mask (F, P); 0 inside.

    NaN where no point is masked or q is NaN.
    """
    n = pts.shape[1]
    dist = np.full(len(q), np.inf)
    for i, j in [(i, i) for i in range(n)] + list(combinations(range(n), 2)):
        d = _segment_distance(q, pts[:, i], pts[:, j])
        dist = np.where(mask[:, i] & mask[:, j], np.minimum(dist, d), dist)
    inside = np.zeros(len(q), bool)
    for i, j, k in combinations(range(n), 3):
        a, b, c = pts[:, i], pts[:, j], pts[:, k]
        area = _cross(a, b, c)
        s1, s2, s3 = _cross(a, b, q), _cross(b, c, q), _cross(c, a, q)
        within = (np.abs(area) > 1e-12) & (((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0)))
        inside |= within & mask[:, i] & mask[:, j] & mask[:, k]
    dist = np.where(inside, 0.0, dist)
    dist[np.isinf(dist) | np.isnan(q).any(axis=1)] = np.nan
    return dist


def sole_outline(points: np.ndarray) -> np.ndarray:
    """(F, 2, 3, 2, 2) ground (x, z) positions of each contact point widened to the foot's breadth.

    Heel, ball and toe lie on the foot's long axis; the sole is wider (Winter 2009: breadth 0.055 of stature,
    0.36 foot lengths), so each point becomes two, HALF_WIDTH[point] foot lengths to either side.
    """
    ground = points[..., HORIZONTAL]
    axis = ground[:, :, 2] - ground[:, :, 0]  # heel -> toe, (F, 2, 2)
    length = np.linalg.norm(axis, axis=-1, keepdims=True)
    lateral = np.stack([-axis[..., 1], axis[..., 0]], axis=-1)  # length-scaled, horizontal
    offset = np.asarray(HALF_WIDTH)[None, None, :, None] * lateral[:, :, None, :] * (length > 1e-9)[:, :, None]
    return np.stack([ground + offset, ground - offset], axis=3)


def support_distance(zmp: np.ndarray, contacts: Contacts) -> np.ndarray:
    """(F,) distance (m) of the ZMP (F, 3) outside the support polygon; 0 inside, NaN in flight."""
    f = len(zmp)
    pts = sole_outline(contacts.points).reshape(f, -1, 2)
    mask = np.repeat(contacts.in_contact.reshape(f, -1), 2, axis=1)
    return polygon_distance(zmp[:, HORIZONTAL], pts, mask)


def moving_average(x: np.ndarray, window: int = 60) -> np.ndarray:
    """Centred moving average over `window` frames along axis 0, ignoring NaN (NaN where a window has none)."""
    x = np.asarray(x, dtype=float)
    ok = ~np.isnan(x)
    total = uniform_filter1d(np.where(ok, x, 0.0), window, axis=0, mode="constant")
    count = uniform_filter1d(ok.astype(float), window, axis=0, mode="constant")
    return np.where(count > 1e-9, total / np.where(count > 1e-9, count, 1.0), np.nan)
